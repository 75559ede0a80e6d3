"""The planner: balanced foldings that meet their goal by the cycle model and stay within budget
by the resource model; honest refusals; the boards table.  `plan` and `export --board` end to end:
tests/test_planner_cli.py."""
from __future__ import annotations

import pytest

from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.hls import planner
from pbdcae_gen.hls.boards import BOARDS, board
from pbdcae_gen.hls.plan import Fold, legal_simd
from pbdcae_gen.hls.planner import PlanRefused, layer_options, plan_for_target, plan_max
from pbdcae_gen.vision.config import ModelConfig
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model

ODD = ModelConfig(height=13, width=11, conv_channels=(5, 9), fc_widths=(7,), feature_size=6)
_cache: dict = {}


def bundle_of(cfg):
    if cfg not in _cache:
        _cache[cfg] = model_to_bundle(get_model(cfg))
    return _cache[cfg]


def paper_max():
    if "max" not in _cache:
        _cache["max"] = plan_max(bundle_of("paper"), board("zcu102"), 200.0, budget=0.7)
    return _cache["max"]


def check_properties(planned, budget):
    plan = planned.plan
    for m in plan.matrices:               # every fold divides its layer
        assert m.matrix_h % m.fold.pe == 0 and m.matrix_w % m.fold.simd == 0
        assert m.fold.simd in legal_simd(m.layer, m.in_word_lanes)
    for r, frac in planned.fractions().items():      # never over budget by the model
        assert frac <= budget + 1e-9, (r, frac)
    # balanced: a cheaper legal fold of any layer would be slower than the bottleneck
    options = layer_options(plan.bundle, planned.board)
    for m in plan.matrices:
        chosen = next(o for o in options[m.name] if o.fold == m.fold)
        cheaper = [o for o in options[m.name] if o.score < chosen.score - 1e-12]
        assert all(o.cycles > plan.bottleneck.cycles for o in cheaper), m.name


def test_boards_table_has_the_five_boards_and_refuses_others():
    assert list(BOARDS) == ["zcu102", "zcu104", "ultra96v2", "kv260", "pynq-z2"]
    assert board("ZCU102").part == "xczu9eg-ffvb1156-2-e"
    assert board("pynq-z2").family == "zynq7" and board("kv260").family == "zynqmp"
    for b in BOARDS.values():
        assert b.lut > 0 and b.ff == 2 * b.lut and b.bram36 > 0 and b.dsp > 0
    with pytest.raises(PbdcaeError, match=r"unknown board .*zcu102, zcu104, ultra96v2, kv260, pynq-z2"):
        board("zc706")


def test_paper_max_plan_reaches_5000_fps_by_the_cycle_model_within_budget():
    p = paper_max()
    fps = p.throughput.run.fps(200.0)
    assert fps >= 5000
    assert p.fractions()["lut"] <= 0.7 and p.fractions()["bram36"] <= 0.7
    assert "input-rate bound" in p.limit
    check_properties(p, 0.7)


@pytest.mark.parametrize("cfg,fps", [("paper", 30), ("paper", 100), ("paper", 2500), ("small", 20000),
                                     ("tiny", 100000), (ODD, 50000)])
def test_a_target_plan_meets_its_target_by_the_cycle_model(cfg, fps):
    p = plan_for_target(bundle_of(cfg), board("zcu102"), fps, 200.0)
    assert p.throughput.run.fps(200.0) >= fps * (1 - 1e-9)
    check_properties(p, planner.DEFAULT_BUDGET)


def test_default_plan_is_a_fraction_of_the_max_plan():
    default = plan_for_target(bundle_of("paper"), board("zcu102"), 100, 200.0)
    assert default.throughput.run.fps(200.0) >= 100
    assert default.used()["lut"] < 0.4 * paper_max().used()["lut"]


def test_a_target_beyond_the_input_rate_bound_names_the_bound():
    with pytest.raises(PbdcaeError, match=r"input-rate bound: one pixel per cycle into the first line buffer .* 142x142 frame at least "
                                          r"20,449 cycles \(\+2 to restart the chain\), at most 9,779 fps"):
        plan_for_target(bundle_of("paper"), board("zcu102"), 9800, 200.0)
    p = plan_for_target(bundle_of("paper"), board("zcu102"), 9779, 200.0)      # just within it
    assert p.throughput.run.fps(200.0) >= 9779


def test_fc1_rom_on_pynq_z2_says_it_does_not_fit_and_what_streaming_gives():
    # issue 27: the planner streams fc1 from DDR there; kept in ROM it does not fit
    p = plan_for_target(bundle_of("paper"), board("pynq-z2"), 30, 100.0)
    assert p.plan.storage["fc1"] == "ddr" and p.throughput.run.fps(100.0) >= 30
    with pytest.raises(PlanRefused) as info:
        plan_for_target(bundle_of("paper"), board("pynq-z2"), 30, 200.0, storage={"fc1": "rom"})
    text = str(info.value)
    assert "fc1" in text and "BRAM36" in text and "140" in text and "do not fit on chip" in text
    assert "33.6 bits a cycle, 0.84 GB/s at 200 MHz (estimate" in text
    shown = info.value.planned                     # what it would take, over budget
    assert shown is not None and shown.fractions()["bram36"] > 1


@pytest.mark.slow
@pytest.mark.parametrize("name,fps,fc1", [("zcu102", 65, "rom"), ("zcu104", 65, "uram"), ("kv260", 65, "uram"),
                                          ("ultra96v2", 65, "ddr"), ("pynq-z2", 100, "ddr")])
def test_paper_preset_plans_on_every_board(name, fps, fc1):
    # issue 27 goals: >= 65 fps on all five boards (>= 100 on the pynq-z2) within 80 % of every resource
    # (cycle model, resource model).  fc1's 1.61 MB stays in BRAM on the zcu102 only and is streamed on
    # the boards without UltraRAM; fc2's 8 KB is never streamed (the DDR tier streams the largest dense
    # layer first, the next only when the goal still fails).  kv260: the per-layer cheapest choices of the
    # URAM tier (conv3, conv4 and fc1 at SIMD 64 in UltraRAM) take 81 % of its URAM together; weighing URAM
    # more (planner._reweighted_fit) keeps fc1 on chip, at SIMD 784 in 44 URAM, instead of streaming it
    b = board(name)
    p = plan_for_target(bundle_of("paper"), b, fps, b.default_clock_mhz)
    assert p.throughput.run.fps(b.default_clock_mhz) >= fps
    assert all(f <= planner.DEFAULT_BUDGET + 1e-9 for f in p.fractions().values()), p.fractions()
    assert p.plan.storage["fc1"] == fc1
    others = {layer: form for layer, form in p.plan.storage.items() if layer != "fc1"}
    assert "ddr" not in others.values(), p.plan.storage
    if not b.uram:
        assert set(others.values()) == {"rom"}, p.plan.storage


def test_the_ddr_tier_streams_the_largest_dense_layer_first():
    b = bundle_of("paper")
    assert planner.streaming_order(b) == ["fc1", "fc2"]
    assert planner.streaming_order(b, {"fc1": "rom"}) == ["fc2"]
    assert planner._attempts(b, board("pynq-z2"), "constant", None) == [
        (("rom",), None), (("rom", "ddr"), frozenset({"fc1"})), (("rom", "ddr"), frozenset({"fc1", "fc2"}))]
    assert [a[0] for a in planner._attempts(b, board("zcu104"), "runtime", None)] == [
        ("ram",), ("ram", "uram"), ("ram", "uram", "ddr"), ("ram", "uram", "ddr")]
    # with fc1 offered alone, fc2 never gets a ddr option
    opts = planner.all_options(b, board("pynq-z2"), forms=("rom", "ddr"), clock_mhz=100.0,
                               ddr_layers=frozenset({"fc1"}))
    assert {o.storage for o in opts["fc2"]} == {"rom"} and "ddr" in {o.storage for o in opts["fc1"]}


def test_a_second_dense_layer_is_streamed_when_the_goal_needs_it(monkeypatch):
    seen = []

    def goal(bundle, board, forms, storage, ddr_layers, **kw):
        seen.append(ddr_layers)
        if ddr_layers != frozenset({"fc1", "fc2"}):
            raise PlanRefused("over budget (stand-in)")
        return planner.Planned(None, None, None, board, 0.8, "stand-in", "")
    monkeypatch.setattr(planner, "_plan_for_target", goal)
    got = plan_for_target(bundle_of("paper"), board("pynq-z2"), 100, 100.0)
    assert got.goal == "stand-in" and seen == [None, frozenset({"fc1"}), frozenset({"fc1", "fc2"})]


def test_a_budget_too_small_names_the_layer_and_resource():
    with pytest.raises(PbdcaeError, match=r"layer fc1 alone needs [\d,.]+ BRAM36"):
        plan_for_target(bundle_of("paper"), board("zcu102"), 5000, 200.0, budget=0.05, storage={"fc1": "rom"})
    # free to stream fc1, the last storage tier answers: DDR cannot feed fc1 at 5000 fps, on chip it is too big
    # (at 5 % fc1 alone is over the FF budget by the estimate -- its loaded thresholds' load loop --
    # and the first check answers; 6 % reaches the storage tiers)
    with pytest.raises(PbdcaeError, match=r"cheapest folding that meets it needs \d+% of the board's BRAM36 "
                                          r"\(estimate\), over the 6% budget; layer fc1 takes the most"):
        plan_for_target(bundle_of("paper"), board("zcu102"), 5000, 200.0, budget=0.06)
    # (9.4 % of the LUT by the second pass of the resource model, issue 26; 12 % was refused before it)
    with pytest.raises(PbdcaeError, match=r"needs \d+% of the board's LUT .*over the 8% budget; layer \w+ takes"):
        plan_for_target(bundle_of("tiny"), board("pynq-z2"), 370000, 200.0, budget=0.08)
    with pytest.raises(PbdcaeError, match=r"even the slowest balanced folding needs \d+% of its LUT"):
        plan_max(bundle_of("tiny"), board("pynq-z2"), 200.0, budget=0.05)


def test_fixed_folds_are_kept_and_checked():
    b = bundle_of("paper")
    p = plan_for_target(b, board("zcu102"), 100, 200.0, fixed={"conv2": Fold(4, 32)})
    assert p.plan.folding["conv2"] == Fold(4, 32)
    with pytest.raises(PbdcaeError, match=r"^fold conv2=1x1: .*slower than the .* that `target_fps` "):
        plan_for_target(b, board("zcu102"), 100, 200.0, fixed={"conv2": Fold(1, 1)})
    with pytest.raises(PbdcaeError, match=r"^fold fc1=1x64: contradicts board pynq-z2"):
        plan_for_target(b, board("pynq-z2"), 30, 200.0, fixed={"fc1": Fold(1, 64)}, storage={"fc1": "rom"})
    with pytest.raises(PbdcaeError, match=r"^fold conv9: no such"):
        plan_max(b, board("zcu102"), 200.0, fixed={"conv9": Fold(1, 1)})


def test_plan_encoder_takes_the_settings_as_a_user_gives_them(tmp_path):
    """hls.planner.plan_encoder: the plan flags' policy for plain values (the CLI only parses)."""
    b = bundle_of("tiny")
    got = planner.plan_encoder(b)                                   # nothing given: the defaults
    want = plan_for_target(b, board("zcu102"), planner.DEFAULT_TARGET_FPS, board("zcu102").default_clock_mhz,
                           budget=planner.DEFAULT_BUDGET)
    assert (got.plan.folding, got.goal, got.budget, got.board.name) == \
        (want.plan.folding, want.goal, want.budget, "zcu102")
    got = planner.plan_encoder(b, board="pynq-z2", target_fps="max", budget=0.5, fold=["conv2=7x5"],
                               fifo_depth=["conv1_mvau_out=64"])
    assert (got.goal, got.board.name, got.plan.clock_mhz, got.plan.folding["conv2"]) == \
        ("max", "pynq-z2", board("pynq-z2").default_clock_mhz, Fold(7, 5))
    assert got.plan.fifo_depths["conv1_mvau_out"] == 64 and got.throughput.sized_period_without_overrides
    with pytest.raises(PbdcaeError, match=r"^board '': unknown board"):   # '' is no board, not the default
        planner.plan_encoder(b, board="")
    with pytest.raises(PbdcaeError, match=r"^fifo_depth 'x': expected STREAM=WORDS"):
        planner.plan_encoder(b, fifo_depth=["x"])
    with pytest.raises(PbdcaeError, match=r"^weights 'rom': expected constant or runtime"):
        planner.plan_encoder(b, weights="rom")


def test_layer_options_are_a_pareto_frontier():
    opts = layer_options(bundle_of("paper"), board("zcu102"))
    for name, frontier in opts.items():
        cycles = [o.cycles for o in frontier]
        scores = [o.score for o in frontier]
        assert cycles == sorted(set(cycles)) and scores == sorted(scores, reverse=True)
    conv1 = opts["conv1"]
    # the whole window per cycle: the window's 20,164 emitting + 285 padding iterations
    assert conv1[0].fold == Fold(32, 27) and conv1[0].cycles == 143 * 143


# ------------------------------------------------------------------ CLI
