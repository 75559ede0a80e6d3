"""`train readout`: a plan-conditioned policy's read-out fit again, for another encoder or on other
recordings, its motion model kept as it is (issue 21, docs/training.md).

Why this is enough: an LSTM trained with --plan-teacher never sees the encoder in training.  Its
training episodes' input is the recorded plan, its normalization is fit on that, so its weights
are the same whichever encoder (or the oracle) it was trained beside; the training logs of three
encoders' seed 0 agree line for line (docs/reproduction.md, Issue 21 section 13).  What an encoder
adds is only its read-out: the ridge map from its features, held over the first frames, to the
plan (motion/plan_head.py).  So a new encoder, or a lab's own recordings for the shipped encoder,
needs a new read-out and not new LSTMs: seconds of features and one solve instead of ~20 minutes a
seed.  An LSTM trained on a read-out instead (no --plan-teacher) learned that read-out's errors;
a refit one is not what it learned from, and the result says so where the run records it.

The result is a policy pack (bundle.pbb + host/, runtime/policy.py), or for a float (fp) encoder
a float pack (encoder.pt + host/, torch backend only: the same motion model without binarization),
whose host/lstm.npz is the source's but for feature_proj_w, feature_proj_b (the new fit) and feature_scale, feature_shift (the
new bundle's host affine), plus readout.json: the fit's error on the training and validation
episodes.  From frames, joints and gripper only.
"""
from __future__ import annotations

import json
import os

import numpy as np

from golden.lstm import LstmFileError, LstmRuntime, hold_rows, load_arrays

from ..artefacts import (CHECKPOINT, DCAE_RUN, FLOAT_PACK, LSTM_RUN, POLICY_FOLDER, POLICY_PACK, identify,
                         open_encoder, open_lstm_run)
from ..common.errors import PbdcaeError
from ..data.demofile import DemoFile
from ..lstm.export import host_files
from ..robot import JOINT_NAMES, NUM_JOINTS
from ..runtime.policy import write_float_pack, write_policy_pack
from ..synth.kinematics import forward
from ..vision.checkpoint import load_checkpoint, model_hash, resolve_model_path
from ..vision.motion_head import episode_plan
from .features import extract, extract_bundle, held_to_length
from .plan_head import PLAN_OUTPUTS, PLAN_OUTPUTS_TASK, plan_projection

PLAN_SOURCE = "plan head"       # how plan_projection's records begin (its "source")


def _policy_arrays(policy: str) -> tuple[dict, object, str | None]:
    """(host arrays, the policy's own bundle or None, whether its LSTM was taught on recorded plans:
    "yes", "no", or None where nothing records it) of a policy pack, policy folder or LSTM run."""
    kind = identify(policy)
    if kind in (POLICY_PACK, POLICY_FOLDER, FLOAT_PACK):
        try:
            arrays = load_arrays(os.path.join(policy, "host", "lstm.npz"))
        except LstmFileError as exc:
            raise PbdcaeError(str(exc)) from None
        return arrays, None if kind == FLOAT_PACK else open_encoder(policy)[0], None
    if kind != LSTM_RUN:
        raise PbdcaeError(f"{policy}: expected a policy pack, an exported policy folder or a `train lstm` run "
                          f"(found a {kind})")
    run = open_lstm_run(policy)
    # the oracle and a float encoder have no bundle: `encoder` must then name the one to read out
    bundle = open_encoder(run.encoder_path)[0] if run.encoder is not None and run.encoder.binary_encoder else None
    return run.host_arrays(), bundle, _taught(policy, run.payload)


def _taught(run_dir: str, payload: dict) -> str | None:
    """Whether the run (or every member of an ensemble) was trained with plan_teacher, from run.json."""
    runs = [m["run"] for m in payload.get("meta", {}).get("members", [])] or [run_dir]
    seen = []
    for r in runs:
        p = os.path.join(r if os.path.isdir(r) else os.path.dirname(r), "run.json")
        try:
            with open(p) as f:
                seen.append(bool(json.load(f).get("plan_teacher")))
        except (OSError, ValueError):
            return None
    return "yes" if all(seen) else "no"


def _plan_space(info: dict, arrays: dict, policy: str) -> str:
    src = str(info.get("projection_source", ""))
    if "feature_proj_w" not in arrays or not src.startswith(PLAN_SOURCE):
        raise PbdcaeError(f"{policy}: its LSTM reads no plan read-out (projection_source {src or 'absent'!r}); "
                          f"a read-out is refit only for an LSTM trained on a plan read-out (`plan_head`)")
    n = int(info["features"])
    if n not in (PLAN_OUTPUTS, PLAN_OUTPUTS_TASK):
        raise PbdcaeError(f"{policy}: policy_json features {n}: expected {PLAN_OUTPUTS} (a joint plan) or "
                          f"{PLAN_OUTPUTS_TASK} (a fingertip plan)")
    return "joints" if n == PLAN_OUTPUTS else "task"


def _fit_errors(feats: dict, demos, names: list[str], proj: dict, space: str) -> dict | None:
    """The read-out against each episode's recorded plan, at its last step (the held value): RMS
    over the grasp's and the release's entries (degrees, or cm for a fingertip plan) and, for a
    joint plan, the distance of the right fingertip at the grasp in the table plane (cm)."""
    w, b, k = np.asarray(proj["weight"], np.float64), np.asarray(proj["bias"], np.float64), int(proj["hold"])
    half = PLAN_OUTPUTS // 2 if space == "joints" else PLAN_OUTPUTS_TASK // 2
    unit = 1.0 if space == "joints" else 100.0
    err, tip = [], []
    for n in names:
        plan = episode_plan(demos.joints[n], demos.gripper[n], space)
        if plan is None:
            continue
        got = w @ hold_rows(feats[n], k)[-1].astype(np.float64) + b
        err.append((got - plan) * unit)
        if space == "joints":
            arm = NUM_JOINTS // 2
            tip.append(100 * np.linalg.norm(forward("r", got[:arm])["tip"][:2] - forward("r", plan[:arm])["tip"][:2]))
    if not err:
        return None
    e = np.array(err)
    out = {"episodes": len(e), "unit": "degree" if space == "joints" else "cm",
           "grasp_rms": round(float(np.sqrt(np.mean(e[:, :half] ** 2))), 3),
           "release_rms": round(float(np.sqrt(np.mean(e[:, half:] ** 2))), 3)}
    if space == "joints":
        # which joints the read-out misses (issue 21: the right hand's roll, i.e. the towel's yaw)
        rms = np.sqrt(np.mean(e ** 2, axis=0))
        out["joint_rms"] = {part: {JOINT_NAMES[j]: round(float(rms[k * half + j]), 3) for j in range(half)}
                            for k, part in enumerate(("grasp", "release"))}
    if tip:
        out.update(grasp_tip_cm_mean=round(float(np.mean(tip)), 3), grasp_tip_cm_median=round(float(np.median(tip)), 3))
    return out


def refit_readout(policy: str, data: str, output: str, encoder: str = "", ridge: float = 0.1, hold: int | None = None,
                  force: bool = False, progress: bool = True) -> dict:
    """Writes the policy pack `output` (a float pack for an fp `encoder`): `policy`'s LSTM with its
    plan read-out fit again on the training episodes of `data`, from the features of `encoder` (a bundle, checkpoint, DCAE run or
    pack; default the policy's own encoder), held over `hold` frames (default the policy's hold; a
    plan-teacher LSTM never saw the hold in training, so it is the read-out's to choose).  Returns
    readout.json's record."""
    arrays, own, taught = _policy_arrays(policy)
    try:
        LstmRuntime(arrays, f"{policy}: host/lstm.npz")
    except LstmFileError as exc:
        raise PbdcaeError(str(exc)) from None
    info = json.loads(str(arrays["policy_json"]))
    space = _plan_space(info, arrays, policy)
    model = _float_model(encoder) if encoder else None
    if model is not None:
        bundle = None
    elif encoder:
        bundle = open_encoder(encoder)[0]
    elif own is not None:
        bundle = own
    else:
        raise PbdcaeError(f"{policy}: trained with `encoder` oracle or a float encoder, it has no binary encoder "
                          f"to read out; give `encoder` (a bundle, checkpoint, DCAE run or policy pack)")
    if hold is None:
        hold = int(info.get("feature_hold", 0))
    if hold < 0:
        raise PbdcaeError(f"feature_hold {hold}: expected >= 0 frames (0: every frame's own read-out)")
    with DemoFile(data) as demos:
        train_names, val_names = demos.names("train"), demos.names("val")
        if not train_names:
            raise PbdcaeError(f"{data}: no training episodes to fit the read-out on")
        raw = (extract(model, data, progress=progress, first=hold) if model is not None
               else extract_bundle(bundle, data, progress=progress, first=hold))
        feats = held_to_length(raw, demos, hold)
        proj = plan_projection(feats, demos, train_names, hold, ridge, space)
        errors = {s: _fit_errors(feats, demos, names, proj, space)
                  for s, names in (("train", train_names), ("val", val_names))}
    if model is not None:         # a float encoder: its own host affine and hash, as `train lstm` records them
        scale, shift = (t.numpy() for t in model.fcs[-1].host_affine())
        (h, w), n_feat, digest = (model.cfg.height, model.cfg.width), model.cfg.feature_size, model_hash(model)
        variant = model.cfg.variant
    else:
        scale, shift = bundle.affine_scale, bundle.affine_shift
        (h, w), n_feat, digest = bundle.input_shape[:2], bundle.feature_size, bundle.digest()
        variant = str(bundle.source.get("variant", "pb"))
    same_encoder = own is not None and bundle is not None and own.digest() == digest
    new = dict(arrays)
    new["feature_proj_w"], new["feature_proj_b"] = proj["weight"], proj["bias"]
    new["feature_scale"] = np.asarray(scale, np.float32)
    new["feature_shift"] = np.asarray(shift, np.float32)
    new_info = {**info, "input": {**info.get("input", {}), "height": int(h), "width": int(w)},
                "encoder_features": int(n_feat), "feature_hold": int(hold),
                "projection_source": f"{proj['source']}; refit by `train readout` on {os.path.basename(data)} "
                                     f"(the LSTM of {os.path.basename(os.path.normpath(policy))})"}
    if not same_encoder:            # a bundle has no torch hash: its digest (golden.Bundle.digest)
        new_info.update(encoder_hash=digest, encoder_variant=variant)
    new["policy_json"] = np.array(json.dumps(new_info))
    try:
        LstmRuntime(new, "refit read-out")
    except LstmFileError as exc:    # e.g. a bundle whose feature count the source's shapes cannot take
        raise PbdcaeError(f"{encoder or policy}: {exc}") from None
    record = {"policy": os.path.abspath(policy), "encoder": os.path.abspath(encoder) if encoder else "(the policy's own)",
              "encoder_digest": digest, "encoder_variant": variant, "data": os.path.abspath(data),
              "plan_space": space, "feature_hold": hold,
              "ridge": ridge, "train_episodes": len(train_names), "val_episodes": len(val_names),
              "motion_model_taught_on_recorded_plans": taught, "fit": errors,
              "train_episodes_without_plan": len(train_names) - (errors["train"] or {}).get("episodes", 0),
              "note": ("the LSTM is the source's; with --plan-teacher its weights do not depend on the encoder, so "
                       "this is what `train lstm` on this encoder and data gives, exactly where every training "
                       "episode of its data recorded a grasp and a release (one that did not is taught the read-out)"
                       if taught == "yes" else
                       "the source LSTM was trained on its own read-out (no --plan-teacher): this read-out is not "
                       "the one it learned from" if taught == "no" else
                       "a pack does not record how its LSTM was trained; the refit equals `train lstm` on this "
                       "encoder only if it was trained with --plan-teacher")}
    files = {**host_files(new), "readout.json": (json.dumps(record, indent=2) + "\n").encode()}
    if model is not None:
        write_float_pack(output, resolve_model_path(encoder), files, force=force)
    else:
        write_policy_pack(output, bundle, files, force=force)
    return record


def _float_model(encoder: str):
    """The float (fp) encoder that `encoder` holds, in eval mode, or None where it is a binary one
    (or a bundle, project or pack: open_encoder's to read)."""
    if identify(encoder) not in (CHECKPOINT, DCAE_RUN):
        return None
    model, _ = load_checkpoint(encoder)
    return None if model.binary_encoder else model
