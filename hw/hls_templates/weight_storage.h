// Weight-storage policies of the matrix-vector unit (mvau.h).
//
// A policy hands the unit, once per cycle, the SIMD-bit weight word of each of the
// PE output channels for the current (fold, input word) step:
//     void fetch(unsigned index, ap_uint<Cfg::SIMD> w[Cfg::PE])    index = nf * SF + sf
// Bit j of a word is the weight of lane j; bit 1 = +1.
//
// A ROM keeps every word on chip as constants of the bitstream (weights/<layer>_rom.h, generated:
// one memory per PE, each initialized from its own file); LoadedWeights keeps them in on-chip RAM
// (block RAM, LUTRAM or UltraRAM) written at start by the load protocol; weights streamed from DDR
// are a stream argument of the mvau (WeightPort), one PE*SIMD-bit word per cycle unpacked from the
// dense beats read_params (the one m_axi reader of the top) fetches every frame: how a layer whose
// ROM does not fit (FC1 of the paper: about 400 BRAM36) leaves the chip.
#ifndef PBDCAE_WEIGHT_STORAGE_H
#define PBDCAE_WEIGHT_STORAGE_H
#include "lane_mac.h"

namespace pbdcae {

template <unsigned Bytes> struct NativeUint;
template <> struct NativeUint<1> { typedef uint8_t type; };
template <> struct NativeUint<2> { typedef uint16_t type; };
template <> struct NativeUint<4> { typedef uint32_t type; };
template <> struct NativeUint<8> { typedef uint64_t type; };

// The element of a weight ROM (LimbBits <= 64).  HLS sizes a memory from its element type, so
// synthesis sees exactly ap_uint<LimbBits>: no padding lanes in the block RAM.  g++ initializes
// an ap_uint array at run time, element by element (FC1's 262,144 words: over 7 minutes at -O0),
// so the C-sim holds the same values in the narrowest native integer, which g++ initializes at
// compile time; the bits above LimbBits are zero, so every read gives the same word.
// -DPBDCAE_AP_UINT_ROMS gives the C-sim the synthesis form (tests/test_weight_storage.py).
template <unsigned Bits>
struct RomLimb {
#if defined(__SYNTHESIS__) || defined(PBDCAE_AP_UINT_ROMS)
    typedef ap_uint<Bits> type;
#else
    typedef typename NativeUint<(Bits <= 8) ? 1 : (Bits <= 16) ? 2 : (Bits <= 32) ? 4 : 8>::type type;
#endif
};

// One PE's weight ROM: Words words (index nf * SF + sf) of Limbs limbs.
template <class Cfg>
struct RomShape {
    static const unsigned Words = (Cfg::MatrixH / Cfg::PE) * (Cfg::MatrixW / Cfg::SIMD);
    typedef typename RomLimb<Cfg::LimbBits>::type limb_t;
    static_assert(Cfg::LimbBits * Cfg::Limbs >= Cfg::SIMD && Cfg::LimbBits <= 64,
                  "RomShape: Limbs limbs of LimbBits <= 64 bits must hold SIMD lanes");
};

// One SIMD-bit weight word from its ROM limbs; limb l holds lanes l*LimbBits .. l*LimbBits+LimbBits-1.
template <class Cfg>
ap_uint<Cfg::SIMD> weight_word(const typename RomShape<Cfg>::limb_t limbs[Cfg::Limbs]) {
#pragma HLS INLINE
    const unsigned Bits = Cfg::LimbBits;
    if (Cfg::Limbs == 1) return ap_uint<Bits>(limbs[0]);  // the common case: one limb
    ap_uint<Bits * Cfg::Limbs> wide;
    for (unsigned l = 0; l < Cfg::Limbs; l++) {
#pragma HLS UNROLL
        wide.range(Bits * l + Bits - 1, Bits * l) = ap_uint<Bits>(limbs[l]);
    }
    return wide;  // lanes beyond SIMD are zero padding and drop here
}

// The parameter image's word: the m_axi port of pbdcae_encoder reads 64 bits a beat.
typedef ap_uint<64> ParamWord;
static const unsigned ParamBits = 64;
static const unsigned LoadMode = 1;   // the `mode` register: 1 loads the RAM layers and thresholds, then runs a frame

// A layer's weight words in the parameter image are packed densely (pbdcae_board/params.py): word i
// of Bits bits is bits [i * Bits, i * Bits + Bits) of the entry, whose last beat is zero-padded, so
// a frame moves ceil(Words * Bits / 64) beats, the payload's size.  The m_axi reads stay one beat per
// iteration, unconditional (UG1448 214-232: a conditional access keeps Vitis from bursting); whoever
// reads more than one word per beat unpacks:
//   Bits <= 64  read_params forwards the beats; the layer takes a beat when it holds fewer than
//               Bits bits (WordUnpacker), at most one a cycle, and cuts one word a cycle;
//   Bits > 64   read_params cuts whole words (at most one per beat), the layer takes one a cycle.
template <unsigned Bits>
struct PackedWords {
    static const bool LayerUnpacks = Bits <= ParamBits;
    static const unsigned StreamBits = LayerUnpacks ? ParamBits : Bits;   // the stream read_params feeds
    typedef ap_uint<StreamBits> stream_t;
};

// The gearbox between beats of In bits and words of Out bits, In >= Out or In < Out, one beat in
// and at most one word out per step or the reverse.  The fill level is a multiple of G =
// gcd(In, Out) bits, so a beat lands at one of Out / G slots (a bounded shifter), at slot 0 alone
// when Out divides In.  Bits at and above the fill level are zero (shifts bring in zeros), so a
// beat is ORed in.  State only: the stream is each step's argument.
template <unsigned In, unsigned Out>
struct Gearbox {
    static const unsigned G = gcd(In, Out), InSlots = In / G, OutSlots = Out / G;
    ap_uint<In + Out> buf;
    ap_uint<value_bits(InSlots + OutSlots)> fill;   // buffered G-bit slots, < InSlots + OutSlots

    Gearbox() : buf(0), fill(0) {}
    bool has_word() const { return fill >= OutSlots; }
    void put(ap_uint<In> beat) {
#pragma HLS INLINE
        // only while fewer than Out bits are buffered: OutSlots positions
        if (OutSlots == 1) {
            buf = beat;
        } else {
            ap_uint<index_bits(OutSlots)> slot = fill;
            buf |= ap_uint<In + Out>(beat) << (slot * G);
        }
        fill += InSlots;
    }
    ap_uint<Out> take() {
#pragma HLS INLINE
        ap_uint<Out> w = buf.range(Out - 1, 0);
        buf >>= Out;
        fill -= OutSlots;
        return w;
    }
};

// The layer's end of a weight-word stream from read_params: next() is one Bits-bit word a call.
template <unsigned Bits, bool LayerUnpacks = PackedWords<Bits>::LayerUnpacks>
struct WordUnpacker {
    Gearbox<ParamBits, Bits> box;
    ap_uint<Bits> next(hls::stream<ParamWord>& in) {
#pragma HLS INLINE
        if (!box.has_word()) box.put(in.read());   // at most one beat: 64 >= Bits
        return box.take();
    }
};
template <unsigned Bits>
struct WordUnpacker<Bits, false> {
    ap_uint<Bits> next(hls::stream<ap_uint<Bits> >& in) {
#pragma HLS INLINE
        return in.read();
    }
};

// Weights in on-chip RAM, written at start by the load protocol (pbdcae_board/params.py): one
// RAM per PE of ap_uint<SIMD> words (nothing to initialize, so no limb padding), NF*SF deep, in
// block RAM, LUTRAM or UltraRAM as the generated BIND_STORAGE says.  load() takes the layer's
// NF*SF words of PE*SIMD bits (PE weight words, pe 0 lowest) in index order, packed (PackedWords).
template <class Cfg>
struct LoadedWeights {
    static const unsigned Words = (Cfg::MatrixH / Cfg::PE) * (Cfg::MatrixW / Cfg::SIMD);
    static const unsigned WordBits = Cfg::PE * Cfg::SIMD;
    typedef typename PackedWords<WordBits>::stream_t stream_t;

    ap_uint<Cfg::SIMD> words[Cfg::PE][Words];

    void load(hls::stream<stream_t>& in) {
        WordUnpacker<WordBits> unpack;
        for (unsigned i = 0; i < Words; i++) {
#pragma HLS PIPELINE II=1
            ap_uint<WordBits> w = unpack.next(in);
            for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
                words[pe][i] = w.range(pe * Cfg::SIMD + Cfg::SIMD - 1, pe * Cfg::SIMD);
            }
        }
    }

    void fetch(unsigned index, ap_uint<Cfg::SIMD> w[Cfg::PE]) const {
#pragma HLS INLINE
        for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
            w[pe] = words[pe][index];
        }
    }
};

// How the mvau gets each cycle's PE weight words from its `weights` argument.  A memory policy
// (a ROM, LoadedWeights) fetches by index; a stream from read_params (weights streamed from DDR)
// is the mvau's own function argument, as finn-hlslib's Matrix_Vector_Activate_Stream_Batch takes
// its weight stream, and is read here in index order, unpacked: the port holds only the
// unpacker's state, never the stream.
template <class Cfg, class Weights>
struct WeightPort {
    void fetch(Weights& weights, unsigned index, ap_uint<Cfg::SIMD> w[Cfg::PE]) {
#pragma HLS INLINE
        weights.fetch(index, w);
    }
};
template <class Cfg, class Word>
struct WeightPort<Cfg, hls::stream<Word> > {
    static const unsigned WordBits = Cfg::PE * Cfg::SIMD;
    static_assert(Word::width == PackedWords<WordBits>::StreamBits,
                  "WeightPort: a weight stream carries PackedWords<PE * SIMD>::stream_t");
    WordUnpacker<WordBits> unpack;
    void fetch(hls::stream<Word>& in, unsigned, ap_uint<Cfg::SIMD> w[Cfg::PE]) {
#pragma HLS INLINE
        ap_uint<WordBits> word = unpack.next(in);
        for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
            w[pe] = word.range(pe * Cfg::SIMD + Cfg::SIMD - 1, pe * Cfg::SIMD);
        }
    }
};

// read_params' loop for one layer's weight entry: Words words of Bits bits, packed, in
// ceil(Words * Bits / 64) beats, one beat an iteration (a sequential, unconditional read: one
// burst-friendly loop).  Bits <= 64: the beats go out as they are; Bits > 64: cut into words.
template <unsigned Bits, unsigned Words, bool LayerUnpacks = PackedWords<Bits>::LayerUnpacks>
struct ParamReader {
    static const unsigned Beats = (unsigned)((1ull * Bits * Words + ParamBits - 1) / ParamBits);
    static void read(const ParamWord* image, hls::stream<ParamWord>& out) {
        for (unsigned i = 0; i < Beats; i++) {
#pragma HLS PIPELINE II=1
            out.write(image[i]);
        }
    }
};
template <unsigned Bits, unsigned Words>
struct ParamReader<Bits, Words, false> {
    static const unsigned Beats = (unsigned)((1ull * Bits * Words + ParamBits - 1) / ParamBits);
    static void read(const ParamWord* image, hls::stream<ap_uint<Bits> >& out) {
        Gearbox<ParamBits, Bits> box;
        for (unsigned i = 0; i < Beats; i++) {
#pragma HLS PIPELINE II=1
            box.put(image[i]);                       // Bits > 64: fewer than Bits bits are buffered here
            if (box.has_word()) out.write(box.take());
        }
    }
};

template <unsigned Bits, unsigned Words>
void read_weight_words(const ParamWord* image, hls::stream<typename PackedWords<Bits>::stream_t>& out) {
#pragma HLS INLINE
    ParamReader<Bits, Words>::read(image, out);
}

// read_params' loop for one layer's thresholds: Words words of Bits <= 64 bits (activations.h
// LoadedThresholdActivation), one a beat in its low bits; read once, in the load run.
template <unsigned Bits, unsigned Words>
void read_threshold_words(const ParamWord* image, hls::stream<ap_uint<Bits> >& out) {
    static_assert(Bits <= ParamBits, "read_threshold_words: one threshold a 64-bit word");
    for (unsigned i = 0; i < Words; i++) {
#pragma HLS PIPELINE II=1
        out.write(image[i].range(Bits - 1, 0));
    }
}

}  // namespace pbdcae
#endif
