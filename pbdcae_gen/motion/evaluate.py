"""`pbdcae-gen eval lstm`: the paper's multi-step test (Sec. IV-B).

For each validation episode only x_1 (features, joints, gripper at t=1) is
given; x_2..x_N are predicted by feeding each prediction back.  The error is
the root mean square difference (degrees) between predicted and recorded joint
angles over the 12 joints and all predicted steps of all validation episodes
(the paper calls its figure a mean square error in degrees; an RMS in degrees
is the reading that has that unit).  Also: mean absolute error and gripper RMS.
Two baselines that need no model put the figures in context: the training
split's mean posture held constant, and its mean trajectory (the time-indexed
mean of the training episodes, each held at its last step once it ends), both
scored the same way.  A multi-step prediction that learned nothing from the
first frame lands near the first; one that only learned the timing of the task,
near the second.  On synthetic demonstrations a third figure estimates the
floor: the error of the best possible prediction from t=1, which knows the
scene but not the operator's later random timing (synth.floor).
Writes lstm.json and joints.png (predicted vs recorded, one validation episode).
A policy pack or exported policy folder is tested as the board runs it (pack_open_loop): its
bundle's features of the first frame, its host projection and hold, its LSTM stepped by the golden
runtime (numpy float32) with the normalized prediction fed back, as the torch test does for a run.
"""
from __future__ import annotations

import math
import os

import numpy as np

from golden.lstm import LstmFileError, LstmRuntime, load_arrays

from ..artefacts import FLOAT_PACK, FLOAT_PACK_ENCODER, POLICY_FOLDER, POLICY_PACK, identify, open_encoder
from ..common.errors import PbdcaeError
from ..data.demofile import DemoFile
from ..lstm.checkpoint import load_lstm
from ..common.atomic import save_figure_atomic, write_json_atomic
from ..synth.floor import held, reproduces, scene_floor_sq
from ..synth.script import HAND_STARTS, NOMINAL_LENGTH
from ..robot import JOINT_NAMES, NUM_JOINTS, gripper_index, joint_slice
from ..vision.checkpoint import load_checkpoint
from .features import extract, extract_bundle
from .train import joint_rmse, load_sequences, multi_step_joint_rmse

FLOOR_REALIZATIONS = 32         # script draws per validation scene for the floor estimate


def baselines(data: str, floor_realizations: int = FLOOR_REALIZATIONS) -> dict:
    """RMSE (deg) on the validation episodes' steps 2..N of the two model-free predictions,
    and, for synthetic demonstrations, the estimated floor (synth.floor)."""
    with DemoFile(data) as demos:
        train = [demos.joints[n].astype(np.float64) for n in demos.names("train")]
        val = [demos.joints[n].astype(np.float64) for n in demos.names("val")]
        val_attrs = [demos.attrs(n) for n in demos.names("val")]
    t_max = max(len(j) for j in train + val)
    train_held = held(train, t_max)
    predictions = {"mean_posture": lambda n: np.broadcast_to(np.concatenate(train).mean(0), (n, NUM_JOINTS)),
                   "mean_trajectory": lambda n: train_held.mean(0)[:n]}
    out = {}
    for name, predict in predictions.items():
        err = np.concatenate([(predict(len(j))[1:] - j[1:]).ravel() for j in val])
        out[name] = round(float(np.sqrt(np.mean(err ** 2))), 4)
    if floor_realizations:
        floor = scripted_floor(val_attrs, val, floor_realizations)
        if floor is not None:
            out["scene_floor_estimate"] = round(floor, 4)
    return out


def scripted_floor(attrs: list[dict], joints: list[np.ndarray], realizations: int) -> float | None:
    """RMSE floor (deg) over the episodes, or None unless every one is a synthetic episode
    that its seed regenerates exactly."""
    sq, count = 0.0, 0
    for a, j in zip(attrs, joints):
        if a.get("source") != "synthetic" or "seed" not in a:
            return None
        seed, length = int(a["seed"]), int(a.get("script_length", NOMINAL_LENGTH))
        hand_start = str(a.get("hand_start", "grasp"))
        if hand_start not in HAND_STARTS or not reproduces(seed, length, j.astype(np.float32), hand_start):
            return None
        s, c = scene_floor_sq(seed, length, realizations, hand_start)
        sq, count = sq + s, count + c
    return math.sqrt(sq / count) if count else None


def check_splits(data: str) -> None:
    """The scores are on validation episodes and the baselines need training ones: both must be there."""
    with DemoFile(data) as demos:
        for split in ("val", "train"):
            if not demos.names(split):
                raise PbdcaeError(f"{data}: no {split} episodes (attribute split={split!r}); eval lstm scores "
                                  f"the validation episodes against baselines from the training ones "
                                  f"(data synth/import with `val_every` N makes every N-th one validation)")


def evaluate_lstm(runs: list[str], data: str, output: str, episode: int = 0, progress: bool = True) -> dict:
    check_splits(data)
    results, curves = {}, []
    recorded = None
    for r in runs:
        if identify(r) in (POLICY_PACK, POLICY_FOLDER, FLOAT_PACK):
            names, val, preds, nf, variant = pack_open_loop(r, data, progress)
            rmse = joint_rmse(preds, val, nf)
            payload = {"encoder": {"run": os.path.abspath(r), "variant": variant}, "meta": {}}
        else:
            model, norm, payload = load_lstm(r)
            _, _, split = load_sequences(payload["encoder"]["run"], data, progress,
                                         payload["encoder"].get("projection") or False)
            nf = int(payload["dims"]["features"])
            val = [x for _, x in split["val"]]
            names = [n for n, _ in split["val"]]
            rmse, preds = multi_step_joint_rmse(model, norm, val, nf)
        js = joint_slice(nf)
        mae = float(np.mean(np.concatenate([np.abs(p[1:, js] - s[1:, js]).ravel() for p, s in zip(preds, val)])))
        gi = gripper_index(nf)
        g_rmse = math.sqrt(float(np.mean(np.concatenate([(p[1:, gi] - s[1:, gi]) ** 2
                                                          for p, s in zip(preds, val)]))))
        key = payload["encoder"]["variant"]
        key = key if key not in results else f"{key}:{r}"
        results[key] = {"run": os.path.abspath(r), "encoder": payload["encoder"]["run"],
                        "joint_rmse_deg": round(rmse, 4), "joint_mae_deg": round(mae, 4),
                        "gripper_rmse": round(g_rmse, 4), "episodes": len(val),
                        "steps": int(sum(len(s) - 1 for s in val)), "epoch": payload["meta"].get("epoch")}
        k = min(episode, len(val) - 1)
        curves.append((key, preds[k][:, js]))
        recorded = (names[k], val[k][:, js])
    out = {"data": os.path.abspath(data), "split": "val",
           "metric": "multi-step prediction from t=1, RMS joint error in degrees over 12 joints and all steps",
           "models": results, "baselines_joint_rmse_deg": baselines(data)}
    os.makedirs(output, exist_ok=True)
    write_json_atomic(os.path.join(output, "lstm.json"), out, sort_keys=False)
    _figure(recorded, curves, os.path.join(output, "joints.png"))
    print(f"multi-step joint prediction on the validation episodes of {data}:")
    print(f"  {'model':<8} {'RMSE (deg)':>11} {'MAE (deg)':>10} {'gripper RMSE':>13}")
    for key, r in results.items():
        print(f"  {key:<8} {r['joint_rmse_deg']:>11.3f} {r['joint_mae_deg']:>10.3f} {r['gripper_rmse']:>13.3f}")
    b = out["baselines_joint_rmse_deg"]
    print(f"  baselines without a model (RMSE, deg): training mean posture {b['mean_posture']:.3f}, "
          f"training mean trajectory {b['mean_trajectory']:.3f}")
    if "scene_floor_estimate" in b:
        print(f"  floor for any prediction from t=1 on these synthetic scenes (estimate, RMSE, deg): "
              f"{b['scene_floor_estimate']:.3f}")
    print(f"wrote {os.path.join(output, 'lstm.json')} and {os.path.join(output, 'joints.png')}")
    return out


def pack_open_loop(pack: str, data: str, progress: bool = True):
    """(validation names, recorded sequences [features, joints, gripper] with the pack's held
    projection as features, predictions from x_1, the LSTM's feature count, the encoder variant) of a
    policy pack or folder (or a float pack: its encoder.pt on torch): x_1's features are the host's
    projection of frame 0's encoder features (golden/lstm.py LstmRuntime.project), then open_loop."""
    try:
        rt = LstmRuntime(load_arrays(os.path.join(pack, "host", "lstm.npz")), f"{pack}: host/lstm.npz")
    except LstmFileError as exc:
        raise PbdcaeError(str(exc)) from None
    if rt.head is not None or rt.relative:
        raise PbdcaeError(f"{pack}: host/lstm.npz has a residual head or relative joints; eval lstm tests those "
                          f"from their `train lstm` run")
    if identify(pack) == FLOAT_PACK:
        feats = extract(load_checkpoint(os.path.join(pack, FLOAT_PACK_ENCODER))[0], data, progress=progress, first=1)
    else:
        feats = extract_bundle(open_encoder(pack)[0], data, progress=progress, first=1)
    first = {}
    with DemoFile(data) as demos:
        for n in demos.names("val"):
            rt.reset()              # the hold keeps an episode's state: each read-out from a fresh one
            first[n] = rt.project(feats[n][0])
        names, val, preds = open_loop(rt, demos, first)
    return names, val, preds, int(rt.info["features"]), str(rt.info.get("encoder_variant", "pb"))


def open_loop(rt: LstmRuntime, demos: DemoFile, first: dict[str, np.ndarray]):
    """(names, recorded sequences [first[name] held, joints, gripper], predictions from x_1) of the
    episodes named in `first`, whose value is the LSTM's feature input, held over the episode (a
    pack's read-out of frame 0; benchmarks/issue21/open_loop_exact_plan.py gives the recorded plan):
    each normalized prediction is fed back, as the paper's multi-step test does."""
    nf = int(rt.info["features"])
    names, val, preds = [], [], []
    for n, f in first.items():
        j = np.asarray(demos.joints[n], np.float32)
        g = np.asarray(demos.gripper[n], np.float32).reshape(len(j), -1)
        rt.reset()
        seq = np.concatenate([np.broadcast_to(np.asarray(f, np.float32), (len(j), nf)), j, g], axis=1)
        z, out = (seq[0] - rt.mean) / rt.std, [seq[0]]
        for _ in range(len(j) - 1):
            z = rt.step_normalized(z)
            out.append(z * rt.std + rt.mean)
        names.append(n)
        val.append(seq.astype(np.float64))
        preds.append(np.stack(out).astype(np.float32))
    return names, val, preds


def _figure(recorded, curves, path):
    import matplotlib       # only for the figure: every other command starts without it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    name, rec = recorded
    fig, axes = plt.subplots(3, 4, figsize=(14, 7.5), sharex=True)
    for k, ax in enumerate(axes.ravel()):
        ax.plot(rec[:, k], color="k", lw=1.6, label="recorded")
        for key, pred in curves:
            ax.plot(pred[:, k], lw=1.0, label=key.upper())
        ax.set_title(JOINT_NAMES[k], fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"multi-step prediction from t=1, validation episode {name} (degrees)", fontsize=10)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)
