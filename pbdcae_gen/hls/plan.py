"""Hardware plan of an encoder bundle: per-layer folding (PE, SIMD), accumulator
widths, weight ROM layout, the dataflow stages of the top function, and the
II=1 cycle estimates.  numpy only; the C++ text is rendered by hls.render."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from golden.bundle import CONV, POOL, Bundle, Layer
from pbdcae_board import params

from ..common.errors import PbdcaeError
from . import resources as R
from .boards import DEFAULT_BOARD, board as get_board
from .kinds import KINDS, Boundary, estimate_rows, mvau_shape

MAX_WORD_BITS = 4096      # widest ap_uint word the HLS code uses (AP_INT_MAX_W): every stream word within it
DEFAULT_CLOCK_MHZ = 200.0
DEFAULT_TARGET_FPS = 100.0   # >= 30 fps with margin for stalls the II=1 count ignores
MAX_BINARY_SIMD = 64
LARGE_ROM_BRAM36 = 32
MAX_ROM_ENTRIES = 1 << 20  # planner: a ROM layer's initializer at most this many limbs (g++ ~15-20 us an entry
                           # here, csynth's time grows with it too): fc1 of the paper at SIMD >= 16
ROM_READ_LATENCY = 1      # cycles of a weight read that kinds.Mvau.latency includes (assumed: HLS's BRAM/LUTRAM ROM)
BEAT_PIXELS = (1, 2, 4)   # pixels per AXI4-Stream input beat: 32-, 64- or 128-bit MM2S
DMA_SLACK = 0.10          # the planner widens the beat until the DMA idles this much of a frame
DEFAULT_DEPTH = 2         # Vitis HLS's depth for a stream without a STREAM pragma
SRL_MAX_DEPTH = R.SRL_MAX_DEPTH   # deeper FIFOs go to BRAM (one SRL32 per bit up to 32 words)
STORAGE_FORMS = ("rom", "ram", "uram", "ddr")   # where a layer's weights live (weight_storage.h)
LOADED = ("ram", "uram")  # written into on-chip RAM through the load protocol at start
PARAM_BEAT_BITS = R.PARAM_BEAT_BITS
DDR_LATENCY_CYCLES = 256  # assumed read latency of the HP port and DRAM at the PL clock (estimate): the
                          # streamed weights' FIFO holds this many cycles of words


@dataclass(frozen=True)
class Fold:
    pe: int
    simd: int

    def __str__(self):
        return f"PE={self.pe} SIMD={self.simd}"


def divisors(n: int) -> list[int]:
    return [d for d in range(1, n + 1) if n % d == 0]


@dataclass
class MatrixLayer:
    """A conv or dense layer as a matrix-vector unit."""
    layer: Layer
    fold: Fold
    matrix_w: int          # lanes per input vector
    matrix_h: int          # output channels
    num_vectors: int       # output pixels (conv) or 1 (dense)
    lane_bits: int         # 1 binary, 8 pixels
    in_word_lanes: int     # lanes of the incoming stream word (conv: channels; dense: previous word)
    storage: str = "rom"   # STORAGE_FORMS
    ddr_bits_per_cycle: float = 0.0   # streamed weights: what the board's HP port gives (boards.py, estimate)

    @property
    def name(self) -> str:
        return self.layer.name

    @property
    def sf(self) -> int:
        return self.matrix_w // self.fold.simd

    @property
    def nf(self) -> int:
        return self.matrix_h // self.fold.pe

    @property
    def stage_kinds(self) -> tuple[str, str]:
        """The kinds of the layer's two stages (hls/kinds.py): the feed (window or resize), the mvau."""
        return ("window" if self.is_conv else "resize", "mvau")

    @property
    def dataflow_kinds(self) -> tuple[str, ...]:
        """The kinds of the stages the layer adds to the dataflow region: its two, and after an
        integer output the AXI output adapter (write_features: a stage, but no part of the layer's cost)."""
        return self.stage_kinds + (("write_features",) if self.integer_output else ())

    @property
    def cycles(self) -> int:
        """Cycles per frame of the mvau: output pixels x out-channels/PE x in-lanes/SIMD at II=1
        (trip count), or, with weights streamed from DDR, as long as the HP port takes to deliver
        them when that is longer (hls/kinds.py Mvau.trips)."""
        return KINDS["mvau"].trips(self)

    @property
    def weight_word_bits(self) -> int:
        """Bits of one fetch: the PE weight words of one (fold, input word) step."""
        return self.fold.pe * self.fold.simd

    @property
    def weight_stream_bits(self) -> int:
        """Width of the stream from read_params: 64-bit beats where a weight word is at most a beat
        (the layer unpacks them), else whole weight words (weight_storage.h PackedWords)."""
        return max(self.weight_word_bits, PARAM_BEAT_BITS)

    @property
    def param_words(self) -> int:
        """64-bit words of the parameter image for the layer's weights, packed densely: the beats
        read_params moves per pass (weight_storage.h ParamReader; pbdcae_board/params.py)."""
        return params.packed_words(self.weight_words, self.weight_word_bits)

    @property
    def weight_words(self) -> int:
        """Weight words of the layer (NF * SF): what the load protocol writes, or DDR streams a frame."""
        return self.nf * self.sf

    @property
    def loaded(self) -> bool:
        return self.storage in LOADED

    @property
    def streamed(self) -> bool:
        return self.storage == "ddr"

    @property
    def thresholds_loaded(self) -> bool:
        """The thresholds live where the weights do: constants beside a ROM, else in on-chip RAM
        written by the load protocol (activations.h LoadedThresholdActivation), so a bitstream whose
        weights are not constants does not hold a bundle's thresholds either."""
        return self.storage != "rom" and not self.integer_output

    @property
    def threshold_word_bits(self) -> int:
        """Bits of one threshold word of the load protocol: one threshold (params.py)."""
        return self.acc_bits

    @property
    def threshold_domain(self) -> str:
        """What the hardware compares a threshold with (pbdcae_board/params.py)."""
        return "popcount" if self.lane_bits == 1 else "sum"

    def ddr_cycles(self) -> int:
        """Cycles the HP port takes to deliver one frame's weight words (estimate from boards.py)."""
        if not self.streamed or self.ddr_bits_per_cycle <= 0:
            return 0
        bits = self.param_words * PARAM_BEAT_BITS * self.num_vectors     # dense beats, the payload rounded up
        return int(np.ceil(bits / self.ddr_bits_per_cycle))

    def weight_fifo_depth(self) -> int:
        """Stream words (weight_stream_bits) of the FIFO between read_params and a streamed mvau:
        DDR_LATENCY_CYCLES of them at the port's rate (at least 2, the words of one burst the
        reader has under way)."""
        per_word = self.weight_stream_bits / max(self.ddr_bits_per_cycle, 1e-9)
        return max(2, int(np.ceil(DDR_LATENCY_CYCLES / per_word)))

    @property
    def feed_cycles(self) -> int:
        """Trip count of the stage feeding the mvau (the window's or the resize adapter's)."""
        return KINDS[self.stage_kinds[0]].trips(self)

    @property
    def stage_cycles(self) -> int:
        """Trip count of the layer's slower stage (feed or mvau): what the layer costs the frame."""
        return max(KINDS[k].trips(self) for k in self.stage_kinds)

    @property
    def integer_output(self) -> bool:
        return self.layer.output == "integer"

    @property
    def acc_bits(self) -> int:
        """Accumulator (and threshold) width: unsigned popcount for binary lanes, signed for pixels."""
        n = self.matrix_w
        if self.lane_bits == 1:
            return (n + 1).bit_length()          # popcount 0..N, threshold 0..N+1
        return (255 * n + 1).bit_length() + 1    # acc and threshold in [-255N, 255N+1]

    @property
    def out_bits(self) -> int:
        """Field width of an integer output, a in [-N, N]."""
        return self.matrix_w.bit_length() + 1

    @property
    def limbs(self) -> int:
        """Limbs per SIMD-bit weight word of a ROM: one per 64 lanes (a limb's initializer is one
        integer literal, so at most 64 bits)."""
        return -(-self.fold.simd // 64)

    @property
    def limb_bits(self) -> int:
        """Width of a weight-ROM limb, the element HLS sizes each ROM from: the SIMD lanes shared
        evenly over the limbs (ap_uint<LimbBits>), so a word pads fewer than Limbs bits (none when
        Limbs divides SIMD, and none at SIMD <= 64)."""
        return -(-self.fold.simd // self.limbs)

    @property
    def sim_limb_bits(self) -> int:
        """The native integer the g++ C-sim holds a limb in (weight_storage.h RomLimb)."""
        return next(b for b in (8, 16, 32, 64) if self.limb_bits <= b)

    @property
    def in_word_bits(self) -> int:
        """Bits of a word of the stream feeding this layer (conv: one pixel; dense: the previous word)."""
        return self.in_word_lanes * self.lane_bits

    @property
    def in_words(self) -> int:
        """Stream words per input vector of a dense layer (the resize adapter's count)."""
        return self.matrix_w // self.in_word_lanes

    @property
    def is_conv(self) -> bool:
        return self.layer.kind == CONV

    @property
    def taps_per_word(self) -> str:
        """Window taps in one input word: '1/k' when a tap is split over k words, '-' for dense layers."""
        if not self.is_conv:
            return "-"
        c = self.in_word_lanes
        return f"{self.fold.simd // c}" if self.fold.simd >= c else f"1/{c // self.fold.simd}"

    def hw_thresholds(self) -> np.ndarray:
        """Thresholds in the domain the hardware compares in, shaped (PE, NF)."""
        t = params.hw_thresholds(self.layer.thresholds, self.matrix_w, self.threshold_domain)
        return t.reshape(self.nf, self.fold.pe).T

    def rom_limbs(self) -> np.ndarray:
        """Weights as ROM limbs (PE, NF*SF, limbs), each in the C-sim's native integer: channel
        nf*PE+pe, word sf = lanes sf*SIMD..; limb l holds lanes l*LimbBits .. l*LimbBits+LimbBits-1,
        lane j of a limb in its bit j; 1 = +1; bits above SIMD zero."""
        bits, limbs, native = self.limb_bits, self.limbs, self.sim_limb_bits
        simd, pe = self.fold.simd, self.fold.pe
        w = self.layer.weights > 0                                      # (H, W) bits
        words = w.reshape(self.matrix_h, self.sf, simd)
        padded = np.zeros((self.matrix_h, self.sf, limbs, native), dtype=bool)
        flat = np.zeros((self.matrix_h, self.sf, limbs * bits), dtype=bool)
        flat[:, :, :simd] = words
        padded[:, :, :, :bits] = flat.reshape(self.matrix_h, self.sf, limbs, bits)
        raw = np.packbits(padded, axis=3, bitorder="little")           # bytes, little-endian
        vals = raw.reshape(self.matrix_h, self.sf, limbs * (native // 8)).copy().view(f"<u{native // 8}")
        vals = vals.reshape(self.matrix_h, self.sf, limbs)
        return vals.reshape(self.nf, pe, self.sf, limbs).transpose(1, 0, 2, 3).reshape(pe, self.nf * self.sf, limbs)

    @property
    def rom_impl(self) -> str:
        """The weight memory's BIND_STORAGE impl: for a ROM 'lutram' or 'bram', whichever the resource
        model finds cheaper for one LimbBits-wide (ap_uint<LimbBits>, the width HLS gives the memory),
        NF*SF-deep ROM; for a loaded RAM the same choice at SIMD bits wide (an ap_uint<SIMD> element);
        'uram' for UltraRAM; 'none' when streamed from DDR."""
        if self.storage == "uram":
            return "uram"
        if self.storage == "ddr":
            return "none"
        width = self.fold.simd if self.storage == "ram" else self.limb_bits
        return R.memory_impl(width, self.nf * self.sf)

    @property
    def rom_latency(self) -> int:
        """Read latency asked of the weight memory (BIND_STORAGE latency=N; 0: HLS's own choice, which
        the cycle model takes as ROM_READ_LATENCY).  Block RAM: 3 when one PE's memory is
        LARGE_ROM_BRAM36 blocks or more (its cascade's output mux gets a register of its own after the
        blocks' output registers), 2 when the layer's memories together are (spread far over the die:
        the blocks' output registers); UltraRAM cascades of 8 or more per layer: 2."""
        if self.rom_impl == "uram":
            return 2 if R.weight_rom_cost(mvau_shape(self)).uram >= 8 else 0
        if self.rom_impl != "bram":
            return 0
        if self.rom_bram36_per_pe() >= LARGE_ROM_BRAM36:
            return 3
        return 2 if self.rom_bram36() >= LARGE_ROM_BRAM36 else 0

    @property
    def rom_entries(self) -> int:
        """Limbs in the ROM initializers of the layer (every PE's file together)."""
        return self.matrix_h * self.sf * self.limbs

    @property
    def rom_extra_cycles(self) -> int:
        """Cycles the weight read adds to the mvau loop's pipeline depth beyond the read latency the
        cycle model's mvau depth assumes (kinds.Mvau: ROM_READ_LATENCY)."""
        return max(0, self.rom_latency - ROM_READ_LATENCY)

    def rom_bram36(self) -> float:
        """BRAM36 of the weight ROMs (resource-model estimate; 0 when they are LUTRAM)."""
        return R.weight_rom_cost(mvau_shape(self)).bram36

    def rom_bram36_per_pe(self) -> float:
        """BRAM36 behind one PE's weight word (resource-model estimate)."""
        return self.rom_bram36() / self.fold.pe


@dataclass
class Stage:
    """One process of the dataflow region, as data: hls.render turns it into a C++ function
    (the kernel call for each kind lives in layers.cpp.j2)."""
    kind: str              # read_pixels | window | resize | mvau | pool | write_features
    name: str              # C++ function name
    layer: str             # bundle layer whose config struct (<layer>_cfg) it instantiates
    in_bits: int           # stream word widths
    out_bits: int
    comment: str
    boundary: Boundary | None = None


@dataclass
class PixelInput:
    """What the AXI input stage (read_pixels) instantiates: the first layer's map, and the beat."""
    layer: Layer
    beat_pixels: int
    dataflow_kinds = ("read_pixels",)

    @property
    def name(self) -> str:
        return self.layer.name


@dataclass
class PoolLayer:
    """A 3x3/2 max-pool stage's numbers."""
    layer: Layer
    stage_kinds = dataflow_kinds = ("pool",)

    @property
    def name(self) -> str:
        return self.layer.name


@dataclass
class HardwarePlan:
    DEFAULT_DEPTH = DEFAULT_DEPTH
    SRL_MAX_DEPTH = SRL_MAX_DEPTH
    bundle: Bundle
    matrices: list[MatrixLayer]
    stages: list[Stage]
    clock_mhz: float
    board: str = DEFAULT_BOARD
    beat_pixels: int = 1                              # pixels per AXI input beat (BEAT_PIXELS)
    fifo_depths: dict = field(default_factory=dict)   # stream -> words (hls.dataflow sizes them); else 2
    modelled: dict = field(default_factory=dict)      # cycle-model figures hls.dataflow.throughput recorded

    @property
    def part(self) -> str:
        return get_board(self.board).part

    @property
    def layers(self) -> list:
        """MatrixLayer / PoolLayer per bundle layer, in order: the config structs of src/config.h."""
        by_name = {m.name: m for m in self.matrices}
        return [by_name.get(lay.name) or PoolLayer(lay) for lay in self.bundle.layers]

    def matrix(self, name: str) -> MatrixLayer:
        return next(m for m in self.matrices if m.name == name)

    def layer_of(self, s: "Stage"):
        """The MatrixLayer, PoolLayer or PixelInput whose numbers a stage instantiates (its kind says
        which: hls/kinds.py numbers)."""
        return KINDS[s.kind].numbers(self, s)

    def pool_layer(self, name: str) -> "PoolLayer":
        return PoolLayer(self.bundle.layer(name))

    def pixel_input(self) -> "PixelInput":
        return PixelInput(self.bundle.layers[0], self.beat_pixels)

    def dma_slack(self, period: float) -> float:
        """The share of a frame period in which the input DMA has no beat to deliver."""
        h, w, _ = self.bundle.input_shape
        return 1 - h * w / self.beat_pixels / period

    def stream_names(self) -> list[str]:
        """The streams between stages, in order (as the top function names them)."""
        return stream_names(self)

    @property
    def folding(self) -> dict[str, Fold]:
        return {m.name: m.fold for m in self.matrices}

    @property
    def storage(self) -> dict[str, str]:
        return {m.name: m.storage for m in self.matrices}

    @property
    def param_layers(self) -> list[MatrixLayer]:
        """The layers whose weights come through the parameter image (loaded or streamed), in order."""
        return [m for m in self.matrices if m.storage != "rom"]

    def param_layout(self) -> list[dict]:
        """The parameter image's layout (pbdcae_board/params.py): each param layer's weight words,
        then the threshold words of each layer whose thresholds are loaded, with offsets."""
        return params.layout([(m.name, m.matrix_h, m.matrix_w, m.fold.pe, m.fold.simd, m.storage)
                              for m in self.param_layers],
                             [(m.name, m.matrix_h, m.acc_bits, m.threshold_domain)
                              for m in self.param_layers if m.thresholds_loaded])

    def param_offsets(self) -> dict[str, int]:
        """64-bit word offset of each param layer's weight words in the parameter image."""
        return {e["layer"]: e["offset"] for e in self.param_layout() if e.get("kind", "weights") == "weights"}

    def threshold_offsets(self) -> dict[str, int]:
        """64-bit word offset of each loaded layer's threshold words in the parameter image."""
        return {e["layer"]: e["offset"] for e in self.param_layout() if e.get("kind") == "thresholds"}

    @property
    def param_words(self) -> int:
        return sum(e["words"] for e in self.param_layout())

    @property
    def bottleneck(self) -> MatrixLayer:
        return max(self.matrices, key=lambda m: m.stage_cycles)

    @property
    def trip_bound(self) -> int:
        """The slowest stage's trip count per frame (every stall ignored)."""
        h, w, _ = self.bundle.input_shape
        return max(h * w, self.bottleneck.stage_cycles)

    @property
    def ap_int_max_w(self) -> int:
        """AP_INT_MAX_W for both compilers: the widest ap_uint the project uses (at least ap_int's 1024)."""
        widths = [b for s in self.stages for b in KINDS[s.kind].widths(s)]    # streams, a resize's buffer
        widths += [m.limb_bits * m.limbs for m in self.matrices]
        # the gearbox of a packed weight stream (weight_storage.h Gearbox<64, PE * SIMD>)
        widths += [PARAM_BEAT_BITS + m.weight_word_bits for m in self.param_layers]
        return max(1024, *widths)

    def fps_estimate(self) -> float:
        return self.clock_mhz * 1e6 / self.trip_bound

    def estimate_rows(self) -> list[dict]:
        """Per conv/dense layer: folding, trip count, the resource model's estimate of the layer's
        stages and FINN's formulas beside it (hls/kinds.py: estimate_rows)."""
        return estimate_rows(self)


def stream_names(plan: HardwarePlan) -> list[str]:
    """The streams between stages, in order (as the top function names them)."""
    return [f"{s.name}_out" for s in plan.stages[:-1]]


def popcount_threshold(thresholds, fan_in: int):
    """Threshold on the popcount of XNOR(w, x) for binary layers.

    With N = fan_in, a = 2 * popcount - N, so a >= T  <=>  popcount >= ceil((T + N) / 2).
    """
    t = np.asarray(thresholds, dtype=np.int64)
    return -((-(t + fan_in)) // 2)   # ceil division


# ------------------------------------------------------------------ folding
def _lanes(layer: Layer, prev_word_lanes: int) -> tuple[int, int, int, int]:
    """(matrix_w, matrix_h, num_vectors, in_word_lanes) of a conv or dense layer."""
    if layer.kind == CONV:
        h, w, cin = layer.in_shape
        return 9 * cin, layer.out_shape[2], h * w, cin
    return layer.in_shape[0], layer.out_shape[0], 1, prev_word_lanes


def _matrix_layers(bundle: Bundle):
    """Yields (layer, matrix_w, matrix_h, num_vectors, in_word_lanes, lane_bits)."""
    prev_word = 3
    for lay in bundle.layers:
        if lay.kind == POOL:
            prev_word = lay.out_shape[2]
            continue
        mw, mh, nv, lanes = _lanes(lay, prev_word)
        yield lay, mw, mh, nv, lanes, (8 if lay.input == "uint8" else 1)
        prev_word = lay.out_shape[2] if lay.kind == CONV else lay.out_shape[0]


def legal_simd(layer: Layer, in_word_lanes: int) -> list[int]:
    """SIMD values a layer's kernels accept.  conv: a divisor of the input pixel's channels (a tap
    split over words) or a multiple of them dividing the 9-tap window (whole taps per word, up to
    the window; pixel lanes at most 32 per word); dense: a divisor of the incoming word."""
    if layer.kind != CONV:                   # resize_words regroups the input vector into any SIMD
        return divisors(int(np.prod(layer.in_shape)))
    lanes = divisors(in_word_lanes)
    if layer.kind == CONV:
        c = in_word_lanes
        lanes = sorted(set(lanes) | {c * d for d in (3, 9)})
        if layer.input == "uint8":
            lanes = [s for s in lanes if s <= 32]
    return lanes


def auto_fold(matrix_h: int, num_vectors: int, matrix_w: int, in_word_lanes: int, lane_bits: int,
              budget_cycles: float) -> Fold:
    """SIMD: the widest divisor of the incoming word (<= 64 binary lanes; 3 pixel lanes);
    PE: the smallest divisor of the output channels that meets the cycle budget."""
    cap = 3 if lane_bits == 8 else MAX_BINARY_SIMD
    simd = max(d for d in divisors(in_word_lanes) if d <= cap)
    for pe in divisors(matrix_h):
        if num_vectors * (matrix_h // pe) * (matrix_w // simd) <= budget_cycles:
            return Fold(pe, simd)
    return Fold(matrix_h, simd)


def default_folding(bundle: Bundle, target_fps: float = DEFAULT_TARGET_FPS,
                    clock_mhz: float = DEFAULT_CLOCK_MHZ) -> dict[str, Fold]:
    budget = clock_mhz * 1e6 / target_fps
    return {lay.name: auto_fold(mh, nv, mw, lanes, lb, budget)
            for lay, mw, mh, nv, lanes, lb in _matrix_layers(bundle)}


def parse_fold_overrides(specs: list[str]) -> dict[str, Fold]:
    """'conv2=4x32' (PE x SIMD) -> {'conv2': Fold(4, 32)}."""
    out = {}
    for spec in specs or []:
        m = re.fullmatch(r"\s*(\w+)\s*=\s*(\d+)\s*[xX,]\s*(\d+)\s*", spec)
        if not m:
            raise PbdcaeError(f"fold {spec!r}: expected LAYER=PExSIMD, e.g. conv2=4x32")
        if m.group(1) in out:             # the last one winning would hide a typo
            raise PbdcaeError(f"fold {spec!r}: layer {m.group(1)} is folded twice "
                              f"(already {out[m.group(1)].pe}x{out[m.group(1)].simd}); give one `fold` per layer")
        out[m.group(1)] = Fold(int(m.group(2)), int(m.group(3)))
    return out


def parse_storage(specs: list[str]) -> dict[str, str]:
    """'fc1=ddr' -> {'fc1': 'ddr'} (STORAGE_FORMS)."""
    out = {}
    for spec in specs or []:
        m = re.fullmatch(r"\s*(\w+)\s*=\s*(\w+)\s*", spec)
        if not m or m.group(2) not in STORAGE_FORMS:
            raise PbdcaeError(f"storage {spec!r}: expected LAYER=FORM with FORM one of {', '.join(STORAGE_FORMS)}, "
                              f"e.g. fc1=ddr")
        if m.group(1) in out:
            raise PbdcaeError(f"storage {spec!r}: layer {m.group(1)} is given twice; give one `storage` per layer")
        out[m.group(1)] = m.group(2)
    return out


# ------------------------------------------------------------------ plan
def matrix_layer(lay: Layer, mw: int, mh: int, nv: int, lanes: int, lb: int, f: Fold,
                 storage: str = "rom", ddr_bits_per_cycle: float = 0.0) -> MatrixLayer:
    """The MatrixLayer of one fold and weight storage, or one error line saying why it is not legal."""
    if f.pe < 1 or mh % f.pe:
        raise PbdcaeError(f"fold {lay.name}: PE={f.pe} does not divide its {mh} output channels "
                          f"(legal PE: {', '.join(map(str, divisors(mh)))})")
    legal = legal_simd(lay, lanes)
    if f.simd not in legal:
        what = (f"divide the {lanes} lanes of its input pixel, nor is it 3 or 9 whole pixels of the "
                f"{9 * lanes}-lane 3x3 window" if lay.kind == CONV else f"divide its {mw}-lane input vector")
        raise PbdcaeError(f"fold {lay.name}: SIMD={f.simd} does not {what} "
                          f"(legal SIMD: {', '.join(map(str, legal))})")
    m = MatrixLayer(lay, f, mw, mh, nv, lb, lanes, storage, ddr_bits_per_cycle)
    if storage not in STORAGE_FORMS:
        raise PbdcaeError(f"storage {lay.name}={storage}: expected one of {', '.join(STORAGE_FORMS)}")
    if storage == "ddr" and nv != 1:
        raise PbdcaeError(f"storage {lay.name}=ddr: only a dense layer streams its weights from DDR (a conv "
                          f"layer would read them again for each of its {nv:,} output pixels)")
    if storage != "rom" and f.pe * f.simd > MAX_WORD_BITS:
        raise PbdcaeError(f"storage {lay.name}={storage}: PE x SIMD = {f.pe * f.simd} bits a weight word, more "
                          f"than {MAX_WORD_BITS} (the load and DDR words are PE x SIMD bits)")
    if m.integer_output and mh * m.out_bits > MAX_WORD_BITS:
        raise PbdcaeError(f"layer {lay.name}: {mh} outputs of {m.out_bits} bits exceed a {MAX_WORD_BITS}-bit word")
    if f.simd * lb > MAX_WORD_BITS:
        raise PbdcaeError(f"fold {lay.name}: SIMD={f.simd} makes a {f.simd * lb}-bit input word, "
                          f"more than {MAX_WORD_BITS} bits")
    return m


def make_plan(bundle: Bundle, folding: dict[str, Fold] | None = None,
              clock_mhz: float = DEFAULT_CLOCK_MHZ, target_fps: float = DEFAULT_TARGET_FPS,
              board: str = DEFAULT_BOARD, beat_pixels: int = 1, storage: dict[str, str] | None = None) -> HardwarePlan:
    """A plan with the given folds; layers not in `folding` get auto_fold's quick choice (the
    CLI plans them with hls.planner instead, judged by the cycle model and the resource model).
    storage: {layer: rom | ram | uram | ddr}, rom where not given."""
    fold = default_folding(bundle, target_fps, clock_mhz)
    names = {lay.name for lay, *_ in _matrix_layers(bundle)}
    for name, f in (folding or {}).items():
        if name not in names:
            raise PbdcaeError(f"fold {name}: no such conv/dense layer (layers: {', '.join(sorted(names))})")
        fold[name] = f
    b = get_board(board)
    for name, form in (storage or {}).items():
        if name not in names:
            raise PbdcaeError(f"storage {name}: no such conv/dense layer (layers: {', '.join(sorted(names))})")
        if form == "uram" and not b.uram:
            raise PbdcaeError(f"storage {name}=uram: board {b.name} ({b.part}) has no UltraRAM")
    ddr = b.ddr_bits_per_cycle(clock_mhz)
    matrices = [matrix_layer(lay, mw, mh, nv, lanes, lb, fold[lay.name], (storage or {}).get(lay.name, "rom"), ddr)
                for lay, mw, mh, nv, lanes, lb in _matrix_layers(bundle)]
    h, w, _ = bundle.input_shape
    if beat_pixels not in BEAT_PIXELS or (h * w) % beat_pixels:
        raise PbdcaeError(f"beat_pixels {beat_pixels}: expected one of {', '.join(map(str, BEAT_PIXELS))} "
                          f"dividing the {h}x{w} frame's {h * w} pixels")
    return HardwarePlan(bundle, matrices, _stages(bundle, {m.name: m for m in matrices}, beat_pixels), clock_mhz,
                        board=get_board(board).name, beat_pixels=beat_pixels)


def _stages(bundle: Bundle, mats: dict[str, MatrixLayer], beat_pixels: int = 1) -> list[Stage]:
    """The dataflow region's stages in order: the AXI input adapter's, then each layer's, as their
    kinds describe them (hls/kinds.py: stage)."""
    layers = [PixelInput(bundle.layers[0], beat_pixels)] + [mats.get(lay.name) or PoolLayer(lay)
                                                             for lay in bundle.layers]
    stages = [Stage(k, layer=layer.name, **KINDS[k].stage(layer)) for layer in layers for k in layer.dataflow_kinds]
    for s in stages:
        if max(s.in_bits, s.out_bits) > MAX_WORD_BITS:
            raise PbdcaeError(f"stage {s.name}: a {max(s.in_bits, s.out_bits)}-bit stream word exceeds "
                              f"{MAX_WORD_BITS} bits")
    return stages
