"""Issue 21's pieces: demonstrations with recoveries, the residual output head (torch, golden
runtime, checkpoint, host files), first-step feature normalization, event weighting, and the
encoder's motion head (targets from the recording, exact resume, still golden-exact)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from golden import read_bundle, run_encoder
from golden.lstm import LstmFileError, LstmRuntime
from pbdcae_gen.artefacts import open_lstm_run
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.demofile import DemoFile, DemoWriter
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.vision.model import feature_integers, frames_to_tensor
from pbdcae_gen.motion.dense_tune import cached_inputs
from pbdcae_gen.lstm.model import MotionLSTM, Normalizer
from pbdcae_gen.synth.oracle import episode_features
from pbdcae_gen.recipes import steps_of
from pbdcae_gen.motion.train import LstmSettings, event_weights, lead_closings, train_lstm
from pbdcae_gen.robot import joint_slice
from pbdcae_gen.runtime.cpu_encoder import CpuEncoder
from pbdcae_gen.lstm.export import policy_arrays
from pbdcae_gen.synth.script import synthesize_episode
from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.vision.export import model_to_bundle
from pbdcae_gen.vision.motion_head import episode_plan, gripper_changes, joint_weights, target_normalization
from pbdcae_gen.vision.train import TrainSettings, motion_targets, train


@pytest.fixture(scope="module")
def rec_demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "rec.h5"
    synthesize(str(path), 6, seed=2, height=23, width=21, length=60, progress=False, recovery_rate=0.5)
    return path


def _closings(gripper):
    g = np.asarray(gripper).reshape(-1) >= 0.5
    return np.flatnonzero(g[1:] & ~g[:-1]) + 1


def test_a_recovery_misses_first_then_grasps_and_folds():
    for seed in range(4):
        ep = synthesize_episode(23, 21, seed, recovery_rate=1.0)
        assert ep["recovery"]
        closes = _closings(ep["gripper"])
        assert len(closes) == 2
        grasped = episode_features(seed, ep["joints"], ep["gripper"])[:, 5]
        assert grasped[closes[0] + 2] == 0 and grasped[closes[1] + 2] == 1     # the miss, then the grasp
        assert ep["towel"]["success"]
    # an episode without a recovery is the very one recovery_rate 0 gives
    for seed in range(8):
        a = synthesize_episode(23, 21, seed, length=60, recovery_rate=0.4)
        if not a["recovery"]:
            b = synthesize_episode(23, 21, seed, length=60)
            assert np.array_equal(a["frames"], b["frames"]) and np.array_equal(a["joints"], b["joints"])
            break
    else:
        pytest.fail("no episode without a recovery in 8 seeds at rate 0.4")


def test_recoveries_are_recorded_in_the_file(rec_demos):
    with DemoFile(str(rec_demos)) as d:
        flags = [bool(d.attrs(n)["recovery"]) for n in d.names()]
        assert all(float(d.attrs(n)["recovery_rate"]) == 0.5 for n in d.names())
        for n, f in zip(d.names(), flags):
            assert len(_closings(d.gripper[n])) == (2 if f else 1)
    assert 0 < sum(flags) < len(flags)


def _residual_norm(nf, rng):
    seqs = [np.cumsum(rng.normal(size=(50, nf + 13)), axis=0).astype(np.float32) for _ in range(3)]
    return Normalizer.fit(seqs, (joint_slice(nf),), residual=joint_slice(nf)), seqs


def test_residual_head_torch_and_golden_agree_and_survive_the_files(tmp_path):
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    nf = 5
    norm, seqs = _residual_norm(nf, rng)
    assert norm.is_residual and norm.residual[joint_slice(nf)].all() and not norm.residual[:nf].any()
    # the joints' output scale is the per-step change's, far below the position's spread
    assert np.all(norm.out_std[joint_slice(nf)] < norm.std[joint_slice(nf)])
    model = MotionLSTM(nf + 13, 16, 2).set_head(norm)
    with torch.no_grad():
        for p in model.parameters():
            p.uniform_(-0.3, 0.3)
    enc = {"affine_scale": np.ones(nf, np.float32), "affine_shift": np.zeros(nf, np.float32), "height": 23,
           "width": 21, "hash": "x", "variant": "pb"}
    dims = {"features": nf, "joints": 12, "gripper": 1, "hidden": 16, "layers": 2}
    arrays = policy_arrays(model, norm, enc, dims)
    assert {"out_mean", "out_std", "out_residual"} <= set(arrays)
    rt = LstmRuntime(arrays)
    state = model.zero_state(1)
    x = seqs[0]
    for t in range(20):
        with torch.no_grad():
            z, state = model.step(torch.from_numpy(norm.encode(x[t]))[None], state)
            y = model.fc(state[-1][0][0])[0]
        expect = norm.decode(z[0].numpy())
        got = rt.step(x[t])
        assert np.allclose(got, expect, rtol=1e-5, atol=1e-3)
        # the definition: joints are x_t plus the scaled output, the rest absolute
        js = joint_slice(nf)
        assert np.allclose(got[js], x[t][js] + y.numpy()[js] * norm.out_std[js] + norm.out_mean[js], atol=1e-3)
        assert np.allclose(got[:nf], y.numpy()[:nf] * norm.std[:nf] + norm.mean[:nf], atol=1e-3)
    # a paper-head policy writes no head arrays; half a head is refused with the field's name
    paper = Normalizer(norm.mean, norm.std)
    assert not paper.is_residual and "out_mean" not in policy_arrays(model, paper, enc, dims)
    broken = dict(arrays)
    del broken["out_std"]
    with pytest.raises(LstmFileError, match="out_std"):
        LstmRuntime(broken)
    bad = dict(arrays, out_residual=np.full(nf + 13, 0.5, np.float32))
    with pytest.raises(LstmFileError, match="out_residual"):
        LstmRuntime(bad)


def test_first_step_normalization_keeps_the_scale_of_dims_constant_at_t0():
    rng = np.random.default_rng(0)
    seqs = []
    for _ in range(40):
        s = np.zeros((30, 3 + 13), np.float32)
        s[:, 0] = rng.normal(0, 0.1)                    # a scene property, fixed within the episode
        s[:, 1] = np.linspace(0, 5, 30)                 # a phase: the same at t = 0 everywhere
        s[:, 2] = rng.normal(0, 1, 30)
        seqs.append(s)
    plain = Normalizer.fit(seqs)
    first = Normalizer.fit(seqs, first_step=slice(0, 3))
    assert np.isclose(first.std[0], np.std([s[0, 0] for s in seqs]), rtol=1e-4)
    assert first.std[1] == plain.std[1]                 # constant at t = 0: keeps the all-steps scale
    assert np.array_equal(first.std[3:], plain.std[3:])


def test_event_weights_mark_the_steps_around_gripper_changes():
    seq = np.zeros((30, 4), np.float32)
    seq[10:20, -1] = 1.0
    w = event_weights(seq, 4.0, 2)
    assert np.flatnonzero(w > 1).tolist() == [8, 9, 10, 11, 12, 18, 19, 20, 21, 22]
    assert np.all(w[w > 1] == 5.0)
    assert np.all(event_weights(seq, 0.0, 2) == 1.0)


def test_gripper_lead_moves_closings_earlier_and_keeps_openings():
    seq = np.zeros((30, 3), np.float32)
    seq[:, 0] = np.arange(30)
    seq[10:20, -1] = 1.0
    seq[25:, -1] = 0.9
    got = lead_closings(seq, 4)
    assert np.flatnonzero(got[:, -1] >= 0.5).tolist() == list(range(6, 20)) + list(range(21, 30))
    assert np.all(got[21:25, -1] == np.float32(0.9)) and np.array_equal(got[:, :2], seq[:, :2])
    assert np.array_equal(lead_closings(seq, 0), seq) and np.all(seq[6:10, -1] == 0)     # input untouched
    early = np.zeros((5, 2), np.float32)
    early[2:, -1] = 1
    assert lead_closings(early, 9)[:, -1].tolist() == [1, 1, 1, 1, 1]


def test_component_weights_weigh_the_loss_within_a_step():
    """--feature-weight/--gripper-weight: all 1 is the paper's plain mean; a weight moves the loss
    exactly as a weighted mean over the components does, in both Ls and Lm."""
    from pbdcae_gen.motion.losses import paper_losses
    torch.manual_seed(0)
    model = MotionLSTM(5, 8, 1)
    x, mask = torch.randn(2, 6, 5), torch.ones(2, 6)
    plain = paper_losses(model, x, mask)
    ones = paper_losses(model, x, mask, dim_weights=torch.ones(5))
    assert torch.allclose(plain.total, ones.total) and torch.allclose(plain.single, ones.single)
    w = torch.tensor([0.0, 0.0, 1.0, 1.0, 6.0])
    got = paper_losses(model, x, mask, dim_weights=w)
    with torch.no_grad():
        y_s, _ = model.sequence(x[:, :-1])
        e = (x[:, 1:] - y_s) ** 2
        want = ((e * w).sum(2) / 8.0).mean()
    assert torch.allclose(got.single, want)
    assert not torch.allclose(got.multi, plain.multi)


def test_residual_event_weighted_oracle_lstm_trains_resumes_and_rolls_out(rec_demos, tmp_path):
    kw = dict(encoder="oracle", data=str(rec_demos), epochs=3, batch_size=2, device="cpu", progress=False,
              val_every=1, seed=1, head="residual", feature_norm="first", event_weight=3.0, event_window=4,
              feature_weight=0.5, gripper_weight=8.0, gripper_lead=3, binary_gripper=True)
    train_lstm(LstmSettings(output=str(tmp_path / "whole"), **kw))
    assert train_lstm(LstmSettings(output=str(tmp_path / "cut"), **kw), stop_after_steps=3) == {"stopped_at_step": 3}
    train_lstm(LstmSettings(output=str(tmp_path / "cut"), resume=True, **kw))
    a = torch.load(tmp_path / "whole" / "lstm.pt", weights_only=True)
    b = torch.load(tmp_path / "cut" / "lstm.pt", weights_only=True)
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert torch.equal(a["normalizer"]["residual"], b["normalizer"]["residual"])
    with pytest.raises(PbdcaeError, match="head"):
        train_lstm(LstmSettings(output=str(tmp_path / "cut"), resume=True, **{**kw, "head": "absolute"}))
    with pytest.raises(PbdcaeError, match="gripper_weight"):
        train_lstm(LstmSettings(output=str(tmp_path / "cut"), resume=True, **{**kw, "gripper_weight": 1.0}))
    with pytest.raises(PbdcaeError, match="gripper_weight nan"):
        train_lstm(LstmSettings(output=str(tmp_path / "nan"), **{**kw, "gripper_weight": float("nan")}))
    assert not (tmp_path / "nan").exists()
    run = open_lstm_run(str(tmp_path / "whole"))
    assert run.norm.is_residual and float(run.model.out_r.sum()) == 12
    assert main(["rollout", "--policy", str(tmp_path / "whole"), "--backend", "oracle", "--episodes", "1",
                 "--steps", "10", "--quiet"]) == 0
    with pytest.raises(SystemExit) as e:          # argparse: one line, exit 2
        main(["train", "lstm", "--encoder", "oracle", "--data", str(rec_demos), "-o", str(tmp_path / "bad"),
              "--head", "sideways"])
    assert e.value.code == 2 and not (tmp_path / "bad").exists()


def test_motion_targets_are_the_next_event_pose_and_the_joints_ahead(rec_demos):
    with DemoFile(str(rec_demos)) as d:
        name = d.names("train")[0]
        j, g = np.asarray(d.joints[name]), np.asarray(d.gripper[name]).reshape(-1)
    tg = motion_targets(str(rec_demos), [name], 7)[0]
    assert tg.shape == (len(j), 24)
    change = int(np.flatnonzero((g[1:] >= 0.5) != (g[:-1] >= 0.5))[0]) + 1
    assert np.array_equal(tg[0, :12], j[change]) and np.array_equal(tg[change - 1, :12], j[change])
    assert not np.array_equal(tg[change, :12], j[change])       # from the change on: the next one
    assert np.array_equal(tg[3, 12:], j[10]) and np.array_equal(tg[-1, 12:], j[-1])


def test_held_target_skips_grasps_that_did_not_hold(rec_demos):
    """--aux-target held: a closing reopened after less than a third of the longest hold is a miss;
    before it the target is the grasp that held.  Literal episodes, then a recorded one."""
    g = np.zeros(60, bool); g[12:14] = True; g[31:46] = True          # miss (2 steps), hold (15)
    assert gripper_changes(g, "next").tolist() == [12, 14, 31, 46]
    assert gripper_changes(g, "held").tolist() == [31, 46]
    g[12:17] = True                                                    # held 5 of 15: a grasp too
    assert gripper_changes(g, "held").tolist() == [12, 17, 31, 46]
    g = np.zeros(30, bool); g[5:] = True                               # closed to the end
    assert gripper_changes(g, "held").tolist() == [5]
    assert gripper_changes(np.zeros(9, bool), "held").tolist() == []
    with pytest.raises(PbdcaeError, match="aux_target 'later'"):
        motion_targets(str(rec_demos), [], 7, "later")
    with DemoFile(str(rec_demos)) as d:
        for name in d.names():
            j, closed = np.asarray(d.joints[name]), np.asarray(d.gripper[name]).reshape(-1) >= 0.5
            runs = np.diff(np.r_[0, closed.astype(np.int8), 0])
            starts, ends = np.flatnonzero(runs == 1), np.flatnonzero(runs == -1)
            if len(starts) > 1 and (ends - starts).min() * 3 < (ends - starts).max():
                break
        else:
            raise AssertionError("rec_demos (recovery rate 0.5) has no episode with a missed grasp")
    held = motion_targets(str(rec_demos), [name], 7, "held")[0]
    grasp = int(starts[np.argmax(ends - starts)])
    assert np.array_equal(held[0, :12], j[grasp])                       # not the miss at starts[0]
    assert not np.array_equal(motion_targets(str(rec_demos), [name], 7)[0][0, :12], j[grasp])


def test_plan_target_is_the_episode_plan_and_aux_frames_keeps_the_first_steps(rec_demos, tmp_path, capsys):
    """--aux-target plan: every step's target is the episode's plan (the joints at the held grasp and
    at its release), NaN in an episode without one; --aux-frames K: steps from K on are NaN (not
    taught).  The dense-only stage caches only the taught frames and still trains."""
    with DemoFile(str(rec_demos)) as d:
        names = d.names("train")
        j, g = np.asarray(d.joints[names[0]]), np.asarray(d.gripper[names[0]])
    plan = episode_plan(j, g)
    tg = motion_targets(str(rec_demos), names[:1], 7, "plan")[0]
    assert tg.shape == (len(j), 24) and np.array_equal(tg, np.broadcast_to(plan.astype(np.float32), tg.shape))
    first = motion_targets(str(rec_demos), names[:2], 7, "next", first=3)
    assert all(np.isfinite(e[:3]).all() and np.isnan(e[3:]).all() for e in first)
    assert np.array_equal(first[0][:3], motion_targets(str(rec_demos), names[:1], 7)[0][:3])
    with pytest.raises(PbdcaeError, match="aux_frames -1"):
        motion_targets(str(rec_demos), names[:1], 7, "plan", first=-1)
    # an episode that never reopens the gripper has no plan: all NaN, and a file of only such is refused
    with DemoFile(str(rec_demos)) as d:
        frames = d.frames(names[0], slice(0, 6))
        h, w = d.height, d.width
    closed = tmp_path / "closed.h5"
    with DemoWriter(str(closed), h, w) as out:
        out.add_episode("ep0", frames, j[:6], np.ones((6, 1), np.float32), rate_hz=10.0, source="test",
                        robot="test", split="train")
    with pytest.raises(PbdcaeError, match="no training step has a motion-head target"):
        motion_targets(str(closed), ["ep0"], 7, "plan")
    assert np.isnan(motion_targets(str(closed), ["ep0"], 7, "next", first=0)[0]).sum() == 0
    start = tmp_path / "start"
    train(TrainSettings(data=str(rec_demos), output=str(start), variant="pb", preset="tiny", epochs=1,
                        batch_size=8, frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    assert main(["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos), "--init-from",
                 str(start), "--aux-weight", "1", "--dense-only", "--aux-target", "plan", "--aux-frames", "2",
                 "--batch-size", "4", "--epochs", "2", "--threads", "1", "--quiet", "-o", str(tmp_path / "plan")]) == 0
    log = (tmp_path / "plan" / "log.csv").read_text().splitlines()
    n_plans = sum(1 for e in motion_targets(str(rec_demos), names, 7, "plan") if np.isfinite(e[0, 0]))
    frames_seen = int(log[-1].split(",")[log[0].split(",").index("frames_seen")])
    assert n_plans > 2 and frames_seen == 2 * 2 * n_plans          # 2 epochs x 2 frames per planned episode
    # --frames-per-epoch draws from the taught frames, not the taught frames from an evenly spaced subset
    # of every frame (which would hold few first frames)
    sub = ["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos), "--init-from",
           str(start), "--aux-weight", "1", "--dense-only", "--aux-target", "plan", "--aux-frames", "1",
           "--batch-size", "4", "--epochs", "1", "--threads", "1", "--quiet"]
    assert main(sub + ["--frames-per-epoch", "4", "-o", str(tmp_path / "sub")]) == 0
    sub_log = (tmp_path / "sub" / "log.csv").read_text().splitlines()
    assert int(sub_log[-1].split(",")[sub_log[0].split(",").index("frames_seen")]) == 4
    capsys.readouterr()
    assert main(sub + ["--frames-per-epoch", "1", "-o", str(tmp_path / "one")]) == 2
    assert "1 training frame(s) with a motion-head target" in capsys.readouterr().err
    assert not (tmp_path / "one").exists()
    a, _ = load_checkpoint(str(tmp_path / "plan"))
    s0, _ = load_checkpoint(str(start))
    assert not torch.equal(a.state_dict()["fcs.0.weight"], s0.state_dict()["fcs.0.weight"])
    # the full training masks the steps without a target instead
    train(TrainSettings(data=str(rec_demos), output=str(tmp_path / "full"), variant="pb", preset="tiny", epochs=1,
                        batch_size=8, frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1,
                        aux_weight=1.0, aux_target="plan", aux_frames=1))
    assert json.loads((tmp_path / "full" / "run.json").read_text())["aux_frames"] == 1
    # --taught-frames-only: the full training's epochs are the taught frames alone (2 per planned episode)
    assert main(["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos), "--aux-weight",
                 "1", "--aux-target", "plan", "--aux-frames", "2", "--taught-frames-only", "--batch-size", "2",
                 "--epochs", "1", "--threads", "1", "--val-frames", "8", "--quiet", "-o", str(tmp_path / "taught")]) == 0
    log = (tmp_path / "taught" / "log.csv").read_text().splitlines()
    assert int(log[-1].split(",")[log[0].split(",").index("frames_seen")]) == 2 * n_plans
    capsys.readouterr()
    assert main(["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos),
                 "--taught-frames-only", "--epochs", "1", "--quiet", "-o", str(tmp_path / "untaught")]) == 2
    assert "--taught-frames-only: needs aux_weight > 0" in capsys.readouterr().err
    assert not (tmp_path / "untaught").exists()


def test_aux_joint_weight_weighs_the_named_joints_in_the_heads_loss(rec_demos, tmp_path, capsys):
    """--aux-joint-weight NAME=W: both of the joint's target columns weigh W (scaled to a mean of 1),
    through the normalization both trainers share; without it the normalization is unchanged; a
    weighted dense stage trains other weights than an unweighted one; bad specs exit 2 naming the flag."""
    w = joint_weights("r_hand_roll=4")
    k = 5                                             # r_hand_roll: the right arm's sixth joint
    assert w.shape == (24,) and w.mean() == pytest.approx(1.0)
    assert w[k] == w[12 + k] == pytest.approx(4 * w[0]) and np.allclose(np.delete(w, [k, 12 + k]), w[0])
    assert np.array_equal(joint_weights(""), np.ones(24))
    with DemoFile(str(rec_demos)) as d:
        names = d.names("train")
    per_episode = motion_targets(str(rec_demos), names, 7, "plan", first=1)
    mu, sd = target_normalization(per_episode)
    mu_w, sd_w = target_normalization(per_episode, w)
    assert np.array_equal(mu, mu_w) and np.allclose(sd_w * np.sqrt(w), sd)
    # the head's plain MSE on the weighted normalization is the weighted MSE on the plain one
    z = np.random.default_rng(0).normal(size=(4, 24))
    t = np.stack([e[0] for e in per_episode if np.isfinite(e[0, 0])])[:4]
    assert len(t) == 4
    assert np.mean(((z - (t - mu) / sd_w)) ** 2) == pytest.approx(
        np.mean(w * (z * sd_w / sd - (t - mu) / sd) ** 2))
    for bad, why in (("r_hand_yaw=4", "NAME one of"), ("r_hand_roll", "NAME one of"), ("r_hand_roll=0", "> 0"),
                     ("r_hand_roll=inf", "> 0"), ("r_hand_roll=x", "> 0")):
        with pytest.raises(PbdcaeError, match=why):
            joint_weights(bad)
    start = tmp_path / "start"
    train(TrainSettings(data=str(rec_demos), output=str(start), variant="pb", preset="tiny", epochs=1,
                        batch_size=8, frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    dense = ["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos), "--init-from",
             str(start), "--aux-weight", "1", "--dense-only", "--aux-target", "plan", "--aux-frames", "2",
             "--batch-size", "4", "--epochs", "1", "--threads", "1", "--quiet"]
    assert main(dense + ["-o", str(tmp_path / "plain")]) == 0
    assert main(dense + ["--aux-joint-weight", "r_hand_roll=8", "-o", str(tmp_path / "roll")]) == 0
    assert json.loads((tmp_path / "roll" / "run.json").read_text())["aux_joint_weight"] == "r_hand_roll=8"
    a, _ = load_checkpoint(str(tmp_path / "plain"))
    b, _ = load_checkpoint(str(tmp_path / "roll"))
    assert not torch.equal(a.state_dict()["fcs.0.weight"], b.state_dict()["fcs.0.weight"])
    capsys.readouterr()
    # a resume must keep the weights the run was trained with
    assert main(dense + ["--aux-joint-weight", "r_hand_roll=2", "--resume", "--epochs", "1",
                         "-o", str(tmp_path / "roll")]) == 2
    assert "aux_joint_weight" in capsys.readouterr().err
    for extra, why in ((["--aux-joint-weight", "elbow=2"], "--aux-joint-weight 'elbow=2': expected NAME=W"),
                       (["--aux-joint-weight", "r_hand_roll=-1"], "expected a finite number > 0")):
        assert main(dense + extra + ["-o", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert why in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()
    assert main(["train", "dcae", "--variant", "pb", "--preset", "tiny", "--data", str(rec_demos),
                 "--aux-joint-weight", "r_hand_roll=4", "--epochs", "1", "--quiet", "-o", str(tmp_path / "nohead")]) == 2
    assert "--aux-joint-weight 'r_hand_roll=4': needs aux_weight > 0" in capsys.readouterr().err
    assert not (tmp_path / "nohead").exists()


def test_encoder_with_motion_head_resumes_exactly_and_stays_golden_exact(rec_demos, tmp_path):
    base = dict(data=str(rec_demos), variant="pb", preset="tiny", epochs=2, batch_size=8, seed=3,
                frames_per_epoch=64, val_frames=16, device="cpu", progress=False, threads=1, aux_weight=2.0,
                aux_ahead=5)
    train(TrainSettings(output=str(tmp_path / "whole"), **base))
    assert train(TrainSettings(output=str(tmp_path / "cut"), checkpoint_every=3, **base),
                 stop_after_steps=5) == {"stopped_at_step": 5}
    train(TrainSettings(output=str(tmp_path / "cut"), checkpoint_every=3, resume=True, **base))
    a, _ = load_checkpoint(str(tmp_path / "whole"))
    b, _ = load_checkpoint(str(tmp_path / "cut"))
    assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
    with pytest.raises(PbdcaeError, match="aux_weight"):
        train(TrainSettings(output=str(tmp_path / "cut"), resume=True, **{**base, "aux_weight": 1.0}))
    # the head changed the encoder (it is not the reconstruction-only one) ...
    plain = {**{k: v for k, v in base.items() if k != "aux_ahead"}, "aux_weight": 0.0}   # no head: no targets
    train(TrainSettings(output=str(tmp_path / "plain"), **plain))
    c, _ = load_checkpoint(str(tmp_path / "plain"))
    assert not all(torch.equal(a.state_dict()[k], c.state_dict()[k]) for k in a.state_dict())
    # ... and is still an ordinary PB encoder: its bundle is golden-exact
    bundle = model_to_bundle(a)
    with DemoFile(str(rec_demos)) as d:
        frames = d.frames(d.names()[0], slice(0, 4))
    ints = feature_integers(a, frames)
    for k in range(4):
        assert np.array_equal(ints[k], run_encoder(bundle, frames[k])["fc2"])


def test_feature_head_projects_the_features_in_training_and_on_every_runtime(rec_demos, tmp_path, capsys):
    """train lstm --feature-head: the LSTM's features are the encoder's motion head applied to its own
    (24: 12 joints at the next gripper change, 12 ahead); the host applies the same map
    (golden/lstm.py project) on every backend and in a policy pack; bad uses are one line."""
    from pbdcae_gen.motion.train import load_sequences
    from pbdcae_gen.runtime.policy import Policy
    enc, plain = tmp_path / "enc", tmp_path / "plain"
    base = dict(data=str(rec_demos), variant="pb", preset="tiny", epochs=1, batch_size=8, frames_per_epoch=32,
                val_frames=8, device="cpu", progress=False, threads=1)
    train(TrainSettings(output=str(enc), aux_weight=1.0, **base))
    train(TrainSettings(output=str(plain), **base))
    train_lstm(LstmSettings(encoder=str(enc), data=str(rec_demos), output=str(tmp_path / "lstm"), epochs=1,
                            batch_size=2, device="cpu", progress=False, feature_head=True))
    _, _, payload = load_checkpoint(str(enc), with_payload=True)
    w, b = (payload["train_state"]["aux_head"][k].numpy() for k in ("weight", "bias"))
    run = open_lstm_run(str(tmp_path / "lstm"))
    rec = run.payload["encoder"]
    assert np.array_equal(np.asarray(rec["projection"]["weight"]), w) and run.payload["dims"]["features"] == 24
    rt = LstmRuntime(run.host_arrays())
    nfe = load_checkpoint(str(enc))[0].cfg.feature_size          # the tiny preset's features
    assert rt.encoder_features == nfe == w.shape[1] and rt.proj is not None
    f = np.random.default_rng(0).normal(size=nfe).astype(np.float32)
    assert np.allclose(rt.project(f), w @ f + b, atol=1e-5)
    # the runtime's LSTM input at step 0 of a recorded episode is the training sequence's
    _, _, split = load_sequences(str(enc), str(rec_demos), False, True)
    name, seq = split["train"][0]
    with DemoFile(str(rec_demos)) as d:
        frame, joints, grip = d.frames(name, slice(0, 1))[0], d.joints[name][0], float(np.asarray(d.gripper[name]).reshape(-1)[0])
    for backend in ("golden", "cpu", "torch"):
        pol = Policy.from_run(str(tmp_path / "lstm"), backend)
        pol.reset()
        pol.step(np.asarray(frame), joints, grip)
        assert np.allclose(pol.last_input, seq[0], atol=1e-4), backend
    pack = tmp_path / "pack"
    assert main(["export", str(tmp_path / "lstm"), "-o", str(pack), "--format", "policy"]) == 0
    assert main(["rollout", "--policy", str(pack), "--backend", "golden", "--episodes", "1", "--steps", "5",
                 "--quiet"]) == 0
    with np.load(pack / "host" / "lstm.npz") as z:
        arrays = dict(z)
    assert np.array_equal(arrays["feature_proj_w"], w)
    # eval lstm takes the pack as the board runs it (golden runtime, the bundle's features): the
    # run's open-loop test, to float32 rounding
    assert main(["eval", "lstm", str(tmp_path / "lstm"), str(pack), "--data", str(rec_demos), "-o",
                 str(tmp_path / "ev"), "--quiet"]) == 0
    got = list(json.loads((tmp_path / "ev" / "lstm.json").read_text())["models"].values())
    assert len(got) == 2 and got[0]["episodes"] == got[1]["episodes"] > 0 and got[0]["steps"] == got[1]["steps"]
    assert got[1]["run"] == str(pack.resolve()) and got[0]["joint_rmse_deg"] > 0
    assert got[1]["joint_rmse_deg"] == pytest.approx(got[0]["joint_rmse_deg"], rel=1e-3, abs=1e-3)
    assert got[1]["gripper_rmse"] == pytest.approx(got[0]["gripper_rmse"], rel=1e-3, abs=1e-3)
    with pytest.raises(LstmFileError, match="'feature_proj_b' missing"):
        LstmRuntime({k: v for k, v in arrays.items() if k != "feature_proj_b"})
    capsys.readouterr()
    for encoder, word in ((str(plain), "has no motion head"), ("oracle", "no motion head to project with")):
        out = tmp_path / f"bad-{os.path.basename(encoder)}"
        assert main(["train", "lstm", "--encoder", encoder, "--data", str(rec_demos), "-o", str(out),
                     "--epochs", "1", "--feature-head", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
    # members with and without the projection do not merge
    train_lstm(LstmSettings(encoder=str(enc), data=str(rec_demos), output=str(tmp_path / "noproj"), epochs=1,
                            batch_size=2, device="cpu", progress=False))
    assert main(["train", "ensemble", str(tmp_path / "lstm"), str(tmp_path / "noproj"), "-o",
                 str(tmp_path / "ens")]) == 2
    assert "feature projection" in capsys.readouterr().err and not (tmp_path / "ens").exists()


def test_policy_pack_rolls_out_exports_and_deploys(rec_demos, tmp_path, capsys):
    """export RUN --format policy: bundle + host/ only; rollout/run take it on every backend it can run,
    export makes its HLS project with those host files, deploy takes that; bad uses are one line."""
    enc = tmp_path / "enc"
    train(TrainSettings(data=str(rec_demos), output=str(enc), variant="pb", preset="tiny", epochs=1,
                        batch_size=8, frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    train_lstm(LstmSettings(encoder=str(enc), data=str(rec_demos), output=str(tmp_path / "lstm"), epochs=1,
                            batch_size=2, device="cpu", progress=False, head="residual"))
    pack = tmp_path / "pack"
    assert main(["export", str(tmp_path / "lstm"), "-o", str(pack), "--format", "policy"]) == 0
    assert sorted(p.name for p in pack.iterdir()) == ["README.md", "bundle.pbb", "host"]
    for backend in ("cpu", "golden"):
        assert main(["rollout", "--policy", str(pack), "--backend", backend, "--episodes", "1", "--steps", "4",
                     "-o", str(tmp_path / f"roll-{backend}"), "--quiet"]) == 0
    a = (tmp_path / "roll-cpu" / "rollouts.json").read_text()
    b = (tmp_path / "roll-golden" / "rollouts.json").read_text()
    strip = lambda t: {k: v for k, v in json.loads(t).items() if k != "backend"}   # noqa: E731
    assert strip(a) == strip(b)                     # the CPU encoder is golden-exact
    assert main(["export", str(pack), "-o", str(tmp_path / "hls"), "--vectors", "1", "--board", "zcu102"]) == 0
    assert (tmp_path / "hls" / "host" / "lstm.npz").read_bytes() == (pack / "host" / "lstm.npz").read_bytes()
    assert main(["deploy", str(tmp_path / "hls"), "-o", str(tmp_path / "dep"), "--no-bitstream"]) == 0
    capsys.readouterr()
    # a residual head is tested from its run: the pack's open loop is refused, one line
    assert main(["eval", "lstm", str(pack), "--data", str(rec_demos), "-o", str(tmp_path / "ev"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "residual head" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "ev").exists()
    assert main(["export", str(enc), "-o", str(tmp_path / "p2"), "--format", "policy"]) == 2
    assert "needs a `train lstm` run" in capsys.readouterr().err and not (tmp_path / "p2").exists()
    assert main(["export", str(tmp_path / "lstm"), "-o", str(pack), "--format", "policy"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["rollout", "--policy", str(pack), "--backend", "fpga", "--episodes", "1", "--quiet"]) == 2
    assert "policy pack without a bitstream" in capsys.readouterr().err


def test_vision_recipe_end_to_end_at_ci_scale(tmp_path):
    out = tmp_path / "vision"
    names = [s.name for s, _ in steps_of("vision", "ci", str(out), ("pb",))]
    assert names[:4] == ["data", "data-many", "data-scenes", "data-first"] and names[-2:] == ["readback", "policy"]
    argv = dict(steps_of("vision", "ci", str(out), ("pb",)))
    assert main(["recipe", "run", "vision", "-o", str(out), "--scale", "ci", "--variants", "pb"]) == 0
    assert json.loads((out / "recipe.json").read_text())["done"] == names
    with DemoFile(str(out / "many.h5")) as d:
        assert any(bool(d.attrs(n)["recovery"]) for n in d.names())
        assert {d.attrs(n)["hand_start"] for n in d.names()} == {"home"}
    with DemoFile(str(out / "first.h5")) as d:
        assert {d.attrs(n)["hand_start"] for n in d.names()} == {"home"}
    run = open_lstm_run(str(out / "runs" / "pb-lstm"))
    assert run.encoder_path.endswith("pb-plan/model.pt") and "projection" in run.payload["encoder"]
    cplan_run = json.loads((out / "runs" / "pb-cplan" / "run.json").read_text())
    assert cplan_run["taught_frames_only"] is True and cplan_run["dense_only"] is False
    assert cplan_run["init_from"].endswith("runs/pb") and cplan_run["data"].endswith("first.h5")
    pb_member = json.loads((out / "runs" / "pb-lstm-s0" / "run.json").read_text())
    assert pb_member["plan_teacher"] is True and pb_member["teacher_misses"] is True and pb_member["feature_hold"] == 1
    cplan2 = json.loads((out / "runs" / "pb-cplan2" / "run.json").read_text())   # its second round
    assert cplan2["init_from"].endswith("runs/pb-cplan") and cplan2["lr"] == 3e-4 and cplan_run["lr"] == 5e-4
    assert cplan2["taught_frames_only"] is True and cplan2["dense_only"] is False
    plan_run = json.loads((out / "runs" / "pb-plan" / "run.json").read_text())
    assert plan_run["init_from"].endswith("pb-cplan2") and (plan_run["aux_target"], plan_run["aux_frames"]) == ("plan", 1)
    assert plan_run["dense_only"] is True
    for k in range(3):                  # the ci scale's ensembles: 2 of 3 seeds kept by validation rollouts
        oracle_run = json.loads((out / "runs" / f"oracle-lstm-s{k}" / "run.json").read_text())
        assert oracle_run["event_weight"] == 4.0 and oracle_run["feature_norm"] == "first" and oracle_run["seed"] == k
        # the oracle through the image LSTMs' recipe: only the read-out differs (train readout)
        assert all(oracle_run[f] == pb_member[f] for f in ("plan_head", "plan_teacher", "teacher_misses", "feature_hold"))
    for v in ("oracle", "pb"):
        ens = torch.load(out / "runs" / f"{v}-lstm" / "lstm.pt", weights_only=True)
        kept = [os.path.basename(m["run"]) for m in ens["meta"]["members"]]
        sel = json.loads((out / "runs" / f"{v}-lstm" / "selection.json").read_text())
        assert len(kept) == 2 and set(kept) <= {f"{v}-lstm-s{k}" for k in range(3)} and sel["seed"] == 100
        assert [os.path.basename(c["run"]) for c in sel["candidates"]] == [f"{v}-lstm-s{k}" for k in range(3)]
        assert ens["dims"]["hidden"] == 2 * ens["meta"]["member_hidden"]
    rb = json.loads((out / "readback" / "readback.json").read_text())
    assert {r["probe"] for r in rb["results"]} == {"ridge", "mlp"} and len(rb["results"]) == 8     # 4 stages x 2 probes
    assert (out / "policy" / "bundle.pbb").is_file() and (out / "policy" / "host" / "lstm.npz").is_file()
    assert json.loads((out / "rollouts" / "pb" / "rollouts.json").read_text())["backend"] == "cpu"
    assert any("--aux-weight" in " ".join(a) for s, a in argv.items() if s.name == "dcae-pb")


def _dense_only_whole_and_resumed(rec_demos, tmp_path, variant: str, extra: list[str], epochs: int):
    """A tiny `variant` DCAE, then --dense-only from it run whole and cut after 1 epoch then resumed:
    both must be equal, the convolutions and decoder the start's, FC1 trained.  Returns
    (the trained model, the start folder, the dense-only argv without -o/--epochs)."""
    start = tmp_path / "start"
    train(TrainSettings(data=str(rec_demos), output=str(start), variant=variant, preset="tiny", epochs=1,
                        batch_size=8, frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    argv = ["train", "dcae", "--variant", variant, "--preset", "tiny", "--data", str(rec_demos), "--init-from",
            str(start), "--aux-weight", "1", "--dense-only", *extra, "--threads", "1", "--quiet"]
    assert main(argv + ["-o", str(tmp_path / "whole"), "--epochs", str(epochs)]) == 0
    assert main(argv + ["-o", str(tmp_path / "cut"), "--epochs", "1"]) == 0
    assert main(argv + ["-o", str(tmp_path / "cut"), "--epochs", str(epochs), "--resume"]) == 0
    a, _ = load_checkpoint(str(tmp_path / "whole"))
    b, _ = load_checkpoint(str(tmp_path / "cut"))
    s0, _ = load_checkpoint(str(start))
    sd, s0d = a.state_dict(), s0.state_dict()
    assert all(torch.equal(sd[k], b.state_dict()[k]) for k in sd)                                  # exact resume
    assert all(torch.equal(sd[k], s0d[k]) for k in sd if k.startswith(("convs.", "decoder.")))   # frozen
    assert not torch.equal(sd["fcs.0.weight"], s0d["fcs.0.weight"])                            # trained
    assert a.cfg.variant == variant
    return a, start, argv


def test_dense_only_keeps_the_convolutions_resumes_exactly_and_stays_golden_exact(rec_demos, tmp_path, capsys):
    a, start, argv = _dense_only_whole_and_resumed(rec_demos, tmp_path, "pb",
                                                   ["--batch-size", "16", "--frames-per-epoch", "96"], 3)
    bundle = model_to_bundle(a)
    with DemoFile(str(rec_demos)) as d:
        frames = d.frames(d.names()[0], slice(0, 3))
    ints = feature_integers(a, frames)
    for k in range(3):
        assert np.array_equal(ints[k], run_encoder(bundle, frames[k])["fc2"])
    capsys.readouterr()
    no_aux = [x for i, x in enumerate(argv) if x != "--aux-weight" and argv[i - 1] != "--aux-weight"]
    assert main(no_aux + ["-o", str(tmp_path / "bad")]) == 2
    assert "--aux-weight" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    no_init = [x for x in argv if x not in ("--init-from", str(start))]
    assert main(no_init + ["-o", str(tmp_path / "bad")]) == 2
    assert "--init-from" in capsys.readouterr().err


def test_dense_only_trains_a_float_encoder_on_its_own_cached_convolutions(rec_demos, tmp_path):
    """fp: the cache is the float convolutions' last pool as float16 (what encode computes, to
    float16's rounding); the convolutions and decoder stay, FC1 learns, --resume is exact; the
    vision recipe gives fp the same plan stages as pb, on the torch backend."""
    a, _, _ = _dense_only_whole_and_resumed(rec_demos, tmp_path, "fp",
                                            ["--aux-target", "plan", "--aux-frames", "3", "--batch-size", "4"], 2)
    with DemoFile(str(rec_demos)) as d:
        names = d.names()
        frames = d.frames(names[1], slice(0, 4))
    index = np.array([[1, 0], [1, 3], [1, 2]])
    cached = cached_inputs(a, str(rec_demos), names, index, False)
    taps: dict = {}
    a.eval()
    with torch.no_grad():
        a.encode(frames_to_tensor(frames[[0, 3, 2]]), taps)
    last = taps[max(k for k in taps if k.startswith("pool"))]
    want = last.permute(0, 2, 3, 1).reshape(3, -1).numpy()     # (row, col, channel): FC1's order
    assert cached.dtype == np.float16 and cached.shape == want.shape
    assert np.allclose(cached.astype(np.float32), want, rtol=2 ** -10, atol=1e-6)
    names_fp = [s.name for s, _ in steps_of("vision", "ci", str(tmp_path / "v"), ("pb", "fp"))]
    steps = dict(steps_of("vision", "ci", str(tmp_path / "v"), ("pb", "fp")))
    assert {"dcae-fp-cplan", "dcae-fp-cplan2", "dcae-fp-plan", "dcae-pb-cplan", "dcae-pb-cplan2",
            "dcae-pb-plan"} <= set(names_fp)
    cplan = " ".join(next(a for s, a in steps.items() if s.name == "dcae-pb-cplan"))
    assert "--taught-frames-only" in cplan and "first.h5" in cplan and "--dense-only" not in cplan
    fp_member = " ".join(next(a for s, a in steps.items() if s.name == "lstm-fp-s0"))
    assert "runs/fp-plan" in fp_member and "--teacher-misses" in fp_member
    assert "--backend torch" in " ".join(next(a for s, a in steps.items() if s.name == "rollout-fp"))


def test_the_shipped_policy_runs_out_of_the_box(tmp_path):
    """models/pb-vision: a policy pack under 5 MB; rollout takes it, its CPU encoder is golden-exact."""
    pack = Path(__file__).resolve().parents[1] / "models" / "pb-vision"
    size = sum(p.stat().st_size for p in pack.rglob("*") if p.is_file())
    assert size < 5 * 2 ** 20, size
    assert (pack / "README.md").is_file() and (pack / "recipe.txt").is_file()
    assert main(["rollout", "--policy", str(pack), "--backend", "cpu", "--episodes", "1", "--steps", "3",
                 "-o", str(tmp_path / "roll"), "--quiet"]) == 0
    assert json.loads((tmp_path / "roll" / "rollouts.json").read_text())["episodes"] == 1
    bundle = read_bundle(str(pack / "bundle.pbb"))
    frame = np.random.default_rng(0).integers(0, 256, bundle.input_shape, dtype=np.uint8)
    assert np.array_equal(CpuEncoder(bundle).integers(frame), run_encoder(bundle, frame)[bundle.layers[-1].name])
    info = json.loads((pack / "host" / "policy.json").read_text())
    assert info.get("encoder_features", info["features"]) == 64 and bundle.input_shape == (142, 142, 3)


def test_feature_hold_is_a_running_mean_then_held_and_the_file_field_is_checked():
    """golden.lstm.FeatureHold: the mean of the first k vectors (running while fewer), held after;
    k = 0 passes through; reset starts the next episode; a bad feature_hold is one line."""
    from golden.lstm import FeatureHold, hold_rows
    rows = np.random.default_rng(3).normal(size=(7, 4)).astype(np.float32)
    held = hold_rows(rows, 3)
    for t in range(7):
        want = rows[:min(t, 2) + 1].mean(0)
        assert np.allclose(held[t], want, atol=1e-6), t
    assert np.array_equal(held[3], held[6]) and np.array_equal(hold_rows(rows, 0), rows)
    h = FeatureHold(2)
    a = [h(r) for r in rows[:4]]
    h.reset()
    assert np.array_equal(h(rows[4]), rows[4]) and np.array_equal(np.stack(a), hold_rows(rows[:4], 2))
    net = MotionLSTM(4 + 13, 8, 2)
    norm = Normalizer.fit([np.random.default_rng(0).normal(size=(5, 17)).astype(np.float32)], ())
    enc = {"affine_scale": np.ones(6), "affine_shift": np.zeros(6), "height": 8, "width": 8, "hash": "h",
           "variant": "pb", "projection": {"weight": np.ones((4, 6), np.float32), "bias": np.zeros(4, np.float32),
                                           "hold": 2}}
    arrays = policy_arrays(net, norm, enc, {"features": 4, "joints": 12, "gripper": 1, "hidden": 8, "layers": 2})
    rt = LstmRuntime(arrays)
    assert rt.hold.k == 2 and json.loads(str(arrays["policy_json"]))["feature_hold"] == 2
    f = np.random.default_rng(1).normal(size=(3, 6)).astype(np.float32)
    outs = [rt.project(x) for x in f]
    assert np.allclose(outs[2], (f[:2] @ np.ones((6, 4))).mean(0), atol=1e-5)
    rt.reset()
    assert np.allclose(rt.project(f[2]), f[2].sum() * np.ones(4), atol=1e-5)
    for bad in (-1, 1.5, True, "3"):
        info = {**json.loads(str(arrays["policy_json"])), "feature_hold": bad}
        with pytest.raises(LstmFileError, match="feature_hold"):
            LstmRuntime({**arrays, "policy_json": np.array(json.dumps(info))})
    plain = {k: v for k, v in arrays.items() if not k.startswith("feature_proj")}
    info = {**json.loads(str(arrays["policy_json"])), "encoder_features": 4}
    with pytest.raises(LstmFileError, match="without a feature projection"):
        LstmRuntime({**plain, "feature_scale": np.ones(4, np.float32), "feature_shift": np.zeros(4, np.float32),
                     "policy_json": np.array(json.dumps(info))})


def test_episode_plan_is_the_held_grasp_and_its_release():
    """The plan read-out's target: the joints at the first closing that held and at the reopening after it."""
    j = np.arange(20 * 12, dtype=np.float64).reshape(20, 12)
    g = np.zeros(20)
    g[3:5] = 1            # a miss: held 2 steps
    g[8:16] = 1           # the grasp that held, released at 16
    p = episode_plan(j, g)
    assert np.array_equal(p[:12], j[8]) and np.array_equal(p[12:], j[16])
    assert episode_plan(j, np.zeros(20)) is None
    g2 = np.zeros(20)
    g2[10:] = 1           # never released
    assert episode_plan(j, g2) is None


def test_plan_head_with_hold_trains_and_every_runtime_sees_the_training_sequence(rec_demos, tmp_path, capsys):
    """train lstm --plan-head --feature-hold K: the LSTM's features are a ridge read-out of the plan from
    the features held over K frames; the policy file carries the map and the hold, and every backend's
    loop feeds the LSTM the training sequence step for step (the hold's state included, reset between
    episodes); bad uses are one line, nothing written."""
    from pbdcae_gen.motion.plan_head import PLAN_OUTPUTS
    from pbdcae_gen.motion.train import load_sequences
    from pbdcae_gen.runtime.policy import Policy
    enc = tmp_path / "enc"
    train(TrainSettings(data=str(rec_demos), output=str(enc), variant="pb", preset="tiny", epochs=1, batch_size=8,
                        frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    assert main(["train", "lstm", "--encoder", str(enc), "--data", str(rec_demos), "-o", str(tmp_path / "lstm"),
                 "--epochs", "1", "--batch-size", "2", "--plan-head", "--feature-hold", "3", "--quiet"]) == 0
    run = open_lstm_run(str(tmp_path / "lstm"))
    proj = run.payload["encoder"]["projection"]
    assert proj["hold"] == 3 and run.payload["dims"]["features"] == PLAN_OUTPUTS and "plan head" in proj["source"]
    rt = LstmRuntime(run.host_arrays())
    assert rt.hold.k == 3 and rt.proj[0].shape == (PLAN_OUTPUTS, load_checkpoint(str(enc))[0].cfg.feature_size)
    _, _, split = load_sequences(str(enc), str(rec_demos), False, proj)
    name, seq = split["train"][0]
    assert np.array_equal(seq[3, :PLAN_OUTPUTS], seq[-1, :PLAN_OUTPUTS])     # held from step 3 on
    assert not np.array_equal(seq[0, :PLAN_OUTPUTS], seq[3, :PLAN_OUTPUTS])
    with DemoFile(str(rec_demos)) as d:
        frames, joints = d.frames(name, slice(0, 5)), d.joints[name][:5]
        grip = np.asarray(d.gripper[name]).reshape(-1)[:5]
    # --plan-teacher: the training episodes see their recorded plan, validation the read-out
    _, _, taught = load_sequences(str(enc), str(rec_demos), False, False, True, 0.1, 3, True)
    planned = 0
    with DemoFile(str(rec_demos)) as d:
        for n, x in taught["train"]:
            plan = episode_plan(d.joints[n], d.gripper[n])
            if plan is not None:
                planned += 1
                assert np.array_equal(x[:, :PLAN_OUTPUTS], np.broadcast_to(plan.astype(np.float32), (len(x), 24)))
    assert planned >= 2
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(taught["val"], split["val"]))
    # --feature-hold alone: the identity projection, held
    from golden.lstm import hold_rows
    from pbdcae_gen.motion.features import extract
    rec, _, alone = load_sequences(str(enc), str(rec_demos), False, False, False, 0.1, 3)
    raw = extract(load_checkpoint(str(enc))[0], str(rec_demos), progress=False)
    n0, x0 = alone["train"][0]
    nfe = raw[n0].shape[1]
    assert rec["projection"]["hold"] == 3 and np.array_equal(np.asarray(rec["projection"]["weight"]), np.eye(nfe))
    assert np.allclose(x0[:, :nfe], hold_rows(raw[n0], 3), atol=1e-6)
    with pytest.raises(PbdcaeError, match="plan_teacher True: needs `plan_head`"):
        load_sequences(str(enc), str(rec_demos), False, False, False, 0.1, 3, True)
    for backend in ("golden", "cpu", "torch"):
        pol = Policy.from_run(str(tmp_path / "lstm"), backend)
        for episode in range(2):           # the second episode starts its hold afresh
            pol.reset()
            for t in range(5):
                pol.step(np.asarray(frames[t]), joints[t], float(grip[t]))
                assert np.allclose(pol.last_input, seq[t], atol=1e-4), (backend, episode, t)
    capsys.readouterr()
    base = ["train", "lstm", "--encoder", str(enc), "--data", str(rec_demos), "--epochs", "1", "--quiet"]
    for extra, word in ((["--plan-head", "--feature-head"], "one projection"),
                        (["--plan-head", "--plan-ridge", "-1"], "plan-ridge"),
                        (["--feature-hold", "-2"], "feature-hold")):
        out = tmp_path / f"bad{len(extra)}{extra[-1]}"
        try:
            code = main(base + ["-o", str(out)] + extra)
        except SystemExit as exc:           # argparse's own range checks exit from the parser
            code = exc.code
        assert code == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
