// Types shared by every PB-DCAE kernel.
#ifndef PBDCAE_TYPES_H
#define PBDCAE_TYPES_H

// FC vectors and wide channel counts travel as one word of up to 4096 bits.
// This must precede the first ap_int.h include; Vitis HLS accepts up to 4096.
#ifndef AP_INT_MAX_W
#define AP_INT_MAX_W 4096
#endif
#include <ap_int.h>
#include <ap_axi_sdata.h>
#include <hls_stream.h>
#include <stdint.h>

namespace pbdcae {

// AXI4-Stream beat of the top function: 32 data bits (AXI DMA needs a power of two).
// Input: one pixel per beat, R in [7:0], G in [15:8], B in [23:16]; output: one
// sign-extended feature integer per beat.  TLAST marks the last beat of a frame.
typedef ap_axiu<32, 1, 1, 1> axis_beat_t;

}  // namespace pbdcae
#endif
