"""Checkpoints: data only.  Loaded with torch.load(weights_only=True), which
refuses any pickle that would execute code, then checked against the
architecture that its config describes."""
from __future__ import annotations

import os
import pickle
import re
import warnings
import zipfile

import torch

from ..common.atomic import atomic_path
from .config import ModelConfig
from ..common.errors import PbdcaeError
from .model import PBDCAE

CHECKPOINT_FORMAT = "pbdcae-checkpoint"
CHECKPOINT_VERSION = 1


def save_checkpoint(model: PBDCAE, path: str, meta: dict | None = None, train_state: dict | None = None) -> None:
    """One file, written under a temporary name and renamed: a kill at any moment
    leaves either the previous checkpoint or this one.  `train_state` (optimizer,
    position in the run) travels in the same file so that model and optimizer
    can never come from different steps."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": model.cfg.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "meta": meta or {},
    }
    if train_state is not None:
        payload["train_state"] = train_state
    atomic_torch_save(payload, path)


def atomic_torch_save(payload, path: str) -> None:
    with atomic_path(path, prefix=".ckpt-", suffix=".pt") as tmp:
        torch.save(payload, tmp)


def resolve_run_file(path: str, name: str, what: str) -> str:
    """A run folder stands for its checkpoint file `name`."""
    if os.path.isdir(path):
        inner = os.path.join(path, name)
        if not os.path.isfile(inner):
            raise PbdcaeError(f"{path}: a folder without {name} (expected {what})")
        return inner
    return path


def resolve_model_path(path: str) -> str:
    """A `train dcae` run folder stands for its model.pt."""
    return resolve_run_file(path, "model.pt", "a training run folder or a checkpoint")


def read_payload(path: str, fmt: str = CHECKPOINT_FORMAT) -> dict:
    """The checkpoint's dict, loaded as data only; its 'format' must be `fmt`."""
    if not os.path.isfile(path):
        raise PbdcaeError(f"{path}: no such file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # torch's pickle-protocol notes are not for the user
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        detail = next((ln.strip() for ln in str(exc).splitlines() if "GLOBAL" in ln), "")
        detail = re.sub(r"\s*was not an allowed global.*", "", detail)
        raise PbdcaeError(f"{path}: refused, the pickle holds more than plain data and could execute code "
                          f"(expected a pbdcae checkpoint){': ' + detail if detail else ''}") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        raise PbdcaeError(f"{path}: not a checkpoint torch can read as data ({str(exc).splitlines()[0][:160]})") from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise PbdcaeError(f"{path}: not a {fmt} file (expected a dict with format={fmt!r}, "
                          f"found {payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})")
    return payload


def load_checkpoint(path: str, with_payload: bool = False):
    """Returns (model in eval mode, meta) [+ the raw payload].  Every problem is a
    PbdcaeError naming path and field.  A run folder means its model.pt."""
    path = resolve_model_path(path)
    payload = read_payload(path)
    if payload.get("version") != CHECKPOINT_VERSION:
        raise PbdcaeError(f"{path}: checkpoint version {payload.get('version')!r}, expected {CHECKPOINT_VERSION}")
    if not isinstance(payload.get("config"), dict):
        raise PbdcaeError(f"{path}: field 'config' missing or not a dict")
    cfg = ModelConfig.from_dict(payload["config"], where=f"{path}: config")
    model = PBDCAE(cfg)
    expected = model.state_dict()
    state = payload.get("state_dict")
    if not isinstance(state, dict):
        raise PbdcaeError(f"{path}: field 'state_dict' missing or not a dict")
    unexpected = sorted(set(state) - set(expected))
    if unexpected:
        raise PbdcaeError(f"{path}: unsupported layer/parameter '{unexpected[0]}' "
                          f"(not part of the PB-DCAE that config describes)")
    missing = sorted(set(expected) - set(state))
    if missing:
        raise PbdcaeError(f"{path}: parameter '{missing[0]}' missing (checkpoint of another architecture?)")
    for key, ref in expected.items():
        val = state[key]
        if not isinstance(val, torch.Tensor):
            raise PbdcaeError(f"{path}: '{key}' is {type(val).__name__}, expected a tensor")
        if tuple(val.shape) != tuple(ref.shape):
            raise PbdcaeError(f"{path}: '{key}' has shape {tuple(val.shape)}, expected {tuple(ref.shape)} "
                              f"for the config (another architecture?)")
        if val.is_floating_point() and not torch.isfinite(val).all():
            bad = int((~torch.isfinite(val)).sum())
            raise PbdcaeError(f"{path}: '{key}' has {bad} NaN/inf value(s); weights and BN statistics must be finite")
        if key.endswith("running_var") and (val < 0).any():
            raise PbdcaeError(f"{path}: '{key}' has negative variances")
    model.load_state_dict(state)
    model.eval()
    meta = payload.get("meta", {})
    meta = meta if isinstance(meta, dict) else {}
    return (model, meta, payload) if with_payload else (model, meta)
