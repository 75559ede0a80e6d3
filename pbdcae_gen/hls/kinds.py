"""One description per hardware stage kind: what the planner, the cycle model, the resource
model and the renderer ask of a dataflow stage, in one place per kind.

Each kind (read_pixels, window, mvau, pool, resize, write_features) owns
  * trips(layer): its loop's trip count per frame (II = 1, stalls ignored);
  * schedule(layer): the iterations that read and write a stream word (hls/schedule.py holds
    the transcriptions of the kernel loops; tests/test_dataflow.py checks them against the C-sim);
  * latency: the pipeline depth the cycle model assumes for its loop (issue to write commit; an
    assumption until csynth reports the loops' depths) and the resource model counts its
    pipeline registers at, and depth(layer): that depth for one layer (an mvau's grows with its
    weight memory's read latency);
  * cost(layer): its resource estimate, part by part, counted from the kernel's structure
    (hls/resources.py holds the primitives), before calibration;
  * view(layer): the numbers its stage function needs (memory choices and notes, the headers
    included before it: `includes`), ports(layer): its stream ports besides in and out, and
    template: the file with its kernel call (hw/hls_templates/stages/<kind>.cpp.j2);
  * widths(stage): the ap_uint widths its kernel declares (the project's AP_INT_MAX_W);
  * numbers(plan, stage): the plan object a stage of this kind instantiates, and in_layer:
    whether its cost counts toward its bundle layer's (the AXI adapters' does not);
  * config(layer): the members it reads from its layer's struct in src/config.h (a layer's
    struct is the members of its stages' kinds, in order);
  * stage(layer): the stage it adds to the dataflow region (function name, stream word widths,
    comment, and the golden boundary its output stream carries, if any).
`layer` is the plan's MatrixLayer (conv/dense stages and the AXI adapters beside them) or
PoolLayer of the bundle layer the stage instantiates.  A new kernel kind is one class here
and its template.  numpy only; nothing here imports the plan (the plan imports this)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import resources as R
from . import schedule as S

AXI_BITS = 32              # the AXI4-Stream beat of the top's ports (pbdcae_types.h: axis_beat_t)


@dataclass(frozen=True)
class Boundary:
    """A stream that carries a golden layer's output: the C-sim taps it there."""
    layer: str
    words: int            # stream words per frame
    fields: int           # values per word
    field_bits: int = 1
    signed: bool = False


def mvau_shape(m) -> R.MvauShape:
    """The resource model's view of a plan.MatrixLayer."""
    return R.MvauShape(m.matrix_w, m.matrix_h, m.fold.pe, m.fold.simd, m.lane_bits, m.acc_bits,
                       not m.integer_output, m.out_bits if m.integer_output else 1, m.limb_bits,
                       m.rom_impl if m.storage != "ddr" else None, storage=m.storage, vectors=m.num_vectors)


def _memory_note(impl: str, width: int, depth: int, ports: int) -> str:
    c = R.memory_cost(width, depth, impl, ports)
    what = f"{c.lut:,.0f} LUT" if impl == "lutram" else f"{c.bram18 / 2:g} BRAM36"
    return f"{impl}, {width} bits x {depth} words, {what} (resource model, estimate)"


class StageKind:
    kind = ""
    latency: int           # the loop's pipeline depth (issue to write commit), assumed: see above
    in_layer = True        # its cost is part of its bundle layer's (PlanCost.layer)

    @property
    def template(self) -> str:
        return f"stages/{self.kind}.cpp.j2"

    def numbers(self, plan, s):
        """The plan's object whose numbers stage `s` instantiates: a conv/dense layer's MatrixLayer."""
        return plan.matrix(s.layer)

    def widths(self, s) -> list[int]:
        """The ap_uint widths the stage's kernel declares: its stream words."""
        return [s.in_bits, s.out_bits]

    def ports(self, layer) -> tuple[list[dict], bool]:
        """(stream ports besides in and out: {bits, param, arg}, whether it takes the load mode)."""
        return [], False

    def trips(self, layer) -> int:
        return self.schedule(layer).trips

    def schedule(self, layer) -> S.Schedule:
        raise NotImplementedError

    def stretch(self, layer) -> float:
        """Cycles per loop iteration beyond II = 1 that the cycle model applies (1: none)."""
        return 1.0

    def depth(self, layer) -> int:
        """The pipeline depth (issue to write commit) the cycle model gives this layer's loop."""
        return self.latency

    def cost(self, layer) -> dict[str, R.Cost]:
        raise NotImplementedError

    def view(self, layer) -> dict:
        return {}

    def config(self, layer) -> list[tuple[str, int, str]]:
        """(member, value, comment) of the layer's config struct this kind's kernel reads."""
        return []

    def describe(self, layer) -> str:
        """The one-line comment over the layer's struct, when this is the layer's last stage kind."""
        return layer.name

    def stage(self, layer) -> dict:
        """The fields of the plan's Stage this kind adds for `layer`, besides kind and layer: name
        (the C++ function), in_bits and out_bits (stream words), comment, boundary."""
        raise NotImplementedError


class ReadPixels(StageKind):
    """axis_to_pixels: one 24-bit pixel word out every iteration, an AXI beat of beat_pixels in
    every beat_pixels-th (`layer` is the plan's PixelInput)."""
    kind = "read_pixels"
    latency = 2
    in_layer = False

    def numbers(self, plan, s):
        return plan.pixel_input()

    def trips(self, p) -> int:
        h, w, _ = p.layer.in_shape
        return h * w

    def schedule(self, p):
        return S.read_pixels(self.trips(p), p.beat_pixels)

    def cost(self, p):
        # the beat register and a beat_pixels:1 mux of 24 bits; the loop: H x W iterations, j the
        # pixel of the beat (index_bits(beat_pixels))
        bits = AXI_BITS * p.beat_pixels
        return {"buffer": R.Cost(lut=R.mux_luts(p.beat_pixels, 24) + 24, ff=bits + 24),
                "control": R.loop_control(self.trips(p), (R.index_bits(p.beat_pixels),), self.latency)}

    def view(self, p):
        return {"in_type": "pixel_beat_t"}

    def stage(self, p):
        return {"name": "read_pixels", "in_bits": 0, "out_bits": 24,
                "comment": "AXI4-Stream beats -> 24-bit RGB pixel words, one a cycle"}


class Window(StageKind):
    """sliding_window_3x3: (Rows+1) x (Cols+1) positions; an emitting one takes 9*C/SIMD iterations."""
    kind = "window"
    latency = 3

    def trips(self, m) -> int:
        rows, cols, _ = m.layer.in_shape
        return m.num_vectors * m.sf + rows + cols + 1

    def schedule(self, m):
        h, w, cin = m.layer.in_shape
        return S.window(h, w, 9 * cin // m.fold.simd)

    def _line(self, m):
        _, cols, cin = m.layer.in_shape
        width = cin * m.lane_bits
        return width, cols, R.memory_impl(width, cols, ports=2)

    def cost(self, m):
        rows, cols, cin = m.layer.in_shape
        return R.window_cost(rows, cols, cin, m.lane_bits, m.fold.simd, self._line(m)[2], depth=self.latency)

    def view(self, m):
        width, depth, impl = self._line(m)
        return {"memory_impl": impl, "memory_note": _memory_note(impl, width, depth, 2) + " per row"}

    def config(self, m):
        rows, cols, cin = m.layer.in_shape
        return [("Rows", rows, "input map rows (sliding_window_3x3)"), ("Cols", cols, "input map columns"),
                ("IFMChannels", cin, "lanes per input pixel")]

    def stage(self, m):
        hh, ww, cin = m.layer.in_shape
        return {"name": f"{m.name}_window", "in_bits": cin * m.lane_bits, "out_bits": m.fold.simd * m.lane_bits,
                "comment": f"{m.name}: 3x3 line buffer, {hh}x{ww}x{cin}, {m.fold.simd} lanes per word"}


class Mvau(StageKind):
    """mvau: NumVectors x NF x SF iterations; reads while nf == 0, writes at the last (nf, sf).
    With weights streamed from DDR (storage 'ddr') an iteration also waits for its weight word:
    the loop takes as long as the HP port needs for the frame's words when that is longer
    (the board's DDR estimate, boards.py); `stretch` is that ratio, which the cycle model applies."""
    kind = "mvau"
    latency = 6            # its stages: resources.MVAU_NON_TREE_STAGES

    def trips(self, m) -> int:
        return max(m.num_vectors * m.nf * m.sf, m.ddr_cycles())

    def stretch(self, m) -> float:
        return max(1.0, m.ddr_cycles() / (m.num_vectors * m.nf * m.sf))

    def schedule(self, m):
        return S.mvau(m.num_vectors, m.nf, m.sf)

    def depth(self, m) -> int:
        """latency assumes a weight read of plan.ROM_READ_LATENCY cycles; a BIND_STORAGE latency=N
        (MatrixLayer.rom_latency) adds its N - ROM_READ_LATENCY registers to the loop."""
        return self.latency + m.rom_extra_cycles

    def cost(self, m):
        parts = R.mvau_cost(mvau_shape(m), depth=self.latency)
        if m.rom_impl == "bram" and m.rom_latency >= 3:
            # latency 3: beyond the blocks' own output registers, one fabric register of each PE's
            # word after its cascade's output mux
            parts["weight read register"] = R.Cost(ff=m.fold.pe * m.limbs * m.limb_bits)
        if m.storage != "rom":
            # the stream from read_params (streamed: deep enough to ride out the DDR latency;
            # loaded: Vitis's depth 2), of 64-bit beats where PE x SIMD <= 64, unpacked here
            depth = m.weight_fifo_depth() if m.streamed else 2
            parts["weight stream"] = R.fifo_cost(depth, m.weight_stream_bits, R.SRL_MAX_DEPTH)
            unpacker = R.unpacker_cost(m.weight_word_bits)
            if unpacker != R.Cost():
                parts["weight unpacker"] = unpacker
        return parts

    def view(self, m):
        impl = m.rom_impl
        bram = f"{m.rom_bram36():g} BRAM36 (estimate)" + (
            f", read latency {m.rom_latency}: registers over a memory spread over the die keep the clock "
            f"(+{m.rom_extra_cycles} in the mvau's pipeline depth, cycle model)" if m.rom_latency else "")
        if m.storage == "ddr":
            note = (f"streamed from DDR: {m.weight_words:,} words of {m.weight_word_bits} bits a frame, packed "
                    f"into {m.param_words:,} 64-bit beats ({m.param_words * 8:,} bytes), {m.ddr_cycles():,} "
                    f"cycles at the HP port (estimate) against {m.num_vectors * m.nf * m.sf:,} iterations")
        elif m.storage == "uram":
            c = R.weight_rom_cost(mvau_shape(m))
            note = (f"UltraRAM loaded at start: {m.fold.pe} x ({m.fold.simd} bits x {m.weight_words:,} words) "
                    f"= {c.uram} URAM288 (72-bit columns x 4K rows, estimate)")
        elif impl == "lutram":
            note = "LUTRAM: cheaper than block RAM at this depth (resource model, estimate)"
            if m.storage == "ram":
                note = "loaded at start; " + note
        else:
            note = ("loaded at start; " if m.storage == "ram" else "") + bram
        return {"rom_impl": impl, "rom_latency": m.rom_latency, "rom_note": note,
                "includes": [f"weights/{m.name}_rom.h"] if m.storage == "rom" else [],
                "thresholds": not m.integer_output, "thresholds_loaded": m.thresholds_loaded,
                "threshold_bits": m.threshold_word_bits, "storage": m.storage,
                "word_bits": m.weight_word_bits, "weight_stream_bits": m.weight_stream_bits,
                "weight_fifo": m.weight_fifo_depth() if m.streamed else 2}

    def ports(self, m):
        # weights not in a ROM come from read_params as a stream, the thresholds too where they are
        # loaded; the load protocol's mode where the layer loads anything
        if m.storage == "rom":
            return [], False
        streams = [{"bits": m.weight_stream_bits, "param": "weights_in", "arg": f"{m.name}_weights"}]
        if m.thresholds_loaded:
            streams.append({"bits": m.threshold_word_bits, "param": "thresholds_in", "arg": f"{m.name}_thresholds"})
        return streams, m.storage != "ddr" or m.thresholds_loaded

    def config(self, m):
        members = [("MatrixW", m.matrix_w, "lanes per input vector" + (" (9 x IFMChannels)" if m.is_conv else "")),
                   ("MatrixH", m.matrix_h, "output channels"), ("SIMD", m.fold.simd, "lanes per cycle"),
                   ("PE", m.fold.pe, "output channels per cycle"), ("NumVectors", m.num_vectors, "input vectors per frame"),
                   ("LaneBits", m.lane_bits, "1 binary (XNOR-popcount), 8 uint8 pixels"),
                   ("AccBits", m.acc_bits, "accumulator (and threshold) bits")]
        if m.integer_output:
            members.append(("OutBits", m.out_bits, "bits per output integer"))
        return members + [("LimbBits", m.limb_bits, "weight ROM element ap_uint<LimbBits> (SIMD over Limbs)"),
                          ("Limbs", m.limbs, "limbs per SIMD-bit weight word (one per 64 lanes)")]

    def describe(self, m) -> str:
        return (f"{m.name}: {'3x3 conv' if m.is_conv else 'dense'}, {m.matrix_h} x {m.matrix_w} "
                f"{'pixel' if m.lane_bits == 8 else 'binary'} lanes, {m.fold}, "
                f"{'integer' if m.integer_output else 'threshold'} output")

    def stage(self, m):
        what = (f"{m.name}: {m.matrix_h} x {m.matrix_w} {'pixel' if m.lane_bits == 8 else 'binary'} lanes, "
                f"{m.num_vectors} vector(s), {m.fold}, {m.cycles} cycles")
        out = {"name": f"{m.name}_mvau", "in_bits": m.fold.simd * m.lane_bits}
        if m.integer_output:          # one word of signed integers, the features
            return {**out, "out_bits": m.matrix_h * m.out_bits, "comment": what + ", integer output",
                    "boundary": Boundary(m.name, 1, m.matrix_h, m.out_bits, signed=True)}
        return {**out, "out_bits": m.matrix_h, "comment": what,
                "boundary": Boundary(m.name, m.num_vectors, m.matrix_h)}


class Pool(StageKind):
    """maxpool_3x3s2: one input pixel per iteration."""
    kind = "pool"
    latency = 3

    def numbers(self, plan, s):
        return plan.pool_layer(s.layer)

    def trips(self, p) -> int:
        h, w, _ = p.layer.in_shape
        return h * w

    def schedule(self, p):
        h, w, _ = p.layer.in_shape
        return S.pool(h, w)

    def _row(self, p):
        _, wo, c = p.layer.out_shape
        return c, wo, R.memory_impl(c, wo, ports=2)

    def cost(self, p):
        rows, cols, c = p.layer.in_shape
        return R.pool_cost(rows, cols, c, self._row(p)[2], depth=self.latency)

    def view(self, p):
        width, depth, impl = self._row(p)
        return {"memory_impl": impl, "memory_note": _memory_note(impl, width, depth, 2)}

    def config(self, p):
        rows, cols, c = p.layer.in_shape
        return [("Rows", rows, "input map rows"), ("Cols", cols, "input map columns"),
                ("Channels", c, "bits per pixel word")]

    def describe(self, p) -> str:
        return f"{p.name}: 3x3/2 max-pool of a binary map"

    def stage(self, p):
        hh, ww, c = p.layer.in_shape
        ho, wo, _ = p.layer.out_shape
        return {"name": p.name, "in_bits": c, "out_bits": c,
                "comment": f"{p.name}: 3x3/2 max-pool {hh}x{ww} -> {ho}x{wo}, {c} channels",
                "boundary": Boundary(p.name, ho * wo, c)}


class Resize(StageKind):
    """resize_words: one operation an iteration, InWords reads and SF writes."""
    kind = "resize"
    latency = 2

    def trips(self, m) -> int:
        return m.in_words + m.sf

    def widths(self, s) -> list[int]:
        return super().widths(s) + [s.in_bits + s.out_bits]          # its buffer

    def schedule(self, m):
        return S.resize(m.in_words, m.in_word_bits, m.fold.simd * m.lane_bits)

    def cost(self, m):
        return R.adapter_cost(m.in_word_bits, m.fold.simd * m.lane_bits, self.trips(m), depth=self.latency)

    def config(self, m):
        return [("InWordBits", m.in_word_bits, "incoming stream word (resize_words)"),
                ("InWords", m.in_words, "incoming words per input vector")]

    def stage(self, m):
        return {"name": f"{m.name}_resize", "in_bits": m.in_word_bits, "out_bits": m.fold.simd * m.lane_bits,
                "comment": f"{m.name}: {m.in_word_bits}-bit words -> {m.fold.simd}-lane words"}


class WriteFeatures(StageKind):
    """integers_to_axis: reads the feature word once, writes a beat every iteration."""
    kind = "write_features"
    latency = 2
    in_layer = False

    def trips(self, m) -> int:
        return m.matrix_h

    def schedule(self, m):
        return S.write_features(m.matrix_h)

    def cost(self, m):
        # the word shifts down one field a beat (no landing slots): a register and a 2:1 choice
        # per bit, and the sign extension into the beat
        bits = m.matrix_h * m.out_bits
        return {"buffer": R.Cost(lut=bits + AXI_BITS, ff=bits + AXI_BITS),
                "control": R.loop_control(self.trips(m), (), self.latency)}

    def stage(self, m):
        return {"name": "write_features", "in_bits": m.matrix_h * m.out_bits, "out_bits": 0,
                "comment": "feature integers -> AXI4-Stream beats, TLAST on the last"}


KINDS: dict[str, StageKind] = {k.kind: k for k in (ReadPixels(), Window(), Mvau(), Pool(), Resize(), WriteFeatures())}


def kind(name: str) -> StageKind:
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f"unknown stage kind {name!r} (kinds: {', '.join(KINDS)})") from None


def config_struct(layer) -> dict:
    """A layer's struct of src/config.h: {'name', 'comment', 'members': [(member, value, comment)]},
    the members of its stages' kinds in stage order (a conv: window then mvau)."""
    members, seen = [], set()
    for k in layer.stage_kinds:
        for name, value, comment in kind(k).config(layer):
            if name not in seen:
                seen.add(name)
                members.append((name, int(value), comment))
    return {"name": layer.name, "comment": kind(layer.stage_kinds[-1]).describe(layer), "members": members}


def stage_schedule(plan, s) -> S.Schedule:
    """The read/write schedule of one stage of a plan."""
    return kind(s.kind).schedule(plan.layer_of(s))


# ------------------------------------------------------------------ a plan's estimate
@dataclass
class StageCost:
    stage: str
    layer: str
    kind: str
    parts: dict[str, R.Cost]

    @property
    def structural(self) -> R.Cost:
        """The count from the kernel's structure, before calibration."""
        out = R.Cost()
        for c in self.parts.values():
            out = out + c
        return out

    @property
    def total(self) -> R.Cost:
        return self.structural.calibrated()


@dataclass
class PlanCost:
    stages: list[StageCost]
    fifos: dict[str, R.Cost] = field(default_factory=dict)
    top: R.Cost = field(default_factory=R.Cost)

    def layer(self, name: str) -> R.Cost:
        """Every stage of one bundle layer (a conv's window and mvau; a dense layer's resize and mvau)."""
        out = R.Cost()
        for s in self.stages:
            if s.layer == name and s.kind in KINDS and KINDS[s.kind].in_layer:
                out = out + s.total
        return out

    @property
    def total(self) -> R.Cost:
        out = self.top.calibrated()
        for s in self.stages:
            out = out + s.total
        for c in self.fifos.values():
            out = out + c.calibrated()
        return out


def plan_cost(plan) -> PlanCost:
    """Estimate of every stage and FIFO of a hls.plan.HardwarePlan (FIFO depths as the plan holds them)."""
    stages = [StageCost(s.name, s.layer, s.kind, kind(s.kind).cost(plan.layer_of(s))) for s in plan.stages]
    if plan.param_layers:
        stages.append(StageCost("read_params", "read_params", "read_params",
                                R.params_reader_cost([(m.weight_word_bits, m.weight_words) for m in plan.param_layers],
                                                     [(m.threshold_word_bits, m.matrix_h) for m in plan.param_layers
                                                      if m.thresholds_loaded])))
    fifos = {}
    for name, s in zip(plan.stream_names(), plan.stages):
        fifos[name] = R.fifo_cost(plan.fifo_depths.get(name, plan.DEFAULT_DEPTH), s.out_bits, plan.SRL_MAX_DEPTH)
    return PlanCost(stages, fifos, top_cost(plan, len(stages)))


def top_cost(plan, processes: int) -> R.Cost:
    """pbdcae_encoder itself: s_axilite with ap_ctrl_chain's registers (and, with a parameter image,
    the 64-bit `params` offset and the 32-bit `mode`), the register slices of pixels_in
    (32 x beat_pixels bits) and features_out (32), and the DATAFLOW region's synchronisation."""
    registers = [R.CTRL_REGISTER_BITS] + ([64, 32] if plan.param_layers else [])
    return R.top_cost([AXI_BITS * plan.beat_pixels, AXI_BITS], registers, processes)


def layer_cost(m) -> R.Cost:
    """One conv/dense plan.MatrixLayer with the stage that feeds it (window or resize), calibrated."""
    total = R.Cost()
    for k in m.stage_kinds:
        for c in kind(k).cost(m).values():
            total = total + c
    return total.calibrated()


def estimate_rows(plan) -> list[dict]:
    """Per conv/dense layer: folding, trip count, the resource model's estimate of the layer's
    stages (window or resize, and mvau), and FINN's published formulas for its mvau beside it."""
    from_finn = {m.name: finn_mvau(mvau_shape(m)) for m in plan.matrices}
    cost = plan_cost(plan)
    rows = []
    for m in plan.matrices:
        rows.append({"layer": m.name, "pe": m.fold.pe, "simd": m.fold.simd, "taps_per_word": m.taps_per_word,
                     "cycles": m.stage_cycles, "mvau_cycles": m.cycles,
                     "fps": plan.clock_mhz * 1e6 / m.stage_cycles, "rom": m.rom_impl, "storage": m.storage,
                     **cost.layer(m.name).as_dict(),
                     "finn_lut": from_finn[m.name]["lut"], "finn_bram36": from_finn[m.name]["bram18"] / 2})
    return rows


# ------------------------------------------------------------------ FINN's formulas, a second opinion
def finn_mvau(m: R.MvauShape) -> dict[str, float]:
    """LUT and BRAM18 of one MVAU by the formulas FINN publishes for its HLS MVAU (FINN-R, Blott et
    al. 2018, as FINN's lut_estimation / bram_estimation state them), with W = 1 weight bit and
    A = LaneBits input bits: LUT = 300 + 1.1 P (mult + adder tree + acc + thr + comp) + distributed
    weights, mult = SIMD (2 ceil((W+A)/6) - 1)(W+A), adder tree = (W+A)(2 SIMD - 1), acc/comp = the
    accumulator width, thr = acc ceil(NF/64).  They model a generic W x A multiplier per lane, not
    an XNOR, so they run high on binary lanes; our own estimate stays the planner's."""
    w, a, q, p = 1, m.lane_bits, m.simd, m.pe
    wa = w + a
    mult = q * (2 * math.ceil(wa / 6) - 1) * wa
    tree = wa * (2 * q - 1)
    acc = m.acc_bits
    thr = comp = 0
    if m.thresholds:
        thr = acc * math.ceil(m.nf / 64)
        comp = acc
    wmem = m.nf * m.sf
    omega, width = wmem, q * w * p
    distributed = R.memory_impl(m.limb_bits, wmem) == "lutram" if m.rom_impl is None else m.rom_impl == "lutram"
    c2 = p * q * w * math.ceil(wmem / 64) if distributed else 0
    lut = 300 + 1.1 * p * (mult + tree + acc + thr + comp) + c2
    if distributed or m.storage in ("uram", "ddr"):     # UltraRAM or off chip: no block RAM to count
        bram18 = 0
    elif width == 1:
        bram18 = math.ceil(omega / 16384)
    elif width == 2:
        bram18 = math.ceil(omega / 8192)
    elif width <= 4:
        bram18 = math.ceil(omega / 4096) * math.ceil(width / 4)
    elif width <= 9:
        bram18 = math.ceil(omega / 2048) * math.ceil(width / 9)
    elif width <= 18 or omega > 512:
        bram18 = math.ceil(omega / 1024) * math.ceil(width / 18)
    else:
        bram18 = math.ceil(omega / 512) * math.ceil(width / 36)
    return {"lut": round(lut), "bram18": bram18}
