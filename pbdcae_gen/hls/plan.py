"""Hardware plan of an encoder bundle: per-layer folding (PE, SIMD), accumulator
widths, weight ROM layout, the dataflow stages of the top function, and the
II=1 cycle estimates.  numpy only; the C++ text is rendered by hls.render."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from golden.bundle import CONV, DENSE, POOL, Bundle, Layer

from ..vision.config import MAX_WORD_BITS
from ..common.errors import PbdcaeError
from ..vision.threshold import popcount_threshold

DEFAULT_CLOCK_MHZ = 200.0
DEFAULT_TARGET_FPS = 100.0   # >= 30 fps with margin for stalls the II=1 count ignores
MAX_BINARY_SIMD = 64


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
    def cycles(self) -> int:
        """II=1 cycles per frame: output pixels x out-channels/PE x in-lanes/SIMD."""
        return self.num_vectors * self.nf * self.sf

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
    def limb(self) -> tuple[str, int, int]:
        """(C type, bits, limbs per weight word) of the weight ROM."""
        s = self.fold.simd
        for ctype, bits in (("uint8_t", 8), ("uint16_t", 16), ("uint32_t", 32)):
            if s <= bits:
                return ctype, bits, 1
        return "uint64_t", 64, -(-s // 64)

    def hw_thresholds(self) -> np.ndarray:
        """Thresholds in the domain the hardware compares in, shaped (PE, NF)."""
        t = self.layer.thresholds
        if self.lane_bits == 1:
            t = popcount_threshold(t, self.matrix_w)
        return t.reshape(self.nf, self.fold.pe).T

    def rom_limbs(self) -> np.ndarray:
        """Weights as ROM limbs (PE, NF*SF, limbs): channel nf*PE+pe, word sf = lanes
        sf*SIMD.., lane j of a word in bit j (limb 0 lowest); 1 = +1."""
        ctype, bits, limbs = self.limb
        simd, pe = self.fold.simd, self.fold.pe
        w = self.layer.weights > 0                                      # (H, W) bits
        words = w.reshape(self.matrix_h, self.sf, simd)
        padded = np.zeros((self.matrix_h, self.sf, limbs * bits), dtype=bool)
        padded[:, :, :simd] = words
        raw = np.packbits(padded, axis=2, bitorder="little")           # bytes, little-endian
        vals = raw.reshape(self.matrix_h, self.sf, limbs, bits // 8).copy().view(f"<u{bits // 8}")
        vals = vals.reshape(self.matrix_h, self.sf, limbs)
        return vals.reshape(self.nf, pe, self.sf, limbs).transpose(1, 0, 2, 3).reshape(pe, self.nf * self.sf, limbs)

    def rom_bram36(self) -> int:
        """Estimate of BRAM36 blocks for the weight ROMs: each PE's ROM (SIMD bits wide,
        NF*SF deep) on the cheapest BRAM36 aspect ratio.  An estimate: HLS may choose LUTs."""
        depth = self.nf * self.sf
        best = min(-(-self.fold.simd // w) * -(-depth // d)
                   for w, d in ((1, 32768), (2, 16384), (4, 8192), (9, 4096), (18, 2048), (36, 1024), (72, 512)))
        return self.fold.pe * best


@dataclass
class Stage:
    """One process of the dataflow region: a generated C++ function."""
    name: str
    in_type: str
    out_type: str
    call: str                      # kernel call (body of the function)
    comment: str
    pragmas: list = field(default_factory=list)
    boundary: str | None = None    # golden layer name whose output this stage's stream carries
    boundary_words: int = 0
    boundary_fields: int = 0
    boundary_bits: int = 1
    boundary_signed: bool = False
    word_bits: int = 0


@dataclass
class HardwarePlan:
    bundle: Bundle
    matrices: list[MatrixLayer]
    stages: list[Stage]
    clock_mhz: float

    def matrix(self, name: str) -> MatrixLayer:
        return next(m for m in self.matrices if m.name == name)

    @property
    def folding(self) -> dict[str, Fold]:
        return {m.name: m.fold for m in self.matrices}

    @property
    def bottleneck(self) -> MatrixLayer:
        return max(self.matrices, key=lambda m: m.cycles)

    def fps_estimate(self) -> float:
        return self.clock_mhz * 1e6 / self.bottleneck.cycles

    def estimate_rows(self) -> list[dict]:
        rows = []
        for m in self.matrices:
            rows.append({"layer": m.name, "pe": m.fold.pe, "simd": m.fold.simd,
                         "cycles": m.cycles, "fps": self.clock_mhz * 1e6 / m.cycles,
                         "bram36": m.rom_bram36()})
        return rows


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
            raise PbdcaeError(f"--fold {spec!r}: expected LAYER=PExSIMD, e.g. conv2=4x32")
        out[m.group(1)] = Fold(int(m.group(2)), int(m.group(3)))
    return out


# ------------------------------------------------------------------ plan
def make_plan(bundle: Bundle, folding: dict[str, Fold] | None = None,
              clock_mhz: float = DEFAULT_CLOCK_MHZ, target_fps: float = DEFAULT_TARGET_FPS) -> HardwarePlan:
    fold = default_folding(bundle, target_fps, clock_mhz)
    names = {lay.name for lay, *_ in _matrix_layers(bundle)}
    for name, f in (folding or {}).items():
        if name not in names:
            raise PbdcaeError(f"fold {name}: no such conv/dense layer (layers: {', '.join(sorted(names))})")
        fold[name] = f
    matrices = []
    for lay, mw, mh, nv, lanes, lb in _matrix_layers(bundle):
        f = fold[lay.name]
        if f.pe < 1 or mh % f.pe:
            raise PbdcaeError(f"fold {lay.name}: PE={f.pe} does not divide its {mh} output channels "
                              f"(legal PE: {', '.join(map(str, divisors(mh)))})")
        if f.simd < 1 or lanes % f.simd:
            raise PbdcaeError(f"fold {lay.name}: SIMD={f.simd} does not divide the {lanes} lanes of its input word "
                              f"(legal SIMD: {', '.join(map(str, divisors(lanes)))})")
        if lb == 8 and f.simd > 3:
            raise PbdcaeError(f"fold {lay.name}: SIMD={f.simd}, the pixel layer takes at most 3 lanes (one pixel)")
        m = MatrixLayer(lay, f, mw, mh, nv, lb, lanes)
        if m.integer_output and mh * m.out_bits > MAX_WORD_BITS:
            raise PbdcaeError(f"layer {lay.name}: {mh} outputs of {m.out_bits} bits exceed a {MAX_WORD_BITS}-bit word")
        matrices.append(m)
    return HardwarePlan(bundle, matrices, _stages(bundle, {m.name: m for m in matrices}), clock_mhz)


def _u(bits: int) -> str:
    return f"ap_uint<{bits}>"


def _stages(bundle: Bundle, mats: dict[str, MatrixLayer]) -> list[Stage]:
    h, w, _ = bundle.input_shape
    stages = [Stage("read_pixels", "axis_beat_t", _u(24), f"axis_to_pixels<{h * w}>(in, out);",
                    "AXI4-Stream beats -> 24-bit RGB pixel words", word_bits=24)]
    word_bits, words = 24, h * w           # the stream feeding the next stage
    for lay in bundle.layers:
        if lay.kind == POOL:
            hh, ww, c = lay.in_shape
            ho, wo, _ = lay.out_shape
            stages.append(Stage(lay.name, _u(c), _u(c), f"maxpool_3x3s2<{hh}, {ww}, {c}>(in, out);",
                                f"{lay.name}: 3x3/2 max-pool {hh}x{ww} -> {ho}x{wo}, {c} channels",
                                boundary=lay.name, boundary_words=ho * wo, boundary_fields=c, word_bits=c))
            words = ho * wo
            continue
        m = mats[lay.name]
        ctype, _, limbs = m.limb
        simd, pe, lb = m.fold.simd, m.fold.pe, m.lane_bits
        in_bits = simd * lb
        if lay.kind == CONV:
            hh, ww, cin = lay.in_shape
            stages.append(Stage(f"{lay.name}_window", _u(cin * lb), _u(in_bits),
                                f"sliding_window_3x3<{hh}, {ww}, {cin}, {simd}, {lb}>(in, out);",
                                f"{lay.name}: 3x3 line buffer, {hh}x{ww}x{cin}, {simd} lanes per word",
                                word_bits=in_bits))
        else:
            stages.append(Stage(f"{lay.name}_split", _u(word_bits), _u(in_bits),
                                f"split_words<{word_bits}, {in_bits}, {words}>(in, out);",
                                f"{lay.name}: {word_bits}-bit words -> {simd}-lane words", word_bits=in_bits))
        wv, tv = f"{lay.name}_weights", f"{lay.name}_thresholds"
        pragmas = [f"#pragma HLS ARRAY_PARTITION variable={wv} complete dim=1",
                   f"#pragma HLS ARRAY_PARTITION variable={wv} complete dim=3"]
        tmpl = f"{m.matrix_w}, {m.matrix_h}, {simd}, {pe}, {m.num_vectors}"
        what = (f"{lay.name}: {m.matrix_h} x {m.matrix_w} {'pixel' if lb == 8 else 'binary'} lanes, "
                f"{m.num_vectors} vector(s), {m.fold}, {m.cycles} cycles")
        if m.integer_output:
            out_bits = m.out_bits
            stages.append(Stage(f"{lay.name}_mvau", _u(in_bits), _u(m.matrix_h * out_bits),
                                f"mvau_integer<{tmpl}, {m.acc_bits}, {out_bits}, {ctype}, {limbs}>(in, out, {wv});",
                                what + ", integer output", pragmas, boundary=lay.name, boundary_words=1,
                                boundary_fields=m.matrix_h, boundary_bits=out_bits, boundary_signed=True,
                                word_bits=m.matrix_h * out_bits))
            stages.append(Stage("write_features", _u(m.matrix_h * out_bits), "axis_beat_t",
                                f"integers_to_axis<{m.matrix_h}, {out_bits}>(in, out);",
                                "feature integers -> AXI4-Stream beats, TLAST on the last"))
        else:
            pragmas.append(f"#pragma HLS ARRAY_PARTITION variable={tv} complete dim=1")
            stages.append(Stage(f"{lay.name}_mvau", _u(in_bits), _u(m.matrix_h),
                                f"mvau_threshold<{tmpl}, {lb}, {m.acc_bits}, {ctype}, {limbs}>(in, out, {wv}, {tv});",
                                what, pragmas, boundary=lay.name,
                                boundary_words=m.num_vectors, boundary_fields=m.matrix_h, word_bits=m.matrix_h))
            word_bits, words = m.matrix_h, m.num_vectors
    for s in stages:
        if s.word_bits > MAX_WORD_BITS:
            raise PbdcaeError(f"stage {s.name}: a {s.word_bits}-bit stream word exceeds {MAX_WORD_BITS} bits")
    return stages
