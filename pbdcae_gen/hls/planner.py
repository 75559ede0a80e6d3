"""The planner: a folding (PE, SIMD per conv/dense layer) for a board, a clock and a goal.

Two goals, as FINN's SetFolding balances a network to its bottleneck:
  * a target frame rate: every layer gets its cheapest legal fold whose trip count meets the
    frame period (so no layer is faster than it needs to be), and the result must meet the
    target by the *cycle model* with its FIFOs sized; where stalls make it miss, the layers'
    cycle bound is tightened and the plan made again;
  * 'max': the shortest frame period whose cheapest balanced plan stays within the budget,
    a fraction of the board's LUT, FF, BRAM36 and DSP by the *resource model*.
Cheapest means the smallest sum of the resource fractions of the board a fold takes.
A goal that cannot be met is one error line naming the layer and the resource (or the
input-rate bound) that blocks it.  Every figure is a trip count, cycle model or estimate."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from golden.bundle import Bundle

from ..common.errors import PbdcaeError
from . import dataflow
from .boards import DEFAULT_BOARD, Board, board as get_board
from .plan import (BEAT_PIXELS, DEFAULT_CLOCK_MHZ, DEFAULT_TARGET_FPS, DMA_SLACK, LARGE_ROM_BRAM36, MAX_ROM_ENTRIES,
                   MAX_WORD_BITS, STORAGE_FORMS, Fold, HardwarePlan, _matrix_layers, divisors, legal_simd, make_plan,
                   matrix_layer, parse_fold_overrides, parse_storage)
from .project import project_plan, read_manifest
from .kinds import PlanCost, layer_cost, plan_cost
from .resources import Cost

RESOURCES = ("lut", "ff", "bram36", "dsp", "uram")
DEFAULT_BUDGET = 0.8        # of every resource: the rest is for the block design (DMA, interconnect) and routing
MAX_TIGHTEN = 8             # target mode: re-plans when the cycle model misses what the trip counts meet
MAX_MODELLED = 3            # max mode: feasible plans (fastest first) judged by the cycle model
MAX_REWEIGH = 6             # target mode: rounds of weighing a resource over budget twice as much before refusing


class PlanRefused(PbdcaeError):
    """A goal the board cannot meet; .planned (or None) is the plan that would meet it, over budget.
    `planned` may be a function that makes it: sizing its FIFOs runs the cycle model a hundred
    times or more, and a refusal in a storage tier the planner then leaves behind (_tiered) is
    never shown, so it is made only when asked for."""

    def __init__(self, message: str, planned=None):
        super().__init__(message)
        self._planned = planned

    @property
    def planned(self) -> "Planned | None":
        if callable(self._planned):
            self._planned = self._planned()
        return self._planned


@dataclass(frozen=True)
class Option:
    """One legal fold and weight storage of one layer, with its trip count and resource estimate."""
    fold: Fold
    cycles: int
    cost: Cost
    score: float            # sum over resources of the fraction of the board it takes
    storage: str = "rom"


@dataclass
class Planned:
    """A planner's answer: the plan (FIFOs sized), its cycle-model and resource figures."""
    plan: HardwarePlan
    throughput: dataflow.Throughput
    cost: PlanCost
    board: Board
    budget: float
    goal: str                          # "1000 fps" or "max"
    limit: str                         # what stops it being faster (max) or what binds (target)
    notes: list[str] = field(default_factory=list)
    weights: str = "constant"          # constant (ROMs where they fit) or runtime (every layer loaded)

    def used(self) -> dict[str, float]:
        return _amounts(self.cost.total)

    def fractions(self) -> dict[str, float]:
        cap = self.board.capacity()
        return {r: (v / cap[r] if cap[r] else (0.0 if v == 0 else math.inf)) for r, v in self.used().items()}

    def as_dict(self) -> dict:
        """What project.json records of the plan (docs/format.md)."""
        return {"board": self.board.name, "goal": self.goal, "budget": self.budget, "limit": self.limit,
                "note": "resource figures are resource-model estimates; fps is the cycle model's",
                "fps_cycle_model": self.throughput.run.fps(self.plan.clock_mhz),
                "storage": self.plan.storage, "weights": self.weights,
                "ddr_estimate": self.board.ddr_text(self.plan.clock_mhz),
                "estimate": {r: round(v, 1) for r, v in self.used().items()},
                "capacity": self.board.capacity(),
                "fraction": {r: round(v, 4) for r, v in self.fractions().items()}}


def _amounts(c: Cost) -> dict[str, float]:
    return {"lut": c.lut, "ff": c.ff, "bram36": c.bram36, "dsp": float(c.dsp), "uram": float(c.uram)}


def _score(c: Cost, board: Board) -> float:
    cap = board.capacity()
    return sum(v / cap[r] for r, v in _amounts(c).items() if cap[r])


def input_bound(bundle: Bundle) -> int:
    """Trip count below which no folding goes: the first line buffer takes one pixel a cycle and
    adds its padding row and column, (H + 1) x (W + 1) iterations a frame (the AXI beat may carry
    more pixels: that gives the DMA slack, not the chain speed)."""
    h, w, _ = bundle.input_shape
    return (h + 1) * (w + 1)


def _bound_text(bundle: Bundle, clock_mhz: float) -> str:
    h, w, _ = bundle.input_shape
    cycles = input_bound(bundle) + dataflow.RESTART_CYCLES
    return (f"the input-rate bound: one pixel per cycle into the first line buffer and its padding row and column make a "
            f"{h}x{w} frame at least {input_bound(bundle):,} cycles (+{dataflow.RESTART_CYCLES} to restart the "
            f"chain), at most {clock_mhz * 1e6 / cycles:,.0f} fps at {clock_mhz:g} MHz")


# ------------------------------------------------------------------ options per layer
def all_options(bundle: Bundle, board: Board, fixed: dict[str, Fold] | None = None,
                forms: tuple[str, ...] = ("rom",), clock_mhz: float = DEFAULT_CLOCK_MHZ,
                storage: dict[str, str] | None = None,
                ddr_layers: frozenset[str] | None = None) -> dict[str, list[Option]]:
    """Per layer, every legal fold (a layer in `fixed`: just that fold) in every storage form of
    `forms` the layer and board allow (a layer in `storage`: just that form), with its trip count
    (the slower of the layer's feeding stage and its mvau) and its resource estimate.  'ddr' is
    offered to dense layers only, and of those only to `ddr_layers` when it is given."""
    fixed, storage = fixed or {}, storage or {}
    names = [lay.name for lay, *_ in _matrix_layers(bundle)]
    for name in fixed:
        if name not in names:
            raise PbdcaeError(f"fold {name}: no such conv/dense layer (layers: {', '.join(names)})")
    for name in storage:
        if name not in names:
            raise PbdcaeError(f"storage {name}: no such conv/dense layer (layers: {', '.join(names)})")
    ddr = board.ddr_bits_per_cycle(clock_mhz)
    out = {}
    for lay, mw, mh, nv, lanes, lb in _matrix_layers(bundle):
        if lay.name in fixed:
            folds = [fixed[lay.name]]
        else:
            folds = [Fold(pe, simd) for pe in divisors(mh) for simd in legal_simd(lay, lanes)
                     if simd * lb <= MAX_WORD_BITS]
        allowed = [storage[lay.name]] if lay.name in storage else [
            f for f in forms if (f != "uram" or board.uram)
            and (f != "ddr" or (nv == 1 and (ddr_layers is None or lay.name in ddr_layers)))]
        made = {}
        for f in folds:
            for form in allowed:
                if form != "rom" and f.pe * f.simd > MAX_WORD_BITS and lay.name not in fixed:
                    continue
                m = matrix_layer(lay, mw, mh, nv, lanes, lb, f, form, ddr)   # fixed folds raise here when illegal
                if form == "rom" and m.rom_entries > MAX_ROM_ENTRIES and lay.name not in fixed:
                    continue          # a constant initializer that would take minutes to compile (issue 26)
                c = layer_cost(m)
                made[(f.pe, f.simd, form)] = (m, Option(f, m.stage_cycles, c, _score(c, board), form))
        out[lay.name] = [o for (pe, simd, form), (m, o) in made.items()
                         if not _splittable_rom(m, made.get((2 * pe, simd, form)))]
    return out


def _splittable_rom(m, doubled) -> bool:
    """A fold whose weight ROM is one large memory per PE (LARGE_ROM_BRAM36 or more block RAMs behind
    one output register, a timing risk) while twice the PEs split it at no more block RAM: the planner
    takes the split instead (issue 26, defect 5)."""
    if doubled is None or m.rom_impl != "bram" or m.rom_bram36_per_pe() < LARGE_ROM_BRAM36:
        return False
    return doubled[0].rom_bram36() <= m.rom_bram36()


def frontier(opts: list[Option]) -> list[Option]:
    """The Pareto frontier of a layer's options: cycles ascending, cost descending (a fold slower
    and no cheaper than another is never the cheapest for any frame period).  Ties of cycles and
    score keep the earlier storage form of STORAGE_FORMS (a ROM before a loaded RAM)."""
    out = []
    for o in sorted(opts, key=lambda o: (o.cycles, o.score, STORAGE_FORMS.index(o.storage))):
        if not out or o.score < out[-1].score:
            if out and out[-1].cycles == o.cycles:
                out[-1] = o
            else:
                out.append(o)
    return out


def layer_options(bundle: Bundle, board: Board, fixed: dict[str, Fold] | None = None,
                  forms: tuple[str, ...] = ("rom",), clock_mhz: float = DEFAULT_CLOCK_MHZ) -> dict[str, list[Option]]:
    """Per layer, the frontier of its legal folds."""
    return {name: frontier(opts) for name, opts in all_options(bundle, board, fixed, forms, clock_mhz).items()}


def _cheapest(frontier: list[Option], bound: float) -> Option | None:
    """The cheapest option whose trip count is within `bound` cycles."""
    ok = [o for o in frontier if o.cycles <= bound]
    return ok[-1] if ok else None


def _over_budget(cost: PlanCost, board: Board, budget: float) -> tuple[str, float] | None:
    """(resource, fraction) of the resource most over budget, or None."""
    cap = board.capacity()
    worst = None
    for r, v in _amounts(cost.total).items():
        frac = v / cap[r] if cap[r] else (math.inf if v else 0.0)
        if frac > budget + 1e-12 and (worst is None or frac > worst[1]):
            worst = (r, frac)
    return worst


def _heaviest_layer(cost: PlanCost, plan: HardwarePlan, resource: str) -> str:
    return max((m.name for m in plan.matrices), key=lambda n: _amounts(cost.layer(n))[resource])


def _fmt(r: str, v: float) -> str:
    return f"{v:,.1f} BRAM36" if r == "bram36" else f"{v:,.0f} {r.upper()}"


def _check_layers_fit(bundle: Bundle, every: dict[str, list[Option]], board: Board, budget: float,
                      fixed: dict[str, Fold], clock_mhz: float, fps: float | None) -> str | None:
    """Why no fold of some layer fits the budget even alone (None when each has one); the resource
    named is the one that blocks the layer's least-bad fold.  A fixed fold that does not fit raises."""
    cap = board.capacity()

    def worst(o):
        return max(((_amounts(o.cost)[r] / cap[r], r) for r in RESOURCES if cap[r]))

    for name, opts in every.items():
        if any(worst(o)[0] <= budget for o in opts):
            continue
        best = min(opts, key=lambda o: worst(o)[0])
        r = worst(best)[1]
        least = _amounts(best.cost)[r]
        if name in fixed:
            raise PbdcaeError(
                f"fold {name}={fixed[name].pe}x{fixed[name].simd}: contradicts board {board.name}, where the layer "
                f"alone needs {_fmt(r, least)} (estimate), more than {budget:.0%} of the board's {cap[r]:,}")
        return _does_not_fit(bundle, name, r, least, board, budget, clock_mhz, fps)
    return None


def _refuse(message: str, bundle, options, bound, clock_mhz, board, budget, goal, fifo_overrides, fixed):
    """PlanRefused with the plan that would meet the goal at `bound` cycles, budget ignored (sized
    only when the refusal's plan is asked for)."""
    plan = _build(bundle, options, bound, clock_mhz, board, fixed)

    def planned():
        return Planned(plan, dataflow.sized(plan, fifo_overrides), plan_cost(plan), board, budget, goal, message)
    raise PlanRefused(message, planned if plan is not None else None)


def _does_not_fit(bundle: Bundle, name: str, r: str, least: float, board: Board, budget: float,
                  clock_mhz: float, fps: float | None) -> str:
    lay = next(lay for lay, *_ in _matrix_layers(bundle) if lay.name == name)
    text = (f"board {board.name}: layer {name} alone needs {_fmt(r, least)} at its cheapest folding (estimate), "
            f"more than {budget:.0%} of the board's {board.capacity()[r]:,}")
    if r != "bram36":
        return text
    bits = int(lay.weights.size)
    mbytes = bits / 8 / 1e6
    return (f"{text}: its weights ({lay.weights.shape[1]:,} x {lay.weights.shape[0]:,} bits = {mbytes:.2f} MB) "
            f"do not fit on chip in the storage forms this board allows here; weights streamed from DDR "
            f"arrive at {board.ddr_text(clock_mhz)}")


# ------------------------------------------------------------------ the two goals
def _build(bundle: Bundle, options: dict[str, list[Option]], bound: float, clock_mhz: float,
           board: Board, fixed: dict[str, Fold] | None = None) -> HardwarePlan | None:
    """The plan of each layer's cheapest option within `bound` cycles (fixed layers keep their fold,
    in their cheapest storage within the bound, else their fastest)."""
    folding, storage = {}, {}
    for name, opts in options.items():
        o = _cheapest(opts, bound)
        if o is None and name in (fixed or {}):
            o = opts[0]
        if o is None:
            return None
        folding[name], storage[name] = o.fold, o.storage
    return with_input_headroom(make_plan(bundle, folding, clock_mhz, board=board.name, storage=storage))


def with_input_headroom(plan: HardwarePlan) -> HardwarePlan:
    """The plan with the narrowest AXI input beat (1, 2 or 4 pixels) at which the DMA idles at least
    DMA_SLACK of the frame at its trip-count bound (the period is never shorter): at the input-rate
    bound a one-pixel beat leaves the DMA no slack, so any MM2S or HP-port bubble would cost fps."""
    h, w, _ = plan.bundle.input_shape
    fits = [b for b in BEAT_PIXELS if (h * w) % b == 0]
    beat = next((b for b in fits if 1 - h * w / b / plan.trip_bound >= DMA_SLACK), fits[-1])
    if beat == plan.beat_pixels:
        return plan
    return make_plan(plan.bundle, plan.folding, plan.clock_mhz, board=plan.board, beat_pixels=beat,
                     storage=plan.storage)


def _slowest_possible(options: dict[str, list[Option]], fixed: dict[str, Fold]) -> tuple[str, int]:
    """(layer, its fastest trip count) of the free layer that is slowest at its fastest."""
    free = [n for n in options if n not in fixed] or list(options)
    name = max(free, key=lambda n: options[n][0].cycles)
    return name, options[name][0].cycles


def _floor(options: dict[str, list[Option]], bundle: Bundle) -> int:
    """The fewest cycles any plan can have: the input-rate bound, or a layer slower at its fastest."""
    return max([input_bound(bundle)] + [opts[0].cycles for opts in options.values()])


def storage_tiers(board: Board, weights: str = "constant") -> list[tuple[str, ...]]:
    """The storage forms the planner tries, in order, until a plan meets the goal: on-chip ROMs
    first (constant weights: the bitstream alone), then UltraRAM loaded at start where the board
    has it, then weights streamed from DDR.  weights='runtime' puts every layer's weights in RAM
    loaded at start (block/LUT RAM, then UltraRAM, then DDR): no ROM holds a weight."""
    first = "ram" if weights == "runtime" else "rom"
    tiers = [(first,)]
    if board.uram:
        tiers.append((first, "uram"))
    tiers.append(tiers[-1] + ("ddr",))
    return tiers


def streaming_order(bundle: Bundle, storage: dict[str, str] | None = None) -> list[str]:
    """The dense layers the DDR tier may stream, largest weight memory first (a layer whose storage
    is given is not the planner's to choose)."""
    dense = [lay for lay, _, _, nv, *_ in _matrix_layers(bundle) if nv == 1 and lay.name not in (storage or {})]
    return [lay.name for lay in sorted(dense, key=lambda lay: -int(lay.weights.size))]


def _attempts(bundle: Bundle, board: Board, weights: str, storage: dict[str, str] | None):
    """(forms, ddr_layers) in the order the planner tries them: the tiers of storage_tiers, the DDR
    tier split so that it streams the largest dense layer first and one more only when the goal
    still fails: DDR costs no on-chip memory, so offered to every dense layer at once it would win
    wherever it is cheaper by the resource model (fc2's 2 BRAM36 on the pynq-z2) and spend DDR
    bandwidth, and the CPU's share of it, on weights the chip has room for."""
    out = []
    for forms in storage_tiers(board, weights):
        if "ddr" not in forms:
            out.append((forms, None))
            continue
        order = streaming_order(bundle, storage)
        out += [(forms, frozenset(order[:k])) for k in range(1, len(order) + 1)] or [(forms, frozenset())]
    return out


def _tiered(goal, bundle: Bundle, board: Board, weights: str, storage: dict[str, str] | None, **kw) -> Planned:
    """The first storage attempt (_attempts) in which `goal` (_plan_for_target or _plan_max)
    succeeds; the last attempt's refusal when none does."""
    if weights not in ("constant", "runtime"):
        raise PbdcaeError(f"weights {weights!r}: expected constant or runtime")
    last = None
    attempts = _attempts(bundle, board, weights, storage)
    for i, (forms, ddr_layers) in enumerate(attempts):
        try:
            planned = goal(bundle, board, forms=forms, storage=storage, ddr_layers=ddr_layers, **kw)
        except PlanRefused as exc:
            last = exc
            continue
        except PbdcaeError as exc:
            if i == len(attempts) - 1:
                raise
            last = exc
            continue
        planned.weights = weights
        return planned
    raise last


def plan_for_target(bundle: Bundle, board: Board, fps: float, clock_mhz: float, budget: float = DEFAULT_BUDGET,
                    fixed: dict[str, Fold] | None = None, fifo_overrides: dict[str, int] | None = None,
                    weights: str = "constant", storage: dict[str, str] | None = None) -> Planned:
    """The cheapest balanced folding that meets `fps` by the cycle model, within `budget`, in the
    first storage tier that allows it (storage_tiers)."""
    return _tiered(_plan_for_target, bundle, board, weights, storage, fps=fps, clock_mhz=clock_mhz, budget=budget,
                   fixed=fixed, fifo_overrides=fifo_overrides)


def plan_max(bundle: Bundle, board: Board, clock_mhz: float, budget: float = DEFAULT_BUDGET,
             fixed: dict[str, Fold] | None = None, fifo_overrides: dict[str, int] | None = None,
             weights: str = "constant", storage: dict[str, str] | None = None) -> Planned:
    """The fastest balanced folding within `budget`, in the first storage tier that has one."""
    return _tiered(_plan_max, bundle, board, weights, storage, clock_mhz=clock_mhz, budget=budget,
                   fixed=fixed, fifo_overrides=fifo_overrides)


# ------------------------------------------------------------------ the settings a user gives
def plan_encoder(bundle: Bundle, *, board: str | None = None, clock_mhz: float | None = None,
                 target_fps: float | str | None = None, budget: float | None = None, fold: list[str] = (),
                 storage: list[str] = (), weights: str | None = None, fifo_depth: list[str] = (),
                 project: str | Path | None = None) -> Planned:
    """The plan (FIFO depths sized by the cycle model) for the plan settings as a user gives them,
    None or empty where not given: board (default DEFAULT_BOARD; '' is no board, not the
    default), clock_mhz (the board's), target_fps (a rate or 'max'; default DEFAULT_TARGET_FPS),
    budget (DEFAULT_BUDGET), weights (constant), and the specs fold 'LAYER=PExSIMD', storage
    'LAYER=FORM' and fifo_depth 'STREAM=WORDS', around which the planner chooses the rest.
    project: the exported project (or policy folder) `bundle` comes from; with no other setting
    given its board, clock, folding and weight storage are kept (a broken project.json is
    refused, not silently replanned)."""
    fixed = parse_fold_overrides(fold)
    forms = parse_storage(storage)
    if (project is not None and not fixed and not forms and weights is None
            and (board, clock_mhz, target_fps, budget) == (None,) * 4):
        man = read_manifest(project)
        old = project_plan(project, man)
        fixed, board, clock_mhz, target_fps, budget = old.folding, old.board, old.clock_mhz, "max", 1.0
        forms, weights = old.storage, man.get("weights", "constant")
    b = get_board(DEFAULT_BOARD if board is None else board)
    clock = clock_mhz or b.default_clock_mhz
    target = target_fps or DEFAULT_TARGET_FPS
    overrides = dataflow.parse_depth_overrides(fifo_depth, make_plan(bundle, board=b.name, clock_mhz=clock))
    kw = dict(clock_mhz=clock, budget=budget or DEFAULT_BUDGET, fixed=fixed, fifo_overrides=overrides,
              weights=weights or "constant", storage=forms)
    if target == "max":
        planned = plan_max(bundle, b, **kw)
    else:
        planned = plan_for_target(bundle, b, target, **kw)
    if overrides:                        # what the hand-set depths cost against sizing them all
        free = make_plan(bundle, planned.plan.folding, clock, board=b.name, storage=planned.plan.storage)
        planned.throughput.sized_period_without_overrides = dataflow.sized(free).run.period
    return planned


def _plan_for_target(bundle: Bundle, board: Board, fps: float, clock_mhz: float, budget: float = DEFAULT_BUDGET,
                     fixed: dict[str, Fold] | None = None, fifo_overrides: dict[str, int] | None = None,
                     forms: tuple[str, ...] = ("rom",), storage: dict[str, str] | None = None,
                     ddr_layers: frozenset[str] | None = None) -> Planned:
    """The cheapest balanced folding that meets `fps` by the cycle model, within `budget`."""
    fixed = fixed or {}
    goal = f"{fps:g} fps"
    period = clock_mhz * 1e6 / fps
    if period < input_bound(bundle) + dataflow.RESTART_CYCLES:
        raise PbdcaeError(f"target_fps {fps:g}: beyond {_bound_text(bundle, clock_mhz)}")
    every = all_options(bundle, board, fixed, forms, clock_mhz, storage, ddr_layers)
    options = {n: frontier(o) for n, o in every.items()}
    for name, f in fixed.items():
        if options[name][0].cycles > period:
            raise PbdcaeError(f"fold {name}={f.pe}x{f.simd}: {options[name][0].cycles:,} cycles per frame (trip count), "
                              f"slower than the {period:,.0f} that `target_fps` {fps:g} allows at {clock_mhz:g} MHz")
    blocked = _check_layers_fit(bundle, every, board, budget, fixed, clock_mhz, fps)
    if blocked:
        _refuse(blocked, bundle, options, period, clock_mhz, board, budget, goal, fifo_overrides, fixed)
    bound = period
    for _ in range(MAX_TIGHTEN):
        plan = _build(bundle, options, bound, clock_mhz, board, fixed)
        if plan is None:
            name, fastest = _slowest_possible(options, fixed)
            raise PbdcaeError(f"target_fps {fps:g}: the cycle model asks every layer for at most {bound:,.0f} "
                              f"cycles per frame, and layer {name} cannot go below {fastest:,} (trip count, widest "
                              f"legal folding{'; the `fold` layers stay as given' if fixed else ''})")
        cost = plan_cost(plan)
        over = _over_budget(cost, board, budget)
        if over:
            refit = _reweighted_fit(bundle, every, bound, clock_mhz, board, budget, fixed, over[0])
            if refit is not None:
                plan, options = refit
                cost, over = plan_cost(plan), None
        if over:
            r, frac = over
            _refuse(f"target_fps {fps:g} on {board.name}: the cheapest folding that meets it needs "
                    f"{frac:.0%} of the board's {r.upper()} (estimate), over the {budget:.0%} budget; "
                    f"layer {_heaviest_layer(cost, plan, r)} takes the most",
                    bundle, options, bound, clock_mhz, board, budget, goal, fifo_overrides, fixed)
        tp = dataflow.sized(plan, fifo_overrides, goal_period=period)
        cost = plan_cost(plan)
        if tp.run.period <= period * (1 + 1e-9):
            over = _over_budget(cost, board, budget)
            if over:
                raise PlanRefused(f"target_fps {fps:g} on {board.name}: with its FIFOs sized the plan needs "
                                  f"{over[1]:.0%} of the board's {over[0].upper()} (estimate), over the "
                                  f"{budget:.0%} budget", Planned(plan, tp, cost, board, budget, goal, ""))
            limit = (f"slowest layer {plan.bottleneck.name} ({plan.bottleneck.stage_cycles:,} cycles, trip count) "
                     f"against {period:,.0f} allowed")
            return Planned(plan, tp, cost, board, budget, goal, limit)
        # stalls the trip counts ignore: ask every free layer for proportionally fewer cycles
        free = [m.stage_cycles for m in plan.matrices if m.name not in fixed]
        bound = min(bound * period / tp.run.period, (max(free) if free else bound) - 1)
    raise PbdcaeError(f"target_fps {fps:g}: the cycle model stays at {tp.run.fps(clock_mhz):,.1f} fps after "
                      f"{MAX_TIGHTEN} re-plans (stage waits the folding cannot remove; see pbdcae-gen dataflow)")


def _reweighted_fit(bundle: Bundle, every: dict[str, list[Option]], bound: float, clock_mhz: float, board: Board,
                    budget: float, fixed: dict[str, Fold], over: str) -> tuple[HardwarePlan, dict] | None:
    """Each layer's cheapest option by the summed resource fractions can together exceed one
    resource's budget where other choices fit (kv260 at 65 fps: fc1 at SIMD 64 and conv3/conv4 in
    UltraRAM take 81 % of its URAM, while fc1 at SIMD 784 alone takes 44 of 64).  Weigh the resource
    over budget twice as much and rebuild, MAX_REWEIGH rounds (each round the one then over budget):
    (plan, its options) of the first plan within budget, or None."""
    cap = board.capacity()
    weight = dict.fromkeys(RESOURCES, 1.0)
    for _ in range(MAX_REWEIGH):
        weight[over] *= 2.0
        options = {n: frontier([replace(o, score=sum(weight[r] * v / cap[r] for r, v in _amounts(o.cost).items()
                                                     if cap[r])) for o in opts]) for n, opts in every.items()}
        plan = _build(bundle, options, bound, clock_mhz, board, fixed)
        if plan is None:
            return None
        worst = _over_budget(plan_cost(plan), board, budget)
        if worst is None:
            return plan, options
        over = worst[0]
    return None


def _plan_max(bundle: Bundle, board: Board, clock_mhz: float, budget: float = DEFAULT_BUDGET,
              fixed: dict[str, Fold] | None = None, fifo_overrides: dict[str, int] | None = None,
              forms: tuple[str, ...] = ("rom",), storage: dict[str, str] | None = None,
              ddr_layers: frozenset[str] | None = None) -> Planned:
    """The fastest balanced folding (by the cycle model) whose resource estimate stays within budget.
    Frame periods are tried from the fastest up (no monotonicity assumed); the first MAX_MODELLED
    plans within budget are judged by the cycle model with their FIFOs sized, and the fastest kept."""
    fixed = fixed or {}
    every = all_options(bundle, board, fixed, forms, clock_mhz, storage, ddr_layers)
    options = {n: frontier(o) for n, o in every.items()}
    floor = _floor(options, bundle)
    bounds = sorted({o.cycles for fr in options.values() for o in fr if o.cycles >= floor} | {floor})
    blocked = _check_layers_fit(bundle, every, board, budget, fixed, clock_mhz, None)
    if blocked:
        _refuse(blocked, bundle, options, bounds[-1], clock_mhz, board, budget, "max", fifo_overrides, fixed)
    best, first, modelled, seen = None, None, 0, set()
    for i, b in enumerate(bounds):
        plan = _build(bundle, options, b, clock_mhz, board, fixed)
        if plan is None or tuple(plan.folding.items()) in seen:
            continue
        seen.add(tuple(plan.folding.items()))
        if _over_budget(plan_cost(plan), board, budget):
            continue
        tp = dataflow.sized(plan, fifo_overrides)
        cost = plan_cost(plan)
        if _over_budget(cost, board, budget):          # its sized FIFOs tip it over: try slower
            continue
        if first is None:
            first = i
        modelled += 1
        if best is None or tp.run.period < best.throughput.run.period:
            best = Planned(plan, tp, cost, board, budget, "max", "")
        if modelled == MAX_MODELLED:
            break
    if best is None:
        plan = _build(bundle, options, bounds[-1], clock_mhz, board, fixed)
        r, frac = _over_budget(plan_cost(plan), board, budget)
        raise PbdcaeError(f"board {board.name}: even the slowest balanced folding needs {frac:.0%} of its "
                          f"{r.upper()} (estimate), over the {budget:.0%} budget")
    best.limit = _max_limit(bundle, options, bounds, first, board, budget, clock_mhz, fixed)
    return best


def _max_limit(bundle, options, bounds, first, board, budget, clock_mhz, fixed) -> str:
    """Why the max plan is not faster: the input-rate bound, a layer's widest fold, or the budget."""
    if first == 0:
        if bounds[0] == input_bound(bundle):
            return _bound_text(bundle, clock_mhz)
        name, fastest = _slowest_possible(options, {})
        by = " (given by --fold)" if name in fixed else " at its widest legal folding"
        return f"layer {name}{by}: {fastest:,} cycles per frame (trip count)"
    plan = _build(bundle, options, bounds[first - 1], clock_mhz, board, fixed)
    cost = plan_cost(plan)
    over = _over_budget(cost, board, budget)
    if over is None:
        return (f"the next faster balanced folding ({bounds[first - 1]:,} cycles, trip count) goes over the "
                f"{budget:.0%} budget once its FIFOs are sized (estimate)")
    r, frac = over
    return (f"{r.upper()}: the next faster balanced folding ({bounds[first - 1]:,} cycles, trip count) needs "
            f"{frac:.0%} of the board (estimate), over the {budget:.0%} budget; layer "
            f"{_heaviest_layer(cost, plan, r)} takes the most")
