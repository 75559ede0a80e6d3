// Weight-storage policies of the matrix-vector unit (mvau.h).
//
// A policy hands the unit, once per cycle, the SIMD-bit weight word of each of the
// PE output channels for the current (fold, input word) step:
//     void fetch(unsigned index, ap_uint<Cfg::SIMD> w[Cfg::PE])    index = nf * SF + sf
// Bit j of a word is the weight of lane j; bit 1 = +1.
//
// A ROM keeps every word on chip as constants of the bitstream (weights/<layer>_rom.h, generated:
// one memory per PE, each initialized from its own file); LoadedWeights keeps them in on-chip RAM
// (block RAM, LUTRAM or UltraRAM) written at start by the load protocol; StreamedWeights takes
// them from DDR as one PE*SIMD-bit stream word per cycle, which read_params (the one m_axi reader
// of the top) fetches every frame: how a layer whose ROM does not fit (FC1 of the paper: about
// 400 BRAM36) leaves the chip.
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

// Weights in on-chip RAM, written at start by the load protocol (pbdcae_board/params.py): one
// RAM per PE of ap_uint<SIMD> words (nothing to initialize, so no limb padding), NF*SF deep, in
// block RAM, LUTRAM or UltraRAM as the generated BIND_STORAGE says.  load() takes the layer's
// NF*SF words of PE*SIMD bits (PE weight words, pe 0 lowest) in index order.
template <class Cfg>
struct LoadedWeights {
    static const unsigned Words = (Cfg::MatrixH / Cfg::PE) * (Cfg::MatrixW / Cfg::SIMD);
    typedef ap_uint<Cfg::PE * Cfg::SIMD> word_t;

    ap_uint<Cfg::SIMD> words[Cfg::PE][Words];

    void load(hls::stream<word_t>& in) {
        for (unsigned i = 0; i < Words; i++) {
#pragma HLS PIPELINE II=1
            word_t w = in.read();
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

// Weights streamed from DDR: every fetch takes the next PE*SIMD-bit word that read_params
// writes (index order, NF*SF words a frame for a dense layer); the FIFO between them, sized by
// the generator, rides out the DDR latency.  index is implied by the order.
template <class Cfg>
struct StreamedWeights {
    typedef ap_uint<Cfg::PE * Cfg::SIMD> word_t;
    hls::stream<word_t>& in;

    void fetch(unsigned, ap_uint<Cfg::SIMD> w[Cfg::PE]) {
#pragma HLS INLINE
        word_t word = in.read();
        for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
            w[pe] = word.range(pe * Cfg::SIMD + Cfg::SIMD - 1, pe * Cfg::SIMD);
        }
    }
};

// The parameter image's word: the m_axi port of pbdcae_encoder reads 64 bits a beat.
typedef ap_uint<64> ParamWord;
static const unsigned LoadMode = 1;   // the `mode` register: 1 loads the RAM layers and thresholds, then runs a frame

// read_params' loop for one image entry: Words words of Bits bits (a layer's weight words, or
// its thresholds, one a word: activations.h LoadedThresholdActivation), each from ceil(Bits / 64)
// consecutive words of the image (lowest bits first), in one burst-friendly sequential loop.
template <unsigned Bits, unsigned Words>
void read_weight_words(const ParamWord* image, hls::stream<ap_uint<Bits> >& out) {
    const unsigned Beats = (Bits + 63) / 64;
    ap_uint<64 * Beats> word = 0;
    unsigned beat = 0;
    for (unsigned i = 0; i < Words * Beats; i++) {
#pragma HLS PIPELINE II=1
        ParamWord b = image[i];
        if (Beats == 1) {
            word = b;
        } else {
            // shift the beat in from the top: after Beats beats, beat 0 sits in bits 63:0
            word = (word >> 64) | (ap_uint<64 * Beats>(b) << (64 * (Beats - 1)));
        }
        if (++beat == Beats) {
            beat = 0;
            out.write(word.range(Bits - 1, 0));
        }
    }
}

}  // namespace pbdcae
#endif
