// Activation policies of the matrix-vector unit (mvau.h): what becomes of a
// finished accumulator.  Each policy has
//     static const unsigned OutBits;                    bits per output channel
//     ap_uint<OutBits> activate(unsigned nf, unsigned pe, acc_t acc) const;
// for output channel nf*PE + pe, where acc_t = LaneMac<SIMD, LaneBits, AccBits>::acc_t:
// the popcount of XNOR(w, x) for binary lanes, the signed sum of +-pixel for pixel lanes.
#ifndef PBDCAE_ACTIVATIONS_H
#define PBDCAE_ACTIVATIONS_H
#include "lane_mac.h"

namespace pbdcae {

// Batch norm + sign, folded offline into one threshold per channel
// (pbdcae_gen/vision/threshold.py): bit = (acc >= threshold); 1 = +1.  Channels
// with gamma < 0 had their weights negated, so every channel compares the same way.
// Binary lanes compare in the popcount domain: ceil((T + MatrixW) / 2) for the +-1
// threshold T (pbdcae_gen/hls/plan.py:popcount_threshold).
template <class Cfg>
struct ThresholdActivation {
    static const unsigned OutBits = 1;
    typedef typename LaneMac<Cfg::SIMD, Cfg::LaneBits, Cfg::AccBits>::acc_t acc_t;

    acc_t thresholds[Cfg::PE][Cfg::MatrixH / Cfg::PE];   // [pe][nf]

    ap_uint<1> activate(unsigned nf, unsigned pe, const acc_t& acc) const {
#pragma HLS INLINE
        return acc >= thresholds[pe][nf];
    }
};

// Pass-through (the feature layer): the +-1 dot product itself as an OutBits-bit
// two's-complement field; for binary lanes a = 2 * popcount - MatrixW.
//   Cfg::OutBits  holds [-MatrixW, MatrixW] (binary) or the pixel sum's range
template <class Cfg>
struct PassThroughActivation {
    static const unsigned OutBits = Cfg::OutBits;
    static_assert(Cfg::OutBits >= 2 && Cfg::OutBits <= 32, "PassThroughActivation: OutBits in 2..32");
    static_assert(Cfg::LaneBits != 1 || (1ull << (Cfg::OutBits - 1)) > Cfg::MatrixW,
                  "PassThroughActivation: OutBits too narrow for [-MatrixW, MatrixW]");
    typedef typename LaneMac<Cfg::SIMD, Cfg::LaneBits, Cfg::AccBits>::acc_t acc_t;

    ap_uint<OutBits> activate(unsigned, unsigned, const acc_t& acc) const {
#pragma HLS INLINE
        ap_int<Cfg::AccBits + 2> a = acc;
        if (Cfg::LaneBits == 1) a = a * 2 - (int)Cfg::MatrixW;
        ap_int<OutBits> field = a;
        return field;
    }
};

}  // namespace pbdcae
#endif
