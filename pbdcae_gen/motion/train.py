"""`pbdcae-gen train lstm`: the motion generator on the features the exported encoder produces.

Data: per episode the visuo-motor sequence x_t = [features_t, joints_t, gripper_t]
(features from features.extract: torch integers checked against golden, host
affine), normalized (lstm.model.Normalizer, fit on the training split).
Batches are whole episodes, padded at the end and masked.  Loss: the paper's
alpha*Lm + beta*Ls + gamma*Lh (motion.losses).  Adam, gradient norm clipped,
constant or cosine learning rate.  The gate biases start from the chrono
initialization (lstm.model.chrono_init_) with t_max the longest training
episode: without it the closed loop did not learn the task's timing.
Beyond the paper (issue 21, each measured in docs/reproduction.md): --head residual (the
joints as per-step changes, lstm/model.py), --feature-norm first (features normalized by
their spread over the episodes' first frames, where the grasp is aimed), --event-weight W
(steps within --event-window of a gripper change weigh 1 + W: the grasp pose and the
release are a few of ~440 steps but decide the fold), --feature-weight F and --gripper-weight G
(within a step, each feature component weighs F and the gripper G against a joint's 1: with the
paper's plain mean over 77 components the 64 features outweigh the motor command 5:1 and the
gripper, whose closing step decides the grasp, is 1/77 of the loss), --gripper-lead K (every closing of
the recorded gripper command moved K steps earlier: lead_closings), --binary-gripper (the closed-loop
loss feeds the gripper back as 0/1: losses.BinaryGripper).  Same hygiene as the DCAE: fixed seeds, episode order a function of (seed,
epoch), one atomic checkpoint per epoch with the optimizer, exact --resume,
log.csv, TensorBoard, tqdm.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from tqdm import tqdm

from golden.lstm import hold_rows, relative_rows

from ..lstm.checkpoint import load_lstm, save_lstm
from ..lstm.model import MotionLSTM, Normalizer, chrono_init_
from ..synth import oracle
from ..vision.checkpoint import load_checkpoint, model_hash, resolve_model_path
from ..vision.motion_head import PLAN_SPACES, episode_plan, miss_spans, step_plans
from ..data.demofile import DemoFile
from ..common.distributed import pick_device
from ..common.errors import PbdcaeError
from .features import extract, held_to_length
from .plan_head import plan_projection
from .losses import BinaryGripper, ChunkHead, motor_loss, multi_step_prediction, paper_losses
from .visits import dagger_targets, load_visits, visit_files
from ..robot import MOTOR_DIMS, NUM_GRIPPERS, NUM_JOINTS, joint_slice
from ..common.runlog import EpochLog
from ..common.training import (RunSettings, check_common_settings, checkpoint_replacing, cleanup_failed_start,
                               check_run_start, refuse_unused_settings, restore_train_state, scheduled_lr,
                               write_run_settings)

LOG_FIELDS = ["epoch", "global_step", "loss", "loss_multi", "loss_single", "loss_state", "loss_dagger",
              "loss_chunk", "val_joint_rmse_deg", "lr", "epoch_s", "wall_s"]
RESUME_MUST_MATCH = ("encoder", "batch_size", "lr", "lr_schedule", "lr_min", "alpha", "beta", "gamma", "seed",
                     "hidden", "layers", "clip", "init", "joint_norm", "init_from", "dagger", "dagger_rounds",
                     "dagger_weight", "dagger_gripper_weight", "head", "feature_norm", "event_weight",
                     "event_window", "feature_weight", "gripper_weight", "gripper_lead",
                     "binary_gripper", "chunk", "chunk_weight", "feature_head", "plan_head", "plan_ridge",
                     "feature_hold", "plan_teacher", "plan_space", "relative_joints", "teacher_misses",
                     "plan_data")
INITS = ("chrono", "torch")            # LSTM gate biases: chrono (lstm.model.chrono_init_) or torch's default
JOINT_NORMS = ("pooled", "per-joint")  # one std for the 12 joints, or one per joint (lstm.model.Normalizer)
HEADS = ("absolute", "residual")      # the output head (lstm/model.py)
FEATURE_NORMS = ("all", "first")      # feature mean/std over all steps, or over the episodes' first steps


@dataclass(kw_only=True)
class LstmSettings(RunSettings):
    encoder: str                     # the DCAE run (or checkpoint) whose features the LSTM learns from
    epochs: int = 300
    batch_size: int = 16             # episodes per batch
    alpha: float = 0.1               # weights of the paper's Lm, Ls, Lh
    beta: float = 1.0
    gamma: float = 0.1
    hidden: int = 100
    layers: int = 2
    clip: float = 1.0
    init: str = "chrono"
    joint_norm: str = "pooled"
    val_every: int = 10
    init_from: str = ""              # start from this LSTM run's weights and normalization (same encoder)
    dagger: str = ""                 # a DAgger folder (motion/dagger.py): its visits are trained on too
    dagger_rounds: int = 0           # ... those of rounds 1..dagger_rounds
    dagger_weight: float = 1.0       # weight of the motor loss on the visits (losses.motor_loss)
    dagger_gripper_weight: float = 12.0   # ... in which the gripper weighs as much as the 12 joints together
    head: str = "absolute"           # the output head (lstm/model.py)
    feature_norm: str = "all"
    event_weight: float = 0.0        # extra loss weight of steps near a gripper change
    event_window: int = 10           # ... within this many steps of it
    feature_weight: float = 1.0      # loss weight of each feature component against a joint's 1 (losses.paper_losses)
    gripper_weight: float = 1.0      # ... and of the gripper component
    gripper_lead: int = 0            # train on demonstrations whose every closing comes this many steps earlier
    binary_gripper: bool = False     # the multi-step loss feeds back the gripper as 0/1 (losses.BinaryGripper)
    chunk: int = 0                   # Lc: an auxiliary head predicts the motor part of the next `chunk` steps (losses.ChunkHead)
    chunk_weight: float = 1.0        # ... its weight in L
    feature_head: bool = False       # the LSTM sees the encoder's motion head's outputs, not its features (feature_projection)
    plan_head: bool = False          # ... a ridge read-out of the episode's grasp and release poses (motion/plan_head.py)
    plan_ridge: float = 0.1          # ... its penalty against the mean squared error
    plan_teacher: bool = False       # ... trained on the recording's own plan, the read-out only at run time
    plan_space: str = "joints"       # ... the plan's coordinates: "joints" (24) or "task" (fingertip, 6)
    feature_hold: int = 0            # ... the mean of the first K projected feature vectors, held (golden.lstm.FeatureHold)
    relative_joints: bool = False    # ... the joints measured from the plan's grasp pose, in and out (golden.lstm.relative_rows)
    teacher_misses: bool = False     # ... the teacher's grasp is a missed grasp until it is reopened (motion_head.step_plans)
    plan_data: str = ""              # ... the read-out fit on this file's training episodes instead of data's


def oracle_encoder_record(height: int, width: int) -> dict:
    """The LSTM checkpoint's encoder record for the oracle (synth/oracle.py): no weights, identity host affine."""
    n = len(oracle.FEATURE_NAMES)
    return {"run": oracle.ORACLE, "variant": oracle.ORACLE, "preset": "", "hash": oracle.ORACLE_VERSION, "height": int(height),
            "width": int(width), "features": n, "affine_scale": torch.ones(n), "affine_shift": torch.zeros(n)}


def visuomotor_sequences(features: dict, demos: DemoFile, names: list[str]) -> list[np.ndarray]:
    seqs = []
    for n in names:
        f, j, g = features[n], demos.joints[n], demos.gripper[n]
        if len(f) != len(j):
            raise PbdcaeError(f"{demos.path}: episode {n}: {len(f)} feature rows for {len(j)} steps (stale cache?)")
        seqs.append(np.concatenate([f, j, g], axis=1).astype(np.float32))
    return seqs


def event_weights(seq: np.ndarray, weight: float, window: int) -> np.ndarray:
    """(T,) step weights: 1 + weight within `window` steps of a change of the gripper command
    (the sequence's last column, closed >= 0.5), else 1."""
    g = seq[:, -1] >= 0.5
    w = np.ones(len(seq), np.float32)
    if weight > 0:
        for t in np.flatnonzero(g[1:] != g[:-1]) + 1:
            w[max(0, t - window):t + window + 1] = 1.0 + weight
    return w


def lead_closings(seq: np.ndarray, lead: int) -> np.ndarray:
    """A copy of `seq` whose gripper command (last column) closes `lead` steps earlier at every
    open -> closed change (closed >= 0.5); openings stay where they are.  Why: the operator dwells
    with the fingertip at the corner for ~15 steps before closing, and a regressed command that
    rises late in that window closes after the arm has lifted; closing earlier in the same window
    still grasps (docs/reproduction.md, issue 21)."""
    out = seq.copy()
    if lead <= 0:
        return out
    g = seq[:, -1] >= 0.5
    for t in np.flatnonzero(g[1:] & ~g[:-1]) + 1:
        out[max(0, t - lead):t, -1] = seq[t, -1]
    return out


def pad_batch(seqs: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    t = max(len(s) for s in seqs)
    x = np.zeros((len(seqs), t, seqs[0].shape[1]), np.float32)
    mask = np.zeros((len(seqs), t), np.float32)
    for i, s in enumerate(seqs):
        x[i, :len(s)] = s
        x[i, len(s):] = s[-1]
        mask[i, :len(s)] = 1
    return torch.from_numpy(x), torch.from_numpy(mask)


def encoder_record(run: str, model, meta: dict) -> dict:
    scale, shift = model.fcs[-1].host_affine()
    return {"run": os.path.abspath(run), "variant": model.cfg.variant, "preset": meta.get("preset", ""),
            "hash": model_hash(model), "height": model.cfg.height, "width": model.cfg.width,
            "features": model.cfg.feature_size, "affine_scale": scale.clone(), "affine_shift": shift.clone()}


def feature_projection(encoder_run: str, model) -> dict:
    """train lstm --feature-head: the encoder run's motion head (train dcae --aux-weight, its train
    state), a linear map of the 64 features to what the recording says the arm does next (the
    joints at the next gripper change and some steps ahead, normalized), as the LSTM's features.
    Why: the features hold the grasped corner linearly to ~2.2 cm (a ridge probe on 1,600
    scenes), but the LSTM, fit on 400 scenes, must find that direction among 64 by itself; the
    head was fit on the encoder's own (more) scenes.  It is a fixed linear map: the host runs it
    before the LSTM (golden/lstm.py LstmRuntime.project), so the encoder and its hardware are
    unchanged."""
    _, _, payload = load_checkpoint(encoder_run, with_payload=True)
    ts = payload.get("train_state")
    head = ts.get("aux_head") if isinstance(ts, dict) else None
    if not isinstance(head, dict) or "weight" not in head or "bias" not in head:
        raise PbdcaeError(f"feature_head True: {encoder_run} has no motion head in its checkpoint (train it with "
                          f"`aux_weight` > 0, or `dense_only`)")
    w, b = head["weight"].detach().float().cpu(), head["bias"].detach().float().cpu()
    if w.ndim != 2 or w.shape[1] != model.cfg.feature_size or b.shape != (w.shape[0],):
        raise PbdcaeError(f"feature_head True: {encoder_run}'s motion head has shape {tuple(w.shape)}, expected "
                          f"(outputs, {model.cfg.feature_size})")
    return {"weight": w.clone(), "bias": b.clone(), "source": f"motion head of {os.path.abspath(encoder_run)}"}


def load_sequences(encoder_run: str, data: str, progress: bool = True, feature_head: bool | dict = False,
                   plan_head: bool = False, plan_ridge: float = 0.1, hold: int = 0, plan_teacher: bool = False,
                   plan_space: str = "joints", relative_joints: bool = False, teacher_misses: bool = False,
                   plan_data: str = ""):
    """(encoder record, feature count, {split: [(name, sequence before normalization)]}).
    encoder_run 'oracle': the demonstrator's towel state in place of image features (synth/oracle.py).
    feature_head: True, or a record's projection (its "hold" included): the features projected
    (feature_projection); plan_head: projected by a ridge fit to the plan (plan_head.plan_projection);
    hold > 0 alone: the identity projection, held.  Projected features are held as the runtime holds
    them (golden.lstm.hold_rows).  plan_teacher (with plan_head): the training episodes' features are
    their own recorded plan at every step (vision.motion_head.episode_plan), the validation episodes keep
    the read-out the policy runs on: trained on the read-out, whose error on the training episodes
    is as large as anywhere, the LSTM learns to trust the plan only in part (the closed loop
    closed 6-12 cm from the corner, docs/reproduction.md Issue 21 section 9).  plan_space: the plan's
    coordinates, joints or the fingertip (vision.motion_head.plan_in_space).  relative_joints (or a
    projection record's "relative_joints"): the sequences' joints are measured from the plan's grasp
    pose, features[0:12] (golden.lstm.relative_rows); it needs the joint plan held from frame 0
    (plan_head, plan_space joints, hold 1), so that the origin is one pose for the whole episode.
    teacher_misses: the training episodes' teacher aims at each missed grasp until it is reopened: with
    plan_teacher the plan's grasp is the miss (vision.motion_head.step_plans); with the oracle alone its
    corner is (synth.oracle.aim_at_misses).  The validation episodes keep what the policy runs on.
    The oracle takes plan_head and hold like an image encoder (its 7 features in place of the 64):
    the PB recipe's motion model given the towel's exact state, which isolates what the read-out costs.
    plan_data (with plan_head): the read-out is fit on that file's training episodes instead of
    data's (their first `hold` frames, or every frame without a hold): a file of many short recordings
    shows the read-out far more scenes than the long demonstrations the LSTM learns from."""
    if plan_teacher and not plan_head:
        raise PbdcaeError("plan_teacher True: needs `plan_head` (it replaces the plan read-out in training)")
    if plan_space not in PLAN_SPACES:
        raise PbdcaeError(f"plan_space {plan_space!r}: expected one of {', '.join(PLAN_SPACES)}")
    if plan_space != "joints" and not plan_head:
        raise PbdcaeError(f"plan_space {plan_space!r}: needs `plan_head` (the coordinates of its read-out)")
    if teacher_misses and not (plan_teacher or encoder_run == oracle.ORACLE):
        raise PbdcaeError("teacher_misses True: needs `plan_teacher` (it changes the teacher's plan) or the "
                          "`encoder` oracle (it changes the oracle's corner)")
    if relative_joints and not (plan_head and plan_space == "joints" and hold == 1):
        raise PbdcaeError("relative_joints True: needs `plan_head` with plan_space joints and feature_hold 1 (the "
                          "origin is the grasp pose read out from frame 0, one pose for the whole episode)")
    if hold < 0:
        raise PbdcaeError(f"feature_hold {hold}: expected >= 0 frames (0: no hold)")
    if plan_data and not plan_head:
        raise PbdcaeError("plan_data set: needs `plan_head` (it is the file the plan read-out is fit on)")
    if feature_head is True and plan_head:
        raise PbdcaeError("plan_head True: `feature_head` is also set; the LSTM sees one projection")
    if feature_head is True and encoder_run == oracle.ORACLE:
        raise PbdcaeError("feature_head True: the oracle has no motion head to project with (`encoder` oracle); "
                          "`plan_head` fits its own read-out")
    if encoder_run == oracle.ORACLE:
        model = None
        feats = _features(None, data, hold, progress)
        with DemoFile(data) as demos:
            if teacher_misses and not plan_teacher:     # the corner aims at the misses (with a plan teacher,
                for n in demos.names("train"):          # the plan does, below); validation keeps the corner
                    feats[n] = oracle.aim_at_misses(feats[n], demos.joints[n], miss_spans(demos.gripper[n]))
            record = oracle_encoder_record(demos.height, demos.width)
        nf = len(oracle.FEATURE_NAMES)
    else:
        model, meta = load_checkpoint(encoder_run)
        feats = _features(model, data, hold, progress)
        record, nf = encoder_record(encoder_run, model, meta), model.cfg.feature_size
    proj = None
    if isinstance(feature_head, dict):
        proj = feature_head
    elif feature_head:
        proj = {**feature_projection(encoder_run, model), "hold": int(hold)}
    elif plan_head:
        fit_on = plan_data or data
        with DemoFile(fit_on) as demos:
            if plan_data:
                _check_plan_data(plan_data, demos, data)
            fit_feats = _features(model, plan_data, hold, progress) if plan_data else feats
            proj = plan_projection(fit_feats, demos, demos.names("train"), hold, plan_ridge, plan_space)
        proj = {**proj, "weight": torch.from_numpy(proj["weight"]), "bias": torch.from_numpy(proj["bias"]),
                **({"relative_joints": True} if relative_joints else {})}
    elif hold:
        proj = {"weight": torch.eye(nf), "bias": torch.zeros(nf), "hold": int(hold),
                "source": f"identity, held over {hold} frame(s)"}
    if proj is not None:
        w, b = np.asarray(proj["weight"], np.float32), np.asarray(proj["bias"], np.float32)
        k = int(proj.get("hold", 0))
        feats = {n: hold_rows((f.astype(np.float32) @ w.T + b).astype(np.float32), k) for n, f in feats.items()}
    if plan_teacher:
        with DemoFile(data) as demos:
            for n in demos.names("train"):
                if teacher_misses:
                    plans = step_plans(demos.joints[n], demos.gripper[n], plan_space)
                    if plans is not None:
                        feats[n] = plans.astype(np.float32)
                    continue
                plan = episode_plan(demos.joints[n], demos.gripper[n], plan_space)
                if plan is not None:        # no grasp and release recorded: the read-out stays
                    feats[n] = np.broadcast_to(plan.astype(np.float32), feats[n].shape).copy()
    with DemoFile(data) as demos:
        split = {s: list(zip(demos.names(s), visuomotor_sequences(feats, demos, demos.names(s))))
                 for s in ("train", "val")}
    if proj is not None and proj.get("relative_joints"):
        nfp = int(np.asarray(proj["weight"]).shape[0])
        split = {k: [(n, relative_rows(x, nfp, NUM_JOINTS)) for n, x in v] for k, v in split.items()}
    if proj is not None:
        record["projection"], nf = proj, int(np.asarray(proj["weight"]).shape[0])
    if not split["train"]:
        raise PbdcaeError(f"{data}: no training episodes")
    return record, nf, split


def _features(model, data: str, hold: int, progress: bool) -> dict[str, np.ndarray]:
    """{episode: (T, E)} of every episode of `data`: the oracle's towel state (model None), else the
    encoder's features.  A held input reads the first `hold` frames only: the rest are extracted
    never, and stand in as copies of the last of them (every reader holds them, golden.lstm.hold_rows)."""
    if model is None:
        with DemoFile(data) as demos:
            return oracle.dataset_features(demos)
    feats = extract(model, data, progress=progress, first=hold)
    with DemoFile(data) as demos:
        return held_to_length(feats, demos, hold)


def _check_plan_data(path: str, demos: DemoFile, data: str) -> None:
    """plan_data's frames are the LSTM data's size (the encoder reads both) and it has training episodes."""
    with DemoFile(data) as d:
        if (demos.height, demos.width) != (d.height, d.width):
            raise PbdcaeError(f"{path}: frames {demos.height}x{demos.width}, expected {d.height}x{d.width} as in "
                              f"{data} (plan_data)")
    if not demos.names("train"):
        raise PbdcaeError(f"{path}: no training episodes to fit the plan read-out on (plan_data)")


@torch.no_grad()
def multi_step_joint_rmse(model: MotionLSTM, norm: Normalizer, seqs: list[np.ndarray], n_features: int,
                          device=None) -> tuple[float, list[np.ndarray]]:
    """The paper's test: only x_1 given, x_2..x_N predicted by feeding predictions back.
    Returns the RMSE (degrees) over the 12 joints and all predicted steps, and the
    denormalized predictions per sequence."""
    device = device or torch.device("cpu")
    preds = []
    for s in seqs:
        z0 = torch.from_numpy(norm.encode(s[:1])).to(device)
        preds.append(norm.decode(multi_step_prediction(model, z0, len(s))[0].cpu().numpy()))
    return joint_rmse(preds, seqs, n_features), preds


def joint_rmse(preds: list[np.ndarray], seqs: list[np.ndarray], n_features: int) -> float:
    """The paper's figure: RMS (degrees) over the 12 joints and all predicted steps (2..N) of the
    predictions against the recorded sequences (eval lstm scores runs and policy packs with it)."""
    sq, count = 0.0, 0
    js = joint_slice(n_features)
    for p, s in zip(preds, seqs):
        err = p[1:, js].astype(np.float64) - s[1:, js]
        sq += float(np.sum(err ** 2))
        count += err.size
    return math.sqrt(sq / max(count, 1))


def train_lstm(s: LstmSettings, stop_after_steps: int = 0) -> dict:
    with cleanup_failed_start(s, os.path.join(s.output, "lstm.pt")):
        return _train_lstm(s, stop_after_steps)


def _train_lstm(s: LstmSettings, stop_after_steps: int) -> dict:
    check_common_settings(s)
    if min(s.alpha, s.beta, s.gamma) < 0 or s.alpha + s.beta + s.gamma <= 0:
        for name in ("alpha", "beta", "gamma"):
            if getattr(s, name) < 0:
                raise PbdcaeError(f"{name} {getattr(s, name)}: expected a loss weight >= 0")
        raise PbdcaeError(f"alpha {s.alpha}: expected > 0 while `beta` and `gamma` are 0 (the loss weights "
                          f"must not all be 0)")
    if s.val_every < 1:
        raise PbdcaeError(f"val_every {s.val_every}: expected >= 1")
    if not s.clip > 0:
        raise PbdcaeError(f"clip {s.clip}: expected > 0")
    if s.threads:
        torch.set_num_threads(s.threads)
    for name, choices in (("init", INITS), ("joint_norm", JOINT_NORMS), ("head", HEADS),
                          ("feature_norm", FEATURE_NORMS)):
        if getattr(s, name) not in choices:
            raise PbdcaeError(f"{name} {getattr(s, name)!r}: expected one of {', '.join(choices)}")
    if not (s.event_weight >= 0 and math.isfinite(s.event_weight)):
        raise PbdcaeError(f"event_weight {s.event_weight}: expected a finite number >= 0")
    if s.event_window < 0:
        raise PbdcaeError(f"event_window {s.event_window}: expected >= 0 steps")
    if s.chunk < 0:
        raise PbdcaeError(f"chunk {s.chunk}: expected >= 0 (0: no chunk head)")
    if not (s.chunk_weight >= 0 and math.isfinite(s.chunk_weight)):
        raise PbdcaeError(f"chunk_weight {s.chunk_weight}: expected a finite number >= 0")
    for name in ("feature_weight", "gripper_weight"):
        if not (getattr(s, name) >= 0 and math.isfinite(getattr(s, name))):
            raise PbdcaeError(f"{name} {getattr(s, name)}: expected a finite number >= 0")
    refuse_unused_settings(s, [("chunk_weight", s.chunk > 0, "`chunk` N > 0 (the chunk head's weight)"),
                               ("event_window", s.event_weight > 0, "`event_weight` > 0 (the steps it weighs)"),
                               ("plan_ridge", s.plan_head, "`plan_head` (the penalty of its read-out)")])
    device = pick_device(s.device)
    if s.encoder != oracle.ORACLE:
        s.encoder = os.path.abspath(resolve_model_path(s.encoder))
    ckpt = os.path.join(s.output, "lstm.pt")
    settings = asdict(s)
    check_run_start(s, ckpt, settings, RESUME_MUST_MATCH)
    encoder, nf, split = load_sequences(s.encoder, s.data, s.progress, s.feature_head, s.plan_head, s.plan_ridge,
                                        s.feature_hold, s.plan_teacher, s.plan_space, s.relative_joints,
                                        s.teacher_misses, s.plan_data)
    if s.gripper_lead < 0:
        raise PbdcaeError(f"gripper_lead {s.gripper_lead}: expected >= 0 steps")
    train_seqs = [lead_closings(x, s.gripper_lead) for _, x in split["train"]]
    val_seqs = [lead_closings(x, s.gripper_lead) for _, x in split["val"]] or train_seqs[:1]
    norm = Normalizer.fit(train_seqs, (joint_slice(nf),) if s.joint_norm == "pooled" else (),
                          first_step=slice(0, nf) if s.feature_norm == "first" else None,
                          residual=joint_slice(nf) if s.head == "residual" else None)
    dims = {"features": nf, "joints": NUM_JOINTS, "gripper": NUM_GRIPPERS, "hidden": s.hidden, "layers": s.layers}
    torch.manual_seed(s.seed)
    model = MotionLSTM(nf + MOTOR_DIMS, s.hidden, s.layers)
    if s.init_from:
        start, start_norm, start_payload = load_lstm(s.init_from)
        if start_payload["encoder"].get("hash") != encoder["hash"]:
            raise PbdcaeError(f"init_from {s.init_from}: trained on another encoder (hash "
                              f"{start_payload['encoder'].get('hash')}, {s.encoder} has {encoder['hash']})")
        if (start.hidden, start.layers) != (s.hidden, s.layers):
            raise PbdcaeError(f"init_from {s.init_from}: {start.layers} layers of {start.hidden}, "
                              f"expected {s.layers} of {s.hidden}")
        if start_norm.is_residual != (s.head == "residual"):
            raise PbdcaeError(f"init_from {s.init_from}: its output head is "
                              f"{'residual' if start_norm.is_residual else 'absolute'}, `head` is {s.head}")
        model.load_state_dict(start.state_dict())
        norm = start_norm                    # the start's normalization: its weights expect it
    elif s.init == "chrono":
        chrono_init_(model, max(3, max(len(x) for x in train_seqs)))     # 3: the smallest t_max it takes
    model = model.set_head(norm).to(device)
    visits = []
    if s.dagger:
        if s.dagger_rounds < 1:
            raise PbdcaeError(f"dagger_rounds {s.dagger_rounds}: expected >= 1 (the rounds of {s.dagger} to train on)")
        if not s.dagger_weight > 0:
            raise PbdcaeError(f"dagger_weight {s.dagger_weight}: expected > 0")
        if not s.dagger_gripper_weight >= 0:
            raise PbdcaeError(f"dagger_gripper_weight {s.dagger_gripper_weight}: expected >= 0")
        visits = [(norm.encode(x[:-1]), norm.encode(dagger_targets(x, y, nf)))
                  for x, y in load_visits(visit_files(s.dagger, s.dagger_rounds), nf)]
    chunk = ChunkHead(s.hidden, s.chunk, nf, MOTOR_DIMS).to(device) if s.chunk else None
    opt = torch.optim.Adam(list(model.parameters()) + (list(chunk.parameters()) if chunk else []), lr=s.lr)
    state = {"epoch": 0, "global_step": 0, "wall_s": 0.0}
    if s.resume:
        old, old_norm, payload = load_lstm(ckpt)
        if "train_state" not in payload:
            raise PbdcaeError(f"{ckpt}: no 'train_state', cannot resume")
        if payload["encoder"]["hash"] != encoder["hash"]:
            raise PbdcaeError(f"{ckpt}: trained on another encoder (hash {payload['encoder']['hash']}, "
                              f"{s.encoder} has {encoder['hash']})")
        model.load_state_dict(old.state_dict())
        norm = old_norm
        model.set_head(norm)
        if chunk is not None:
            head = payload["train_state"].get("chunk_head") if isinstance(payload["train_state"], dict) else None
            try:
                chunk.load_state_dict(head)
            except (TypeError, RuntimeError, AttributeError) as exc:
                raise PbdcaeError(f"{ckpt}: train_state.chunk_head is not this run's chunk head "
                                  f"({(str(exc).splitlines() or ['?'])[0][:120]})") from None
        restore_train_state(ckpt, payload["train_state"], opt, state, s.epochs)
    else:
        write_run_settings(s, settings)
    log = EpochLog(s.output, LOG_FIELDS, state["global_step"] if s.resume else None)
    z_train = [norm.encode(x) for x in train_seqs]
    w_train = [event_weights(x, s.event_weight, s.event_window) for x in train_seqs]
    weights = {"alpha": s.alpha, "beta": s.beta, "gamma": s.gamma}
    dim_w = None
    if (s.feature_weight, s.gripper_weight) != (1.0, 1.0):
        dim_w = torch.ones(nf + MOTOR_DIMS)
        dim_w[:nf] = s.feature_weight
        dim_w[nf + NUM_JOINTS:] = s.gripper_weight
        dim_w = dim_w.to(device)
    gi = nf + NUM_JOINTS
    binary = BinaryGripper.of(gi, float(norm.mean[gi]), float(norm.std[gi])) if s.binary_gripper else None
    t0, wall0, steps_this_call, row = time.time(), state["wall_s"], 0, {}
    total_steps = s.epochs * math.ceil(len(z_train) / s.batch_size)

    def lr_at(step: int) -> float:
        return scheduled_lr(s.lr, s.lr_min, s.lr_schedule, step, total_steps)
    replacing = checkpoint_replacing(s)
    bar = tqdm(total=s.epochs, initial=state["epoch"], desc="lstm", unit="epoch", disable=not s.progress)
    while state["epoch"] < s.epochs:
        epoch = state["epoch"]
        te = time.time()
        order = np.random.default_rng([s.seed, epoch, 0x157]).permutation(len(z_train))
        sums = np.zeros(6)
        nb = 0
        v_order = np.random.default_rng([s.seed, epoch, 0xDA6]).permutation(len(visits)) if visits else []
        v_next = 0
        model.train()
        for i in range(0, len(order), s.batch_size):
            x, mask = pad_batch([z_train[k] for k in order[i:i + s.batch_size]])
            if s.event_weight > 0:
                for r, k in enumerate(order[i:i + s.batch_size]):
                    mask[r, :len(w_train[k])] *= torch.from_numpy(w_train[k])
            for group in opt.param_groups:
                group["lr"] = lr_at(state["global_step"])
            losses = paper_losses(model, x.to(device), mask.to(device), (s.alpha, s.beta, s.gamma), dim_w,
                                  binary, chunk, s.chunk_weight)
            total = losses.total
            loss_d = torch.zeros(())
            if visits:
                # one batch of visited states with the expert's commands as targets (single step)
                pick = [v_order[(v_next + k) % len(visits)] for k in range(min(s.batch_size, len(visits)))]
                v_next += len(pick)
                vx, vmask = pad_batch([visits[k][0] for k in pick])
                vy, _ = pad_batch([visits[k][1] for k in pick])
                loss_d = motor_loss(model, vx.to(device), vy.to(device), vmask.to(device), nf,
                                    s.dagger_gripper_weight)
                total = total + s.dagger_weight * loss_d
            opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), s.clip)
            opt.step()
            vals = [total.item(), losses.multi.item(), losses.single.item(), losses.state.item(), loss_d.item(),
                    losses.chunk.item() if chunk is not None else 0.0]
            if not all(math.isfinite(v) for v in vals):
                raise PbdcaeError(f"LSTM training diverged at step {state['global_step']}: losses {vals}")
            sums += vals
            nb += 1
            state["global_step"] += 1
            steps_this_call += 1
            if stop_after_steps and steps_this_call >= stop_after_steps:
                return {"stopped_at_step": state["global_step"]}
        state["epoch"] = epoch + 1
        state["wall_s"] = wall0 + time.time() - t0
        val = float("nan")
        if state["epoch"] % s.val_every == 0 or state["epoch"] == s.epochs:
            model.eval()
            val, _ = multi_step_joint_rmse(model, norm, val_seqs, nf, device)
        m = sums / max(nb, 1)
        row = {"epoch": state["epoch"], "global_step": state["global_step"], "loss": round(m[0], 6),
               "loss_multi": round(m[1], 6), "loss_single": round(m[2], 6), "loss_state": round(m[3], 6),
               "loss_dagger": round(m[4], 6) if visits else "",
               "loss_chunk": round(m[5], 6) if chunk is not None else "",
               "val_joint_rmse_deg": "" if math.isnan(val) else round(val, 4),
               "lr": lr_at(state["global_step"]),
               "epoch_s": round(time.time() - te, 3), "wall_s": round(state["wall_s"], 1)}
        log.row(row)
        bar.update(1)
        bar.set_postfix(loss=f"{m[0]:.4f}", val_deg="-" if math.isnan(val) else f"{val:.2f}")
        save_lstm(ckpt, model, norm, encoder, dims, weights,
                  {"epoch": state["epoch"], "data": os.path.abspath(s.data), "origin": "pbdcae-gen train lstm",
                   "val_joint_rmse_deg": None if math.isnan(val) else val},
                  {"optimizer": opt.state_dict(), **state,
                   **({"chunk_head": {k: v.detach().cpu() for k, v in chunk.state_dict().items()}} if chunk else {})},
                  replace=next(replacing))
    bar.close()
    log.close()
    return row
