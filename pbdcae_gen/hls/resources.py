"""Resource model: LUT, FF, BRAM and DSP *estimates* of a plan, stage by stage.

Analytical, from the structure of the kernels in hw/hls_templates on a LUT6 fabric
(7-series and UltraScale+ alike); every constant below says what it counts.  Two
scale factors (CALIBRATION) are fitted to published FINN designs (hls/calibration.py,
docs/architecture.md "Resource model"), which states how far off the model is on them.
Every figure from here is an estimate until a csynth or implementation report replaces it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# --- compute: counted from the structure of lane_mac.h (every adder one LUT per bit of its
# wider operand, on the carry chain; every register one FF per bit) ----------------------
LIMB_LANES, CHUNK_LANES = 64, 6        # popcount: 64-bit limbs of 6-bit chunks (10 of 6, one of 4)
XNOR_LANES_PER_LUT = 2                 # ~(w ^ x): two 2-input functions per LUT6 (dual output)
PIXEL_BITS = 9                         # a +-pixel term: 8 bits and a sign
# --- memories ---------------------------------------------------------------------------
LUTRAM_WORDS = 64          # one LUT6 is a 64 x 1 ROM/RAM (ROM64X1, RAM64X1S)
LUT_PER_BRAM36 = 300       # storage trade-off: a ROM goes to LUTRAM when that costs fewer LUTs
                           # than this per BRAM36 it saves (about a ZCU102's LUT/BRAM36 ratio, 300)
BRAM18_SHAPES = ((1, 16384), (2, 8192), (4, 4096), (9, 2048), (18, 1024), (36, 512))  # width x depth
URAM_WIDTH, URAM_DEPTH = 72, 4096  # one UltraScale+ URAM288: 4K x 72 (DS891; no other aspect ratio), cascaded
                                   # in 72-bit columns for width and 4K rows for depth
# --- weights from DDR (hls/kinds.py ParamsReader): the m_axi adapter Vitis HLS builds for one
# read-only 64-bit port with 16 outstanding bursts of up to 256 beats: its read-data buffer
# (512 x 64 bits: 2 BRAM18), address channel and burst logic (LUT/FF: assumed, of the order of
# what Vitis HLS reports for such an adapter; an estimate until a csynth report replaces it)
SRL_MAX_DEPTH = 32                 # stream FIFOs deeper than this go to BRAM (one SRL32 a bit up to 32 words)
MAXI_LUT, MAXI_FF, MAXI_BRAM18 = 1_200, 1_800, 2
PARAM_BEAT_BITS = 64               # the parameter image's m_axi word (weight_storage.h: ParamWord)
# --- control ----------------------------------------------------------------------------
STAGE_LUT, STAGE_FF = 120, 150     # one dataflow process: loop counters, stream handshakes, FSM
TOP_LUT, TOP_FF = 700, 1000        # the top: s_axilite control, ap_ctrl_chain, two AXI4-Stream ports
MUX_INPUTS_PER_LUT = 4             # a LUT6 is a 4:1 mux (F7/F8 muxes extend it for free)
# --- calibration: published / model on the designs of hls/calibration.py (geometric mean).
# Those are BNN-PYNQ's finn-hlslib kernels rebuilt with these cost functions, not our kernels:
# the factor stands for what HLS adds around any such datapath (pipeline registers, glue) and
# for the published totals' shells.  tests/test_resources.py checks it equals
# calibration.fitted_scale().
CALIBRATION = {"lut": 1.30, "ff": 1.93}


@dataclass
class Cost:
    """One part's estimate.  BRAM is counted in 18 Kb halves; bram36 = bram18 / 2; URAM in URAM288s."""
    lut: float = 0.0
    ff: float = 0.0
    bram18: int = 0
    dsp: int = 0
    uram: int = 0

    def __add__(self, other: "Cost") -> "Cost":
        return Cost(self.lut + other.lut, self.ff + other.ff, self.bram18 + other.bram18, self.dsp + other.dsp,
                    self.uram + other.uram)

    def scaled(self, n: float) -> "Cost":
        return Cost(self.lut * n, self.ff * n, int(self.bram18 * n), self.dsp * int(n), self.uram * int(n))

    @property
    def bram36(self) -> float:
        return self.bram18 / 2

    def calibrated(self) -> "Cost":
        return Cost(self.lut * CALIBRATION["lut"], self.ff * CALIBRATION["ff"], self.bram18, self.dsp, self.uram)

    def as_dict(self) -> dict:
        return {"lut": round(self.lut), "ff": round(self.ff), "bram36": self.bram36, "dsp": self.dsp,
                "uram": self.uram}


# ------------------------------------------------------------------ memories
def bram18_blocks(width: int, depth: int) -> int:
    """18 Kb block RAMs for a width x depth memory, on the cheapest aspect ratio."""
    if width <= 0 or depth <= 0:
        return 0
    return min(math.ceil(width / w) * math.ceil(depth / d) for w, d in BRAM18_SHAPES)


def uram_blocks(width: int, depth: int) -> int:
    """URAM288s of a width x depth memory: 72-bit columns times 4K-word rows (UltraRAM has one
    aspect ratio, 4K x 72; wider or deeper memories cascade), so a width that fills its columns
    (72, 144, ... bits) wastes none."""
    if width <= 0 or depth <= 0:
        return 0
    return math.ceil(width / URAM_WIDTH) * math.ceil(depth / URAM_DEPTH)


def lutram_luts(width: int, depth: int, ports: int = 1) -> float:
    """LUTs of a width x depth LUT ROM/RAM: 64 words a LUT per bit (ROM64X1), two for a RAM read
    and written in the same cycle (RAM64X1D, ports=2); deeper than 256 words (what F7/F8 muxes
    join for free) adds a LUT mux level."""
    if width <= 0 or depth <= 0:
        return 0.0
    cells = math.ceil(depth / LUTRAM_WORDS)
    return width * (ports * cells + (mux_luts(math.ceil(cells / 4), 1) if cells > 4 else 0))


def memory_impl(width: int, depth: int, ports: int = 1) -> str:
    """'lutram' or 'bram' for one memory: the cheaper at LUT_PER_BRAM36 (the weight ROMs' choice is
    what the generated BIND_STORAGE asks for; line buffers carry none, so there it is the model's guess)."""
    return ("lutram" if lutram_luts(width, depth, ports) <= LUT_PER_BRAM36 * bram18_blocks(width, depth) / 2
            else "bram")


def memory_cost(width: int, depth: int, impl: str | None = None, ports: int = 1) -> Cost:
    impl = impl or memory_impl(width, depth, ports)
    if impl == "lutram":
        return Cost(lut=lutram_luts(width, depth, ports))
    if impl == "uram":
        return Cost(uram=uram_blocks(width, depth))
    return Cost(bram18=bram18_blocks(width, depth))


# ------------------------------------------------------------------ datapath primitives
def value_bits(n: int) -> int:
    """Bits of an unsigned value up to n (pbdcae_types.h: value_bits)."""
    return max(1, int(n).bit_length())


def adder_luts(a_max: int, b_max: int) -> int:
    """A ripple-carry adder of two unsigned operands up to a_max and b_max: one LUT per bit of
    the wider operand (the carry out is the chain's, free)."""
    return value_bits(max(a_max, b_max)) if a_max and b_max else 0


def chunk_luts(bits: int) -> int:
    """The count of a chunk of `bits` lanes (<= 6 inputs): one LUT6 per count bit; one lane is a wire."""
    return value_bits(bits) if bits > 1 else 0


def popcount_tree(lanes: int) -> dict[str, int]:
    """lane_mac.h's popcount of `lanes` bits, counted from its structure: per 64-bit limb 11
    chunks (10 of 6 lanes, one of 4) and the fixed in-limb tree ((c0+c1)+(c2+c3)) +
    ((c4+c5)+(c6+c7)) + ((c8+c9)+c10); then the limb counts pairwise, level by level.  An adder
    with an operand that is constant zero (a chunk past the lanes) is no adder.
    Returns {'chunk_luts', 'adder_luts', 'adders', 'levels'} (adder levels on the longest path)."""
    tally = {"chunk_luts": 0, "adder_luts": 0, "adders": 0}

    def add(a, b):                       # nodes are (largest value, adder levels below)
        if not (a[0] and b[0]):
            return a if a[0] else b
        tally["adder_luts"] += adder_luts(a[0], b[0])
        tally["adders"] += 1
        return (a[0] + b[0], max(a[1], b[1]) + 1)

    limbs = []
    for first in range(0, lanes, LIMB_LANES):
        n = min(LIMB_LANES, lanes - first)
        bits = [max(0, min(6 if j < 10 else 4, n - 6 * j)) for j in range(11)]
        tally["chunk_luts"] += sum(chunk_luts(b) for b in bits)
        c = [(b, 0) for b in bits]
        q0 = add(add(c[0], c[1]), add(c[2], c[3]))
        q1 = add(add(c[4], c[5]), add(c[6], c[7]))
        q2 = add(add(c[8], c[9]), c[10])
        limbs.append(add(add(q0, q1), q2))
    stride = 1
    while stride < len(limbs):
        for l in range(0, len(limbs), 2 * stride):
            if l + stride < len(limbs):
                limbs[l] = add(limbs[l], limbs[l + stride])
        stride *= 2
    return {**tally, "levels": limbs[0][1] if limbs else 0}


def pixel_tree_luts(lanes: int) -> int:
    """LaneMac<SIMD, 8>: the sum of `lanes` +-pixel terms (9-bit signed) as a balanced adder
    tree; the weight bit picks add or subtract inside the first level's LUTs (one LUT per bit),
    and a lane left over at a level passes up unchanged."""
    widths, luts = [PIXEL_BITS] * lanes, 0
    if lanes == 1:
        return PIXEL_BITS                       # the conditional negation alone
    while len(widths) > 1:
        nxt = []
        for i in range(0, len(widths) - 1, 2):
            w = max(widths[i], widths[i + 1])
            luts += w
            nxt.append(w + 1)
        if len(widths) % 2:
            nxt.append(widths[-1])
        widths = nxt
    return luts


def mux_luts(inputs: int, bits: int) -> float:
    """An inputs:1 multiplexer of `bits` bits: a LUT6 is a 4:1 mux, each further level joins 4."""
    if inputs <= 1:
        return 0.0
    return bits * math.ceil((inputs - 1) / (MUX_INPUTS_PER_LUT - 1))


# ------------------------------------------------------------------ kernels
@dataclass
class MvauShape:
    """What the resource model needs of one matrix-vector unit (ours or a published design's)."""
    matrix_w: int
    matrix_h: int
    pe: int
    simd: int
    lane_bits: int         # 1 binary, 8 pixels
    acc_bits: int
    thresholds: bool       # threshold activation (else integer outputs)
    out_bits: int = 1      # bits per output channel
    limb_bits: int = 64    # width of one ROM partition: its element ap_uint<LimbBits>, which HLS sizes it from
    rom_impl: str | None = None        # None: memory_impl decides (what our plans do)
    threshold_impl: str = "lutram"
    storage: str = "rom"               # rom | ram (loaded block/LUT RAM) | uram (loaded UltraRAM) | ddr (streamed)
                                       # (thresholds: constants beside a ROM, else loaded RAM)

    @property
    def sf(self) -> int:
        return self.matrix_w // self.simd

    @property
    def nf(self) -> int:
        return self.matrix_h // self.pe

    @property
    def limbs(self) -> int:
        return math.ceil(self.simd / self.limb_bits)

    def rom_depth(self) -> int:
        return self.nf * self.sf


def weight_rom_cost(m: MvauShape) -> Cost:
    """The weight memory by storage form (weight_storage.h):
      rom   PE x limbs ROMs (one per PE, its own array and file; limbs partitioned), each of
            ap_uint<LimbBits> elements (HLS sizes a memory from its element: LimbBits wide, the
            SIMD lanes shared evenly over ceil(SIMD/64) limbs) and NF*SF deep;
      ram   PE RAMs of ap_uint<SIMD> words, NF*SF deep, in LUTRAM or block RAM as memory_impl
            finds cheaper, written by the load protocol;
      uram  the same PE RAMs in UltraRAM: 72-bit columns x 4K rows each;
      ddr   none on chip: the words arrive from DDR (the reader and its FIFO are costed apart)."""
    if m.storage == "ddr":
        return Cost()
    if m.storage == "uram":
        return memory_cost(m.simd, m.rom_depth(), "uram").scaled(m.pe)
    if m.storage == "ram":
        return memory_cost(m.simd, m.rom_depth(), m.rom_impl).scaled(m.pe)
    return memory_cost(m.limb_bits, m.rom_depth(), m.rom_impl).scaled(m.pe * m.limbs)


def params_reader_cost(word_bits: list[int]) -> dict[str, Cost]:
    """read_params (weight_storage.h read_weight_words, one loop per layer it feeds): the m_axi
    adapter, and per layer a word assembled from 64-bit beats (a register of the beats and a
    shift, one LUT a bit) with its loop counters."""
    parts = {"m_axi adapter": Cost(lut=MAXI_LUT, ff=MAXI_FF, bram18=MAXI_BRAM18)}
    for i, bits in enumerate(word_bits):
        beats = math.ceil(bits / PARAM_BEAT_BITS) * PARAM_BEAT_BITS
        parts[f"word {i}"] = Cost(lut=beats + 40, ff=beats + 40)
    parts["control"] = Cost(lut=STAGE_LUT, ff=STAGE_FF)
    return parts


def lanes_cost(m: MvauShape) -> Cost:
    """The PE dot products of one cycle.  Binary: XNOR (two lanes a LUT), then the popcount tree;
    registers where the II=1 schedule cuts it (assumed: after the chunk counts, 3 bits each, and
    after each limb's count, 7 bits).  Pixels: the +-pixel adder tree, one register cut halfway."""
    if m.lane_bits == 1:
        t = popcount_tree(m.simd)
        xnor = math.ceil(m.simd / XNOR_LANES_PER_LUT)
        chunks = -(-m.simd // CHUNK_LANES)
        ff = 3 * chunks + 7 * -(-m.simd // LIMB_LANES)
        return Cost(lut=m.pe * (xnor + t["chunk_luts"] + t["adder_luts"]), ff=m.pe * ff)
    return Cost(lut=m.pe * pixel_tree_luts(m.simd), ff=m.pe * (PIXEL_BITS + 2) * math.ceil(m.simd / 2))


def mvau_cost(m: MvauShape) -> dict[str, Cost]:
    """The parts of one mvau<Cfg> instance, counted from mvau.h, activations.h and weight_storage.h."""
    parts = {"lanes": lanes_cost(m)}
    # acc[pe] = (sf == 0) ? partial : acc + partial: an adder whose operand is zeroed (folded into
    # the adder's LUTs) and its register
    parts["accumulators"] = Cost(lut=m.pe * m.acc_bits, ff=m.pe * m.acc_bits)
    if m.thresholds:
        # acc >= thresholds[pe][nf]: a carry-chain compare per PE against an NF-deep LUTRAM ROM
        parts["thresholds"] = Cost(lut=m.pe * m.acc_bits, ff=m.pe) + \
            memory_cost(m.acc_bits, m.nf, m.threshold_impl).scaled(m.pe)
        if m.storage != "rom":
            # LoadedThresholdActivation: the same NF-deep memories as RAMs (a LUTRAM's write port
            # comes with its LUTs), plus the load loop: its counters, handshake, the PE write
            # enables and the AccBits data fanned out to every PE RAM (estimate)
            parts["threshold load"] = Cost(lut=STAGE_LUT // 2 + m.pe + m.acc_bits, ff=STAGE_FF // 2)
    else:
        # PassThroughActivation: a = 2 acc - MatrixW, one subtract per PE
        parts["thresholds"] = Cost(lut=m.pe * m.out_bits)
    in_bits = m.simd * m.lane_bits
    if m.nf > 1:
        # input_buf: SF registers of a word, re-read at folds 1.. through an SF:1 mux, and the
        # nf == 0 ? in : input_buf select
        parts["input buffer"] = Cost(lut=mux_luts(m.sf, in_bits) + in_bits, ff=m.sf * in_bits)
    # the output word assembled fold by fold (a shift register when NF > 1)
    out_bits = m.matrix_h * m.out_bits
    parts["output word"] = Cost(lut=out_bits if m.nf > 1 else 0, ff=out_bits)
    parts["weight ROM"] = weight_rom_cost(m)
    parts["control"] = Cost(lut=STAGE_LUT, ff=STAGE_FF)
    return parts


def window_cost(cols: int, channels: int, lane_bits: int, simd: int, impl: str | None = None) -> dict[str, Cost]:
    """sliding_window_3x3: two line-buffer rows (Cols pixel words each, read and written every
    cycle), the 3x3 register window, the padding masks of the new column (top, mid, bot), and
    the mux that picks the emitted word: a 9:1 tap mux then a WordsPerTap:1 word mux when a
    tap spans words, else one WordsPerPixel:1 mux per tap slot of the word."""
    pixel = channels * lane_bits
    word = simd * lane_bits
    if simd <= channels:
        words_per_tap = channels // simd
        pick = mux_luts(9, pixel) + mux_luts(words_per_tap, word)
    else:
        words_per_pixel = 9 * channels // simd
        pick = mux_luts(words_per_pixel, word)
    return {"line buffer": memory_cost(pixel, cols, impl, ports=2).scaled(2),
            "window": Cost(lut=pick + 3 * pixel, ff=9 * pixel + word),
            "control": Cost(lut=STAGE_LUT, ff=STAGE_FF)}


def pool_cost(out_cols: int, channels: int, impl: str | None = None) -> dict[str, Cost]:
    """maxpool_3x3s2 on bits: per channel one LUT each for the output OR (row run | col run | v),
    the row run's next value and the column run's next value; registers for the column run, the
    input and the output word; the row run a dual-port memory of OutCols words."""
    return {"row runs": memory_cost(channels, out_cols, impl, ports=2),
            "or": Cost(lut=3 * channels, ff=3 * channels),
            "control": Cost(lut=STAGE_LUT, ff=STAGE_FF)}


def resize_positions(in_bits: int, out_bits: int) -> int:
    """Where an incoming word can land in resize_words' buffer: OutBits / gcd(InBits, OutBits) slots."""
    return out_bits // math.gcd(in_bits, out_bits)


def adapter_cost(in_bits: int, out_bits: int) -> dict[str, Cost]:
    """resize_words (and the AXI adapters, as the 1:1 case): an InBits + OutBits register; each bit
    is kept, shifted down by OutBits on a write, or loaded from the incoming word (a 2:1 choice,
    one LUT) through a shifter over the word's landing slots, log4(slots) LUT levels (none when
    OutBits divides InBits)."""
    slots = resize_positions(in_bits, out_bits)
    levels = math.ceil(math.log(slots, MUX_INPUTS_PER_LUT)) if slots > 1 else 0
    return {"buffer": Cost(lut=(in_bits + out_bits) * (1 + levels), ff=in_bits + out_bits),
            "control": Cost(lut=STAGE_LUT, ff=STAGE_FF)}


def fifo_cost(depth: int, bits: int, srl_max_depth: int) -> Cost:
    """A stream FIFO: SRL32 shift registers (one LUT per bit per 32 words) up to srl_max_depth,
    else BRAM18 blocks; plus its read/write pointers."""
    if depth <= srl_max_depth:
        return Cost(lut=bits * math.ceil(depth / 32) + 10, ff=bits + 10)
    return Cost(lut=30, ff=40, bram18=bram18_blocks(bits, depth))
