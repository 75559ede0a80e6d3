// Types shared by every PB-DCAE kernel.
#ifndef PBDCAE_TYPES_H
#define PBDCAE_TYPES_H

// FC vectors and wide channel counts travel as one word.  A generated project sets
// AP_INT_MAX_W to its widest word on both compilers' command lines (run_hls.tcl and the
// C-sim, from project.json); 4096, Vitis HLS's limit, only for use outside a project.
#ifndef AP_INT_MAX_W
#define AP_INT_MAX_W 4096
#endif
#include <ap_int.h>
#include <ap_axi_sdata.h>
#include <hls_stream.h>
#include <stdint.h>

// The one boundary between simulation and synthesis inside the kernels: the first
// statement of every pipelined loop body.  The checking hls::stream stand-in of the
// C-sim (tb/sim_include/hls_stream.h) defines it to count loop iterations, so the read
// and write schedule of each kernel can be recorded for the cycle model; for Vitis
// (csim and synthesis) it is nothing.
#ifndef PBDCAE_LOOP_ITERATION
#define PBDCAE_LOOP_ITERATION()
#endif

namespace pbdcae {

// AXI4-Stream beat of the top function: 32 data bits (AXI DMA needs a power of two).
// Input: one pixel per beat, R in [7:0], G in [15:8], B in [23:16]; output: one
// sign-extended feature integer per beat.  TLAST marks the last beat of a frame.
typedef ap_axiu<32, 1, 1, 1> axis_beat_t;

}  // namespace pbdcae
#endif
