"""Published binarized dataflow designs against the resource model, for the same folding.

Each design is rebuilt from its published layer shapes and folding with the primitives of
hls.resources (the model estimates what *our* kernels would cost at that folding, which is
the question a plan asks), and compared with the published post-place utilization.  They are
BNN-PYNQ's finn-hlslib kernels, not ours (a generic multiply-add popcount, their own window
and pool units, weights loaded at run time into ap_uint<SIMD> block RAMs): the fit says how
much a post-place total exceeds a structural count of that shape of datapath, nothing more.  The
rebuild has what both their code and ours build (issue 26, second pass): the layers, the streams
between them at their declared depths (top.cpp's STREAM pragmas, else 2) and their width
converters (resize_words' count), the loops' control and pipeline registers, and the IP's own
interfaces: its s_axilite register file (the arguments of BlackBoxJam) and its one m_axi bundle
(hostmem, read and written: the m_axi adapter of resources.py) with the Mem2Stream and
Stream2Mem loops.  The published totals also hold the block design's AXI interconnect and
reset (axi_mem_intercon, the GP0 interconnect, rst_ps7), and BNN-PYNQ builds with
Flow_PerfOptimized_high (equivalent registers kept), synthesis retiming and AggressiveExplore
phys_opt (register replication), which no code here describes.  fits() compares two one-parameter
forms per resource on the two designs (a factor; factor 1.0 plus a constant shell) and reports each
design's residual, which tests the form (one parameter, two points: not exact by construction):
FF takes the shell form (SHELL_FF, BNN-PYNQ's block design and flow: both designs short by ~13.3 k FF
at factor 1.0, residuals +0.2 % / -0.2 %, against +6.4 % / -6.0 % for a factor of 1.57); LUT keeps
the factor (1.19: +6.3 % / -5.9 %; a shell of 4.5 k LUT leaves +6.1 % / -5.6 %: the two points do
not tell the forms apart, the shortfalls 2.9 k and 6.0 k are no more a constant than the ratios 1.12
and 1.27 are one, so the factor stays, the larger estimate for our kernels).  SHELL_FF is a term of the published designs
only: resources.CALIBRATION carries the factors to our estimates, no shell.
docs/architecture.md prints the table."""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import resources as R
from .kinds import Mvau, Pool, Resize, Window

# What BNN-PYNQ's published totals hold besides their HLS kernel, as one constant fitted on the two
# designs (fits()["ff"]["shell"]: the mean of published - structural FF, (13,263 + 13,399) / 2): its
# block design's axi_mem_intercon (HP0, width and protocol converters), GP0 interconnect and rst_ps7,
# and Flow_PerfOptimized_high / retiming / AggressiveExplore register replication.  Ours is not in it.
SHELL_FF = 13_331

# The model must land within these of every published figure (after calibration).
TOLERANCE = {"lut": 0.25, "ff": 0.25, "bram36": 0.25}


@dataclass(frozen=True)
class Published:
    name: str
    device: str
    source: str
    layers: tuple          # ("conv", H, W, Cin, Cout, PE, SIMD, lane_bits, thresholds) | ("fc", MW, MH, PE, SIMD, thr)
    pools: tuple           # (in_rows, in_cols, out_cols, channels) of each 2x2 max-pool
    streams: tuple         # (bits, depth) of each stream of DoCompute (top.cpp)
    converters: tuple      # (in_bits, out_bits, words in) of each StreamingDataWidthConverter / width adapter
    in_words: int          # 64-bit words Mem2Stream reads per frame, and Stream2Mem writes (out_words)
    out_words: int
    lut: int
    ff: int
    bram36: float          # "Block RAM Tile" of the Vivado report: RAMB36 + RAMB18 / 2
    memory: str = "bram"   # where the design keeps weights and line buffers (BNN-PYNQ loads weights at
                           # run time into block RAM, so every PE's weight memory is BRAM however shallow)

    def parts(self) -> dict[str, R.Cost]:
        """The rebuild, part by part (uncalibrated)."""
        out: dict[str, R.Cost] = {}

        def put(name, parts):
            for k, c in parts.items():
                out[f"{name} {k}"] = c
        processes = 2 + len(self.converters) + len(self.pools)        # Mem2Stream, Stream2Mem, ...
        for i, lay in enumerate(self.layers):
            if lay[0] == "conv":
                _, h, w, cin, cout, pe, simd, lb, thr = lay
                mw = 9 * cin
                shape = R.MvauShape(mw, cout, pe, simd, lb, _acc_bits(mw, lb), thr, limb_bits=simd,
                                    rom_impl=self.memory, vectors=(h - 2) * (w - 2))    # no padding: (H-2)^2 outputs
                put(f"L{i} window", R.window_cost(h, w, cin, lb, simd, self.memory, depth=Window.latency))
                processes += 2
            else:
                _, mw, mh, pe, simd, thr = lay
                shape = R.MvauShape(mw, mh, pe, simd, 1, _acc_bits(mw, 1), thr,
                                    out_bits=1 if thr else 16, limb_bits=simd,   # finn-hlslib: ap_uint<SIMD> words
                                    rom_impl=self.memory)
                processes += 1
            put(f"L{i} mvau", R.mvau_cost(shape, depth=Mvau.latency))
        for i, (rows, cols, out_cols, ch) in enumerate(self.pools):
            put(f"pool{i}", R.pool_cost(rows, cols, ch, out_cols=out_cols, depth=Pool.latency))
        for i, (a, b, words) in enumerate(self.converters):
            put(f"converter{i}", R.adapter_cost(a, b, words + words * a // b, depth=Resize.latency))
        for i, (bits, depth) in enumerate(self.streams):
            out[f"stream{i}"] = R.fifo_cost(depth, bits, R.SRL_MAX_DEPTH)
        # Mem2Stream / Stream2Mem: a 64-bit word through a loop each, over the one m_axi bundle
        out["Mem2Stream"] = R.loop_control(self.in_words, (), 2) + R.Cost(ff=64)
        out["Stream2Mem"] = R.loop_control(self.out_words, (), 2) + R.Cost(ff=64)
        out["m_axi adapter"] = R.Cost(lut=R.MAXI_LUT, ff=R.MAXI_FF, bram18=R.MAXI_BRAM18)
        # BlackBoxJam's s_axilite: ap_ctrl_hs's bits, in and out (32-bit offsets on the Zynq-7000),
        # doInit, targetLayer, targetMem, targetInd, targetThresh, val (64), numReps
        out["top"] = R.top_cost([], [R.CTRL_REGISTER_BITS, 32, 32, 1, 32, 32, 32, 32, 64, 32], processes)
        return out

    def model(self, calibrated: bool = True) -> R.Cost:
        """The rebuild's total; calibrated: x CALIBRATION plus the published design's own shell (SHELL_FF)."""
        total = sum(self.parts().values(), R.Cost())
        return total.calibrated() + R.Cost(ff=SHELL_FF) if calibrated else total


def _acc_bits(mw: int, lane_bits: int) -> int:
    return (mw + 1).bit_length() if lane_bits == 1 else (255 * mw + 1).bit_length() + 1


_BNN_PYNQ = "Xilinx/BNN-PYNQ @d39c1c7, bnn/src/network/{net}/hw/config.h and {net}/README.md (Vivado 2018.2)"

DESIGNS = (
    Published(
        "BNN-PYNQ CNV W1A1", "xc7z020 (Pynq-Z1/Z2), 100 MHz", _BNN_PYNQ.format(net="cnvW1A1"),
        (("conv", 32, 32, 3, 64, 16, 3, 8, True), ("conv", 30, 30, 64, 64, 32, 32, 1, True),
         ("conv", 14, 14, 64, 128, 16, 32, 1, True), ("conv", 12, 12, 128, 128, 16, 32, 1, True),
         ("conv", 5, 5, 128, 256, 4, 32, 1, True), ("conv", 3, 3, 256, 256, 1, 32, 1, True),
         ("fc", 256, 512, 1, 4, True), ("fc", 512, 512, 1, 8, True), ("fc", 512, 64, 4, 1, False)),
        ((28, 28, 14, 64), (10, 10, 5, 128)),
        # inter0 .. inter10 and memOutStrm, STREAM depths of top.cpp (2 where none is given)
        ((64, 2), (192, 2), (24, 128), (64, 128), (64, 2), (64, 128), (128, 128), (128, 2), (128, 81),
         (256, 1), (256, 1), (64, 128), (64, 3), (64, 2)),
        # 64 -> 192 -> 24 bits at the input (3,072 bytes a frame); the last layer's 16 x 4-bit output
        # words widened to 64 bits (WidthAdjustedOutputStream)
        ((64, 192, 384), (192, 24, 128), (64, 64, 16)),
        384, 16,
        26_072, 41_312, 124),
    Published(
        "BNN-PYNQ LFC W1A1", "xc7z020 (Pynq-Z1/Z2), 100 MHz", _BNN_PYNQ.format(net="lfcW1A1"),
        (("fc", 832, 1024, 32, 64, True), ("fc", 1024, 1024, 64, 32, True),
         ("fc", 1024, 1024, 32, 64, True), ("fc", 1024, 64, 16, 8, False)),
        (),
        # memInStrm (1024 deep), inter0 .. inter2 (512 / PE deep), memOutStrm (1024)
        ((64, 1024), (32, 16), (64, 8), (32, 16), (64, 1024)),
        (),
        13, 1,
        28_360, 33_470, 110),
)


def fits() -> dict[str, dict]:
    """The two one-parameter forms per resource, fitted on DESIGNS, with each design's residual
    (model / published - 1): "factor", published = f x structural (f the geometric mean of the
    ratios); "shell", published = structural + s (s the mean of the differences)."""
    out = {}
    for key in ("lut", "ff"):
        pub = [getattr(d, key) for d in DESIGNS]
        st = [getattr(d.model(calibrated=False), key) for d in DESIGNS]
        f = math.exp(sum(math.log(p / m) for p, m in zip(pub, st)) / len(pub))
        s = sum(p - m for p, m in zip(pub, st)) / len(pub)
        out[key] = {"factor": f, "factor_residuals": [m * f / p - 1 for p, m in zip(pub, st)],
                    "shell": s, "shell_residuals": [(m + s) / p - 1 for p, m in zip(pub, st)]}
    return out


def fitted_scale() -> dict[str, float]:
    """What CALIBRATION holds: LUT the factor form's f; FF 1.0 (its shell, SHELL_FF, stays with the
    published designs)."""
    return {"lut": fits()["lut"]["factor"], "ff": 1.0}


def calibration_rows() -> list[dict]:
    rows = []
    for d in DESIGNS:
        m = d.model()
        rows.append({"design": d.name, "device": d.device, "source": d.source,
                     "published": {"lut": d.lut, "ff": d.ff, "bram36": d.bram36},
                     "estimate": {"lut": round(m.lut), "ff": round(m.ff), "bram36": m.bram36},
                     "error": {"lut": m.lut / d.lut - 1, "ff": m.ff / d.ff - 1, "bram36": m.bram36 / d.bram36 - 1}})
    return rows
