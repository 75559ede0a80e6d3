"""Resource model: LUT, FF, BRAM and DSP *estimates* of a plan, stage by stage.

Analytical, from the structure of the kernels in hw/hls_templates on a LUT6 fabric
(7-series and UltraScale+ alike); every constant below says what it counts.  Besides the
datapath it counts what Vitis HLS builds around it from the code (issue 26, second pass): the
pipeline registers of each II=1 loop at the depth the cycle model assumes (hls/kinds.py), the
registered read port of every LUTRAM, each process's loop counters, valid bits, FSM and stream
handshakes (loop_control), and the top's s_axilite register file and AXI4-Stream register slices
(top_cost).  CALIBRATION (a LUT factor; FF at 1.0, the published designs' block-design FF a
constant of theirs) is fitted to published FINN designs rebuilt with
the same functions (hls/calibration.py, docs/architecture.md "Resource model"), which states how
far off the model is on them.  Every figure from here is an estimate until a csynth or
implementation report replaces it.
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
# --- control (loop_control, top_cost) ---------------------------------------------------
MUX_INPUTS_PER_LUT = 4             # a LUT6 is a 4:1 mux (F7/F8 muxes extend it for free)
LUT_INPUTS = 6                     # a LUT6 compares 6 bits against a constant
# The II=1 loops' pipeline depths are the stage kinds' facts (hls/kinds.py: latency); the kernel
# counts below take theirs as `depth`.
# mvau's stages at depth 6 (mvau.h): 0 input word and ROM address, 1 weight word out of memory,
# XNOR and chunk counts, then the popcount tree, then the accumulate, then the activation and
# the write.  So the tree has depth - MVAU_NON_TREE_STAGES stages of its own.
MVAU_NON_TREE_STAGES = 4
INDEX_BITS = 32                    # an `unsigned` loop index (mvau.h: sf, nf, tile) keeps its 32 bits
BLOCK_FSM_FF, BLOCK_FSM_LUT = 4, 7 # a process's ap_CS_fsm (idle, loop, exit: one-hot) and ap_done_reg;
                                   # next state, ap_ready, ap_idle and ap_done, one LUT each
PORT_LUT = 2                       # a stream port: its empty_n/full_n into the stall condition, and its
                                   # read/write enable out
AXIS_STROBES = 4 + 4               # ap_axiu<32*B,0,0,0> besides TDATA: TKEEP and TSTRB, 4 bits each a 32-bit word,
                                   # and one TLAST
AXIS_REGSLICE_FF, AXIS_REGSLICE_LUT = 2, 4   # a register slice's state (two-entry buffer) and its valid/ready logic
AXILITE_FSM_FF = 5 + 6 + 32        # s_axilite: write (idle, data, resp) and read (idle, data) FSMs one-hot,
                                   # the write address register (6 bits: a 64-byte map) and the read data register
CTRL_REGISTER_BITS = 6 + 1 + 2 + 2 # ap_start, ap_done, ap_idle, ap_ready, ap_continue, auto_restart; GIE; IER; ISR
DATAFLOW_SYNC_FF, DATAFLOW_SYNC_LUT = 2, 2   # per process of the DATAFLOW region: ap_start/ap_done handshake
                                             # registers and the join of its ready/done into the region's
# --- calibration (hls/calibration.py, docs/architecture.md "Resource model"), fitted on BNN-PYNQ's
# finn-hlslib designs rebuilt with these cost functions (their layers at their folding, their
# streams, width converters, m_axi and s_axilite), not our kernels.  LUT: a factor, the geometric
# mean of published / structural (a shell term fits the two designs no better, +6.1 % / -5.6 %
# against +6.3 % / -5.9 %).  FF: factor 1.0 and a constant the published totals have besides the
# kernel (calibration.SHELL_FF: BNN-PYNQ's block design and implementation flow), which fits both
# designs to 0.2 % where a factor (1.57) leaves +6.4 % / -6.0 %; that constant belongs to the
# published designs only, so an estimate of ours is structural x CALIBRATION and holds no shell
# of ours (AXI DMA, interconnect, reset of vivado/build_bd.tcl).
# tests/test_resources.py checks both against calibration.fits().
CALIBRATION = {"lut": 1.19, "ff": 1.0}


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
    """A memory by its implementation.  LUTRAM: its LUTs, and a register of its width on the read
    port (Vitis HLS's rom_1p / ram_s2p cores at latency 1 register q0 in fabric flip-flops; a
    block RAM or UltraRAM holds its read data in the primitive's own output latch, no FF)."""
    impl = impl or memory_impl(width, depth, ports)
    if impl == "lutram":
        return Cost(lut=lutram_luts(width, depth, ports), ff=width if depth > 0 and width > 0 else 0)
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


def popcount_tree(lanes: int, cuts: tuple[int, ...] = ()) -> dict[str, int]:
    """lane_mac.h's popcount of `lanes` bits, counted from its structure: per 64-bit limb 11
    chunks (10 of 6 lanes, one of 4) and the fixed in-limb tree ((c0+c1)+(c2+c3)) +
    ((c4+c5)+(c6+c7)) + ((c8+c9)+c10); then the limb counts pairwise, level by level.  An adder
    with an operand that is constant zero (a chunk past the lanes) is no adder.
    Returns {'chunk_luts', 'adder_luts', 'adders', 'levels'} (adder levels on the longest path),
    'chunk_bits' (the chunk counts' bits), and with `cuts` (adder levels after which the pipeline
    registers the tree) 'cut_bits': the bits of every value crossing a cut (an edge from a node
    at level <= L into an adder above L; a value that waits for a deeper operand is registered too)."""
    tally = {"chunk_luts": 0, "adder_luts": 0, "adders": 0, "chunk_bits": 0, "cut_bits": 0}

    def add(a, b):                       # nodes are (largest value, adder levels below)
        if not (a[0] and b[0]):
            return a if a[0] else b
        tally["adder_luts"] += adder_luts(a[0], b[0])
        tally["adders"] += 1
        level = max(a[1], b[1]) + 1
        for child in (a, b):
            tally["cut_bits"] += value_bits(child[0]) * sum(1 for cut in cuts if child[1] <= cut < level)
        return (a[0] + b[0], level)

    limbs = []
    for first in range(0, lanes, LIMB_LANES):
        n = min(LIMB_LANES, lanes - first)
        bits = [max(0, min(6 if j < 10 else 4, n - 6 * j)) for j in range(11)]
        tally["chunk_luts"] += sum(chunk_luts(b) for b in bits)
        tally["chunk_bits"] += sum(value_bits(b) for b in bits if b)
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


def tree_cuts(levels: int, stages: int) -> tuple[int, ...]:
    """Adder levels after which a tree of `levels` levels spread over `stages` pipeline stages is
    registered: evenly, stages - 1 cuts (none when it fits one stage or has no adders)."""
    if stages <= 1 or levels <= 1:
        return ()
    return tuple(sorted({max(1, min(levels - 1, round(k * levels / stages))) for k in range(1, stages)}))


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


def eq_luts(bits: int) -> int:
    """A test of `bits` bits against a constant (a loop bound, a wrap): a LUT6 per 6 bits, and one
    more LUT to join the groups when there are several."""
    if bits <= 0:
        return 0
    groups = math.ceil(bits / LUT_INPUTS)
    return groups + (math.ceil((groups - 1) / (LUT_INPUTS - 1)) if groups > 1 else 0)


def counter_cost(bits: int) -> Cost:
    """An index register with its increment (one LUT a bit on the carry chain) and its wrap or
    exit test."""
    return Cost(lut=bits + eq_luts(bits), ff=bits) if bits > 0 else Cost()


def loop_control(trips: int, counters: tuple[int, ...] = (), depth: int = 1, ports: int = 2) -> Cost:
    """The control Vitis HLS builds for one dataflow process whose body is one II=1 loop: the
    loop's own iteration counter (value_bits(trips) wide: it holds the bound at the exit test); each index
    the body keeps (`counters`: their declared widths, an `unsigned` 32); the pipeline's valid
    bits ap_enable_reg_pp0_iter1..depth-1 (one FF and one enable LUT each); the block FSM
    (BLOCK_FSM_*); each stream port's handshake into the stall condition (PORT_LUT)."""
    c = counter_cost(value_bits(trips))
    for bits in counters:
        c = c + counter_cost(bits)
    return c + Cost(lut=BLOCK_FSM_LUT + (depth - 1) + PORT_LUT * ports, ff=BLOCK_FSM_FF + (depth - 1))


def axis_regslice(data_bits: int) -> Cost:
    """The register slice Vitis HLS puts on a top-level AXI4-Stream port (register_mode both, its
    default): two entries of the payload (TDATA and the sidebands) and their state; one LUT a
    payload bit selects the entry, a few more the valid/ready logic."""
    payload = data_bits + AXIS_STROBES * data_bits // 32 + 1
    return Cost(lut=payload + AXIS_REGSLICE_LUT, ff=2 * payload + AXIS_REGSLICE_FF)


def axilite_cost(registers: list[int]) -> Cost:
    """An s_axilite slave (Vitis HLS's control adapter) with these register widths (bits actually
    stored): its FSMs, address and read-data registers; the stored bits; the read mux (the 32-bit
    rdata picks one of the registers' words, 4:1 a LUT) and a write decode per 32-bit word."""
    words = sum(math.ceil(b / 32) for b in registers)
    return Cost(lut=mux_luts(words, 32) + words * eq_luts(6), ff=AXILITE_FSM_FF + sum(registers))


def top_cost(axis_bits: list[int], registers: list[int], processes: int) -> Cost:
    """The top function's own hardware: the s_axilite control with its registers (ap_ctrl_chain's
    and the arguments'), a register slice per AXI4-Stream port, and the DATAFLOW region's
    start/done synchronisation of each process."""
    c = axilite_cost(registers) + Cost(lut=DATAFLOW_SYNC_LUT * processes, ff=DATAFLOW_SYNC_FF * processes)
    for bits in axis_bits:
        c = c + axis_regslice(bits)
    return c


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
    vectors: int = 1                   # input vectors per frame (the loop's trip count: vectors x NF x SF)

    @property
    def sf(self) -> int:
        return self.matrix_w // self.simd

    @property
    def nf(self) -> int:
        return self.matrix_h // self.pe

    @property
    def limbs(self) -> int:
        return math.ceil(self.simd / self.limb_bits)

    @property
    def mvau_trips(self) -> int:
        return self.vectors * self.nf * self.sf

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


def params_reader_cost(weights: list[tuple[int, int]], thresholds: list[tuple[int, int]] = ()) -> dict[str, Cost]:
    """read_params (weight_storage.h ParamReader, read_threshold_words): the m_axi adapter, then
    one loop per layer and word kind it feeds, `weights` and `thresholds` as (word bits, words).
    A weight loop reads its packed beats, ceil(words x bits / 64), one an iteration: at most 64
    bits a word it forwards the beat (its 64-bit register), wider it cuts words in the gearbox
    of `gearbox_cost` (fill level its index); a threshold loop takes a word's low bits from each
    beat.  Each loop: two stages, the m_axi read and the layer's stream (the process FSM's states)."""
    parts = {"m_axi adapter": Cost(lut=MAXI_LUT, ff=MAXI_FF, bram18=MAXI_BRAM18)}
    for i, (bits, words) in enumerate(weights):
        beats = math.ceil(bits * words / PARAM_BEAT_BITS)
        if bits <= PARAM_BEAT_BITS:
            parts[f"weights {i}"] = Cost(ff=PARAM_BEAT_BITS) + loop_control(beats, (), 2, 2)
        else:
            parts[f"weights {i}"] = gearbox_cost(PARAM_BEAT_BITS, bits) + loop_control(
                beats, (gearbox_fill_bits(PARAM_BEAT_BITS, bits),), 2, 2)
    for i, (bits, words) in enumerate(thresholds):
        parts[f"thresholds {i}"] = Cost(ff=bits) + loop_control(words, (), 2, 2)
    return parts


def gearbox_fill_bits(in_bits: int, out_bits: int) -> int:
    """The fill level of weight_storage.h Gearbox / resize_words, counted in gcd-bit slots."""
    return value_bits((in_bits + out_bits) // math.gcd(in_bits, out_bits))


def gearbox_cost(in_bits: int, out_bits: int) -> Cost:
    """An InBits + OutBits register (weight_storage.h Gearbox, resize_words): each bit kept,
    shifted down by OutBits on a take, or ORed from the incoming word (a 2:1 choice, one LUT)
    through a shifter over the word's landing slots, log4(slots) LUT levels (none when OutBits
    divides InBits)."""
    slots = resize_positions(in_bits, out_bits)
    levels = math.ceil(math.log(slots, MUX_INPUTS_PER_LUT)) if slots > 1 else 0
    return Cost(lut=(in_bits + out_bits) * (1 + levels), ff=in_bits + out_bits)


def unpacker_cost(word_bits: int) -> Cost:
    """A layer's end of a packed weight stream (weight_storage.h WordUnpacker): words of at most
    64 bits cut from the beats by a Gearbox<64, word_bits> inside the layer's loop, its fill
    level a counter of that loop; wider words arrive whole (nothing)."""
    if word_bits > PARAM_BEAT_BITS:
        return Cost()
    return gearbox_cost(PARAM_BEAT_BITS, word_bits) + counter_cost(gearbox_fill_bits(PARAM_BEAT_BITS, word_bits))


def lanes_cost(m: MvauShape, depth: int) -> Cost:
    """The PE dot products of one cycle.  Binary: XNOR (two lanes a LUT), then the popcount tree.
    Registers where the II=1 pipeline of `depth` stages cuts it (stage 1 ends with
    the chunk counts; the tree's adder levels are spread evenly over the depth -
    MVAU_NON_TREE_STAGES stages left to it, tree_cuts; its sum, value_bits(SIMD), is registered
    into the accumulate stage).  Pixels: the +-pixel adder tree, one register cut halfway."""
    if m.lane_bits == 1:
        stages = depth - MVAU_NON_TREE_STAGES
        t = popcount_tree(m.simd, tree_cuts(popcount_tree(m.simd)["levels"], stages))
        xnor = math.ceil(m.simd / XNOR_LANES_PER_LUT)
        ff = t["chunk_bits"] + t["cut_bits"] + (value_bits(m.simd) if t["adders"] else 0)
        return Cost(lut=m.pe * (xnor + t["chunk_luts"] + t["adder_luts"]), ff=m.pe * ff)
    return Cost(lut=m.pe * pixel_tree_luts(m.simd), ff=m.pe * (PIXEL_BITS + 2) * math.ceil(m.simd / 2))


def mvau_cost(m: MvauShape, *, depth: int) -> dict[str, Cost]:
    """The parts of one mvau<Cfg> instance, counted from mvau.h, activations.h and weight_storage.h,
    its loop pipelined `depth` stages deep."""
    parts = {"lanes": lanes_cost(m, depth)}
    # acc[pe] = (sf == 0) ? partial : acc + partial: an adder whose operand is zeroed (folded into
    # the adder's LUTs) and its register
    parts["accumulators"] = Cost(lut=m.pe * m.acc_bits, ff=m.pe * m.acc_bits)
    if m.thresholds:
        # acc >= thresholds[pe][nf]: a carry-chain compare per PE against an NF-deep LUTRAM ROM
        parts["thresholds"] = Cost(lut=m.pe * m.acc_bits, ff=m.pe) + \
            memory_cost(m.acc_bits, m.nf, m.threshold_impl).scaled(m.pe)
        if m.storage != "rom":
            # LoadedThresholdActivation: the same NF-deep memories as RAMs (a LUTRAM's write port
            # comes with its LUTs), plus the load loop (one AccBits word per channel: its counter,
            # FSM and stream port), the PE write enables and the AccBits data fanned out to every PE RAM
            parts["threshold load"] = loop_control(m.matrix_h, (), 2, 1) + Cost(lut=m.pe + m.acc_bits)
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
    # pipeline registers besides the lanes': the input word x waits one stage for its weight word
    # (the memory's read latency), and what the last stages use of the iteration travels with it
    # through every stage: nf (the threshold address), sf == 0 (accumulate or restart), sf == SF-1
    # (activate) and nf == NF-1 (write)
    carried = (value_bits(m.nf - 1) if m.nf > 1 else 0) + 3
    parts["pipeline"] = Cost(ff=in_bits + carried * (depth - 1))
    # the loop: i, and sf, nf, tile where they count (a constant-zero index is folded away);
    # ports in, out and (non-ROM weights) the weight stream
    idx = tuple(INDEX_BITS for n in (m.sf, m.nf, m.sf * m.nf) if n > 1)
    parts["control"] = loop_control(m.mvau_trips, idx, depth, 2 + (m.storage != "rom"))
    return parts


def index_bits(n: int) -> int:
    """Bits of an index over n values (pbdcae_types.h: index_bits); 0 for n = 1, a constant HLS folds away."""
    return 0 if n <= 1 else max(1, (n - 1).bit_length())


def window_cost(rows: int, cols: int, channels: int, lane_bits: int, simd: int,
                impl: str | None = None, *, depth: int) -> dict[str, Cost]:
    """sliding_window_3x3: two line-buffer rows (Cols pixel words each, read and written every
    cycle), the 3x3 register window, the padding masks of the new column (top, mid, bot), and
    the mux that picks the emitted word: a 9:1 tap mux then a WordsPerTap:1 word mux when a
    tap spans words, else one WordsPerPixel:1 mux per tap slot of the word.  Its loop:
    Rows x Cols x WordsPerPixel + Rows + Cols + 1 iterations, indices r, c (value_bits(Rows+1),
    value_bits(Cols+1)), k, ky and kx (2 bits each) and part, as sliding_window.h declares them."""
    pixel = channels * lane_bits
    word = simd * lane_bits
    words_per_tap = channels // simd if simd <= channels else 1
    words_per_pixel = 9 * channels // simd
    if simd <= channels:
        pick = mux_luts(9, pixel) + mux_luts(words_per_tap, word)
    else:
        pick = mux_luts(words_per_pixel, word)
    counters = (value_bits(rows + 1), value_bits(cols + 1), index_bits(words_per_pixel), 2, 2,
                index_bits(words_per_tap))
    trips = rows * cols * words_per_pixel + rows + cols + 1
    return {"line buffer": memory_cost(pixel, cols, impl, ports=2).scaled(2),
            "window": Cost(lut=pick + 3 * pixel, ff=9 * pixel + word),
            "control": loop_control(trips, counters, depth)}


def pool_cost(rows: int, cols: int, channels: int, impl: str | None = None,
              out_cols: int | None = None, *, depth: int) -> dict[str, Cost]:
    """maxpool_3x3s2 on bits of a Rows x Cols map: per channel one LUT each for the output OR
    (row run | col run | v), the row run's next value and the column run's next value; registers
    for the column run, the input and the output word; the row run a dual-port memory of OutCols
    words.  Its loop: Rows x Cols iterations, indices r and c (value_bits(Rows), value_bits(Cols))."""
    out_cols = out_cols or (cols - 3) // 2 + 1
    return {"row runs": memory_cost(channels, out_cols, impl, ports=2),
            "or": Cost(lut=3 * channels, ff=3 * channels),
            "control": loop_control(rows * cols, (value_bits(rows), value_bits(cols)), depth)}


def resize_positions(in_bits: int, out_bits: int) -> int:
    """Where an incoming word can land in resize_words' buffer: OutBits / gcd(InBits, OutBits) slots."""
    return out_bits // math.gcd(in_bits, out_bits)


def adapter_cost(in_bits: int, out_bits: int, trips: int, *, depth: int) -> dict[str, Cost]:
    """resize_words (and the AXI adapters, as the 1:1 case): an InBits + OutBits register; each bit
    is kept, shifted down by OutBits on a write, or loaded from the incoming word (a 2:1 choice,
    one LUT) through a shifter over the word's landing slots, log4(slots) LUT levels (none when
    OutBits divides InBits).  Its loop: `trips` iterations (InWords + OutWords), the fill level
    (value_bits(InSlots + OutSlots)) its index."""
    return {"buffer": gearbox_cost(in_bits, out_bits),
            "control": loop_control(trips, (gearbox_fill_bits(in_bits, out_bits),), depth)}


def fifo_cost(depth: int, bits: int, srl_max_depth: int) -> Cost:
    """A stream FIFO: SRL32 shift registers (one LUT per bit per 32 words) up to srl_max_depth,
    else BRAM18 blocks; plus its read/write pointers."""
    if depth <= srl_max_depth:
        return Cost(lut=bits * math.ceil(depth / 32) + 10, ff=bits + 10)
    return Cost(lut=30, ff=40, bram18=bram18_blocks(bits, depth))
