// Matrix-vector unit: binary weights times a streamed input vector, one unit for
// every conv and dense layer.  What becomes of an accumulator is the activation
// policy (activations.h: threshold -> bits, constant or loaded, pass-through -> integers); where the
// weights live is the weight-storage policy (weight_storage.h: ROM, loaded RAM), or, for weights
// streamed from DDR, the weight stream itself (weight_storage.h WeightPort: `weights` is then the
// hls::stream read_params feeds, passed as an argument as finn-hlslib passes its weight streams).
#ifndef PBDCAE_MVAU_H
#define PBDCAE_MVAU_H
#include "activations.h"
#include "lane_mac.h"
#include "weight_storage.h"

namespace pbdcae {

// Cfg (a generated per-layer struct of static const members, src/config.h):
//   MatrixW       lanes per input vector (conv: 9 * IFMChannels, dense: input features)
//   MatrixH       output channels
//   SIMD          lanes consumed per cycle; divides MatrixW (one input word = SIMD lanes)
//   PE            output channels computed in parallel; divides MatrixH
//   NumVectors    input vectors per frame (conv: output pixels, dense: 1)
//   LaneBits      1 = binary lanes (XNOR-popcount), 8 = uint8 pixel lanes (+-pixel)
//   AccBits       accumulator width, sized by the generator to the layer's range
// Output: one MatrixH * Activation::OutBits-bit word per vector, channel c in
// bits [c * OutBits, c * OutBits + OutBits).
// Each vector is read once into input_buf and reused by all MatrixH/PE folds.
// Cycles per frame: NumVectors * (MatrixH / PE) * (MatrixW / SIMD), II = 1.
template <class Cfg, class Weights, class Activation>
void mvau(hls::stream<ap_uint<Cfg::SIMD * Cfg::LaneBits> >& in,
          hls::stream<ap_uint<Cfg::MatrixH * Activation::OutBits> >& out,
          Weights& weights, const Activation& activation) {
    static_assert(Cfg::MatrixW % Cfg::SIMD == 0, "mvau: SIMD must divide MatrixW");
    static_assert(Cfg::MatrixH % Cfg::PE == 0, "mvau: PE must divide MatrixH");
    static_assert(Cfg::LaneBits == 1 || Cfg::LaneBits == 8, "mvau: LaneBits is 1 (binary) or 8 (pixels)");
    static_assert(Cfg::LaneBits == 1 || Cfg::SIMD <= 32, "mvau: at most 32 pixel lanes per word");
    static_assert(Cfg::AccBits >= 2 && Cfg::AccBits < 63, "mvau: AccBits in 2..62");
    static_assert(Cfg::LaneBits != 1 || (1ull << Cfg::AccBits) > Cfg::MatrixW + 1,
                  "mvau: AccBits too narrow for a popcount 0..MatrixW and its threshold MatrixW+1");
    static_assert(Cfg::LaneBits != 8 || (1ull << (Cfg::AccBits - 1)) > 255ull * Cfg::MatrixW + 1,
                  "mvau: AccBits too narrow for a signed pixel sum in [-255 MatrixW, 255 MatrixW + 1]");
    static_assert(Cfg::MatrixH * Activation::OutBits <= AP_INT_MAX_W, "mvau: output word wider than AP_INT_MAX_W");
    const unsigned SF = Cfg::MatrixW / Cfg::SIMD;  // input words per vector
    const unsigned NF = Cfg::MatrixH / Cfg::PE;    // output folds per vector
    const unsigned FoldBits = Cfg::PE * Activation::OutBits;
    const unsigned OutWordBits = Cfg::MatrixH * Activation::OutBits;
    typedef LaneMac<Cfg::SIMD, Cfg::LaneBits, Cfg::AccBits> Mac;

    ap_uint<Cfg::SIMD * Cfg::LaneBits> input_buf[SF];
    // registers, as finn-hlslib's MVAU keeps its input buffer: word sf is written at fold 0 and
    // read at folds 1.. only SF iterations later, which for small SF a RAM's read latency would break
#pragma HLS ARRAY_PARTITION variable=input_buf complete
    typename Mac::acc_t acc[Cfg::PE];
#pragma HLS ARRAY_PARTITION variable=acc complete
    ap_uint<OutWordBits> out_word = 0;
    WeightPort<Cfg, Weights> port;                 // a stream's unpacker state; nothing for a memory
    unsigned sf = 0, nf = 0;
    unsigned tile = 0;                             // nf * SF + sf, counted rather than multiplied
    for (unsigned i = 0; i < Cfg::NumVectors * NF * SF; i++) {
#pragma HLS PIPELINE II=1
        PBDCAE_LOOP_ITERATION();
        ap_uint<Cfg::SIMD * Cfg::LaneBits> x;
        if (nf == 0) {
            x = in.read();
            input_buf[sf] = x;
        } else {
            x = input_buf[sf];
        }
        ap_uint<Cfg::SIMD> w[Cfg::PE];
#pragma HLS ARRAY_PARTITION variable=w complete
        port.fetch(weights, tile, w);
        for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
            typename Mac::acc_t partial = Mac::dot(w[pe], x);
            acc[pe] = (sf == 0) ? partial : (typename Mac::acc_t)(acc[pe] + partial);
        }
        if (sf == SF - 1) {
            ap_uint<FoldBits> fold;
            for (unsigned pe = 0; pe < Cfg::PE; pe++) {
#pragma HLS UNROLL
                fold.range(pe * Activation::OutBits + Activation::OutBits - 1, pe * Activation::OutBits) =
                    activation.activate(nf, pe, acc[pe]);
            }
            // shift the fold in from the top: after NF folds channel nf*PE+pe sits at field nf*PE+pe
            if (NF > 1) out_word >>= FoldBits;
            out_word.range(OutWordBits - 1, OutWordBits - FoldBits) = fold;
            if (nf == NF - 1) out.write(out_word);
        }
        tile = (tile + 1 == NF * SF) ? 0 : tile + 1;
        if (++sf == SF) {
            sf = 0;
            if (++nf == NF) nf = 0;
        }
    }
}

}  // namespace pbdcae
#endif
