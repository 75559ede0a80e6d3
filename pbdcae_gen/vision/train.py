"""`pbdcae-gen train dcae`: the reconstruction training of the PB-DCAE (and of the
FP and FB variants, same recipe).

Recipe: loss = mean squared error between the decoder's sigmoid output and the
frame scaled to [0, 1] (with --foreground-weight K, issue 16's "features that keep the
corner": pixels off the scene's static background, the towel and the arms, weigh 1 + K in
a weighted mean; synthetic data only, the background is rebuilt from each scene's seed); Adam (lr 1e-3 by default; --lr-schedule cosine decays it
per step to --lr-min over the run's epochs); latent weights of binarized
layers clipped to [-1, 1] after each step; batch 32.  An epoch is the training
split (or --frames-per-epoch frames of it) in an order fixed by (seed, epoch).

With --aux-weight W (issue 21, "features that keep what the task needs"): a linear head on
the 64 features predicts what the recording says the arm does next, and W times its loss is
added: the joints at the next change of the gripper command (before the grasp: the grasp
pose; while holding: the release pose) and the joints --aux-ahead steps later, normalized
(mean and pooled std over the training frames); with --aux-target plan the episode's plan (the
joints at the grasp that held and at its release) from every frame, and with --aux-frames K
from each episode's first K frames only.  Only frames, joints and gripper are used,
what a real recording holds.  Why: reconstruction is dominated by the table, and its
features read the grasped corner back no better than the mean; the grasp pose depends on
exactly that corner.  The head is discarded like the decoder: the encoder, its bundle and
the hardware path are unchanged.

Reproducible and resumable: the model is initialized from --seed, the data
order of every epoch is a function of (seed, epoch), and nothing else is
random, so the checkpoint (model + optimizer + position in the epoch, one file
written atomically) lets --resume continue as if never stopped.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from .checkpoint import load_checkpoint, save_checkpoint
from .config import preset
from ..common.distributed import Dist, barrier, same_on_all_ranks, setup, teardown
from ..common.errors import PbdcaeError
from ..data.demofile import DemoFile
from ..data.loader import FrameDataset, stack_frames
from .metrics import psnr_db, reconstruct
from .motion_head import joint_weights, motion_targets, target_normalization
from .model import PBDCAE
from ..common.runlog import EpochLog
from ..common.training import (RunSettings, check_common_settings, checkpoint_replacing, cleanup_failed_start,
                               check_run_start, refuse_unused_settings, restore_train_state, scheduled_lr,
                               write_run_settings)
from ..synth.scene import Demonstrator

LOG_FIELDS = ["epoch", "global_step", "frames_seen", "train_loss", "train_psnr_db", "val_psnr_db", "lr",
              "epoch_s", "frames_per_s", "wall_s"]
RESUME_MUST_MATCH = ("variant", "preset", "batch_size", "lr", "lr_schedule", "lr_min", "seed", "frames_per_epoch", "world_size", "init_from",
                     "foreground_weight", "aux_weight", "aux_ahead", "aux_target", "aux_frames", "taught_frames_only",
                     "aux_joint_weight", "camera_augment")
FOREGROUND_LEVELS = 20     # grey levels off the background that make a pixel foreground (sensor noise sigma <= 5)


def scene_backgrounds(data: str, names: list[str], height: int, width: int) -> np.ndarray:
    """uint8 (E, 3, H, W): the static view (table, floor, light; no towel, arms or noise) of every
    episode's scene, rebuilt from its seed.  Synthetic episodes only."""
    out = np.empty((len(names), 3, height, width), np.uint8)
    with DemoFile(data) as demos:
        for i, n in enumerate(names):
            a = demos.attrs(n)
            if a.get("source") != "synthetic" or "seed" not in a:
                raise PbdcaeError(f"{data}: episode {n} is not a synthetic one with a 'seed' attribute; "
                                  f"`foreground_weight` needs the scene's static background")
            bg = np.asarray(Demonstrator(height, width, int(a["seed"])).painter.background, np.uint8)
            out[i] = bg.transpose(2, 0, 1)
    return out


def foreground_mask(x: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) float 1 where a frame (B, 3, H, W, 0..255) differs from its scene's static background
    by more than FOREGROUND_LEVELS in some channel: the towel and the arms."""
    return ((x - background.float()).abs().amax(dim=1, keepdim=True) > FOREGROUND_LEVELS).float()


def reconstruction_loss(recon: torch.Tensor, x: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
    """The paper's MSE on [0, 1] frames; with a weight map (B, 1, H, W), the weighted mean
    sum(w (r - x)^2) / sum(w), which is the plain MSE when w is constant."""
    if weight is None:
        return F.mse_loss(recon, x / 255.0)
    sq = (recon - x / 255.0) ** 2
    return (sq * weight).sum() / (weight.sum() * x.shape[1])


@dataclass(kw_only=True)
class TrainSettings(RunSettings):
    epochs: int = 10
    batch_size: int = 32
    variant: str = "pb"
    preset: str = "paper"
    frames_per_epoch: int = 0        # 0: the whole training split
    val_frames: int = 256            # evenly spaced validation frames for the per-epoch PSNR
    checkpoint_every: int = 0        # steps; 0: only at the end of each epoch
    workers: int = 0
    init_from: str = ""              # start from this checkpoint's weights (a fine-tune); optimizer fresh
    world_size: int = 1
    foreground_weight: float = 0.0   # > 0: pixels off the scene's static background weigh 1 + this (foreground_mask)
    aux_weight: float = 0.0          # > 0: weight of the motion head's loss (motion_targets)
    aux_ahead: int = 20              # ... whose second target is the joints this many steps ahead
    aux_target: str = "next"         # ... whose first is at the next gripper change; "held": skipping misses;
                                     #     "plan": the episode's plan (held grasp and release joints)
    aux_frames: int = 0              # > 0: the head is taught on each episode's first this many steps only
    taught_frames_only: bool = False  # True: sample only the frames the head is taught (reconstruction sees those only)
    aux_joint_weight: str = ""       # "NAME=W,...": the head's loss weighs those joints W times (joint_weights)
    dense_only: bool = False         # motion/dense_tune.py: the dense layers alone, convolutions frozen
    camera_augment: float = 0.0      # > 0: inputs shown through a camera (camera_view), targets clean


CAMERA_GAIN = 0.2                    # camera_view's exposure: a gain in 1 +- this per frame


def camera_view(x: torch.Tensor, sigma: float, seed: int, step: int) -> torch.Tensor:
    """A batch (N, 3, H, W) in grey levels as a camera might show it: each frame's brightness x a
    gain in 1 +- CAMERA_GAIN, then Gaussian noise of sigma in 0..`sigma` grey levels, clipped and
    rounded.  The reconstruction target stays the clean frame: a denoising encoder whose features
    hold still under a real camera's noise and exposure.  Seeded by (seed, step): a resumed run
    draws what the uninterrupted one did."""
    g = torch.Generator().manual_seed(int(np.random.SeedSequence([seed, step, 0xCA]).generate_state(1)[0]))
    n = x.shape[0]
    gain = 1.0 + CAMERA_GAIN * (2 * torch.rand(n, 1, 1, 1, generator=g) - 1)
    noise = sigma * torch.rand(n, 1, 1, 1, generator=g) * torch.randn(x.shape, generator=g)
    return torch.clamp(torch.round(x * gain.to(x.device) + noise.to(x.device)), 0.0, 255.0)


def epoch_order(seed: int, epoch: int, n: int, frames_per_epoch: int) -> np.ndarray:
    order = np.random.default_rng([seed, epoch, 0xDCAE]).permutation(n)
    return order[:frames_per_epoch] if frames_per_epoch else order


def step_lr(s: TrainSettings, global_step: int, total_steps: int) -> float:
    return scheduled_lr(s.lr, s.lr_min, s.lr_schedule, global_step, total_steps)


def rank_batches(order: np.ndarray, batch_size: int, d: Dist) -> list[np.ndarray]:
    """This rank's batches: every world-th frame, cut to whole batches (BN needs > 1 sample)."""
    mine = order[d.rank::d.world]
    per_rank = len(order) // d.world
    mine = mine[:per_rank]
    batches = [mine[i:i + batch_size] for i in range(0, len(mine), batch_size)]
    return [b for b in batches if len(b) > 1]


def train(s: TrainSettings, stop_after_steps: int = 0) -> dict:
    """Runs (or resumes) training; returns a summary.  stop_after_steps > 0 stops
    abruptly after that many steps of this invocation, without saving (tests use
    it to stand for a kill)."""
    d = setup(s.device)
    try:
        with cleanup_failed_start(s, os.path.join(s.output, "model.pt"), lock=d.main):
            return _train(s, d, stop_after_steps)
    finally:
        teardown(d)


def _train(s: TrainSettings, d: Dist, stop_after_steps: int) -> dict:
    s.world_size = d.world
    check_common_settings(s, min_batch=2)            # batch norm needs two frames
    if s.workers < 0 or s.frames_per_epoch < 0 or s.val_frames < 1 or s.checkpoint_every < 0:
        bad = next(k for k in ("workers", "frames_per_epoch", "checkpoint_every", "val_frames")
                   if getattr(s, k) < (1 if k == "val_frames" else 0))
        raise PbdcaeError(f"{bad} {getattr(s, bad)}: expected >= {1 if bad == 'val_frames' else 0}")
    if s.threads:
        torch.set_num_threads(s.threads)
    cfg = preset(s.preset, s.variant)
    ckpt_path = os.path.join(s.output, "model.pt")
    settings = asdict(s)
    check_run_start(s, ckpt_path, settings, RESUME_MUST_MATCH)

    if not (s.foreground_weight >= 0 and math.isfinite(s.foreground_weight)):
        raise PbdcaeError(f"foreground_weight {s.foreground_weight}: expected a finite number >= 0")
    if not (s.aux_weight >= 0 and math.isfinite(s.aux_weight)):
        raise PbdcaeError(f"aux_weight {s.aux_weight}: expected a finite number >= 0")
    if not (math.isfinite(s.camera_augment) and 0 <= s.camera_augment <= 64):
        raise PbdcaeError(f"camera_augment {s.camera_augment}: expected a noise sigma in 0..64 grey levels")
    if s.aux_ahead < 1:
        raise PbdcaeError(f"aux_ahead {s.aux_ahead}: expected a step count >= 1")
    refuse_unused_settings(s, [(name, s.aux_weight > 0, "`aux_weight` > 0 (the motion head's targets)")
                               for name in ("aux_ahead", "aux_target", "aux_frames")])
    if s.aux_joint_weight and not s.aux_weight > 0:
        raise PbdcaeError(f"aux_joint_weight {s.aux_joint_weight!r}: needs aux_weight > 0 (it weighs the motion "
                          f"head's loss), got {s.aux_weight}")
    joint_weights(s.aux_joint_weight)                # its errors before any data is read
    if s.taught_frames_only and not s.aux_weight > 0:
        raise PbdcaeError(f"taught_frames_only True: needs aux_weight > 0 (the frames a motion head is taught), "
                          f"got {s.aux_weight}")
    train_set = FrameDataset(s.data, "train", cfg.height, cfg.width)
    backgrounds = None
    if s.foreground_weight > 0:
        backgrounds = torch.from_numpy(scene_backgrounds(s.data, train_set.names, cfg.height, cfg.width))
    val_set = FrameDataset(s.data, "val", cfg.height, cfg.width, max_frames=s.val_frames)
    if len(train_set) // d.world < 2:
        raise PbdcaeError(f"{s.data}: only {len(train_set)} training frame(s)")

    aux_targets = aux = None
    torch.manual_seed(s.seed)
    model = PBDCAE(cfg).to(d.device)
    params = list(model.parameters())
    if s.aux_weight > 0:
        per_episode = motion_targets(s.data, train_set.names, s.aux_ahead, s.aux_target, s.aux_frames)
        if s.taught_frames_only:
            # why: with --aux-frames K most frames teach the head nothing; the epochs then go to the
            # frames a plan read-out sees, as the dense stage's do (motion/dense_tune.py)
            train_set.restrict([bool(np.isfinite(per_episode[e][t, 0])) for e, t in train_set.index])
            if len(train_set) // d.world < 2:
                raise PbdcaeError(f"{s.data}: {len(train_set)} training frame(s) with a motion-head target "
                                  f"(aux_target {s.aux_target!r}, aux_frames {s.aux_frames}); batch norm needs 2")
        mu, sd = target_normalization(per_episode, joint_weights(s.aux_joint_weight) if s.aux_joint_weight else None)
        aux_targets = [torch.from_numpy(((e - mu) / sd).astype(np.float32)) for e in per_episode]
        aux = torch.nn.Linear(cfg.feature_size, len(mu)).to(d.device)
        params += list(aux.parameters())
    opt = torch.optim.Adam(params, lr=s.lr)
    state = {"epoch": 0, "step_in_epoch": 0, "global_step": 0, "frames_seen": 0, "loss_sum": 0.0,
             "loss_count": 0, "wall_s": 0.0}
    if s.resume:
        model_cpu, _, payload = load_checkpoint(ckpt_path, with_payload=True)
        if "train_state" not in payload:
            raise PbdcaeError(f"{ckpt_path}: no 'train_state' (not written by train dcae), cannot resume")
        if model_cpu.cfg != cfg:
            raise PbdcaeError(f"{ckpt_path}: config {model_cpu.cfg} differs from preset {s.preset} variant {s.variant}")
        model.load_state_dict(model_cpu.state_dict())
        ts = payload["train_state"]
        restore_train_state(ckpt_path, ts, opt, state, s.epochs, len(rank_batches(
            epoch_order(s.seed, 0, len(train_set), s.frames_per_epoch), s.batch_size, d)))
        if aux is not None:
            if not isinstance(ts.get("aux_head"), dict):
                raise PbdcaeError(f"{ckpt_path}: train_state has no 'aux_head' (the run had no `aux_weight`)")
            try:
                aux.load_state_dict(ts["aux_head"])
            except (RuntimeError, TypeError, AttributeError) as exc:
                raise PbdcaeError(f"{ckpt_path}: train_state.aux_head does not fit the motion head "
                                  f"({(str(exc).splitlines() or [''])[0][:160]})") from None
    else:
        if s.init_from:
            start, _ = load_checkpoint(s.init_from)
            if start.cfg != cfg:
                raise PbdcaeError(f"init_from {s.init_from}: config {start.cfg} differs from preset "
                                  f"{s.preset} variant {s.variant}")
            model.load_state_dict(start.state_dict())
        if d.main:
            write_run_settings(s, settings)
    barrier(d)

    net = model
    if d.active:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[d.device.index] if d.device.type == "cuda" else None)
    log = EpochLog(s.output, LOG_FIELDS, state["global_step"] if s.resume else None) if d.main else None
    val_frames = np.stack([f.numpy() for f in val_set.__getitems__(list(range(len(val_set))))])

    replacing = checkpoint_replacing(s)

    def save(meta_extra: dict | None = None):
        if not d.main:
            return
        ts = {"optimizer": opt.state_dict(), **state}
        if aux is not None:
            ts["aux_head"] = {k: v.detach().cpu() for k, v in aux.state_dict().items()}
        meta = {"preset": s.preset, "variant": s.variant, "data": os.path.abspath(s.data),
                "epoch": state["epoch"], "global_step": state["global_step"], "origin": "pbdcae-gen train dcae",
                **(meta_extra or {})}
        save_checkpoint(model, ckpt_path, meta, train_state=ts, replace=next(replacing))

    steps_this_call = 0
    t_start = time.time()
    wall_at_start = state["wall_s"]
    summary = {}
    # Steps of the whole run (every epoch has the same number of batches), for the schedule.
    total_steps = s.epochs * len(rank_batches(epoch_order(s.seed, 0, len(train_set), s.frames_per_epoch),
                                              s.batch_size, d))
    while state["epoch"] < s.epochs:
        epoch = state["epoch"]
        batches = rank_batches(epoch_order(s.seed, epoch, len(train_set), s.frames_per_epoch), s.batch_size, d)
        start = state["step_in_epoch"]
        loader = torch.utils.data.DataLoader(train_set, batch_sampler=batches[start:], num_workers=s.workers,
                                             collate_fn=stack_frames)
        net.train()
        t_epoch = time.time()
        frames_epoch = 0
        bar = tqdm(loader, total=len(batches) - start, desc=f"{s.variant} epoch {epoch + 1}/{s.epochs}",
                   unit="batch", disable=not (s.progress and d.main), leave=False)
        for frames, idx in zip(bar, batches[start:]):
            x = frames.to(d.device, non_blocking=True).permute(0, 3, 1, 2).float()
            lr = step_lr(s, state["global_step"], total_steps)
            for group in opt.param_groups:
                group["lr"] = lr
            recon, z = net(camera_view(x, s.camera_augment, s.seed, state["global_step"])
                            if s.camera_augment > 0 else x)
            weight = None
            if backgrounds is not None:
                bg = backgrounds[torch.from_numpy(train_set.index[np.asarray(idx), 0])].to(d.device)
                weight = 1.0 + s.foreground_weight * foreground_mask(x, bg)
            loss = reconstruction_loss(recon, x, weight)
            rec_loss = loss.item()           # the logged train loss and PSNR stay the reconstruction's
            if aux is not None:
                target = torch.stack([aux_targets[e][t] for e, t in train_set.index[np.asarray(idx)]]).to(d.device)
                taught = torch.isfinite(target[:, 0])        # steps without a target (motion_targets)
                if taught.any():
                    loss = loss + s.aux_weight * F.mse_loss(aux(z[taught]), target[taught])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            model.clip_latent_weights()
            if not math.isfinite(loss.item()):
                raise PbdcaeError(f"training diverged at step {state['global_step']}: loss is {loss.item()}")
            state["step_in_epoch"] += 1
            state["global_step"] += 1
            state["frames_seen"] += len(frames) * d.world
            state["loss_sum"] += rec_loss
            state["loss_count"] += 1
            frames_epoch += len(frames) * d.world
            steps_this_call += 1
            bar.set_postfix(loss=f"{loss.item():.4f}")
            if log is not None and state["global_step"] % 10 == 0:
                log.scalar("step/train_loss", loss.item(), state["global_step"])
            if stop_after_steps and steps_this_call >= stop_after_steps:
                return {"stopped_at_step": state["global_step"]}
            if s.checkpoint_every and state["global_step"] % s.checkpoint_every == 0:
                state["wall_s"] = wall_at_start + time.time() - t_start
                save()
        epoch_s = time.time() - t_epoch
        train_loss = state["loss_sum"] / max(state["loss_count"], 1)
        val_psnr = float(np.mean(psnr_db(val_frames, reconstruct(model, val_frames, d.device)))) if d.main else 0.0
        state.update({"epoch": epoch + 1, "step_in_epoch": 0, "loss_sum": 0.0, "loss_count": 0,
                      "wall_s": wall_at_start + time.time() - t_start})
        row = {"epoch": epoch + 1, "global_step": state["global_step"], "frames_seen": state["frames_seen"],
               "train_loss": round(train_loss, 6),
               "train_psnr_db": round(10 * math.log10(1.0 / max(train_loss, 1e-12)), 3),
               "val_psnr_db": round(val_psnr, 3), "lr": step_lr(s, state["global_step"], total_steps), "epoch_s": round(epoch_s, 2),
               "frames_per_s": round(frames_epoch / max(epoch_s, 1e-9), 2), "wall_s": round(state["wall_s"], 1)}
        if log is not None:
            log.row(row)
            if s.progress:
                print(f"{s.variant} epoch {epoch + 1}/{s.epochs}: train loss {train_loss:.5f}, "
                      f"val PSNR {val_psnr:.2f} dB (on {len(val_frames)} evenly spaced val frames), "
                      f"{row['frames_per_s']:.1f} frames/s", flush=True)
        save({"val_psnr_db": round(val_psnr, 3)})
        summary = row
    replicas_equal = same_on_all_ranks(d, float(sum(p.double().sum().item() for p in model.parameters())))
    if not replicas_equal:
        raise PbdcaeError("DDP replicas diverged: parameters differ between ranks")
    if log is not None:
        log.close()
    barrier(d)
    return {**summary, "replicas_equal": replicas_equal, "world_size": d.world}
