"""The cycle model of a plan's DATAFLOW chain, and FIFO depths sized with it.

Every number from here is a *cycle model* figure: the stage loops' schedules
(schedule.py, checked against the kernels' own C-sim) run against bounded FIFOs
in hw/tb/cycle_model.cpp, with assumed pipeline depths (each stage kind's latency, hls/kinds.py).  The
"trip count" figures of the plan ignore stalls; a csynth report is the tool's own."""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.atomic import write_json_atomic
from ..common.errors import PbdcaeError
from ..common.native import cache_dir, digest, host_extension, hw_dir
from .kinds import KINDS, stage_schedule
from .plan import DEFAULT_DEPTH, SRL_MAX_DEPTH, HardwarePlan, stream_names
from .resources import fifo_cost as _fifo_cost

RESTART_CYCLES = 2        # ap_ctrl_chain: a stage's loop restarts this long after its pipeline drained
FRAMES = 3                # frames simulated: the period is averaged over frames 2..3
TOLERANCE = 1e-3          # sizing stops within 0.1 % of the unbounded period
MAX_DEPTH = 1 << 20       # words: a FIFO of a whole paper frame's window words fits below it


@dataclass
class StageStats:
    name: str
    busy: int
    read_stall: int
    write_stall: int
    frame_stall: int


@dataclass
class FifoStats:
    name: str
    depth: int            # 0: unbounded
    bits: int
    high_water: int


@dataclass
class ModelRun:
    period: float          # cycles per frame in steady state
    latency: int           # cycles from the first beat in to the first frame's last feature out
    frames: int
    overlap: bool
    stages: list[StageStats]
    fifos: list[FifoStats]
    deadlock: str | None = None
    leftovers: list[str] = field(default_factory=list)

    def fps(self, clock_mhz: float) -> float:
        return clock_mhz * 1e6 / self.period


def _engine():
    return host_extension(hw_dir() / "tb" / "cycle_model.cpp", "pbdcae_cycle_model")


def _specs(plan: HardwarePlan) -> list[dict]:
    n = len(plan.stages)
    specs = []
    for i, s in enumerate(plan.stages):
        sch = stage_schedule(plan, s)
        its, rtok, wtok = sch.events()
        trips = sch.trips
        stretch = KINDS[s.kind].stretch(plan.layer_of(s))
        if stretch > 1.0:
            # weights streamed from DDR: iteration i waits for its weight word, which the HP port
            # delivers at i * stretch (the board's DDR estimate); the FIFO before it hides the latency
            its = np.floor(its * stretch).astype(np.int64)
            trips = int(np.ceil(trips * stretch))
            its[-1] = trips - 1                # the loop's last iteration ends the frame (events() keeps it last)
        specs.append({"iters": its, "rtok": rtok, "wtok": wtok, "trips": trips,
                      "latency": KINDS[s.kind].depth(plan.layer_of(s)), "in": i - 1, "out": i if i < n - 1 else -1,
                      "reads": len(sch.reads), "writes": len(sch.writes)})
    return specs


def run_model(plan: HardwarePlan, depths: dict[str, int] | None = None, frames: int = FRAMES,
              overlap: bool = True, _specs_cache: list | None = None) -> ModelRun:
    """depths: {stream: words}, 0 for unbounded; missing streams take plan.fifo_depths, else 2."""
    names = stream_names(plan)
    d = {n: plan.fifo_depths.get(n, DEFAULT_DEPTH) for n in names}
    d.update(depths or {})
    specs = _specs_cache if _specs_cache is not None else _specs(plan)
    r = _engine().run_model(specs, np.array([d[n] for n in names], np.int64), frames, RESTART_CYCLES, overlap)
    stages = [StageStats(s.name, b, rs, ws, fs) for s, b, rs, ws, fs in
              zip(plan.stages, r["busy"], r["read_stall"], r["write_stall"], r["frame_stall"])]
    fifos = [FifoStats(n, d[n], s.out_bits, hw) for n, s, hw in zip(names, plan.stages, r["high_water"])]
    run = ModelRun(0.0, 0, frames, overlap, stages, fifos)
    for s, spec, blocked in zip(plan.stages, specs, r["blocked"]):
        if blocked is not None and run.deadlock is None:
            run.deadlock = _deadlock_text(plan, names, s, spec, blocked, r)
    for n, w, k in zip(names, r["written"], r["read"]):
        if w > k and run.deadlock is None:
            run.leftovers.append(f"{n}: {w - k} word(s) written and never read")
    last = r["done"][-1]
    if run.deadlock is None:
        run.latency = int(last[0])
        run.period = (last[-1] - last[0]) / (frames - 1) if frames > 1 else float(last[0])
    return run


def _deadlock_text(plan, names, s, spec, b, r) -> str:
    where = f"stage {s.name} (frame {b['frame']}, loop iteration {b['iteration']})"
    if b["read_word"] >= 0 and spec["in"] >= 0:
        q = spec["in"]
        return (f"deadlock: {where} waits for word {b['read_word']} of {names[q]}, "
                f"which {plan.stages[q].name} stopped after writing {r['written'][q]}")
    if b["write_word"] >= 0 and spec["out"] >= 0:
        q = spec["out"]
        return (f"deadlock: {where} cannot write word {b['write_word']} of {names[q]}: the FIFO is full and "
                f"{plan.stages[q + 1].name} stopped after reading {r['read'][q]}")
    return f"deadlock: {where} waits for the previous frame of the region"


def require(run: ModelRun) -> ModelRun:
    if run.deadlock:
        raise PbdcaeError(run.deadlock)
    return run


# ------------------------------------------------------------------ FIFO sizing
def size_fifos(plan: HardwarePlan, overrides: dict[str, int] | None = None,
               goal_period: float | None = None) -> tuple[dict[str, int], dict]:
    """Depths per stream (at least 2, Vitis's default) at which the modelled period stays
    within TOLERANCE of the period with unbounded FIFOs, for few FIFO bits; `overrides` are
    kept as given.  From all-2, the stream whose doubling gains the most cycles per added bit
    is doubled until the period is reached (a burst is then absorbed where it costs least:
    after a pool, in words of the pool, rather than after the window that fans each word out
    nine times); then each grown stream is cut back to the smallest depth that still meets it.
    goal_period (a planner's target) tightens the tolerance to it where the unbounded period allows.
    Returns the depths and {unbounded_period, depth2_period, period, runs}.
    Cached in cache_dir()/fifo-sizing by a digest of everything the result depends on (the stages'
    schedules, widths and depths, the overrides, the goal, this file and the engine's source): a
    plan is sized once, however often it is planned, exported or reported."""
    names = stream_names(plan)
    bits = {n: max(1, s.out_bits) for n, s in zip(names, plan.stages)}
    overrides = dict(overrides or {})
    specs = _specs(plan)
    key = _sizing_key(specs, names, bits, overrides, goal_period)
    path = cache_dir() / "fifo-sizing" / f"{key[:32]}.json"
    try:
        hit = json.loads(path.read_text())
        if hit.get("key") == key:
            return {n: int(hit["depths"][n]) for n in names}, hit["info"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):   # absent or damaged: sized again
        pass
    depths, info = _size_fifos(plan, names, bits, overrides, goal_period, specs)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(str(path), {"key": key, "depths": depths, "info": info})
    except OSError:                            # a read-only cache costs time, not the result
        pass
    return depths, info


def _sizing_key(specs: list[dict], names: list[str], bits: dict, overrides: dict, goal_period) -> str:
    parts = [Path(__file__).read_bytes(), (hw_dir() / "tb" / "cycle_model.cpp").read_bytes(),
             json.dumps([names, bits, sorted(overrides.items()), repr(goal_period), FRAMES, RESTART_CYCLES,
                         TOLERANCE, DEFAULT_DEPTH]).encode()]
    for sp in specs:
        parts += [np.ascontiguousarray(sp[k], np.int64).tobytes() for k in ("iters", "rtok", "wtok")]
        parts.append(json.dumps([int(sp[k]) for k in ("trips", "latency", "in", "out", "reads", "writes")]).encode())
    return digest(parts)


def _size_fifos(plan: HardwarePlan, names: list[str], bits: dict, overrides: dict, goal_period, specs: list[dict]):
    runs = 0

    def model(depths):
        nonlocal runs
        runs += 1
        return require(run_model(plan, depths, _specs_cache=specs))

    target = model({n: overrides.get(n, 0) for n in names}).period
    limit = target * (1 + TOLERANCE)
    if goal_period is not None:              # within the goal, never below what unbounded FIFOs give
        limit = max(target, min(limit, goal_period))
    depths = {n: overrides.get(n, DEFAULT_DEPTH) for n in names}
    cur = start = model(depths)
    while cur.period > limit and runs < 400:
        tried = []
        for i, n in enumerate(names):
            if n in overrides or cur.stages[i].write_stall == 0:
                continue
            trial = model({**depths, n: depths[n] * 2})
            tried.append(((cur.period - trial.period) / (depths[n] * bits[n]), cur.stages[i].write_stall, n, trial))
        if not tried:
            break
        gain, _, n, trial = max(tried, key=lambda t: (t[0], t[1]))
        if gain <= 0:                        # no single doubling helps: grow the most blocked writer's stream
            _, _, n, trial = max(tried, key=lambda t: t[1])
        depths[n] *= 2
        cur = trial
    for n in names:                          # cut back each grown stream
        if n in overrides or depths[n] <= DEFAULT_DEPTH:
            continue
        lo, hi = DEFAULT_DEPTH, depths[n]
        while lo < hi:
            mid = (lo + hi) // 2
            if model({**depths, n: mid}).period <= max(limit, cur.period):
                hi = mid
            else:
                lo = mid + 1
        depths[n] = hi
    final = model(depths)
    return depths, {"unbounded_period": target, "depth2_period": start.period, "period": final.period,
                    "runs": runs}


def parse_depth_overrides(specs: list[str], plan: HardwarePlan) -> dict[str, int]:
    """'conv1_mvau_out=64' -> {'conv1_mvau_out': 64}; the name may omit '_out'."""
    names = stream_names(plan)
    out = {}
    for spec in specs or []:
        m = re.fullmatch(r"\s*(\w+)\s*=\s*(-?\d+)\s*", spec)
        if not m:
            raise PbdcaeError(f"fifo_depth {spec!r}: expected STREAM=WORDS, e.g. pool1_out=64")
        name = m.group(1) if m.group(1) in names else f"{m.group(1)}_out"
        if name not in names:
            raise PbdcaeError(f"fifo_depth {spec!r}: no stream {m.group(1)!r} (streams: {', '.join(names)})")
        depth = int(m.group(2))
        if not 1 <= depth <= MAX_DEPTH:
            raise PbdcaeError(f"fifo_depth {spec!r}: a depth must be at least 1 word and at most {MAX_DEPTH:,}")
        out[name] = depth
    return out


def fifo_storage(depth: int) -> str:
    return "srl" if depth <= SRL_MAX_DEPTH else "bram"


def fifo_cost(depth: int, bits: int) -> dict:
    """Resource estimate of one FIFO (hls.resources.fifo_cost: SRL LUTs or BRAM18 blocks), uncalibrated."""
    c = _fifo_cost(depth, bits, SRL_MAX_DEPTH)
    return {"lut": int(round(c.lut)), "bram18": c.bram18}


# ------------------------------------------------------------------ the numbers a user sees
@dataclass
class Throughput:
    """What report/export print: trip counts beside the cycle model, before and after sizing."""
    trip_count_cycles: int          # the slowest loop's trip count (ignores every stall)
    run: ModelRun                   # the plan as exported (its FIFO depths), frames overlapped
    depth2_period: float            # every stream at Vitis's default depth 2
    unbounded_period: float         # no FIFO ever full
    no_overlap_period: float        # ap_ctrl_hs: each frame waits for the whole region
    fifo_lut: int
    fifo_bram18: int
    sizing_runs: int = 0
    sized_period_without_overrides: float | None = None   # set by the CLI when --fifo-depth was given


def sized(plan: HardwarePlan, overrides: dict[str, int] | None = None,
          goal_period: float | None = None) -> Throughput:
    """Sizes plan.fifo_depths (keeping overrides) and models the result."""
    depths, info = size_fifos(plan, overrides, goal_period)
    plan.fifo_depths = depths
    return throughput(plan, info)


def throughput(plan: HardwarePlan, info: dict | None = None) -> Throughput:
    """The cycle-model figures of a plan with its current fifo_depths."""
    names = stream_names(plan)
    specs = _specs(plan)
    run = require(run_model(plan, _specs_cache=specs))
    if info is None:
        info = {"depth2_period": require(run_model(plan, {n: DEFAULT_DEPTH for n in names},
                                                   _specs_cache=specs)).period,
                "unbounded_period": require(run_model(plan, {n: 0 for n in names}, _specs_cache=specs)).period}
    hs = require(run_model(plan, overlap=False, _specs_cache=specs)).period
    lut = bram = 0
    for f in run.fifos:
        c = fifo_cost(f.depth, f.bits)
        lut, bram = lut + c["lut"], bram + c["bram18"]
    plan.modelled = {"note": "cycle model (pbdcae_gen/hls/dataflow.py), not synthesis results",
                     "period_cycles": run.period, "latency_cycles": run.latency,
                     "fps": run.fps(plan.clock_mhz), "depth2_period_cycles": info["depth2_period"],
                     "no_overlap_period_cycles": hs, "fifo_lut_estimate": lut, "fifo_bram18_estimate": bram}
    return Throughput(plan.trip_bound, run, info["depth2_period"], info["unbounded_period"], hs, lut, bram,
                      info.get("runs", 0))
