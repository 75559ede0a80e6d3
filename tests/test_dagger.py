"""Issue 16: the scripted operator as an expert (synth/expert.py), the oracle features
(synth/oracle.py) and DAgger (motion/dagger.py): labels, aggregation, resume, CLI."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import torch

from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.synth import oracle
from pbdcae_gen.motion.dagger import DaggerSettings, operator_hand_start, run_dagger
from pbdcae_gen.motion.visits import dagger_targets, load_visits, visit_files
from pbdcae_gen.synth.scene import scene_towel
from pbdcae_gen.motion.train import LstmSettings, train_lstm
from pbdcae_gen.runtime.rollout import rollout_seed
from pbdcae_gen.synth.expert import ScriptedExpert
from pbdcae_gen.synth.kinematics import both_arms
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.vision.train import TrainSettings, train


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("expert")
    data = root / "demos.h5"
    synthesize(str(data), 6, seed=4, height=23, width=21, length=60, progress=False)
    return root, data


def _episodes(data):
    with DemoFile(str(data)) as d:
        for n in d.names():
            a = d.attrs(n)
            yield int(a["seed"]), int(a["script_length"]), d.joints[n], d.gripper[n][:, 0]


def _answers_the_recording(expert, seed, joints, grip):
    """Along a recorded episode (the towel replayed from its commands) the expert answers each
    recorded next command exactly."""
    towel = scene_towel(seed)
    was = False
    for t in range(len(joints) - 1):
        closed = grip[t] >= 0.5
        towel.update(both_arms(joints[t].astype(np.float64))["r"]["tip"], closed, was)
        was = closed
        cmd, g = expert.label(joints[t], grip[t], towel)
        assert np.array_equal(cmd, joints[t + 1]) and g == grip[t + 1], (seed, t)


def test_expert_gives_the_operator_its_own_commands_back(recorded):
    """On the recorded states (joints, gripper, towel) the expert answers the recorded next command, exactly."""
    _, data = recorded
    for seed, length, joints, grip in _episodes(data):
        expert = ScriptedExpert(seed, length)
        assert np.array_equal(expert.plan, joints) and np.array_equal(expert.grip, grip)
        _answers_the_recording(expert, seed, joints, grip)


def test_the_expert_is_the_operator_of_the_file_its_hand_start_included(tmp_path, recorded):
    """On a `--hand-start home` file the expert (hand_start="home") gives the recorded commands back
    exactly, where the default operator's plan differs from the first step; DAgger takes the hand
    start from the demonstration file and refuses a file that mixes two operators."""
    data = tmp_path / "home.h5"
    synthesize(str(data), 3, seed=4, height=23, width=21, length=60, progress=False, hand_start="home")
    for seed, length, joints, grip in _episodes(data):
        expert = ScriptedExpert(seed, length, hand_start="home")
        assert np.array_equal(expert.plan, joints) and np.array_equal(expert.grip, grip)
        assert not np.array_equal(ScriptedExpert(seed, length).plan[0], joints[0])
        _answers_the_recording(expert, seed, joints, grip)
    assert operator_hand_start(str(data)) == "home" and operator_hand_start(str(recorded[1])) == "grasp"
    with pytest.raises(PbdcaeError, match="hand_start 'sideways'"):
        ScriptedExpert(4, 60, hand_start="sideways")
    with h5py.File(data, "r+") as f:
        f["episodes"]["ep0001"].attrs["hand_start"] = "grasp"
    with pytest.raises(PbdcaeError, match=r"home\.h5: episodes' hand_start \['grasp', 'home'\]: expected one of"):
        operator_hand_start(str(data))


def _closed_loop(seed, perturb, steps=480):
    demo = Demonstrator(16, 16, seed)
    demo.reset()
    expert = ScriptedExpert(seed)
    for t in range(steps):
        cmd, g = expert.label(demo.joints, demo.gripper, demo.towel)
        cmd, g = perturb(t, cmd, g)
        demo.step(cmd, g)
    return demo.towel.state()


def test_expert_brings_a_drifting_policy_back_and_folds():
    """Off the plan the expert corrects: a policy that wanders 3 deg off in every joint for the first
    300 steps, and one that closes its fingers far from the corner, still fold under its labels."""
    bias = np.random.default_rng(0).normal(0.0, 3.0, 12)
    for i in range(2):
        s = _closed_loop(rollout_seed(11, i), lambda t, c, g: (c + bias * np.sin(t / 30) if t < 300 else c, g))
        assert s["success"], s
    # closes early, 40 steps in (far above the towel), and keeps the fingers closed for 30 steps: a missed grasp
    s = _closed_loop(rollout_seed(11, 0), lambda t, c, g: (c, 1.0 if 40 <= t < 70 else g))
    assert s["success"], s
    # without the expert's grasp guard the same early close would be copied from the plan: check the guard
    # said 'open' while the fingers were far from the corner
    demo = Demonstrator(16, 16, rollout_seed(11, 0))
    demo.reset()
    expert = ScriptedExpert(demo.seed)
    demo.step(demo.joints, 1.0)                       # closed on nothing at home
    expert.tau = expert.close_at                      # the plan thinks it is at the grasp
    _, g = expert.label(demo.joints, demo.gripper, demo.towel)
    assert g == 0.0 and expert.tau == expert.close_at - 1


def test_oracle_features_follow_the_folded_corner(recorded):
    _, data = recorded
    for seed, _, joints, grip in _episodes(data):
        f = oracle.episode_features(seed, joints, grip)
        assert f.shape == (len(joints), len(oracle.FEATURE_NAMES))
        held = f[:, oracle.FEATURE_NAMES.index("grasped")]
        assert held[0] == 0 and held.max() == 1 and held[-1] == 0       # grasped, then released
        assert f[-1, oracle.FEATURE_NAMES.index("fold")] == pytest.approx(1.0)
        # the corner ends on its target (the operator's fold is a success here)
        assert np.hypot(*(f[-1, :2] - f[-1, 3:5])) < 0.05
        # at rest the corner is the one the operator grasps
        from pbdcae_gen.synth.script import grasp_corner
        assert np.allclose(f[0, :2], grasp_corner(seed), atol=1e-6)


def test_the_oracle_replay_is_the_demonstrators_towel_step_for_step(recorded):
    """One towel step (synth/scene.py: towel_step) for the demonstrator and the oracle's replay of
    recorded commands: the replay's features equal the live oracle's on a demonstrator driven by
    the same commands, bit for bit."""
    _, data = recorded
    for seed, _, joints, grip in _episodes(data):
        demo = Demonstrator(8, 8, seed)           # the frames do not matter here, only the towel
        live = oracle.OracleFeatures()
        live.bind(demo)
        want = []
        for j, g in zip(joints, grip):
            demo.step(j, g)
            want.append(live(None))
        assert np.array_equal(np.stack(want), oracle.episode_features(seed, joints, grip))


@pytest.fixture(scope="module")
def tiny_policy(recorded):
    root, data = recorded
    train(TrainSettings(data=str(data), output=str(root / "pb"), variant="pb", preset="tiny", epochs=1,
                        batch_size=16, device="cpu", progress=False, val_frames=32))
    train_lstm(LstmSettings(encoder=str(root / "pb"), data=str(data), output=str(root / "l0"), epochs=2,
                            batch_size=2, device="cpu", progress=False, seed=1))
    return root, data


def _dagger(root, data, out, **kw):
    base = dict(policy=str(root / "l0"), data=str(data), output=str(root / out), rounds=2, episodes=2, steps=30,
                epochs=2, batch_size=2, progress=False)
    base.update(kw)
    return DaggerSettings(**base)


def test_dagger_labels_aggregation_and_resume(tiny_policy):
    root, data = tiny_policy
    whole = run_dagger(_dagger(root, data, "whole"))
    assert [r["round"] for r in whole["rounds"]] == [1, 2] and whole["result"].endswith("round_02/lstm")
    # the visits: the policy's inputs and the expert's labels for exactly those states
    with np.load(root / "whole" / "round_01" / "visits.npz") as z:
        info = json.loads(str(z["info"]))
        x, y = z["x_0000"], z["y_0000"]
    nf = int(torch.load(root / "l0" / "lstm.pt", weights_only=True)["dims"]["features"])   # the tiny preset's
    assert x.shape == (30, nf + 13) and y.shape == (30, 13) and info["round"] == 1
    from pbdcae_gen.runtime.policy import Policy
    demo = Demonstrator(23, 21, info["seeds"][0])
    frame = demo.reset()
    expert = ScriptedExpert(info["seeds"][0])
    pol = Policy.from_run(str(root / "l0"), backend="cpu")
    pol.bind_scene(demo)
    pol.reset()
    for t in range(30):
        assert np.array_equal(x[t, nf:nf + 12], demo.joints.astype(np.float32))
        cmd, g = expert.label(demo.joints, demo.gripper, demo.towel)
        assert np.array_equal(y[t], np.concatenate([cmd, [g]]).astype(np.float32))
        j, gp = pol.step(frame, demo.joints, demo.gripper)
        assert np.array_equal(pol.last_input, x[t])
        frame = demo.step(j, float(np.clip(gp, 0, 1)))
    # targets: next visited features, the expert's motor command
    tg = dagger_targets(x, y, nf)
    assert np.array_equal(tg[:, :nf], x[1:, :nf]) and np.array_equal(tg[:, nf:], y[:-1])
    # aggregation: round 2 trains on the visits of rounds 1 and 2
    run2 = json.loads((root / "whole" / "round_02" / "lstm" / "run.json").read_text())
    assert run2["dagger_rounds"] == 2 and run2["init_from"].endswith("round_01/lstm")
    assert len(load_visits(visit_files(str(root / "whole"), 2), nf)) == 4
    # resume: one round, then continue to two, gives the same weights as two at once
    run_dagger(_dagger(root, data, "cut", rounds=1))
    with pytest.raises(PbdcaeError, match="already exists"):
        run_dagger(_dagger(root, data, "cut", rounds=2))
    with pytest.raises(PbdcaeError, match=r"^episodes 3: .*dagger\.json records \d+; `resume` must use the same"):
        run_dagger(_dagger(root, data, "cut", rounds=2, episodes=3, resume=True))
    run_dagger(_dagger(root, data, "cut", rounds=2, resume=True))
    a = torch.load(root / "whole" / "round_02" / "lstm" / "lstm.pt", weights_only=True)["state_dict"]
    b = torch.load(root / "cut" / "round_02" / "lstm" / "lstm.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_dagger_rounds_keep_the_policys_motion_recipe(tiny_policy):
    """A round retrains with the start's head, normalization and event weighting (issue 21's recipe),
    not the defaults: a residual-head policy would otherwise be refused, an event-weighted one diluted."""
    root, data = tiny_policy
    recipe = dict(head="residual", feature_norm="first", event_weight=3.0, event_window=4, gripper_weight=6.0)
    train_lstm(LstmSettings(encoder=str(root / "pb"), data=str(data), output=str(root / "l0r"), epochs=1,
                            batch_size=2, device="cpu", progress=False, seed=1, **recipe))
    run_dagger(_dagger(root, data, "dag_recipe", policy=str(root / "l0r"), rounds=2, epochs=1))
    for r in (1, 2):
        got = json.loads((root / "dag_recipe" / f"round_{r:02d}" / "lstm" / "run.json").read_text())
        assert {k: got[k] for k in recipe} == recipe, r
    (root / "l0r" / "run.json").write_text("[1]")
    with pytest.raises(PbdcaeError, match="run.json: expected a JSON object"):
        run_dagger(_dagger(root, data, "dag_bad", policy=str(root / "l0r"), rounds=1, epochs=1))


def test_dagger_and_oracle_cli(tiny_policy, capsys):
    root, data = tiny_policy
    assert main(["train", "dagger", "--policy", str(root / "l0"), "--data", str(data), "-o", str(root / "cli"),
                 "--rounds", "1", "--episodes", "1", "--steps", "20", "--epochs", "1", "--batch-size", "2",
                 "--gripper-rule", "hysteresis", "--quiet"]) == 0
    assert "1 DAgger round(s)" in capsys.readouterr().out
    assert main(["train", "dagger", "--policy", str(root / "l0"), "--data", str(data), "-o", str(root / "cli"),
                 "--rounds", "1", "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err
    # the oracle: an LSTM on the towel state, rolled out on the oracle backend only
    assert main(["train", "lstm", "--encoder", "oracle", "--data", str(data), "-o", str(root / "oracle"),
                 "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet"]) == 0
    assert main(["rollout", "--policy", str(root / "oracle"), "--backend", "oracle", "--episodes", "1",
                 "--steps", "20", "--quiet"]) == 0
    assert "fold success" in capsys.readouterr().out
    assert main(["rollout", "--policy", str(root / "oracle"), "--backend", "cpu", "--episodes", "1",
                 "--steps", "5", "--quiet"]) == 2
    assert "it runs only in the demonstrator: rollout with --backend oracle" in capsys.readouterr().err
    assert main(["rollout", "--policy", str(root / "l0"), "--backend", "oracle", "--episodes", "1",
                 "--steps", "5", "--quiet"]) == 2
    assert "--backend oracle: runs only LSTMs trained with --encoder oracle" in capsys.readouterr().err
    for argv in (["export", str(root / "oracle"), "-o", str(root / "x")], ["report", str(root / "oracle")]):
        assert main(argv) == 2
        assert "no encoder to export" in capsys.readouterr().err
    assert not (root / "x").exists()
    assert main(["eval", "lstm", str(root / "oracle"), "--data", str(data), "-o", str(root / "oracle-eval"),
                 "--quiet"]) == 0
    assert "oracle" in json.loads((root / "oracle-eval" / "lstm.json").read_text())["models"]


def test_recipes_run_resume_and_refuse(tmp_path, capsys):
    """The beyond-paper recipe end to end at the ci scale (pb only), then --resume after a lost tail."""
    from pbdcae_gen.recipes import steps_of
    out = tmp_path / "study"
    names = [s.name for s, _ in steps_of("beyond-paper", "ci", str(out), ("pb",))]
    assert names[:2] == ["data", "data-many"] and "dagger-pb" in names and "rollout-oracle" in names
    assert main(["recipe", "run", "beyond-paper", "-o", str(out), "--scale", "ci", "--variants", "pb"]) == 0
    st = json.loads((out / "recipe.json").read_text())
    assert st["done"] == names
    roll = json.loads((out / "rollouts" / "pb" / "rollouts.json").read_text())
    assert roll["episodes"] == 2 and roll["backend"] == "cpu"
    assert (out / "dagger" / "pb" / "final" / "lstm.pt").is_file()
    assert "pb" in json.loads((out / "eval-lstm" / "lstm.json").read_text())["models"]
    assert main(["recipe", "run", "beyond-paper", "-o", str(out), "--scale", "ci", "--variants", "pb"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["recipe", "run", "paper", "-o", str(out), "--scale", "ci", "--variants", "pb", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "recipe 'paper': " in err and "another recipe's folder" in err and "--resume continues only" in err, err
    # lose the record of the last steps: --resume redoes them (training steps resume, the others --force)
    st["done"] = names[:names.index("lstm-pb")]
    (out / "recipe.json").write_text(json.dumps(st))
    capsys.readouterr()
    assert main(["recipe", "run", "beyond-paper", "-o", str(out), "--scale", "ci", "--variants", "pb",
                 "--resume"]) == 0
    log = capsys.readouterr().out
    assert "step lstm-pb:" in log and "--resume" in log.split("step lstm-pb:")[1].splitlines()[0]
    assert "--force" in log.split("step rollout-pb:")[1].splitlines()[0]
    assert json.loads((out / "recipe.json").read_text())["done"] == names
    assert main(["recipe", "show", "paper", "--variants", "pb,zz"]) == 2
    assert "--variants" in capsys.readouterr().err


def test_pb_rollouts_are_the_same_on_torch_golden_and_cpu(tiny_policy):
    """Issue 16's goal 3: the same closed loop, bit for bit, whichever backend computes the features."""
    from pbdcae_gen.motion.dagger import collect
    from pbdcae_gen.runtime.policy import Policy
    root, _ = tiny_policy
    seeds = [rollout_seed(3, i) for i in range(2)]
    runs = {b: collect(Policy.from_run(str(root / "l0"), backend=b), seeds, 25, progress=False)
            for b in ("torch", "golden", "cpu")}
    ref_arrays, ref_results = runs["torch"]
    for b in ("golden", "cpu"):
        arrays, results = runs[b]
        assert results == ref_results
        assert all(np.array_equal(arrays[k], ref_arrays[k]) for k in ref_arrays), b
