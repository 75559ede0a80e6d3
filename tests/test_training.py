"""DCAE training: exact resume, atomic checkpoints, DDP with gloo, the tiny path end to end."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.vision.train import TrainSettings, train

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "tiny.h5"
    synthesize(str(path), 6, seed=0, height=23, width=21, length=60, progress=False)
    return path


def _settings(data, out, **kw):
    base = dict(data=str(data), output=str(out), variant="pb", preset="tiny", epochs=2, batch_size=8,
                seed=3, frames_per_epoch=96, val_frames=32, device="cpu", progress=False, threads=1)
    base.update(kw)
    return TrainSettings(**base)


def _weights(run):
    model, _ = load_checkpoint(str(run))
    return model.state_dict()


def _same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("stop_after,schedule", [(5, "constant"), (12, "constant"), (17, "constant"),
                                                 (17, "cosine")])  # mid-epoch/checkpoint, epoch end, mid-epoch
def test_resume_after_a_kill_gives_the_uninterrupted_weights(tiny_demos, tmp_path, stop_after, schedule):
    train(_settings(tiny_demos, tmp_path / "whole", lr_schedule=schedule))
    s = _settings(tiny_demos, tmp_path / "cut", checkpoint_every=4, lr_schedule=schedule)
    r = train(s, stop_after_steps=stop_after)                # stops without saving, as a kill would
    assert r == {"stopped_at_step": stop_after}
    train(_settings(tiny_demos, tmp_path / "cut", checkpoint_every=4, resume=True, lr_schedule=schedule))
    assert _same(_weights(tmp_path / "whole"), _weights(tmp_path / "cut"))
    a = (tmp_path / "whole" / "log.csv").read_text().splitlines()
    b = (tmp_path / "cut" / "log.csv").read_text().splitlines()
    assert len(a) == len(b) == 3                              # header + one row per epoch, none doubled
    assert [r.split(",")[:5] for r in a] == [r.split(",")[:5] for r in b]


def test_resume_with_other_settings_is_refused_and_existing_runs_protected(tiny_demos, tmp_path):
    train(_settings(tiny_demos, tmp_path / "r", epochs=1))
    with pytest.raises(PbdcaeError, match=r"^batch_size 16: .*run\.json records 8; "):
        train(_settings(tiny_demos, tmp_path / "r", batch_size=16, resume=True))
    with pytest.raises(PbdcaeError, match="already exists"):
        train(_settings(tiny_demos, tmp_path / "r"))
    more = train(_settings(tiny_demos, tmp_path / "r", epochs=2, resume=True))   # more epochs: allowed
    assert more["epoch"] == 2
    train(_settings(tiny_demos, tmp_path / "c", epochs=1, lr_schedule="cosine", lr_min=1e-5))
    with pytest.raises(PbdcaeError, match=r"^epochs 2: .*run\.json records 1; "):    # would bend the schedule
        train(_settings(tiny_demos, tmp_path / "c", epochs=2, lr_schedule="cosine", lr_min=1e-5, resume=True))


def test_cosine_schedule_runs_from_lr_to_lr_min():
    from pbdcae_gen.vision.train import step_lr
    s = TrainSettings(data="", output="", lr=1e-3, lr_schedule="cosine", lr_min=1e-5)
    lrs = [step_lr(s, k, 100) for k in range(101)]
    assert lrs[0] == pytest.approx(1e-3) and lrs[50] == pytest.approx(0.5 * (1e-3 + 1e-5))
    assert lrs[100] == pytest.approx(1e-5) and all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert step_lr(TrainSettings(data="", output="", lr=2e-3), 77, 100) == 2e-3


def test_a_kill_during_checkpointing_keeps_the_last_checkpoint(tiny_demos, tmp_path, monkeypatch):
    run = tmp_path / "r"
    train(_settings(tiny_demos, run, epochs=1))
    before = _weights(run)
    from pbdcae_gen.common import checkpoint_io
    real_fsync = checkpoint_io.os.fsync

    def dying_fsync(fd):              # the checkpoint is written in memory, then to its temporary: die there
        os.write(fd, b"PK\x03\x04 half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint_io.os, "fsync", dying_fsync)
    with pytest.raises(KeyboardInterrupt):
        train(_settings(tiny_demos, run, epochs=2, resume=True))
    monkeypatch.setattr(checkpoint_io.os, "fsync", real_fsync)
    assert _same(before, _weights(run))
    assert not [p for p in os.listdir(run) if p.startswith(".ckpt-")]


def test_ddp_two_cpu_processes_with_gloo(tiny_demos, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pbdcae_gen.cli", "train", "dcae", "--data", str(tiny_demos), "--preset", "tiny",
           "--variant", "pb", "--epochs", "2", "--batch-size", "8", "--frames-per-epoch", "96",
           "--val-frames", "32", "--device", "cpu", "--threads", "1", "--quiet", "-o", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert p.returncode == 0, p.stderr[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["world_size"] == 2
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) == 3
    # 96 frames per epoch over 2 ranks of batch 8: 6 steps per epoch, 96 frames seen per epoch
    assert rows[-1].split(",")[1:3] == ["12", "192"]
    model, meta = load_checkpoint(str(out))
    assert meta["epoch"] == 2


def test_tiny_path_end_to_end(tiny_demos, tmp_path, capsys):
    """synth -> train pb/fp/fb -> eval -> export PB -> csim, all through the CLI."""
    demos = tmp_path / "demos.h5"
    assert main(["data", "synth", "-o", str(demos), "--episodes", "6", "--preset", "tiny", "--length", "60",
                 "--quiet"]) == 0
    for v in ("pb", "fp", "fb"):
        assert main(["train", "dcae", "--data", str(demos), "--preset", "tiny", "--variant", v, "--epochs", "2",
                     "--batch-size", "16", "--device", "cpu", "--quiet", "-o", str(tmp_path / v)]) == 0
    assert main(["eval", "dcae", *(str(tmp_path / v) for v in ("fp", "fb", "pb")), "--data", str(demos),
                 "-o", str(tmp_path / "eval")]) == 0
    res = json.loads((tmp_path / "eval" / "psnr.json").read_text())
    assert list(res["models"]) == ["fp", "fb", "pb"]
    assert all(5 < m["psnr_db"] < 60 for m in res["models"].values())
    assert (tmp_path / "eval" / "reconstructions.png").stat().st_size > 1000
    assert main(["export", str(tmp_path / "pb"), "-o", str(tmp_path / "hls"), "--vectors", "2"]) == 0
    capsys.readouterr()
    assert main(["csim", str(tmp_path / "hls"), "--frames", "4"]) == 0
    assert "bit-exact at every layer boundary" in capsys.readouterr().out


def test_binary_encoder_signs_move_in_a_short_training(tiny_demos, tmp_path):
    """Latent weights start within +-1/sqrt(fan_in), small enough for Adam steps to flip signs
    early (started in [-1, 1], whole layers kept every sign through such a run)."""
    from pbdcae_gen.vision.config import preset
    from pbdcae_gen.vision.model import PBDCAE
    torch.manual_seed(3)
    start = PBDCAE(preset("tiny", "pb"))
    layers = [*start.convs, *start.fcs]
    for m in layers:
        fan_in = m.weight[0].numel()
        assert m.weight.abs().max() <= fan_in ** -0.5
    train(_settings(tiny_demos, tmp_path / "r"))                 # 24 steps, seed 3: starts from `start`
    trained, _ = load_checkpoint(str(tmp_path / "r"))
    for a, b in zip(layers, [*trained.convs, *trained.fcs]):
        assert (torch.sign(a.weight) != torch.sign(b.weight)).any()


def test_foreground_weighted_loss(tiny_demos, tmp_path):
    """--foreground-weight: the mask is the towel and the arms (off the scene's static background),
    a constant weight gives the plain MSE, the run resumes exactly and refuses other weights."""
    import numpy as np
    from pbdcae_gen.data.demofile import DemoFile
    from pbdcae_gen.synth.scene import Demonstrator
    from pbdcae_gen.vision.train import foreground_mask, reconstruction_loss, scene_backgrounds
    with DemoFile(str(tiny_demos)) as d:
        names = d.names("train")[:2]
        frames = d.frames(names[0], slice(0, 3))
        seed = int(d.attrs(names[0])["seed"])
    bg = scene_backgrounds(str(tiny_demos), names, 23, 21)
    assert np.array_equal(bg[0], np.asarray(Demonstrator(23, 21, seed).painter.background).transpose(2, 0, 1))
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float()
    fg = foreground_mask(x, torch.from_numpy(bg[:1]))
    assert 0.02 < float(fg.mean()) < 0.5                       # the towel and the arms, not the table
    assert float(foreground_mask(torch.from_numpy(bg[:1]).float(), torch.from_numpy(bg[:1])).sum()) == 0
    # the towel's centre pixel is foreground
    demo = Demonstrator(23, 21, seed)
    px, _ = demo.camera.project(np.array([[*demo.towel.center, 0.0]]))
    u, v = px[0]
    assert fg[0, 0, int(round(v)), int(round(u))] == 1
    recon = torch.rand_like(x) / 1.0
    plain = reconstruction_loss(recon, x, None)
    assert torch.allclose(reconstruction_loss(recon, x, torch.full_like(fg, 3.0)), plain)
    heavy = reconstruction_loss(recon, x, 1 + 100 * fg)
    only_fg = ((recon - x / 255) ** 2 * fg).sum() / (fg.sum() * 3)
    assert abs(float(heavy - only_fg)) < abs(float(plain - only_fg))
    # training with it: resumes exactly, and a resume with another weight is refused
    train(_settings(tiny_demos, tmp_path / "whole", foreground_weight=9.0))
    assert train(_settings(tiny_demos, tmp_path / "cut", foreground_weight=9.0, checkpoint_every=4),
                 stop_after_steps=7) == {"stopped_at_step": 7}
    train(_settings(tiny_demos, tmp_path / "cut", foreground_weight=9.0, resume=True, checkpoint_every=4))
    assert _same(_weights(tmp_path / "whole"), _weights(tmp_path / "cut"))
    with pytest.raises(PbdcaeError, match="foreground_weight"):
        train(_settings(tiny_demos, tmp_path / "cut", foreground_weight=1.0, resume=True))
    # still an ordinary PB encoder: it exports, and torch's feature integers are golden's
    from golden import run_encoder
    from pbdcae_gen.vision.model import feature_integers
    from pbdcae_gen.vision.export import model_to_bundle
    model, _ = load_checkpoint(str(tmp_path / "whole"))
    bundle = model_to_bundle(model)
    ints = feature_integers(model, frames)
    for k in range(len(frames)):
        assert np.array_equal(ints[k], run_encoder(bundle, frames[k])[bundle.layers[-1].name])
    plain_run = train(_settings(tiny_demos, tmp_path / "plain"))
    assert plain_run is not None and not _same(_weights(tmp_path / "whole"), _weights(tmp_path / "plain"))


def test_camera_augment_shows_a_camera_and_keeps_the_target_clean(tiny_demos, tmp_path, monkeypatch):
    """camera_view: per-frame gain within 1 +- 0.2, noise up to sigma, the same draw for the same
    (seed, step); training with it reconstructs the clean frames (the loss sees the clean x)."""
    from pbdcae_gen.vision import train as T
    x = torch.full((64, 3, 6, 6), 100.0)
    a, b = T.camera_view(x, 8.0, 3, 7), T.camera_view(x, 8.0, 3, 7)
    assert torch.equal(a, b) and not torch.equal(a, T.camera_view(x, 8.0, 3, 8))
    means, sds = a.mean((1, 2, 3)), a.std((1, 2, 3))
    assert 78 <= float(means.min()) < 95 and 105 < float(means.max()) <= 122 and float(sds.max()) < 10
    assert float((T.camera_view(x, 0.0, 3, 7) - x).std((1, 2, 3)).max()) == 0.0     # sigma 0: the gain alone
    seen = {}
    real = T.reconstruction_loss
    def spy(recon, target, weight):
        seen.setdefault("target", target.detach().clone())
        return real(recon, target, weight)
    monkeypatch.setattr(T, "reconstruction_loss", spy)
    s = TrainSettings(data=str(tiny_demos), output=str(tmp_path / "r"), preset="tiny", epochs=1, batch_size=4,
                      frames_per_epoch=8, val_frames=4, device="cpu", progress=False, camera_augment=8.0)
    train(s)
    assert float(seen["target"].frac().abs().max()) == 0.0 and json.loads((tmp_path / "r" / "run.json").read_text())
    assert main(["train", "dcae", "--data", str(tiny_demos), "-o", str(tmp_path / "d"), "--preset", "tiny",
                 "--init-from", str(tmp_path / "r"), "--dense-only", "--aux-weight", "1", "--camera-augment", "4",
                 "--quiet"]) == 2
