"""A trained LSTM as the host files of a policy (docs/format.md, "Policy files"): the arrays
golden/lstm.py steps on the board's ARM, and their npz/json bytes."""
from __future__ import annotations

import io
import json

import numpy as np

from ..robot import GRIPPER_NAME, JOINT_NAMES


def policy_arrays(lstm_model, norm, encoder: dict, dims: dict) -> dict:
    """The host files' arrays (golden/lstm.py documents them), from a trained LSTM."""
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in lstm_model.state_dict().items()}
    arrays = {"norm_mean": norm.mean.astype(np.float32), "norm_std": norm.std.astype(np.float32),
              "fc_w": sd["fc.weight"], "fc_b": sd["fc.bias"],
              "feature_scale": np.asarray(encoder["affine_scale"], np.float32),
              "feature_shift": np.asarray(encoder["affine_shift"], np.float32)}
    if norm.is_residual:       # train lstm --output residual (lstm/model.py); absent: the paper's head
        arrays.update(out_mean=norm.out_mean.astype(np.float32), out_std=norm.out_std.astype(np.float32),
                      out_residual=norm.residual.astype(np.float32))
    proj = encoder.get("projection")
    if proj is not None:      # train lstm --feature-head/--plan-head/--feature-hold: golden/lstm.py LstmRuntime.project
        arrays["feature_proj_w"] = np.asarray(proj["weight"], np.float32)
        arrays["feature_proj_b"] = np.asarray(proj["bias"], np.float32)
    for l in range(int(dims["layers"])):
        arrays[f"w_ih_{l}"] = sd[f"lstms.{l}.weight_ih_l0"]
        arrays[f"w_hh_{l}"] = sd[f"lstms.{l}.weight_hh_l0"]
        arrays[f"b_ih_{l}"] = sd[f"lstms.{l}.bias_ih_l0"]
        arrays[f"b_hh_{l}"] = sd[f"lstms.{l}.bias_hh_l0"]
    info = {**{k: int(v) for k, v in dims.items()}, "joint_names": list(JOINT_NAMES), "gripper_name": GRIPPER_NAME,
            "joint_unit": "degree", "gripper_range": "0 open .. 1 closed",
            "input": {"height": int(encoder["height"]), "width": int(encoder["width"]), "channels": "RGB uint8"},
            "encoder_hash": encoder["hash"], "encoder_variant": encoder["variant"],
            **({"encoder_features": int(np.asarray(proj["weight"]).shape[1]),
                "feature_projection": "features = feature_proj_w f + feature_proj_b of the encoder's features f",
                "feature_hold": int(proj.get("hold", 0)), "projection_source": str(proj.get("source", ""))}
               if proj is not None else {}),
            **({"relative_joints": True, "joint_origin": "features[0:joints] (the plan's grasp pose)"}
               if proj is not None and proj.get("relative_joints") else {}),
            "normalization": "z = (x - norm_mean) / norm_std, x = [features, joints (deg), gripper]",
            "output": ("x_next = out_residual * x + y * out_std + out_mean" if norm.is_residual
                       else "x_next = y * norm_std + norm_mean")}
    arrays["policy_json"] = np.array(json.dumps(info))
    return arrays


def npz_bytes(arrays: dict) -> bytes:
    # compressed: an ensemble's block-diagonal matrices (lstm/ensemble.py) are mostly zeros, and a
    # shipped policy folder stays under 5 MB; np.load reads both forms alike
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def host_files(arrays: dict) -> dict:
    """{relative path: bytes} of a policy folder's host/ files (docs/format.md, "Policy files")."""
    info = json.loads(str(arrays["policy_json"]))
    return {"host/lstm.npz": npz_bytes(arrays), "host/policy.json": (json.dumps(info, indent=2) + "\n").encode()}
