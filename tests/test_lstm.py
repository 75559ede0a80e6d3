"""LSTM motion generator: numpy runtime vs torch, the paper's losses by hand, feature
extraction checks, policy runtime and its bad input, the tiny path end to end."""
from __future__ import annotations

import json
import math
import os
import shutil

import numpy as np
import pytest
import torch

from golden.lstm import LstmFileError, LstmRuntime
from pbdcae_gen.motion import features as features_mod
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.motion.losses import paper_losses
from pbdcae_gen.lstm.model import MotionLSTM, Normalizer
from pbdcae_gen.runtime.cpu_encoder import available_paths
from pbdcae_gen.lstm.export import policy_arrays
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.vision.train import TrainSettings, train
from pbdcae_gen.motion.train import LstmSettings, train_lstm


def _runtime_for(model, norm, nf):
    enc = {"affine_scale": np.ones(nf, np.float32), "affine_shift": np.zeros(nf, np.float32), "height": 23,
           "width": 21, "hash": "x", "variant": "pb"}
    dims = {"features": nf, "joints": 12, "gripper": 1, "hidden": model.hidden, "layers": model.layers}
    return LstmRuntime(policy_arrays(model, norm, enc, dims))


def test_numpy_lstm_matches_torch_on_random_weights():
    torch.manual_seed(0)
    nf = 9
    model = MotionLSTM(nf + 13, 100, 2)
    with torch.no_grad():
        for p in model.parameters():
            p.uniform_(-0.3, 0.3)
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=nf + 13).astype(np.float32), rng.uniform(0.5, 2, nf + 13).astype(np.float32))
    rt = _runtime_for(model, norm, nf)
    xs = rng.normal(size=(60, nf + 13)).astype(np.float32) * 3
    state = model.zero_state(1)
    worst = 0.0
    for x in xs:
        with torch.no_grad():
            z, state = model.step(torch.from_numpy(norm.encode(x))[None], state)
        expect = norm.decode(z[0].numpy())
        worst = max(worst, float(np.max(np.abs(rt.step(x) - expect) / np.maximum(1, np.abs(expect)))))
    assert worst < 1e-5
    rt.reset()
    assert np.allclose(rt.step(xs[0]), norm.decode(model.step(torch.from_numpy(norm.encode(xs[0]))[None],
                                                              model.zero_state(1))[0][0].detach().numpy()), atol=1e-5)


def _sig(v):
    return 1 / (1 + math.exp(-v))


def test_paper_losses_against_a_hand_computed_case():
    """One input, one unit, one layer, three steps, computed with scalar formulas."""
    model = MotionLSTM(1, 1, 1)
    wi, wh, bi, bh = [0.5, -0.3, 0.8, 0.2], [0.1, 0.4, -0.6, 0.3], [0.05, 0.1, -0.1, 0.0], [0.0, 0.2, 0.1, -0.05]
    fw, fb = 1.5, -0.2
    with torch.no_grad():
        model.lstms[0].weight_ih_l0.copy_(torch.tensor(wi)[:, None])
        model.lstms[0].weight_hh_l0.copy_(torch.tensor(wh)[:, None])
        model.lstms[0].bias_ih_l0.copy_(torch.tensor(bi))
        model.lstms[0].bias_hh_l0.copy_(torch.tensor(bh))
        model.fc.weight.fill_(fw)
        model.fc.bias.fill_(fb)

    def cell(x, h, c):
        g = [wi[k] * x + bi[k] + wh[k] * h + bh[k] for k in range(4)]
        i, f, gg, o = _sig(g[0]), _sig(g[1]), math.tanh(g[2]), _sig(g[3])
        c = f * c + i * gg
        h = o * math.tanh(c)
        return fw * h + fb, h, c

    xs = [0.7, -0.4, 1.1]
    hs, cs, single = 0.0, 0.0, []
    hm, cm, ym, multi, state = 0.0, 0.0, xs[0], [], []
    for k in range(2):
        ys, hs, cs = cell(xs[k], hs, cs)
        ym, hm, cm = cell(ym, hm, cm)
        single.append((xs[k + 1] - ys) ** 2)
        multi.append((xs[k + 1] - ym) ** 2)
        state.append((hs - hm) ** 2)
    ls, lm, lh = sum(single) / 2, sum(multi) / 2, sum(state) / 2
    x = torch.tensor(xs)[None, :, None]
    got = paper_losses(model, x, torch.ones(1, 3), (0.1, 1.0, 0.1))
    assert got.single.item() == pytest.approx(ls, rel=1e-5)
    assert got.multi.item() == pytest.approx(lm, rel=1e-5)
    assert got.state.item() == pytest.approx(lh, rel=1e-5)
    assert got.total.item() == pytest.approx(0.1 * lm + 1.0 * ls + 0.1 * lh, rel=1e-5)
    assert lh > 0 and lm != ls                     # the case exercises all three terms
    # masking: a padded fourth step changes nothing
    xp = torch.tensor([*xs, 5.0])[None, :, None]
    pad = paper_losses(model, xp, torch.tensor([[1.0, 1, 1, 0]]), (0.1, 1.0, 0.1))
    assert pad.total.item() == pytest.approx(got.total.item(), rel=1e-6)


# ------------------------------------------------------------ trained tiny runs
@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("lstm")
    data = root / "demos.h5"
    synthesize(str(data), 6, seed=4, height=23, width=21, length=60, progress=False)
    for v in ("pb", "fp"):
        train(TrainSettings(data=str(data), output=str(root / v), variant=v, preset="tiny", epochs=1,
                            batch_size=16, device="cpu", progress=False, val_frames=32))
    return root, data


def test_features_are_the_golden_integers_and_a_mismatch_is_refused(tiny_runs, monkeypatch):
    from golden import features, run_encoder
    from pbdcae_gen.vision.checkpoint import load_checkpoint
    from pbdcae_gen.data.demofile import DemoFile
    from pbdcae_gen.vision.export import model_to_bundle
    root, data = tiny_runs
    model, _ = load_checkpoint(str(root / "pb"))
    feats = features_mod.extract(model, str(data), progress=False, cache=False)
    bundle = model_to_bundle(model)
    with DemoFile(str(data)) as d:
        frames = d.frames("ep0001", slice(0, 5))
    for k in range(5):
        assert np.array_equal(feats["ep0001"][k], features(bundle, run_encoder(bundle, frames[k])["fc2"]))
    def off_by_one(b, f):                # the golden reference the extraction checks against, made wrong
        out = run_encoder(b, f)
        out["fc2"] = out["fc2"] + 1
        return out
    monkeypatch.setattr(features_mod, "run_encoder", off_by_one)
    with pytest.raises(PbdcaeError, match="(cpu|torch) and golden feature integers differ"):
        features_mod.extract(model, str(data), progress=False, cache=False)


def _lstm_settings(root, data, enc, out, **kw):
    base = dict(encoder=str(root / enc), data=str(data), output=str(root / out), epochs=4, batch_size=2,
                device="cpu", progress=False, val_every=2, seed=1)
    base.update(kw)
    return LstmSettings(**base)


def test_lstm_resume_gives_the_uninterrupted_weights(tiny_runs):
    """Also covers the chrono init (seeded) and the cosine schedule (a function of the step)."""
    root, data = tiny_runs
    cos = dict(lr_schedule="cosine", lr_min=1e-5)
    train_lstm(_lstm_settings(root, data, "pb", "whole", **cos))
    assert train_lstm(_lstm_settings(root, data, "pb", "cut", **cos), stop_after_steps=5) == {"stopped_at_step": 5}
    train_lstm(_lstm_settings(root, data, "pb", "cut", resume=True, **cos))
    with pytest.raises(PbdcaeError, match="epochs"):      # a cosine run's length is part of its schedule
        train_lstm(_lstm_settings(root, data, "pb", "cut", resume=True, epochs=6, **cos))
    a = torch.load(root / "whole" / "lstm.pt", weights_only=True)["state_dict"]
    b = torch.load(root / "cut" / "lstm.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_lstm_resume_with_a_chunk_head_gives_the_uninterrupted_weights(tiny_runs):
    """--chunk: the auxiliary head's weights travel in train_state, so --resume continues it."""
    root, data = tiny_runs
    train_lstm(_lstm_settings(root, data, "pb", "chunk-whole", chunk=3, chunk_weight=0.5))
    train_lstm(_lstm_settings(root, data, "pb", "chunk-cut", chunk=3, chunk_weight=0.5), stop_after_steps=3)
    train_lstm(_lstm_settings(root, data, "pb", "chunk-cut", chunk=3, chunk_weight=0.5, resume=True))
    whole = torch.load(root / "chunk-whole" / "lstm.pt", weights_only=True)
    cut = torch.load(root / "chunk-cut" / "lstm.pt", weights_only=True)
    assert all(torch.equal(whole["state_dict"][k], cut["state_dict"][k]) for k in whole["state_dict"])
    heads = whole["train_state"]["chunk_head"], cut["train_state"]["chunk_head"]
    assert all(torch.equal(heads[0][k], heads[1][k]) for k in heads[0])
    train_lstm(_lstm_settings(root, data, "pb", "chunk-none", epochs=1))      # no --chunk: no head saved
    assert "chunk_head" not in torch.load(root / "chunk-none" / "lstm.pt", weights_only=True)["train_state"]
    with pytest.raises(PbdcaeError, match="chunk"):       # the head is part of the run's settings
        train_lstm(_lstm_settings(root, data, "pb", "chunk-cut", chunk=5, epochs=6, resume=True))


def test_tiny_policy_path_end_to_end(tiny_runs, capsys):
    root, data = tiny_runs
    for v in ("pb", "fp"):
        assert main(["train", "lstm", "--encoder", str(root / v), "--data", str(data), "-o", str(root / f"{v}-lstm"),
                     "--epochs", "6", "--batch-size", "4", "--device", "cpu", "--quiet"]) == 0
    assert main(["eval", "lstm", str(root / "fp-lstm"), str(root / "pb-lstm"), "--data", str(data),
                 "-o", str(root / "eval"), "--quiet"]) == 0
    res = json.loads((root / "eval" / "lstm.json").read_text())
    assert list(res["models"]) == ["fp", "pb"] and all(m["joint_rmse_deg"] > 0 for m in res["models"].values())
    b = res["baselines_joint_rmse_deg"]
    assert set(b) == {"mean_posture", "mean_trajectory", "scene_floor_estimate"} and b["scene_floor_estimate"] > 0
    assert (root / "eval" / "joints.png").is_file()
    outs = {}
    for backend in ("torch", "golden", "cpu", "csim"):
        capsys.readouterr()
        assert main(["run", "--policy", str(root / "pb-lstm"), "--backend", backend, "--data", str(data),
                     "--episode", "2"]) == 0
        first = capsys.readouterr().out.splitlines()[0]
        assert (f"backend cpu, path {available_paths()[0]})" in first) == (backend == "cpu"), first
        outs[backend] = first.split(": ", 1)[1]
    assert outs["torch"] == outs["golden"] == outs["cpu"] == outs["csim"]   # same integers, same joints
    assert main(["run", "--policy", str(root / "pb-lstm"), "--backend", "cpu", "--isa", "portable",
                 "--data", str(data), "--episode", "2"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "path portable)" in first and first.split(": ", 1)[1] == outs["cpu"]
    lacking = "neon" if "neon" not in available_paths() else "avx2"
    assert main(["run", "--policy", str(root / "pb-lstm"), "--backend", "cpu", "--isa", lacking,
                 "--data", str(data)]) == 2
    assert f"--isa {lacking}: this CPU lacks" in capsys.readouterr().err
    assert main(["run", "--policy", str(root / "fp-lstm"), "--backend", "golden", "--data", str(data)]) == 2
    assert "float, it has no hardware path" in capsys.readouterr().err
    # one deployable folder: HLS project + host/ policy files; the policy runs from it
    assert main(["export", str(root / "pb-lstm"), "-o", str(root / "deploy"), "--vectors", "1"]) == 0
    assert (root / "deploy" / "host" / "lstm.npz").is_file()
    capsys.readouterr()
    for backend in ("golden", "cpu"):
        assert main(["run", "--policy", str(root / "deploy"), "--backend", backend, "--data", str(data),
                     "--episode", "2"]) == 0
        assert capsys.readouterr().out.splitlines()[0].split(": ", 1)[1] == outs["golden"]
    assert main(["rollout", "--policy", str(root / "pb-lstm"), "--episodes", "2", "--steps", "30",
                 "-o", str(root / "roll"), "--quiet"]) == 0
    roll = json.loads((root / "roll" / "rollouts.json").read_text())
    assert roll["episodes"] == 2 and len(roll["results"]) == 2 and 0.0 <= roll["success_rate"] <= 1.0
    assert (root / "roll" / "rollout_00.png").is_file() and roll["gripper_rule"] == "raw"
    assert main(["rollout", "--policy", str(root / "pb-lstm"), "--episodes", "1", "--steps", "10",
                 "-o", str(root / "roll-h"), "--quiet", "--gripper-rule", "hysteresis"]) == 0
    assert json.loads((root / "roll-h" / "rollouts.json").read_text())["gripper_rule"] == "hysteresis"
    assert main(["rollout", "--policy", str(root / "pb-lstm"), "--episodes", "1", "--steps", "10",
                 "-o", str(root / "roll-t"), "--quiet", "--gripper-rule", "threshold"]) == 0
    assert json.loads((root / "roll-t" / "rollouts.json").read_text())["gripper_rule"] == "threshold"


def test_policy_bad_input(tiny_runs, capsys):
    root, data = tiny_runs
    if not (root / "pb-lstm").exists():
        train_lstm(_lstm_settings(root, data, "pb", "pb-lstm", epochs=1))
    pol = Policy.from_run(str(root / "pb-lstm"), backend="golden")
    j = np.zeros(12, np.float32)
    with pytest.raises(PbdcaeError, match="frame dtype float32, expected uint8"):
        pol.step(np.zeros((30, 40, 3), np.float32), j, 0.0)
    with pytest.raises(PbdcaeError, match=r"frame shape \(30, 40, 4\)"):
        pol.step(np.zeros((30, 40, 4), np.uint8), j, 0.0)
    bad = j.copy()
    bad[3] = np.nan
    with pytest.raises(PbdcaeError, match="NaN/inf reading for r_wrist_roll"):
        pol.step(np.zeros((30, 40, 3), np.uint8), bad, 0.0)
    joints, grip = pol.step(np.zeros((300, 400, 3), np.uint8), j, 0.0)     # any frame size
    assert joints.shape == (12,) and np.isfinite(grip)
    # the encoder retrained after the LSTM: refused
    lstm_copy = root / "pb-lstm-copy"
    shutil.copytree(root / "pb-lstm", lstm_copy)
    payload = torch.load(lstm_copy / "lstm.pt", weights_only=True)
    payload["encoder"]["affine_shift"] = payload["encoder"]["affine_shift"] + 1
    torch.save(payload, lstm_copy / "lstm.pt")
    assert main(["run", "--policy", str(lstm_copy), "--data", str(data)]) == 2
    assert "host affine (feature normalization) differs" in capsys.readouterr().err
    # a policy folder with a file missing
    assert main(["export", str(root / "pb-lstm"), "-o", str(root / "dep2"), "--vectors", "1"]) == 0
    os.unlink(root / "dep2" / "host" / "lstm.npz")
    assert main(["run", "--policy", str(root / "dep2"), "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert "host/lstm.npz missing" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(LstmFileError, match="field 'fc_w' missing"):
        LstmRuntime({"norm_mean": np.zeros(3), "norm_std": np.ones(3)})


def test_eval_baselines_against_a_hand_computed_case(tmp_path):
    """Train: joints 0 for 3 steps and 2 for 5 steps (held at 2 after it ends).  Val: 4 steps of 1.
    Mean posture = (0*3 + 2*5)/8 = 1.25 -> RMSE 0.25; mean trajectory steps 2..4 = (0+2)/2 = 1 -> RMSE 0."""
    from pbdcae_gen.data.demofile import DemoWriter
    from pbdcae_gen.motion.evaluate import baselines
    path = tmp_path / "d.h5"
    with DemoWriter(str(path), 4, 4) as w:
        for name, value, n, split in (("a", 0.0, 3, "train"), ("b", 2.0, 5, "train"), ("c", 1.0, 4, "val")):
            w.add_episode(name, np.zeros((n, 4, 4, 3), np.uint8), np.full((n, 12), value), np.zeros(n),
                          rate_hz=10, source="test", robot="test", split=split)
    b = baselines(str(path))
    assert b["mean_posture"] == pytest.approx(0.25) and b["mean_trajectory"] == pytest.approx(0.0)


def test_scene_floor_regenerates_synthetic_scenes_and_refuses_others(tmp_path):
    """The floor is computed only where the seed reproduces the recorded joints exactly (same
    seed and script length); eval reports the per-scene figure of its one validation episode."""
    import h5py
    from pbdcae_gen.motion.evaluate import baselines
    from pbdcae_gen.synth.floor import reproduces, scene_floor_sq
    from pbdcae_gen.data.synthesize import synthesize
    path = tmp_path / "s.h5"
    synthesize(str(path), 3, seed=4, height=16, width=16, length=60, progress=False)
    with h5py.File(path, "r") as f:
        g = f["episodes"]["ep0002"]
        seed, joints = int(g.attrs["seed"]), g["joints"][()]
        assert int(g.attrs["script_length"]) == 60
    assert reproduces(seed, 60, joints)
    assert not reproduces(seed, 440, joints)
    sq, count = scene_floor_sq(seed, 60, realizations=6)
    assert count > 0 and 0.1 < np.sqrt(sq / count) < 30
    b = baselines(str(path), floor_realizations=6)
    assert b["scene_floor_estimate"] == pytest.approx(np.sqrt(sq / count), abs=1e-4)   # one val episode
    with h5py.File(path, "r+") as f:
        f["episodes"]["ep0002"]["joints"][5, 0] += 0.5
    assert "scene_floor_estimate" not in baselines(str(path), floor_realizations=6)
    # a --hand-start home file: regenerated with its own hand start, and its floor reported
    home = tmp_path / "home.h5"
    synthesize(str(home), 3, seed=4, height=16, width=16, length=60, progress=False, hand_start="home")
    with h5py.File(home, "r") as f:
        joints = f["episodes"]["ep0002"]["joints"][()]
    assert reproduces(seed, 60, joints, "home") and not reproduces(seed, 60, joints)
    sq, count = scene_floor_sq(seed, 60, realizations=6, hand_start="home")
    assert baselines(str(home), floor_realizations=6)["scene_floor_estimate"] == pytest.approx(np.sqrt(sq / count),
                                                                                               abs=1e-4)


def test_chrono_init_and_pooled_joint_normalization():
    from pbdcae_gen.lstm.model import chrono_init_
    torch.manual_seed(0)
    m = MotionLSTM(5, 7, 2)
    chrono_init_(m, 100)
    for lstm in m.lstms:
        b = (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach()
        f, i = b[7:14], b[:7]
        assert torch.all(f >= 0) and torch.all(f <= np.log(99) + 1e-6) and float(f.std()) > 0.1
        assert torch.equal(i, -f)
    with pytest.raises(ValueError, match="t_max >= 3"):
        chrono_init_(m, 2)
    rng = np.random.default_rng(0)
    seqs = [rng.normal(size=(20, 5)) * [1, 2, 10, 0.1, 3] for _ in range(3)]
    n = Normalizer.fit(seqs, (slice(1, 4),))
    allx = np.concatenate(seqs)
    assert np.allclose(n.std[1:4], np.sqrt(np.mean(allx[:, 1:4].std(0) ** 2)), rtol=1e-5)
    assert np.allclose(n.std[[0, 4]], allx[:, [0, 4]].std(0), rtol=1e-5)
    assert np.allclose(n.mean, allx.mean(0), rtol=1e-5, atol=1e-6)


def test_policy_joint_step_limit(tiny_runs):
    root, data = tiny_runs
    if not (root / "pb-lstm").exists():
        train_lstm(_lstm_settings(root, data, "pb", "pb-lstm", epochs=1))
    pol = Policy.from_run(str(root / "pb-lstm"), backend="golden")
    frame = np.full((30, 40, 3), 90, np.uint8)
    j = np.linspace(-40, 40, 12).astype(np.float32)
    free = [pol.step(frame, j, 0.0)[0] for _ in range(3)]
    pol.reset()
    pol.max_joint_step_deg = 0.5
    limited = [pol.step(frame, j, 0.0)[0] for _ in range(3)]
    for f, l in zip(free, limited):     # the limit clips the command; the LSTM's state is not touched by it
        assert np.all(np.abs(l - j) <= 0.5 + 1e-5)
        assert np.allclose(l, j + np.clip(f - j, -0.5, 0.5), atol=1e-5)
    assert np.max(np.abs(free[0] - j)) > 0.5        # else the test would not exercise the limit


# ------------------------------------------------------------------ train ensemble (lstm/ensemble.py)
def test_a_merged_lstm_predicts_the_members_mean_in_torch_and_golden():
    """The block-diagonal merge is exact: its closed loop, step by step from the zero state, gives
    the mean of the members' predictions (each on the same inputs, keeping its own state), in
    torch and in golden/lstm.py (what the board runs); with the residual head too."""
    from pbdcae_gen.lstm.ensemble import merge
    rng = np.random.default_rng(5)
    seqs = [rng.normal(size=(12, 9)).astype(np.float32) for _ in range(3)]
    for residual in (None, slice(4, 8)):
        norm = Normalizer.fit(seqs, residual=residual)
        members = []
        for seed in range(3):
            torch.manual_seed(seed)
            members.append(MotionLSTM(9, 7, 2).set_head(norm).eval())
        big = merge(members).set_head(norm)
        assert big.hidden == 21 and big.layers == 2
        x = torch.from_numpy(norm.encode(seqs[0]))
        with torch.no_grad():
            mean = torch.stack([m.sequence(x[None])[0][0] for m in members]).mean(0)
            assert torch.allclose(big.sequence(x[None])[0][0], mean, atol=1e-5)
            st, sts = big.zero_state(1), [m.zero_state(1) for m in members]
            for t in range(len(x)):
                y, st = big.step(x[t:t + 1], st)
                outs = []
                for k, m in enumerate(members):
                    yk, sts[k] = m.step(x[t:t + 1], sts[k])
                    outs.append(yk)
                assert torch.allclose(y, torch.stack(outs).mean(0), atol=1e-5), t
        enc = {"affine_scale": np.ones(5), "affine_shift": np.zeros(5), "height": 8, "width": 8, "hash": "h",
               "variant": "pb"}
        dims = {"features": 5, "joints": 3, "gripper": 1, "hidden": 21, "layers": 2}
        rt = LstmRuntime(policy_arrays(big, norm, enc, dims))
        rt.reset()
        with torch.no_grad():
            st = big.zero_state(1)
            for t in range(len(x)):
                y, st = big.step(x[t:t + 1], st)
                raw = rt.step(norm.decode(x[t].numpy()))       # physical units, the head applied
                assert np.allclose(raw, norm.decode(y[0].numpy()), atol=1e-4), t


def test_train_ensemble_end_to_end_and_its_refusals(tiny_runs, capsys):
    root, data = tiny_runs
    for seed in (1, 2):
        train_lstm(_lstm_settings(root, data, "pb", f"ens-m{seed}", epochs=2, seed=seed))
    train_lstm(_lstm_settings(root, data, "fp", "ens-fp", epochs=1))
    train_lstm(_lstm_settings(root, data, "pb", "ens-first", epochs=1, feature_norm="first"))
    shutil.copytree(root / "ens-m1", root / "ens-copy")          # the same LSTM under another name
    out = root / "ens"
    argv = ["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m2"), "-o", str(out)]
    assert main(argv) == 0
    Policy.from_run(str(out), "golden")                   # a policy like any LSTM run
    payload = torch.load(out / "lstm.pt", weights_only=True)
    assert payload["dims"]["hidden"] == 200 and len(payload["meta"]["members"]) == 2
    assert "train_state" not in payload
    capsys.readouterr()
    for bad, word in ((["train", "ensemble", str(root / "ens-m1"), "-o", str(root / "e1")], "members 1"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-fp"), "-o", str(root / "e2")],
                       "another encoder"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-first"), "-o", str(root / "e3")],
                       "normalization differs"),
                      (argv, "already exists"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m1"), "-o", str(root / "e4")],
                       "is named twice"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-copy"), "-o", str(root / "e5")],
                       "holds the same weights as"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m2"), "-o", str(root / "e6"),
                        "--select", "5"], "--select 5: choosing among 2 runs keeps them all"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m2"), "-o", str(root / "e7"),
                        "--steps", "9"], "--steps 9: used only with --select K")):
        assert main(bad) == 2, bad
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err
    assert not any((root / e).exists() for e in ("e1", "e2", "e3", "e4", "e5", "e6", "e7"))
    assert main(argv + ["--force"]) == 0


def test_train_ensemble_select_keeps_the_members_that_fold_most_on_validation_scenes(tiny_runs, capsys,
                                                                                     monkeypatch):
    """--select K: each run rolled out on the validation scenes (rollout seed --select-seed), the K
    best merged (ties: the earlier run), selection.json beside lstm.pt; refusals are one line."""
    from pbdcae_gen.motion import select as select_mod
    root, data = tiny_runs
    runs = []
    for seed in (1, 2, 3):
        train_lstm(_lstm_settings(root, data, "pb", f"sel-m{seed}", epochs=1, seed=seed))
        runs.append(str(root / f"sel-m{seed}"))
    out = root / "sel"
    argv = ["train", "ensemble", *runs, "-o", str(out), "--select", "2", "--select-episodes", "2", "--steps", "6",
            "--select-seed", "7", "--backend", "golden", "--quiet"]
    assert main(argv) == 0                             # real rollouts: the tiny runs fold nothing, so a tie
    sel = json.loads((out / "selection.json").read_text())
    assert [c["successes"] for c in sel["candidates"]] == [0, 0, 0] and sel["seed"] == 7
    assert sel["members"] == [os.path.abspath(r) for r in runs[:2]]
    assert [m["run"] for m in torch.load(out / "lstm.pt", weights_only=True)["meta"]["members"]] == sel["members"]
    seen = []

    def scripted(pol, episodes, seed, steps, *a, **k):       # validation successes 1, 3, 2 for the three runs
        seen.append(seed)
        return {"successes": [1, 3, 2][len(seen) - 1]}
    monkeypatch.setattr(select_mod, "rollout", scripted)
    assert main(argv + ["--force"]) == 0 and seen == [7, 7, 7]
    sel = json.loads((out / "selection.json").read_text())
    assert sel["members"] == [os.path.abspath(r) for r in runs[1:]]        # 3 and 2 kept, in the runs' order
    capsys.readouterr()
    for bad, word in ((argv[:-9] + ["--select", "3", "--force"], "select 3: expected 2 to 2"),
                      ([*argv[:2], runs[0], runs[0], runs[1], "-o", str(root / "e4"), "--select", "2"], "named twice"),
                      (argv, "already exists"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m1"), "-o", str(root / "e4")],
                       "is named twice"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-copy"), "-o", str(root / "e5")],
                       "holds the same weights as"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m2"), "-o", str(root / "e6"),
                        "--select", "5"], "--select 5: choosing among 2 runs keeps them all"),
                      (["train", "ensemble", str(root / "ens-m1"), str(root / "ens-m2"), "-o", str(root / "e7"),
                        "--steps", "9"], "--steps 9: used only with --select K")):
        assert main(bad) == 2, bad
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err
    assert not (root / "e4").exists()
