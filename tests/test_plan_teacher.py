"""The plan-conditioned LSTM's options -- the plan in task space (--plan-space), joints
measured from the plan's grasp pose (--relative-joints) and the miss-aware teacher (--teacher-misses):
their definitions, torch against golden, training end to end and the one-line refusals."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from golden.lstm import LstmFileError, LstmRuntime, hold_rows, relative_rows
from pbdcae_gen.artefacts import open_lstm_run
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.lstm.export import policy_arrays
from pbdcae_gen.lstm.model import MotionLSTM, Normalizer
from pbdcae_gen.motion.features import extract
from pbdcae_gen.motion.plan_head import PLAN_OUTPUTS_TASK, plan_projection
from pbdcae_gen.motion.train import load_sequences
from pbdcae_gen.robot import joint_slice
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.synth import oracle
from pbdcae_gen.synth.kinematics import forward
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.synth.towel import Towel
from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.vision.motion_head import episode_plan, miss_spans, plan_in_space, step_plans
from pbdcae_gen.vision.train import TrainSettings, train


@pytest.fixture(scope="module")
def rec_demos(tmp_path_factory):
    """Six tiny demonstrations, half of them with a missed and retried grasp."""
    path = tmp_path_factory.mktemp("rec") / "rec.h5"
    synthesize(str(path), 6, seed=2, height=23, width=21, length=60, progress=False, recovery_rate=0.5)
    return path


@pytest.fixture(scope="module")
def tiny_encoder(rec_demos, tmp_path_factory):
    """One tiny PB encoder for the module's LSTMs (its features only need to exist)."""
    enc = tmp_path_factory.mktemp("enc") / "enc"
    train(TrainSettings(data=str(rec_demos), output=str(enc), variant="pb", preset="tiny", epochs=1, batch_size=8,
                        frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    return enc


def test_task_space_plan_is_the_fingertip_at_the_grasp_and_the_release():
    """--plan-space task: the plan's 24 joints become the right fingertip's position at the grasp and at the
    release (the demonstrator's forward kinematics); an unknown space is one error naming the field."""
    rng = np.random.default_rng(3)
    j = rng.uniform(-40, 40, size=(20, 12))
    g = np.zeros(20)
    g[8:16] = 1
    p = episode_plan(j, g, "task")
    assert p.shape == (6,)
    assert np.allclose(p[:3], forward("r", j[8, :6])["tip"]) and np.allclose(p[3:], forward("r", j[16, :6])["tip"])
    assert not np.allclose(p[:3], forward("r", j[8, 6:])["tip"])        # the right arm, not the left
    assert np.array_equal(plan_in_space(episode_plan(j, g), "joints"), episode_plan(j, g))
    assert episode_plan(j, np.zeros(20), "task") is None
    with pytest.raises(PbdcaeError, match="plan_space 'cartesian': expected one of joints, task"):
        episode_plan(j, g, "cartesian")


def test_step_plans_teach_the_miss_until_it_is_reopened():
    """--teacher-misses: before a missed grasp is reopened the teacher's grasp is the miss; from the reopening on,
    and in episodes without a miss, it is episode_plan's; the release part is always the held grasp's release."""
    j = np.arange(40 * 12, dtype=np.float64).reshape(40, 12)
    g = np.zeros(40)
    g[5:7] = 1            # a miss, reopened at 7
    g[10:11] = 1          # a second miss, reopened at 11
    g[15:30] = 1          # the grasp that held, released at 30
    p = step_plans(j, g)
    plan = episode_plan(j, g)
    assert p.shape == (40, 24)
    assert np.array_equal(p[:7, :12], np.broadcast_to(j[5], (7, 12)))
    assert np.array_equal(p[7:11, :12], np.broadcast_to(j[10], (4, 12)))
    assert np.array_equal(p[11:, :12], np.broadcast_to(plan[:12], (29, 12)))
    assert np.array_equal(p[:, 12:], np.broadcast_to(plan[12:], (40, 12)))
    clean = np.zeros(40)
    clean[15:30] = 1
    assert np.array_equal(step_plans(j, clean), np.broadcast_to(episode_plan(j, clean), (40, 24)))
    task = step_plans(j, g, "task")
    assert task.shape == (40, 6) and not np.allclose(task[0], task[-1]) and np.allclose(task[11], task[-1])
    assert step_plans(j, np.zeros(40)) is None


def test_plan_head_in_task_space_trains_on_the_recorded_fingertips(rec_demos, tiny_encoder, tmp_path, capsys):
    """train lstm --plan-head --plan-space task --plan-teacher: six features, the training episodes' own
    fingertip plan at every step, validation the read-out; recorded in run.json; the policy runs on
    golden; without --plan-head it is refused in one line, nothing written."""
    enc = tiny_encoder
    out = tmp_path / "lstm"
    assert main(["train", "lstm", "--encoder", str(enc), "--data", str(rec_demos), "-o", str(out), "--epochs", "1",
                 "--batch-size", "2", "--plan-head", "--plan-space", "task", "--plan-teacher", "--feature-hold", "1",
                 "--quiet"]) == 0
    run = open_lstm_run(str(out))
    assert run.payload["dims"]["features"] == PLAN_OUTPUTS_TASK
    assert "fingertip" in run.payload["encoder"]["projection"]["source"]
    assert json.load(open(out / "run.json"))["plan_space"] == "task"
    _, _, taught = load_sequences(str(enc), str(rec_demos), False, False, True, 0.1, 1, True, "task")
    planned = 0
    with DemoFile(str(rec_demos)) as d:
        for n, x in taught["train"]:
            plan = episode_plan(d.joints[n], d.gripper[n], "task")
            if plan is not None:
                planned += 1
                assert np.array_equal(x[:, :6], np.broadcast_to(plan.astype(np.float32), (len(x), 6)))
    assert planned >= 2
    pol = Policy.from_run(str(out), "golden")
    with DemoFile(str(rec_demos)) as d:
        name = d.names("val")[0]
        frame, joints = np.asarray(d.frames(name, slice(0, 1))[0]), d.joints[name][0]
    pol.reset()
    pol.step(frame, joints, 0.0)
    assert pol.last_input.shape[0] == PLAN_OUTPUTS_TASK + 13
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["train", "lstm", "--encoder", str(enc), "--data", str(rec_demos), "-o", str(bad), "--epochs", "1",
                 "--plan-space", "task", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "needs --plan-head" in err and len(err.strip().splitlines()) == 1 and not bad.exists(), err


@pytest.mark.parametrize("residual", [False, True])
def test_relative_joints_torch_and_golden_agree(residual):
    """relative_joints: golden feeds the LSTM the joints minus the origin features[0:12] and adds the origin
    back to its joint prediction; torch, run on the relative sequence (training's view), predicts the same."""
    torch.manual_seed(0)
    rng = np.random.default_rng(2)
    nf = 24
    seqs = [np.cumsum(rng.normal(size=(40, nf + 13)), axis=0).astype(np.float32) for _ in range(3)]
    for x in seqs:
        x[:, :nf] = x[0, :nf]               # the held plan: one origin per episode
    rel = [relative_rows(x, nf, 12) for x in seqs]
    assert np.allclose(rel[0][:, nf:nf + 12], seqs[0][:, nf:nf + 12] - seqs[0][:, :12])
    assert np.array_equal(rel[0][:, :nf], seqs[0][:, :nf]) and np.array_equal(rel[0][:, -1], seqs[0][:, -1])
    norm = Normalizer.fit(rel, (joint_slice(nf),), residual=joint_slice(nf) if residual else None)
    model = MotionLSTM(nf + 13, 16, 2).set_head(norm)
    with torch.no_grad():
        for p in model.parameters():
            p.uniform_(-0.3, 0.3)
    enc = {"affine_scale": np.ones(nf, np.float32), "affine_shift": np.zeros(nf, np.float32), "height": 23,
           "width": 21, "hash": "x", "variant": "pb",
           "projection": {"weight": np.eye(nf, dtype=np.float32), "bias": np.zeros(nf, np.float32), "hold": 1,
                          "relative_joints": True, "source": "test"}}
    dims = {"features": nf, "joints": 12, "gripper": 1, "hidden": 16, "layers": 2}
    arrays = policy_arrays(model, norm, enc, dims)
    info = json.loads(str(arrays["policy_json"]))
    assert info["relative_joints"] is True
    rt = LstmRuntime(arrays)
    state = model.zero_state(1)
    js = joint_slice(nf)
    for t in range(15):
        with torch.no_grad():
            z, state = model.step(torch.from_numpy(norm.encode(rel[0][t]))[None], state)
        expect = norm.decode(z[0].numpy())
        got = rt.step(seqs[0][t])
        assert np.allclose(got[js] - seqs[0][t][:12], expect[js], rtol=1e-5, atol=1e-3), t
        assert np.allclose(got[:nf], expect[:nf], rtol=1e-5, atol=1e-3)
    plain = LstmRuntime(policy_arrays(model, norm, {k: v for k, v in enc.items() if k != "projection"}, dims))
    assert not plain.relative
    with pytest.raises(LstmFileError, match="relative_joints 1"):
        LstmRuntime({**arrays, "policy_json": np.array(json.dumps({**info, "relative_joints": 1}))})
    small = {**info, "features": 5, "relative_joints": True}
    with pytest.raises(LstmFileError, match="relative_joints with 5 features"):
        LstmRuntime({**arrays, "policy_json": np.array(json.dumps(small))})


def test_relative_joints_trains_from_the_plan_and_every_runtime_returns_angles(rec_demos, tiny_encoder, tmp_path, capsys):
    """train lstm --plan-head --feature-hold 1 --plan-teacher --relative-joints: the training sequences' joints
    are measured from each episode's recorded grasp pose, the policy file says so, the runtimes give joint
    angles back (the first prediction near the recorded start, as a trained LSTM's is), an ensemble keeps it,
    and the uses it cannot serve are one line, nothing written."""
    enc = tiny_encoder
    base = ["train", "lstm", "--encoder", str(enc), "--data", str(rec_demos), "--epochs", "3", "--batch-size", "2",
            "--quiet", "--plan-head", "--feature-hold", "1", "--plan-teacher"]
    for seed in (0, 1):
        assert main(base + ["-o", str(tmp_path / f"rel{seed}"), "--relative-joints", "--seed", str(seed)]) == 0
    run = open_lstm_run(str(tmp_path / "rel0"))
    assert run.payload["encoder"]["projection"]["relative_joints"] is True
    assert json.loads(str(run.host_arrays()["policy_json"]))["relative_joints"] is True
    _, _, split = load_sequences(str(enc), str(rec_demos), False, False, True, 0.1, 1, True, "joints", True)
    with DemoFile(str(rec_demos)) as d:
        for n, x in split["train"]:
            plan = episode_plan(d.joints[n], d.gripper[n])
            if plan is not None:
                assert np.allclose(x[:, 24:36], np.asarray(d.joints[n], np.float32) - plan[:12].astype(np.float32),
                                   atol=1e-4)
        name = d.names("val")[0]
        frames, joints = d.frames(name, slice(0, 3)), np.asarray(d.joints[name][:3], np.float32)
        # --teacher-misses: the episodes with a miss are taught the miss first
        _, _, misses = load_sequences(str(enc), str(rec_demos), False, False, True, 0.1, 1, True, "joints", False, True)
        for n, x in misses["train"]:
            plans = step_plans(d.joints[n], d.gripper[n])
            if plans is not None:
                assert np.array_equal(x[:, :24], plans.astype(np.float32))
        # the fixture's recoveries (rate 0.5) are taught their miss first
        recovered = [n for n in d.names() if d.attrs(n)["recovery"]]
        assert recovered and all(not np.allclose(step_plans(d.joints[n], d.gripper[n])[0],
                                                 episode_plan(d.joints[n], d.gripper[n])) for n in recovered)
    assert main(["train", "ensemble", str(tmp_path / "rel0"), str(tmp_path / "rel1"), "-o", str(tmp_path / "ens"),
                 "--quiet"]) == 0
    for where in ("rel0", "ens"):
        for backend in ("golden", "cpu"):
            pol = Policy.from_run(str(tmp_path / where), backend)
            assert pol.loop.lstm.relative
            pol.reset()
            cmd, _ = pol.step(np.asarray(frames[0]), joints[0], 0.0)
            assert np.all(np.isfinite(cmd)) and cmd.shape == (12,)
            # an angle near the start pose (the origin added back), not a pose near the plan's frame
            assert np.sqrt(np.mean((cmd - joints[0]) ** 2)) < np.sqrt(np.mean((cmd - joints[0] + pol.last_input[:12]) ** 2))
    capsys.readouterr()
    for extra, word in ((["--feature-hold", "2", "--relative-joints"], "feature_hold 1"),
                        (["--relative-joints", "--plan-space", "task"], "plan_space joints")):
        out = tmp_path / f"bad{extra[1]}"
        assert main(base + ["-o", str(out)] + extra) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
    out = tmp_path / "bad-misses"
    assert main([a for a in base if a != "--plan-teacher"] + ["-o", str(out), "--teacher-misses"]) == 2
    err = capsys.readouterr().err
    assert "needs --plan-teacher" in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
    assert main(base + ["-o", str(tmp_path / "plain")]) == 0
    assert main(["train", "ensemble", str(tmp_path / "rel0"), str(tmp_path / "plain"), "-o", str(tmp_path / "ens3"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "relative_joints" in err and not (tmp_path / "ens3").exists(), err
    dag = tmp_path / "dag"
    assert main(["train", "dagger", "--policy", str(tmp_path / "rel0"), "--data", str(rec_demos), "-o", str(dag),
                 "--rounds", "1", "--episodes", "1", "--steps", "4", "--epochs", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "relative_joints" in err and len(err.strip().splitlines()) == 1 and not dag.exists(), err


def test_the_oracle_teacher_aims_at_the_misses_in_training_only(tmp_path):
    """train lstm --encoder oracle --teacher-misses: in the training episodes the oracle's corner is, until
    each miss is reopened, the right fingertip's table point at that miss (z 0); every other value and every
    validation episode are the oracle's as before; the run trains, records it and rolls out on the oracle."""
    g = np.zeros(30)
    g[4:6] = 1
    g[9:20] = 1
    assert miss_spans(g) == [(0, 6, 4)] and miss_spans(np.zeros(30)) == [] and miss_spans(g[7:]) == []
    joints = np.random.default_rng(5).uniform(-30, 30, size=(30, 12))
    feats = np.random.default_rng(6).normal(size=(30, 7)).astype(np.float32)
    aimed = oracle.aim_at_misses(feats, joints, miss_spans(g))
    tip = forward("r", joints[4, :6])["tip"]
    assert np.allclose(aimed[:6, :3], np.broadcast_to([tip[0], tip[1], 0.0], (6, 3)), atol=1e-6)
    assert np.array_equal(aimed[6:], feats[6:]) and np.array_equal(aimed[:, 3:], feats[:, 3:])
    rec_demos = tmp_path / "rec.h5"         # seed 3: a miss in a training episode and in the validation one
    synthesize(str(rec_demos), 4, seed=3, height=23, width=21, length=60, progress=False, recovery_rate=0.5)
    _, nf, plain = load_sequences(oracle.ORACLE, str(rec_demos), False)
    _, _, taught = load_sequences(oracle.ORACLE, str(rec_demos), False, teacher_misses=True)
    changed, val_misses = 0, 0
    with DemoFile(str(rec_demos)) as d:
        for split in ("train", "val"):
            for (n, a), (_, b) in zip(plain[split], taught[split]):
                spans = miss_spans(d.gripper[n]) if split == "train" else []
                val_misses += split == "val" and bool(miss_spans(d.gripper[n]))
                rows = np.zeros(len(a), bool)
                for begin, reopen, _ in spans:
                    rows[begin:reopen] = True
                assert np.array_equal(a[~rows], b[~rows]) and np.array_equal(a[:, 3:], b[:, 3:])
                changed += int(rows.any() and not np.array_equal(a[rows], b[rows]))
    assert changed == 1 and val_misses == 1 and nf == len(oracle.FEATURE_NAMES)
    out = tmp_path / "oracle"
    assert main(["train", "lstm", "--encoder", "oracle", "--data", str(rec_demos), "-o", str(out), "--epochs", "1",
                 "--batch-size", "2", "--teacher-misses", "--quiet"]) == 0
    assert json.load(open(out / "run.json"))["teacher_misses"] is True
    assert main(["rollout", "--policy", str(out), "--backend", "oracle", "--episodes", "1", "--steps", "5",
                 "-o", str(tmp_path / "roll"), "--quiet"]) == 0


def test_the_oracle_takes_the_plan_recipe_its_read_out_runs_in_the_closed_loop(tmp_path, capsys):
    """train lstm --encoder oracle --plan-head --feature-hold 1 --plan-teacher --teacher-misses: the oracle's
    7 numbers take the image encoder's place in the PB recipe.  The projection is the ridge fit of frame 0's
    oracle features to the plan; validation sees that read-out held, training its step plans (the misses
    as the grasp); the rollout on the oracle backend feeds the runtime exactly the validation rows' form."""
    rec_demos = tmp_path / "rec.h5"         # seed 3: a miss in a training episode
    synthesize(str(rec_demos), 4, seed=3, height=23, width=21, length=60, progress=False, recovery_rate=0.5)
    record, nf, split = load_sequences(oracle.ORACLE, str(rec_demos), False, plan_head=True, hold=1,
                                       plan_teacher=True, teacher_misses=True)
    proj = record["projection"]
    w, b = np.asarray(proj["weight"]), np.asarray(proj["bias"])
    assert nf == 24 and w.shape == (24, len(oracle.FEATURE_NAMES)) and proj["hold"] == 1
    with DemoFile(str(rec_demos)) as d:
        feats = oracle.dataset_features(d)
        ref = plan_projection(feats, d, d.names("train"), 1, 0.1)
        assert np.allclose(ref["weight"], w, atol=1e-6) and np.allclose(ref["bias"], b, atol=1e-6)
        for n, x in split["val"]:
            first = (feats[n][0] @ w.T + b).astype(np.float32)
            assert np.allclose(x[:, :nf], np.broadcast_to(first, (len(x), nf)), atol=1e-5), n
        misses = 0
        for n, x in split["train"]:
            assert np.allclose(x[:, :nf], step_plans(d.joints[n], d.gripper[n]), atol=1e-4), n
            misses += bool(miss_spans(d.gripper[n]))
    assert misses >= 1
    out = tmp_path / "oracle-plan"
    assert main(["train", "lstm", "--encoder", "oracle", "--data", str(rec_demos), "-o", str(out), "--epochs", "1",
                 "--batch-size", "2", "--plan-head", "--feature-hold", "1", "--plan-teacher", "--teacher-misses",
                 "--quiet"]) == 0
    rt = LstmRuntime(open_lstm_run(str(out)).host_arrays(), "oracle-plan")
    assert np.allclose(rt.proj[0], w) and rt.hold.k == 1
    pol = Policy.from_run(str(out), "oracle")
    demo = Demonstrator(23, 21, seed=4)
    pol.bind_scene(demo)
    pol.reset()
    frame = demo.render()
    first = oracle.towel_features(demo.towel, pol.encode.corner)
    want = (first @ w.T + b).astype(np.float32)
    for step in range(3):       # held: the first step's read-out stays when the towel moves afterwards
        pol.step(frame, demo.joints, float(demo.gripper))
        assert np.allclose(pol.last_input[:nf], want, atol=1e-5), step
        p = demo.params
        demo.towel = Towel(np.array(p.towel_center) + 0.03 * (step + 1), p.towel_yaw, p.towel_size)
    assert not np.allclose(oracle.towel_features(demo.towel, pol.encode.corner), first)
    assert main(["rollout", "--policy", str(out), "--backend", "oracle", "--episodes", "1", "--steps", "5",
                 "-o", str(tmp_path / "roll"), "--quiet"]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["train", "lstm", "--encoder", "oracle", "--data", str(rec_demos), "-o", str(bad), "--epochs", "1",
                 "--feature-head", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no motion head" in err and len(err.strip().splitlines()) == 1 and not bad.exists(), err


def test_plan_data_fits_the_read_out_on_another_file_and_refuses_what_cannot_be_fit(rec_demos, tiny_encoder,
                                                                                     tmp_path, capsys):
    """train lstm --plan-head --plan-data FILE: the projection is the ridge fit on FILE's training episodes
    (their first `hold` frames), the LSTM's sequences are data's episodes through it; the oracle takes it
    too.  Without --plan-head, with frames of another size, or without training episodes: one line, exit 2,
    nothing written."""
    other = tmp_path / "other.h5"
    synthesize(str(other), 5, seed=9, height=23, width=21, length=30, progress=False)
    model, _ = load_checkpoint(str(tiny_encoder))
    record, nf, split = load_sequences(str(tiny_encoder), str(rec_demos), False, plan_head=True, hold=1,
                                       plan_data=str(other))
    w, b = np.asarray(record["projection"]["weight"]), np.asarray(record["projection"]["bias"])
    with DemoFile(str(other)) as d:
        of = extract(model, str(other), progress=False, cache=False)       # every frame: the fit reads the first
        ref = plan_projection(of, d, d.names("train"), 1, 0.1)
    assert np.allclose(ref["weight"], w, atol=1e-5) and np.allclose(ref["bias"], b, atol=1e-5)
    own, _, _ = load_sequences(str(tiny_encoder), str(rec_demos), False, plan_head=True, hold=1)
    assert not np.allclose(np.asarray(own["projection"]["weight"]), w)
    full = extract(model, str(rec_demos), progress=False, cache=False, first=1)
    for n, x in split["train"] + split["val"]:
        assert np.allclose(x[:, :nf], np.broadcast_to(w @ full[n][0] + b, (len(x), nf)), atol=1e-5), n
    orec, _, _ = load_sequences(oracle.ORACLE, str(rec_demos), False, plan_head=True, hold=1, plan_data=str(other))
    with DemoFile(str(other)) as d:
        oref = plan_projection(oracle.dataset_features(d), d, d.names("train"), 1, 0.1)
    assert np.allclose(oref["weight"], np.asarray(orec["projection"]["weight"]), atol=1e-6)
    out = tmp_path / "lstm"
    assert main(["train", "lstm", "--encoder", str(tiny_encoder), "--data", str(rec_demos), "-o", str(out),
                 "--epochs", "1", "--batch-size", "2", "--plan-head", "--feature-hold", "1", "--plan-data",
                 str(other), "--quiet"]) == 0
    assert json.load(open(out / "run.json"))["plan_data"] == str(other)
    assert np.allclose(open_lstm_run(str(out)).host_arrays()["feature_proj_w"], w, atol=1e-5)
    capsys.readouterr()
    wide = tmp_path / "wide.h5"
    synthesize(str(wide), 3, seed=9, height=23, width=25, length=30, progress=False)
    val_only = tmp_path / "val_only.h5"
    synthesize(str(val_only), 1, seed=9, height=23, width=21, length=30, progress=False, val_every=1)
    for extra, word in ((["--plan-data", str(other)], "needs --plan-head"),
                        (["--plan-head", "--plan-data", str(wide)], "expected 23x21"),
                        (["--plan-head", "--plan-data", str(val_only)], "no training episodes"),
                        (["--plan-head", "--plan-data", str(tmp_path / "none.h5")], "none.h5")):
        bad = tmp_path / "bad"
        assert main(["train", "lstm", "--encoder", str(tiny_encoder), "--data", str(rec_demos), "-o", str(bad),
                     "--epochs", "1", "--quiet"] + extra) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not bad.exists(), err


def test_a_held_input_reads_only_its_first_frames_and_gives_the_same_sequences(rec_demos, tiny_encoder):
    """extract(first=k) is the first k rows of the full extraction; the sequences of a plan head held over
    k frames, built from them, equal the held projection of every frame's features."""
    model, _ = load_checkpoint(str(tiny_encoder))
    full = extract(model, str(rec_demos), progress=False, cache=False)
    part = extract(model, str(rec_demos), progress=False, cache=False, first=2)
    assert all(np.array_equal(part[n], full[n][:2]) for n in full)
    record, nf, split = load_sequences(str(tiny_encoder), str(rec_demos), False, plan_head=True, hold=2)
    w, b = np.asarray(record["projection"]["weight"]), np.asarray(record["projection"]["bias"])
    with DemoFile(str(rec_demos)) as d:
        ref = plan_projection(full, d, d.names("train"), 2, 0.1)       # the fit on every frame's features
    assert np.allclose(ref["weight"], w, atol=1e-5) and np.allclose(ref["bias"], b, atol=1e-5)
    for n, x in split["train"] + split["val"]:
        want = hold_rows((full[n].astype(np.float32) @ w.T + b).astype(np.float32), 2)
        assert x.shape[0] == len(full[n]) and np.allclose(x[:, :nf], want, atol=1e-6), n
    with pytest.raises(PbdcaeError, match="first -1"):
        extract(model, str(rec_demos), progress=False, cache=False, first=-1)
