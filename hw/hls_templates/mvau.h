// Matrix-vector units: binary weights (ROM) times a streamed input vector.
#ifndef PBDCAE_MVAU_H
#define PBDCAE_MVAU_H
#include "lane_mac.h"

namespace pbdcae {

// Template parameters of both units:
//   MatrixW       lanes per input vector (conv: 9 * IFMChannels, fc: input features)
//   MatrixH       output channels
//   SIMD          lanes consumed per cycle; divides MatrixW (one input word = SIMD lanes)
//   PE            output channels computed in parallel; divides MatrixH
//   NumVectors    input vectors per frame (conv: output pixels, fc: 1)
//   LaneBits      1 = binary lanes (XNOR-popcount), 8 = uint8 pixel lanes (+-pixel)
//   AccBits       accumulator width, sized by the generator to the layer's range
//   Limb, Limbs   native type and count of the ROM limbs that hold one SIMD-bit weight word
//
// weights[pe][nf * SF + sf]: output channel nf*PE + pe, lanes sf*SIMD .. sf*SIMD + SIMD-1.
// Each vector is read once into input_buf and reused by all MatrixH/PE folds.
// Cycles per frame: NumVectors * (MatrixH / PE) * (MatrixW / SIMD), II = 1.

// Partial sums of one cycle: PE dot products of SIMD lanes, added to acc (reset when sf == 0).
template <unsigned SIMD, unsigned PE, unsigned Words, unsigned LaneBits, unsigned AccBits,
          typename Limb, unsigned Limbs>
void mvau_mac_step(const ap_uint<SIMD * LaneBits>& x, const Limb weights[PE][Words][Limbs],
                   unsigned word, bool first,
                   typename LaneMac<SIMD, LaneBits, AccBits>::acc_t acc[PE]) {
#pragma HLS INLINE
    typedef LaneMac<SIMD, LaneBits, AccBits> Mac;
    for (unsigned pe = 0; pe < PE; pe++) {
#pragma HLS UNROLL
        ap_uint<SIMD> w = weight_word<SIMD, Limb, Limbs>(weights[pe][word]);
        typename Mac::acc_t partial = Mac::dot(w, x);
        acc[pe] = first ? partial : (typename Mac::acc_t)(acc[pe] + partial);
    }
}

// Binary output: bit = (acc >= threshold) per channel -- batch norm + sign folded
// offline (pbdcae_gen.folding).  One MatrixH-bit word per vector, channel c in bit c.
template <unsigned MatrixW, unsigned MatrixH, unsigned SIMD, unsigned PE, unsigned NumVectors,
          unsigned LaneBits, unsigned AccBits, typename Limb, unsigned Limbs>
void mvau_threshold(hls::stream<ap_uint<SIMD * LaneBits> >& in, hls::stream<ap_uint<MatrixH> >& out,
                    const Limb weights[PE][(MatrixH / PE) * (MatrixW / SIMD)][Limbs],
                    const typename LaneMac<SIMD, LaneBits, AccBits>::acc_t thresholds[PE][MatrixH / PE]) {
    const unsigned SF = MatrixW / SIMD;  // input words per vector
    const unsigned NF = MatrixH / PE;    // output folds per vector
    ap_uint<SIMD * LaneBits> input_buf[SF];
    typename LaneMac<SIMD, LaneBits, AccBits>::acc_t acc[PE];
#pragma HLS ARRAY_PARTITION variable=acc complete
    ap_uint<MatrixH> out_word = 0;
    unsigned sf = 0, nf = 0;
    for (unsigned i = 0; i < NumVectors * NF * SF; i++) {
#pragma HLS PIPELINE II=1
        ap_uint<SIMD * LaneBits> x;
        if (nf == 0) {
            x = in.read();
            input_buf[sf] = x;
        } else {
            x = input_buf[sf];
        }
        mvau_mac_step<SIMD, PE, NF * SF, LaneBits, AccBits, Limb, Limbs>(x, weights, nf * SF + sf, sf == 0, acc);
        if (sf == SF - 1) {
            ap_uint<PE> fold_bits;
            for (unsigned pe = 0; pe < PE; pe++) {
#pragma HLS UNROLL
                fold_bits[pe] = acc[pe] >= thresholds[pe][nf];
            }
            // shift the fold in from the top: after NF folds channel nf*PE+pe is bit nf*PE+pe
            if (NF > 1) out_word >>= PE;
            out_word.range(MatrixH - 1, MatrixH - PE) = fold_bits;
            if (nf == NF - 1) out.write(out_word);
        }
        if (++sf == SF) {
            sf = 0;
            if (++nf == NF) nf = 0;
        }
    }
}

// Integer output (the feature layer, binary lanes only): a = 2 * popcount - MatrixW,
// the +-1 dot product, as an OutBits-bit two's-complement field per channel.
// One MatrixH*OutBits-bit word per vector, channel c in bits [c*OutBits, c*OutBits + OutBits).
template <unsigned MatrixW, unsigned MatrixH, unsigned SIMD, unsigned PE, unsigned NumVectors,
          unsigned AccBits, unsigned OutBits, typename Limb, unsigned Limbs>
void mvau_integer(hls::stream<ap_uint<SIMD> >& in, hls::stream<ap_uint<MatrixH * OutBits> >& out,
                  const Limb weights[PE][(MatrixH / PE) * (MatrixW / SIMD)][Limbs]) {
    const unsigned SF = MatrixW / SIMD;
    const unsigned NF = MatrixH / PE;
    const unsigned FoldBits = PE * OutBits;
    ap_uint<SIMD> input_buf[SF];
    ap_uint<AccBits> acc[PE];
#pragma HLS ARRAY_PARTITION variable=acc complete
    ap_uint<MatrixH * OutBits> out_word = 0;
    unsigned sf = 0, nf = 0;
    for (unsigned i = 0; i < NumVectors * NF * SF; i++) {
#pragma HLS PIPELINE II=1
        ap_uint<SIMD> x;
        if (nf == 0) {
            x = in.read();
            input_buf[sf] = x;
        } else {
            x = input_buf[sf];
        }
        mvau_mac_step<SIMD, PE, NF * SF, 1, AccBits, Limb, Limbs>(x, weights, nf * SF + sf, sf == 0, acc);
        if (sf == SF - 1) {
            ap_uint<FoldBits> fold;
            for (unsigned pe = 0; pe < PE; pe++) {
#pragma HLS UNROLL
                ap_int<OutBits> a = (ap_int<AccBits + 2>)acc[pe] * 2 - (int)MatrixW;
                fold.range(pe * OutBits + OutBits - 1, pe * OutBits) = a;
            }
            if (NF > 1) out_word >>= FoldBits;
            out_word.range(MatrixH * OutBits - 1, MatrixH * OutBits - FoldBits) = fold;
            if (nf == NF - 1) out.write(out_word);
        }
        if (++sf == SF) {
            sf = 0;
            if (++nf == NF) nf = 0;
        }
    }
}

}  // namespace pbdcae
#endif
