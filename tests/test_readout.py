"""`train readout`: a --plan-teacher LSTM's weights do not depend on the encoder it was
trained beside, so a read-out fit again for another encoder (or the oracle's LSTM given an image encoder) is
what `train lstm` on that encoder gives; the pack it writes runs in the closed loop; bad input is one line."""
from __future__ import annotations

import json

import numpy as np
import pytest

from golden import read_bundle
from golden.lstm import LstmRuntime
from pbdcae_gen.artefacts import FLOAT_PACK, identify, open_encoder, open_lstm_run
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.motion.features import extract, extract_bundle
from pbdcae_gen.motion.readout import refit_readout
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.vision.motion_head import episode_plan
from pbdcae_gen.vision.train import TrainSettings, train

LSTM = ["--epochs", "2", "--batch-size", "2", "--lr", "2e-3", "--feature-norm", "first", "--event-weight", "4",
        "--plan-head", "--feature-hold", "1", "--plan-teacher", "--teacher-misses", "--seed", "3", "--quiet"]
MOTION = [k for k in ("norm_mean", "norm_std", "fc_w", "fc_b")] + [f"{w}_{l}" for l in (0, 1)
                                                                   for w in ("w_ih", "w_hh", "b_ih", "b_hh")]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Recordings in which every training episode has a grasp and a release (so the teacher replaces the
    read-out in all of them), two tiny PB encoders of different seeds, and one plan-teacher LSTM on each."""
    root = tmp_path_factory.mktemp("readout")
    data = root / "rec.h5"
    synthesize(str(data), 6, seed=2, height=23, width=21, length=90, progress=False, recovery_rate=0.5)
    with DemoFile(str(data)) as d:
        assert all(episode_plan(d.joints[n], d.gripper[n]) is not None for n in d.names("train"))
    encs, runs = [], []
    for seed in (0, 1):
        enc = root / f"enc{seed}"
        train(TrainSettings(data=str(data), output=str(enc), variant="pb", preset="tiny", epochs=1, batch_size=8,
                            frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1, seed=seed))
        run = root / f"lstm{seed}"
        assert main(["train", "lstm", "--encoder", str(enc), "--data", str(data), "-o", str(run)] + LSTM) == 0
        encs.append(enc)
        runs.append(run)
    oracle_run = root / "oracle"
    assert main(["train", "lstm", "--encoder", "oracle", "--data", str(data), "-o", str(oracle_run)] + LSTM) == 0
    return {"root": root, "data": data, "encs": encs, "runs": runs, "oracle": oracle_run}


def _host(path):
    return open_lstm_run(str(path)).host_arrays()


def _pack(path):
    with np.load(path / "host" / "lstm.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_the_plan_teacher_lstm_does_not_depend_on_the_encoder(setup):
    """The premise: the same seed beside two encoders and the oracle gives the same LSTM, bit for bit, with
    different read-outs."""
    a, b, o = (_host(r) for r in (*setup["runs"], setup["oracle"]))
    for k in MOTION:
        assert np.array_equal(a[k], b[k]) and np.array_equal(a[k], o[k]), k
    assert not np.allclose(a["feature_proj_w"], b["feature_proj_w"])
    assert o["feature_proj_w"].shape[1] == 7 and a["feature_proj_w"].shape[1] == b["feature_proj_w"].shape[1]


def test_a_refit_read_out_is_what_train_lstm_on_that_encoder_gives(setup, capsys):
    """train readout --policy (encoder A's run, or the oracle's) --encoder B: B's run's host arrays, the
    projection to float rounding, the LSTM exactly; the pack holds B's bundle and runs on the cpu backend."""
    want = _host(setup["runs"][1])
    for i, src in enumerate((setup["runs"][0], setup["oracle"])):
        out = setup["root"] / f"pack{i}"
        assert main(["train", "readout", "--policy", str(src), "--encoder", str(setup["encs"][1]), "--data",
                     str(setup["data"]), "-o", str(out), "--quiet"]) == 0
        assert "its LSTM unchanged" in capsys.readouterr().out
        got = _pack(out)
        for k in MOTION:
            assert np.array_equal(got[k], want[k]), (src, k)
        for k in ("feature_proj_w", "feature_proj_b", "feature_scale", "feature_shift"):
            assert np.allclose(got[k], want[k], atol=1e-5), (src, k)
        bundle, _ = open_encoder(str(setup["encs"][1]))
        assert read_bundle(str(out / "bundle.pbb")).digest() == bundle.digest()
        rec = json.load(open(out / "readout.json"))
        assert rec["motion_model_taught_on_recorded_plans"] == "yes" and rec["fit"]["train"]["episodes"] >= 4
        assert rec["train_episodes_without_plan"] == 0
        for part in ("grasp", "release"):           # the per-joint errors make up the part's RMS
            per = np.array(list(rec["fit"]["train"]["joint_rms"][part].values()))
            assert len(per) == 12 and np.isclose(np.sqrt(np.mean(per ** 2)), rec["fit"]["train"][f"{part}_rms"],
                                                     atol=2e-3)
        info = LstmRuntime.load(str(out / "host" / "lstm.npz")).info
        assert info["encoder_hash"] == bundle.digest() and "refit by `train readout`" in info["projection_source"]
    assert main(["rollout", "--policy", str(setup["root"] / "pack0"), "--backend", "cpu", "--episodes", "1",
                 "--steps", "5", "-o", str(setup["root"] / "roll"), "--quiet"]) == 0


def test_a_float_encoders_lstm_is_the_same_and_takes_a_binary_read_out(setup, tmp_path, capsys):
    """An FP encoder's plan-teacher LSTM is the binary encoders' too; refit with --encoder B it is B's policy;
    without --encoder it is refused (a float encoder has no bundle to read out)."""
    enc = tmp_path / "fp"
    train(TrainSettings(data=str(setup["data"]), output=str(enc), variant="fp", preset="tiny", epochs=1, batch_size=8,
                        frames_per_epoch=32, val_frames=8, device="cpu", progress=False, threads=1))
    run = tmp_path / "fp-lstm"
    assert main(["train", "lstm", "--encoder", str(enc), "--data", str(setup["data"]), "-o", str(run)] + LSTM) == 0
    fp, want = _host(run), _host(setup["runs"][1])
    assert all(np.array_equal(fp[k], want[k]) for k in MOTION)
    refit_readout(str(run), str(setup["data"]), str(tmp_path / "pack"), encoder=str(setup["encs"][1]), progress=False)
    got = _pack(tmp_path / "pack")
    assert all(np.array_equal(got[k], want[k]) for k in MOTION)
    assert np.allclose(got["feature_proj_w"], want["feature_proj_w"], atol=1e-5)
    capsys.readouterr()
    assert main(["train", "readout", "--policy", str(run), "--data", str(setup["data"]), "-o", str(tmp_path / "no"),
                 "--quiet"]) == 2
    assert "has no binary encoder" in capsys.readouterr().err and not (tmp_path / "no").exists()
    # the other way round: a binary encoder's LSTM given the float encoder's read-out is the fp run, as a
    # float pack (encoder.pt + host/) that runs on torch only and has no hardware path
    fpack = tmp_path / "fpack"
    assert main(["train", "readout", "--policy", str(setup["runs"][0]), "--encoder", str(enc), "--data",
                 str(setup["data"]), "-o", str(fpack), "--quiet"]) == 0
    assert identify(str(fpack)) == FLOAT_PACK and not (fpack / "bundle.pbb").exists()
    got = _pack(fpack)
    for k in MOTION:
        assert np.array_equal(got[k], fp[k]), k
    for k in ("feature_proj_w", "feature_proj_b", "feature_scale", "feature_shift"):
        assert np.allclose(got[k], fp[k], atol=1e-5), k
    assert json.load(open(fpack / "readout.json"))["encoder_variant"] == "fp"
    a, b = Policy.from_project(str(fpack), backend="torch"), Policy.from_run(str(run), backend="torch")
    with DemoFile(str(setup["data"])) as d:
        n = d.names("val")[0]
        for t in range(6):       # the same policy step for step, to the projection's float rounding
            j, g = d.joints[n][t], float(np.ravel(d.gripper[n][t])[0])
            (ja, ga), (jb, gb) = a.step(d.frames(n, t), j, g), b.step(d.frames(n, t), j, g)
            assert np.allclose(ja, jb, atol=1e-3) and abs(ga - gb) < 1e-4, t
    assert main(["rollout", "--policy", str(fpack), "--backend", "torch", "--episodes", "1", "--steps", "5",
                 "-o", str(tmp_path / "froll"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["rollout", "--policy", str(fpack), "--backend", "cpu", "--episodes", "1", "--steps", "5",
                 "-o", str(tmp_path / "no"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "float policy pack" in err and "backend torch only" in err and len(err.strip().splitlines()) == 1
    assert main(["eval", "lstm", str(run), str(fpack), "--data", str(setup["data"]), "-o", str(tmp_path / "ev"),
                 "--quiet"]) == 0              # the open-loop test of the pack is its run's
    ev = list(json.load(open(tmp_path / "ev" / "lstm.json"))["models"].values())
    assert abs(ev[0]["joint_rmse_deg"] - ev[1]["joint_rmse_deg"]) < 1e-2
    capsys.readouterr()
    assert main(["export", str(fpack), "-o", str(tmp_path / "nohls")]) == 2
    err = capsys.readouterr().err
    assert "no binary encoder" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "nohls").exists()
    (fpack / "encoder.pt").write_bytes(open(setup["encs"][0] / "model.pt", "rb").read())     # another encoder
    assert main(["rollout", "--policy", str(fpack), "--backend", "torch", "--episodes", "1", "--steps", "5",
                 "-o", str(tmp_path / "no"), "--quiet"]) == 2
    assert "encoder_hash" in capsys.readouterr().err


def test_the_hold_is_the_read_outs_to_choose(setup, tmp_path):
    """--feature-hold K on the refit is train lstm --feature-hold K on that encoder: the plan-teacher LSTM never
    saw the hold in training.  The pack's runtime holds K frames."""
    run = tmp_path / "hold2"
    args = [a if a != "1" else "2" for a in LSTM]        # --feature-hold 2 (the only "1" in LSTM)
    assert main(["train", "lstm", "--encoder", str(setup["encs"][1]), "--data", str(setup["data"]), "-o", str(run)]
                + args) == 0
    rec = refit_readout(str(setup["runs"][0]), str(setup["data"]), str(tmp_path / "pack"),
                        encoder=str(setup["encs"][1]), hold=2, progress=False)
    want, got = _host(run), _pack(tmp_path / "pack")
    for k in MOTION:
        assert np.array_equal(got[k], want[k]), k
    assert np.allclose(got["feature_proj_w"], want["feature_proj_w"], atol=1e-5)
    assert not np.allclose(got["feature_proj_w"], _host(setup["runs"][1])["feature_proj_w"], atol=1e-5)
    assert rec["feature_hold"] == 2 and LstmRuntime.load(str(tmp_path / "pack" / "host" / "lstm.npz")).hold.k == 2


def test_a_pack_refit_on_its_own_encoder_and_data_is_unchanged_and_on_other_data_differs(setup, tmp_path):
    """A policy pack (export --format policy) is a source too; its own encoder is the default.  Fit on the data
    it was trained on, the read-out is the pack's; on other recordings it is that file's fit."""
    pack = tmp_path / "pack"
    assert main(["export", str(setup["runs"][0]), "--format", "policy", "-o", str(pack)]) == 0
    refit_readout(str(pack), str(setup["data"]), str(tmp_path / "same"), progress=False)
    a, b = _pack(pack), _pack(tmp_path / "same")
    for k in MOTION + ["feature_scale", "feature_shift"]:
        assert np.array_equal(a[k], b[k]), k
    assert np.allclose(a["feature_proj_w"], b["feature_proj_w"], atol=1e-5)
    assert LstmRuntime.load(str(tmp_path / "same" / "host" / "lstm.npz")).info["encoder_hash"] == \
        LstmRuntime.load(str(pack / "host" / "lstm.npz")).info["encoder_hash"]
    other = tmp_path / "other.h5"
    synthesize(str(other), 5, seed=9, height=23, width=21, length=90, progress=False)
    rec = refit_readout(str(pack), str(other), str(tmp_path / "other"), ridge=0.5, progress=False)
    assert rec["ridge"] == 0.5 and rec["motion_model_taught_on_recorded_plans"] is None
    assert not np.allclose(_pack(tmp_path / "other")["feature_proj_w"], a["feature_proj_w"])


def test_bundle_features_are_the_torch_encoders(setup):
    """extract_bundle (the CPU encoder on a bundle, no torch model) gives extract's features bit for bit."""
    model, _ = load_checkpoint(str(setup["encs"][0]))
    bundle, _ = open_encoder(str(setup["encs"][0]))
    a = extract(model, str(setup["data"]), progress=False, cache=False, first=3)
    b = extract_bundle(bundle, str(setup["data"]), progress=False, cache=False, first=3)
    assert a.keys() == b.keys() and all(np.array_equal(a[n], b[n]) and len(b[n]) == 3 for n in a)


def test_bad_input_is_one_line_and_writes_nothing(setup, tmp_path, capsys):
    """No plan read-out, the oracle without an encoder, frames of another size, an existing output without
    --force, no training episodes: one line naming what was wrong, exit 2, nothing written."""
    plain = tmp_path / "plain"
    assert main(["train", "lstm", "--encoder", str(setup["encs"][0]), "--data", str(setup["data"]), "-o", str(plain),
                 "--epochs", "1", "--batch-size", "2", "--quiet"]) == 0
    wide = tmp_path / "wide.h5"
    synthesize(str(wide), 2, seed=9, height=23, width=25, length=30, progress=False)
    val_only = tmp_path / "val_only.h5"
    synthesize(str(val_only), 1, seed=9, height=23, width=21, length=30, progress=False, val_every=1)
    exists = tmp_path / "exists"
    exists.mkdir()
    (exists / "keep.txt").write_text("mine")
    capsys.readouterr()
    cases = ((plain, [], "reads no plan read-out"), (setup["oracle"], [], "has no binary encoder"),
             (setup["runs"][0], ["--data", str(wide)], "expects 23x21"),
             (setup["runs"][0], ["--data", str(val_only)], "no training episodes"),
             (setup["runs"][0], ["--encoder", str(tmp_path / "none.pbb")], "none.pbb"))
    for policy, extra, word in cases:
        out = tmp_path / "bad"
        args = ["train", "readout", "--policy", str(policy), "--data", str(setup["data"]), "-o", str(out), "--quiet"]
        assert main(args + extra) == 2, word
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
    assert main(["train", "readout", "--policy", str(setup["runs"][0]), "--data", str(setup["data"]), "-o",
                 str(exists), "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err and (exists / "keep.txt").read_text() == "mine"
    with pytest.raises(PbdcaeError, match="plan_ridge -1"):
        refit_readout(str(setup["runs"][0]), str(setup["data"]), str(tmp_path / "neg"), ridge=-1, progress=False)
    assert not (tmp_path / "neg").exists()
