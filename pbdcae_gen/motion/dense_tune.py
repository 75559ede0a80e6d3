"""`pbdcae-gen train dcae --dense-only --init-from RUN --aux-weight W`: an encoder's dense layers
(FC1, FC2 and FC2's batch norm, the host affine) trained for the motion head alone, the
convolutions frozen as RUN has them.

Why a stage of its own: the motion head (vision/train.py, --aux-weight) is what makes the 64
features keep the towel, but on a CPU a full PB-DCAE step (convolutions forward and back, the
decoder) takes ~1.1 s for 16 frames at the paper's size, and reconstruction still dominates what
the dense layers learn.  With the convolutions frozen their output is a fixed function of the
frame, so it is computed once and the dense layers train on it at ~0.3 s per 256 frames:
- pb and fb: the last pool's bits, by the bit-packed CPU encoder (runtime/cpu_encoder.py, golden-exact;
  12,544 bits per frame at the paper's size, packed 8 to a byte);
- fp: the last pool's ReLU outputs, by the model's own float convolutions in torch, kept as
  float16 (2 bytes a value: the cache of the paper's 12,544 values is 25 kB a frame; a value
  rounds by at most 2^-11 of itself, far below what the dense layers resolve).
The convolutions, their thresholds and the bundle layout are untouched: the result is an
ordinary encoder of its variant (a pb one exports, and golden, C-sim and the CPU encoder are as
before).  The decoder is not trained here and no longer matches the features: a PSNR of this
encoder says nothing, and run.json records --dense-only.

Cached frames: --frames-per-epoch evenly spaced frames of the training split (all of it when 0),
of them the ones the head has a target for (--aux-frames K: each episode's first K);
every epoch visits all of them in an order fixed by (seed, epoch).  Checkpoints at the end of
every epoch (model, the head, the optimizer); --resume continues from the last one exactly.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from ..common.errors import PbdcaeError
from ..common.runlog import EpochLog
from ..common.training import (check_run_start, checkpoint_replacing, cleanup_failed_start, restore_train_state,
                               scheduled_lr, write_run_settings)
from ..data.demofile import DemoFile
from ..data.loader import FrameDataset
from ..runtime.cpu_encoder import CpuEncoder
from ..vision.checkpoint import load_checkpoint, save_checkpoint
from ..vision.export import model_to_bundle
from ..vision.model import frames_to_tensor
from ..vision.motion_head import joint_weights, motion_targets, target_normalization

LOG_FIELDS = ["epoch", "global_step", "frames_seen", "aux_loss", "lr", "epoch_s", "wall_s"]


def cached_inputs(model, data: str, names: list[str], index: np.ndarray, progress: bool) -> np.ndarray:
    """The dense layers' input (the last pool, in the flatten order FC1 reads) for the (episode,
    step) pairs of `index`: packed bits (N, ceil(F / 8)) uint8 for a binary encoder, by the CPU
    encoder; float16 (N, F) for a float one, by its torch convolutions in eval mode."""
    if model.binary_encoder:
        bundle = model_to_bundle(model)
        enc = CpuEncoder(bundle, threads=1)
        last_pool = [lay.name for lay in bundle.layers if lay.name.startswith("pool")][-1]

        def convs(frames):
            return np.stack([np.packbits(enc.run_layers(f)[last_pool].reshape(-1)) for f in frames])
    else:
        model.eval()

        def convs(frames):
            with torch.no_grad():
                x = frames_to_tensor(frames).contiguous(memory_format=torch.channels_last)
                for conv in model.convs:
                    x = conv(x)
                return x.permute(0, 2, 3, 1).reshape(x.shape[0], -1).numpy().astype(np.float16)
    # each episode's frames are read from its first to its last step in `index`, one episode at a time
    lo, hi = np.full(len(names), np.iinfo(np.int64).max), np.full(len(names), -1)
    np.minimum.at(lo, index[:, 0], index[:, 1])
    np.maximum.at(hi, index[:, 0], index[:, 1])
    out, chunk = None, 32
    with DemoFile(data) as demos, tqdm(total=len(index), desc="conv outputs", unit="frame",
                                       disable=not progress) as bar:
        held, frames, i = -1, None, 0
        while i < len(index):
            e = index[i, 0]
            if e != held:
                held, frames = e, demos.frames(names[e], slice(int(lo[e]), int(hi[e]) + 1))
            j = i
            while j < len(index) and j - i < chunk and index[j, 0] == e:
                j += 1
            y = convs(frames[index[i:j, 1] - lo[e]])
            if out is None:
                out = np.empty((len(index), y.shape[1]), y.dtype)
            out[i:j] = y
            bar.update(j - i)
            i = j
    return out


def _as_input(cached: np.ndarray, n: int) -> torch.Tensor:
    """FC1's float input (B, n) from cached rows: +-1 from packed bits (bit 1 <-> +1), or the float16 values."""
    if cached.dtype == np.uint8:
        return torch.from_numpy(np.unpackbits(cached, axis=1, count=n).astype(np.float32) * 2 - 1)
    return torch.from_numpy(cached.astype(np.float32))


RESUME_MUST_MATCH = ("variant", "preset", "batch_size", "lr", "lr_schedule", "lr_min", "seed", "frames_per_epoch",
                     "init_from", "aux_weight", "aux_ahead", "aux_target", "aux_frames", "dense_only",
                     "aux_joint_weight")


def train_dense(s) -> dict:
    """`train dcae --dense-only` (s: vision.train.TrainSettings)."""
    with cleanup_failed_start(s, os.path.join(s.output, "model.pt")):
        return _train_dense(s)


def _train_dense(s) -> dict:
    if int(os.environ.get("WORLD_SIZE", "1")) != 1:
        raise PbdcaeError("dense_only True: runs in one process (its inputs are cached); drop torchrun")
    if s.threads:
        torch.set_num_threads(s.threads)
    for name, least in (("batch_size", 2), ("epochs", 1), ("frames_per_epoch", 0)):     # batch norm: 2
        if getattr(s, name) < least:
            raise PbdcaeError(f"{name} {getattr(s, name)}: expected >= {least} (dense_only)")
    if not (s.aux_weight >= 0 and math.isfinite(s.aux_weight)):
        raise PbdcaeError(f"aux_weight {s.aux_weight}: expected a finite number >= 0")
    if s.aux_ahead < 1:
        raise PbdcaeError(f"aux_ahead {s.aux_ahead}: expected a step count >= 1")
    joint_weights(s.aux_joint_weight)                # its errors before any data is read
    if not s.init_from:
        raise PbdcaeError(f"init_from {s.init_from!r}: `dense_only` needs the run whose convolutions it keeps")
    if not s.aux_weight > 0:
        raise PbdcaeError(f"aux_weight {s.aux_weight}: expected > 0 (`dense_only` trains the motion head alone)")
    ckpt_path = os.path.join(s.output, "model.pt")
    settings = asdict(s)
    check_run_start(s, ckpt_path, settings, RESUME_MUST_MATCH)
    model, _ = load_checkpoint(s.init_from)
    if s.variant != model.cfg.variant:
        raise PbdcaeError(f"variant {s.variant!r}: expected {model.cfg.variant!r}, the variant of {s.init_from} "
                          f"(`dense_only`)")
    train_set = FrameDataset(s.data, "train", model.cfg.height, model.cfg.width, ram_cache_bytes=0)
    per_episode = motion_targets(s.data, train_set.names, s.aux_ahead, s.aux_target, s.aux_frames)
    # only the steps the head is taught are cached (all of them unless aux_frames or a plan is missing),
    # of them frames_per_epoch evenly spaced
    train_set.restrict([bool(np.isfinite(per_episode[e][t, 0])) for e, t in train_set.index], s.frames_per_epoch)
    if len(train_set) < 2:
        raise PbdcaeError(f"{s.data}: {len(train_set)} training frame(s) with a motion-head target "
                          f"(aux_target {s.aux_target!r}, aux_frames {s.aux_frames}); batch norm needs 2")
    mu, sd = target_normalization(per_episode, joint_weights(s.aux_joint_weight) if s.aux_joint_weight else None)
    targets = torch.from_numpy(np.stack([(per_episode[e][t] - mu) / sd for e, t in train_set.index]).astype(np.float32))
    torch.manual_seed(s.seed)
    aux = torch.nn.Linear(model.cfg.feature_size, targets.shape[1])
    state = {"epoch": 0, "global_step": 0, "frames_seen": 0, "wall_s": 0.0}
    ts = None
    if s.resume:
        model, _, payload = load_checkpoint(ckpt_path, with_payload=True)
        ts = payload.get("train_state")
        head = ts.get("aux_head") if isinstance(ts, dict) else None
        try:
            aux.load_state_dict(head)
        except (TypeError, RuntimeError, AttributeError) as exc:
            raise PbdcaeError(f"{ckpt_path}: train_state.aux_head is not this run's motion head "
                              f"({(str(exc).splitlines() or ['?'])[0][:120]})") from None
    params = [p for fc in model.fcs for p in fc.parameters()] + list(aux.parameters())
    opt = torch.optim.Adam(params, lr=s.lr)
    if s.resume:
        restore_train_state(ckpt_path, ts, opt, state, s.epochs)
    else:
        write_run_settings(s, settings)
    for p in model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    n_in = model.fcs[0].weight.shape[1]
    t0 = time.time()
    inputs = cached_inputs(model, s.data, train_set.names, train_set.index, s.progress)
    log = EpochLog(s.output, LOG_FIELDS, state["global_step"] if s.resume else None)
    total = s.epochs * math.ceil(len(inputs) / s.batch_size)
    replacing = checkpoint_replacing(s)
    wall0, t_start, row = state["wall_s"], time.time(), {}
    print_every = s.progress
    while state["epoch"] < s.epochs:
        te = time.time()
        order = np.random.default_rng([s.seed, state["epoch"], 0xDE45]).permutation(len(inputs))
        model.eval()
        for fc in model.fcs:
            fc.train()                      # batch norm of the dense layers only; the convolutions stay as they are
        loss_sum, nb = 0.0, 0
        for i in range(0, len(order), s.batch_size):
            idx = order[i:i + s.batch_size]
            if len(idx) < 2:
                continue                    # batch norm needs two samples
            for g in opt.param_groups:
                g["lr"] = scheduled_lr(s.lr, s.lr_min, s.lr_schedule, state["global_step"], total)
            x = _as_input(inputs[idx], n_in)
            for fc in model.fcs:
                x = fc(x)
            loss = F.mse_loss(aux(x), targets[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            model.clip_latent_weights()     # binary layers' latent weights in [-1, 1]; float ones untouched
            if not math.isfinite(loss.item()):
                raise PbdcaeError(f"dense-only training diverged at step {state['global_step']}: loss {loss.item()}")
            loss_sum, nb = loss_sum + loss.item(), nb + 1
            state["global_step"] += 1
            state["frames_seen"] += len(idx)
        state["epoch"] += 1
        state["wall_s"] = wall0 + time.time() - t_start
        row = {"epoch": state["epoch"], "global_step": state["global_step"], "frames_seen": state["frames_seen"],
               "aux_loss": round(loss_sum / max(nb, 1), 6),
               "lr": scheduled_lr(s.lr, s.lr_min, s.lr_schedule, state["global_step"], total),
               "epoch_s": round(time.time() - te, 2), "wall_s": round(state["wall_s"], 1)}
        log.row(row)
        if print_every:
            print(f"dense-only epoch {state['epoch']}/{s.epochs}: motion-head loss {row['aux_loss']:.4f} "
                  f"(normalized MSE), {row['epoch_s']:.0f} s", flush=True)
        model.eval()
        ts = {"optimizer": opt.state_dict(), **state, "step_in_epoch": 0, "loss_sum": 0.0, "loss_count": 0,
              "aux_head": {k: v.detach().clone() for k, v in aux.state_dict().items()}}
        save_checkpoint(model, ckpt_path, {"preset": s.preset, "variant": s.variant, "data": os.path.abspath(s.data),
                                           "epoch": state["epoch"], "global_step": state["global_step"],
                                           "origin": "pbdcae-gen train dcae --dense-only",
                                           "init_from": os.path.abspath(s.init_from)}, train_state=ts,
                        replace=next(replacing))
    log.close()
    return {**row, "cache_s": round(time.time() - t0 - (state["wall_s"] - wall0), 1), "world_size": 1}
