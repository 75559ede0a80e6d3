"""The cycle model of the DATAFLOW chain: its schedules are the kernels' own, it finds the
depth-2 stall and the depths that remove it, and it names a deadlock instead of hanging."""
import json
import re

import numpy as np
import pytest

from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.hls import dataflow, kinds as stage_kinds, schedule
from pbdcae_gen.hls.plan import Fold, make_plan
from pbdcae_gen.hls.project import project_plan
from pbdcae_gen.vision.config import ModelConfig
from pbdcae_gen.vision.export import model_to_bundle

from conftest import frames_for, get_model
from test_cli import assert_clean_error, run

ODD = ModelConfig(13, 9, (4, 9), (), 5)
CASES = [("tiny", None), ("tiny", {"conv1": Fold(5, 1), "conv2": Fold(7, 1), "fc1": Fold(37, 7), "fc2": Fold(3, 1)}),
         ("small", None), ("small", {"conv1": Fold(2, 1), "conv2": Fold(10, 3), "conv3": Fold(11, 70),
                                     "fc1": Fold(5, 11), "fc2": Fold(10, 65)}),
         (ODD, None), (ODD, {"conv1": Fold(2, 3), "conv2": Fold(3, 2), "fc1": Fold(5, 9)}),
         ("tiny", {"conv1": Fold(5, 27), "conv2": Fold(7, 15), "fc1": Fold(37, 10), "fc2": Fold(1, 37)})]


@pytest.mark.csim
@pytest.mark.parametrize("cfg,folding", CASES, ids=["tiny", "tiny-alt", "small", "small-alt", "odd", "odd-alt",
                                                    "tiny-taps"])
def test_every_kernel_schedule_is_the_one_the_model_uses(project_factory, cfg, folding):
    from pbdcae_gen.hls import csim
    project, _ = project_factory(cfg, folding=folding, vectors=1)
    plan = project_plan(project)
    recorded = csim.CSim(project).record_schedules(frames_for(cfg, 1)[-1])
    assert [r["name"] for r in recorded] == [s.name for s in plan.stages]
    kinds = set()
    for stage, rec in zip(plan.stages, recorded):
        want = stage_kinds.stage_schedule(plan, stage)
        assert rec["trips"] == want.trips, stage.name
        assert np.array_equal(rec["reads"], want.reads), f"{stage.name}: reads"
        assert np.array_equal(rec["writes"], want.writes), f"{stage.name}: writes"
        kinds.add(stage.kind)
    assert kinds == {"read_pixels", "window", "mvau", "pool", "resize", "write_features"}


def test_paper_preset_depth2_stall_and_sized_fifos():
    plan = make_plan(model_to_bundle(get_model("paper")))
    trip = plan.trip_bound
    names = dataflow.stream_names(plan)
    depth2 = dataflow.run_model(plan, {n: 2 for n in names})
    assert depth2.deadlock is None and depth2.period >= 1.5 * trip
    tp = dataflow.sized(plan)
    assert tp.run.period <= 1.01 * trip and tp.run.period <= tp.unbounded_period * (1 + dataflow.TOLERANCE)
    assert tp.depth2_period == depth2.period and tp.no_overlap_period > tp.run.period
    assert max(plan.fifo_depths.values()) <= 64          # bursts absorbed after the pools, in pool words
    # the sizing is minimal: one word less on any grown stream misses the period
    for n, d in plan.fifo_depths.items():
        if d > 2:
            assert dataflow.run_model(plan, {n: d - 1}).period > tp.unbounded_period * (1 + dataflow.TOLERANCE)


def _round_robin(specs, depths, frames, restart, overlap):
    """The recursion of hw/tb/cycle_model.cpp, evaluated the plain way: sweep the stages in order,
    each as far as it can go, until none moves.  Returns each stage's frame ends and stalls."""
    n = len(specs)
    nxt, tprev, gprev = [0] * n, [-1] * n, [-1] * n
    stalls = [[0, 0, 0] for _ in range(n)]
    done = [[None] * frames for _ in range(n)]
    commit, read = [[] for _ in depths], [[] for _ in depths]
    region = [None] * frames
    moved = True
    while moved:
        moved = False
        for i, s in enumerate(specs):
            e = len(s["iters"])
            while nxt[i] < e * frames:
                f, j = divmod(nxt[i], e)
                g = f * (s["trips"] + restart) + int(s["iters"][j])
                base = g if tprev[i] < 0 else tprev[i] + g - gprev[i]
                t, why = base, None
                if s["rtok"][j] >= 0:
                    k = f * s["reads"] + int(s["rtok"][j])
                    if s["in"] < 0:
                        avail = k + 1
                    elif len(commit[s["in"]]) <= k:
                        break
                    else:
                        avail = commit[s["in"]][k] + 1
                    if avail > t:
                        t, why = avail, 0
                if s["wtok"][j] >= 0 and s["out"] >= 0 and depths[s["out"]] > 0:
                    k, d = f * s["writes"] + int(s["wtok"][j]), depths[s["out"]]
                    if k >= d:
                        if len(read[s["out"]]) <= k - d:
                            break
                        if read[s["out"]][k - d] + 1 - s["latency"] > t:
                            t, why = read[s["out"]][k - d] + 1 - s["latency"], 1
                if not overlap and f > 0 and j == 0:
                    if region[f - 1] is None:
                        break
                    if region[f - 1] + restart > t:
                        t, why = region[f - 1] + restart, 2
                if why is not None:
                    stalls[i][why] += t - base
                if s["rtok"][j] >= 0 and s["in"] >= 0:
                    read[s["in"]].append(t)
                if s["wtok"][j] >= 0 and s["out"] >= 0:
                    commit[s["out"]].append(t + s["latency"])
                if s["iters"][j] == s["trips"] - 1:
                    done[i][f] = t + s["latency"]
                    if all(d[f] is not None for d in done):
                        region[f] = max(d[f] for d in done)
                tprev[i], gprev[i] = t, g
                nxt[i] += 1
                moved = True
    return done, stalls


@pytest.mark.parametrize("cfg,folding", [CASES[0], CASES[4]], ids=["tiny", "odd"])
def test_the_engines_worklist_gives_the_round_robins_times(cfg, folding):
    """The C++ engine visits stages from a worklist; the recursion's solution is unique, so it must
    equal a plain round-robin sweep, at every depth (1 word, 2, random, unbounded), with frames
    overlapped or not."""
    plan = make_plan(model_to_bundle(get_model(cfg)), folding)
    specs = dataflow._specs(plan)
    names = dataflow.stream_names(plan)
    rng = np.random.default_rng(7)
    for depths in ([1] * len(names), [2] * len(names), [0] * len(names), list(rng.integers(1, 9, len(names)))):
        for overlap in (True, False):
            r = dataflow._engine().run_model(specs, np.array(depths, np.int64), 2, dataflow.RESTART_CYCLES, overlap)
            done, stalls = _round_robin(specs, [int(d) for d in depths], 2, dataflow.RESTART_CYCLES, overlap)
            assert r["done"] == done, (depths, overlap)
            assert [list(x) for x in zip(r["read_stall"], r["write_stall"], r["frame_stall"])] == stalls


def test_a_mismatched_stage_is_a_named_deadlock(monkeypatch):
    plan = make_plan(model_to_bundle(get_model("tiny")))
    real = stage_kinds.stage_schedule

    def short_pool(p, s):
        sch = real(p, s)
        if s.name == "pool1":                       # one word too few
            sch = schedule.Schedule(sch.trips, sch.reads, sch.writes[:-1])
        return sch
    monkeypatch.setattr(dataflow, "stage_schedule", short_pool)
    r = dataflow.run_model(plan, frames=1)
    assert r.deadlock and "stage conv2_window" in r.deadlock and "pool1_out" in r.deadlock
    assert "pool1 stopped after writing 109" in r.deadlock
    with pytest.raises(PbdcaeError, match="deadlock"):
        dataflow.require(r)


@pytest.mark.csim
def test_exported_top_carries_the_sized_depths_and_ap_ctrl_chain(tmp_path):
    from pbdcae_gen.vision.checkpoint import save_checkpoint
    save_checkpoint(get_model("small"), str(tmp_path / "m.pt"))
    rc, out, err = run("export", "m.pt", "-o", "hls", "--fifo-depth", "conv1_window_out=7", "--vectors", "1",
                       cwd=tmp_path)
    assert rc == 0, err
    assert re.search(r"frame period: [\d,]+ cycles \([\d.]+ fps at 200 MHz, cycle model\)", out)
    assert re.search(r"--fifo-depth as given: [\d,]+ cycles against [\d,]+ with every depth sized", out)
    top = (tmp_path / "hls" / "src" / "pbdcae_encoder.cpp").read_text()
    assert "#pragma HLS INTERFACE ap_ctrl_chain port=return bundle=control" in top
    assert "#pragma HLS STREAM variable=conv1_window_out depth=7" in top
    depths = json.loads((tmp_path / "hls" / "project.json").read_text())["fifo_depths"]
    for name, depth in depths.items():                                   # the sized depths, as recorded
        assert f"#pragma HLS STREAM variable={name} depth={depth}" in top
    assert any(d > 2 for n, d in depths.items() if n != "conv1_window_out")
    rc, out, err = run("dataflow", "hls", cwd=tmp_path)
    assert rc == 0, err
    assert re.fullmatch(r"frame period: [\d,]+ cycles \([\d.]+ fps at 200 MHz, cycle model\)",
                        out.strip().splitlines()[-1])
    for args, needle in ((("dataflow", "m.pt"), "not a generated HLS project"),
                         (("dataflow", "hls", "--fifo-depth", "nope=4"), "no stream 'nope'"),
                         (("dataflow", "hls", "--fifo-depth", "pool1_out=0"), "at least 1"),
                         (("dataflow", "hls", "--frames", "1"), "argument --frames"),
                         (("export", "m.pt", "-o", "x", "--fifo-depth", "pool1_out"), "expected STREAM=WORDS")):
        rc, out, err = run(*args, cwd=tmp_path)
        assert_clean_error(rc, err, needle)
    assert not (tmp_path / "x").exists()


def test_fifo_sizing_is_cached_by_everything_it_depends_on(tmp_path, monkeypatch):
    """size_fifos keeps each result in cache_dir()/fifo-sizing: the same plan is not modelled again;
    other overrides or another goal are; a damaged entry is sized again, not trusted."""
    monkeypatch.setattr(dataflow, "cache_dir", lambda: tmp_path)     # the engine's build stays where it is
    plan = make_plan(model_to_bundle(get_model("tiny")))
    first = dataflow.size_fifos(plan)
    assert len(list((tmp_path / "fifo-sizing").iterdir())) == 1
    real = dataflow._size_fifos
    calls = []

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)
    monkeypatch.setattr(dataflow, "_size_fifos", counted)
    assert dataflow.size_fifos(plan) == first and not calls
    name = dataflow.stream_names(plan)[1]
    dataflow.size_fifos(plan, {name: 7})
    dataflow.size_fifos(plan, goal_period=first[1]["period"] * 2)
    assert len(calls) == 2 and len(list((tmp_path / "fifo-sizing").iterdir())) == 3
    for entry in (tmp_path / "fifo-sizing").iterdir():
        entry.write_text("{not json")
    assert dataflow.size_fifos(plan) == first and len(calls) == 3
