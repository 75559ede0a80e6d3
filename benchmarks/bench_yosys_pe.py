"""Each distinct PE datapath of a plan through a real synthesizer: Yosys `synth_xilinx`, against
the resource model's LUT count of the same unit.  A benchmark, not a test (`make test` never runs
it): it needs Debian's `yosys` (0.23 here) and takes minutes for the wide PEs.

A PE is what one mvau lane group computes per cycle (hw/hls_templates/lane_mac.h, mvau.h,
activations.h): binary lanes XNOR -> popcount -> accumulate -> threshold compare (or the integer
output's 2 acc - N), pixel lanes (conv1) the +-pixel sum -> accumulate -> compare.  Each is written
as a small Verilog module at the plan's widths in the kernel's own structure: the popcount's 6-lane
chunks as truth tables (one LUT6 per count bit, as the model assumes) and its fixed balanced tree of
adders, each a `+` that synth_xilinx maps to a carry chain with one LUT a bit, as HLS RTL is; the
inputs and the accumulator registered, the tree combinational (LUTs only are compared).  `--flat`
writes the popcount as one sum instead, which Yosys may restructure.

The model's unit (resources.py, structural count, uncalibrated): lanes_cost / PE + the accumulator
(AccBits) + the compare (AccBits) or the integer output (OutBits).  Its estimate is 1.19 x that
(CALIBRATION['lut'], fitted on two BNN-PYNQ designs).  Yosys is not Vivado: its LUT counts are a
second opinion on the structure, not the implementation's figure.

Caveats of this first version (docs/architecture.md, "LUT figures"): Yosys 0.23 maps the chunk
tables partly through MUXF7-9 (the XNOR merged into 12-input functions), and the pixel PE's
`w ? p : -p` terms come out at 5-8x the model, far from any other unit: both are as likely this
script's Verilog form as the model's error, and neither has been checked against Vivado.

    python benchmarks/bench_yosys_pe.py                   # zcu102 default and max plans' foldings
    python benchmarks/bench_yosys_pe.py --plan default --flat
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from conftest import get_model                                   # noqa: E402  (the random paper-preset model)
from pbdcae_gen.hls import resources as R                        # noqa: E402
from pbdcae_gen.hls.boards import BOARDS                         # noqa: E402
from pbdcae_gen.hls.kinds import Mvau, mvau_shape                # noqa: E402
from pbdcae_gen.hls.plan import Fold, make_plan                  # noqa: E402
from pbdcae_gen.vision.export import model_to_bundle             # noqa: E402

# the foldings of docs/architecture.md (planner's zcu102 plans of the paper preset; PE x SIMD)
PLANS = {
    "default": {"conv1": (1, 9), "conv2": (2, 32), "conv3": (1, 64), "conv4": (2, 32), "fc1": (16, 16), "fc2": (1, 1)},
    "max": {"conv1": (32, 27), "conv2": (16, 288), "conv3": (8, 576), "conv4": (4, 1152), "fc1": (16, 49), "fc2": (1, 4)},
}
FAMILY = {"zynqmp": "xcup", "zynq7": "xc7"}
LIMB = 64


def _chunk_table(name: str, src: str, n: int) -> list[str]:
    """A chunk's count of n <= 6 bits as a case table: abc maps each count bit to one LUT."""
    bits = R.value_bits(n)
    lines = [f"  reg [{bits - 1}:0] {name};", f"  always @* case ({src})"]
    lines += [f"    {n}'d{v}: {name} = {bits}'d{bin(v).count('1')};" for v in range(1 << n)]
    return lines + ["  endcase"]


def _tree(simd: int, body: list[str]) -> tuple[str, int]:
    """lane_mac.h's popcount of m[simd-1:0] as Verilog wires: (name of the sum, its max value)."""
    count = [0]

    def add(a, b):
        if not (a[1] and b[1]):
            return a if a[1] else b
        count[0] += 1
        name, top = f"s{count[0]}", a[1] + b[1]
        body.append(f"  (* keep *) wire [{R.value_bits(top) - 1}:0] {name} = {a[0]} + {b[0]};")
        return (name, top)

    limbs = []
    for first in range(0, simd, LIMB):
        n = min(LIMB, simd - first)
        c = []
        for j in range(11):
            k = max(0, min(6 if j < 10 else 4, n - 6 * j))
            lo = first + 6 * j
            name = f"c{first}_{j}"
            if k == 1:
                body.append(f"  wire {name} = m[{lo}];")
            elif k > 1:
                body.extend(_chunk_table(name, f"m[{lo + k - 1}:{lo}]", k))
            c.append((name, k))
        q0 = add(add(c[0], c[1]), add(c[2], c[3]))
        q1 = add(add(c[4], c[5]), add(c[6], c[7]))
        q2 = add(add(c[8], c[9]), c[10])
        limbs.append(add(add(q0, q1), q2))
    stride = 1
    while stride < len(limbs):
        for i in range(0, len(limbs), 2 * stride):
            if i + stride < len(limbs):
                limbs[i] = add(limbs[i], limbs[i + stride])
        stride *= 2
    return limbs[0]


def _pixel_tree(simd: int, body: list[str]) -> str:
    """LaneMac<SIMD, 8>: sum of w ? p : -p over 9-bit signed terms, a balanced tree."""
    nodes = []
    for i in range(simd):
        body.append(f"  wire signed [8:0] t{i} = w[{i}] ? $signed({{1'b0, x[{8 * i + 7}:{8 * i}]}}) "
                    f": -$signed({{1'b0, x[{8 * i + 7}:{8 * i}]}});")
        nodes.append((f"t{i}", 9))
    k = 0
    while len(nodes) > 1:
        nxt = []
        for i in range(0, len(nodes) - 1, 2):
            k += 1
            w = max(nodes[i][1], nodes[i + 1][1]) + 1
            body.append(f"  (* keep *) wire signed [{w - 1}:0] p{k} = {nodes[i][0]} + {nodes[i + 1][0]};")
            nxt.append((f"p{k}", w))
        if len(nodes) % 2:
            nxt.append(nodes[-1])
        nodes = nxt
    return nodes[0][0]


def verilog(lane_bits: int, simd: int, acc_bits: int, thresholds: bool, out_bits: int, flat: bool) -> str:
    xw = simd * lane_bits
    body = []
    if lane_bits == 8:
        total = _pixel_tree(simd, body)
    elif flat:
        body += [f"  reg [{R.value_bits(simd) - 1}:0] pc;", "  integer i;",
                 f"  always @* begin pc = 0; for (i = 0; i < {simd}; i = i + 1) pc = pc + m[i]; end"]
        total = "pc"
    else:
        total = _tree(simd, body)[0]
    sign = "signed " if lane_bits == 8 else ""
    out = (["  always @(posedge clk) y <= $signed(nxt) >= $signed(t);"] if lane_bits == 8 else
           ["  always @(posedge clk) y <= nxt >= t;"]) if thresholds else \
        [f"  always @(posedge clk) y <= (nxt <<< 1) - {simd};"]
    ywidth = 1 if thresholds else out_bits
    return "\n".join([
        f"module pe(input clk, input first, input [{simd - 1}:0] w_in, input [{xw - 1}:0] x_in,",
        f"          input [{acc_bits - 1}:0] t, output reg [{ywidth - 1}:0] y);",
        f"  reg [{simd - 1}:0] w; reg [{xw - 1}:0] x; reg {sign}[{acc_bits - 1}:0] acc;",
        "  always @(posedge clk) begin w <= w_in; x <= x_in; end",
        f"  wire [{simd - 1}:0] m = ~(w ^ x[{simd - 1}:0]);" if lane_bits == 1 else "",
        *body,
        f"  wire {sign}[{acc_bits - 1}:0] nxt = first ? {total} : acc + {total};",
        "  always @(posedge clk) acc <= nxt;",
        *out,
        "endmodule", ""])


def yosys_luts(text: str, family: str, work: Path) -> tuple[int, int, float]:
    """(LUT1..6 cells, MUXF7..9 cells, seconds) of synth_xilinx out of context (no I/O buffers)."""
    src, stat = work / "pe.v", work / "stat.txt"
    src.write_text(text)
    t = time.time()
    subprocess.run(["yosys", "-q", "-p", f"read_verilog {src}; synth_xilinx -family {family} -noiopad -top pe; "
                    f"tee -q -o {stat} stat"], capture_output=True, text=True, check=True)
    out = stat.read_text()
    luts = sum(int(n) for n in re.findall(r"^\s+LUT[1-6]\s+(\d+)\s*$", out, re.M))
    muxes = sum(int(n) for n in re.findall(r"^\s+MUXF[7-9]\s+(\d+)\s*$", out, re.M))
    return luts, muxes, time.time() - t


def model_unit(m) -> float:
    """The resource model's LUT of one PE's datapath (structural: lanes, accumulator, compare)."""
    shape = mvau_shape(m)
    lanes = R.lanes_cost(shape, Mvau.latency).lut / m.fold.pe
    return lanes + m.acc_bits + (m.acc_bits if not m.integer_output else m.out_bits)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plan", choices=[*PLANS, "both"], default="both")
    ap.add_argument("--board", default="zcu102", choices=sorted(BOARDS))
    ap.add_argument("--flat", action="store_true", help="the popcount as one sum (Yosys builds its own tree)")
    args = ap.parse_args()
    if not shutil.which("yosys"):
        print("yosys not found: apt-get install -y yosys (Debian 0.23 was used)")
        return 1
    family = FAMILY[BOARDS[args.board].family]
    bundle = model_to_bundle(get_model("paper"))
    seen = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in (PLANS if args.plan == "both" else [args.plan]):
            plan = make_plan(bundle, {k: Fold(*v) for k, v in PLANS[name].items()}, board=args.board)
            print(f"\n{name} plan, {args.board} ({family}), Yosys synth_xilinx (not Vivado); model = resources.py "
                  f"structural count, estimate = x {R.CALIBRATION['lut']}")
            print(f"{'layer':6} {'PE':>4} {'SIMD':>5} {'acc':>4} {'model/PE':>9} {'est/PE':>8} {'yosys/PE':>9} "
                  f"{'yosys/model':>11} {'yosys/est':>9} {'MUXF':>5} {'s':>5}")
            tot_model = tot_yosys = 0.0
            for m in plan.matrices:
                key = (m.lane_bits, m.fold.simd, m.acc_bits, not m.integer_output, m.out_bits)
                if key not in seen:
                    seen[key] = yosys_luts(verilog(*key, args.flat), family, Path(tmp))
                luts, muxes, secs = seen[key]
                unit = model_unit(m)
                tot_model += unit * m.fold.pe
                tot_yosys += luts * m.fold.pe
                print(f"{m.name:6} {m.fold.pe:4} {m.fold.simd:5} {m.acc_bits:4} {unit:9.0f} "
                      f"{unit * R.CALIBRATION['lut']:8.0f} {luts:9d} {luts / unit:11.2f} "
                      f"{luts / (unit * R.CALIBRATION['lut']):9.2f} {muxes:5d} {secs:5.1f}")
            print(f"{'PEs':6} {'':>4} {'':>5} {'':>4} {tot_model:9.0f} {tot_model * R.CALIBRATION['lut']:8.0f} "
                  f"{tot_yosys:9.0f} {tot_yosys / tot_model:11.2f} {tot_yosys / (tot_model * R.CALIBRATION['lut']):9.2f}"
                  "   (all PEs of the plan's six layers)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
