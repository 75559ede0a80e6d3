"""One way to open an artefact.  Given a path, `identify` says what it is and the
`open_*` functions open it, every problem a PbdcaeError (or golden's BundleError)
that names the path and what was expected.

    bundle         *.pbb: a zip holding manifest.json (golden/bundle.py; no torch)
    checkpoint     a pbdcae-checkpoint .pt: a DCAE's weights (vision/checkpoint.py)
    dcae-run       a `train dcae` folder: model.pt, run.json, log.csv
    lstm-run       a `train lstm` folder (lstm.pt ...), or its lstm.pt
    hls-project    an `export`ed folder: project.json, bundle.pbb, src/, tb/
    policy-folder  an hls-project that also holds host/lstm.npz (export of an LSTM run)
    policy-pack    bundle.pbb + host/ without the HLS sources (export RUN --format policy): what
                   models/ ships; rollout and run take it, export turns it into a policy-folder
    float-pack     encoder.pt (a float encoder's checkpoint) + host/: `train readout` of an fp
                   encoder; rollout and run take it on the torch backend only (no hardware path)

Torch is loaded only for checkpoints and runs (the imports marked so): bundles and projects open
without it.
"""
from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from golden import read_bundle

from .common.errors import PbdcaeError
from .hls.project import read_manifest
from .lstm.export import policy_arrays
from .vision.config import ModelConfig

BUNDLE, CHECKPOINT, DCAE_RUN, LSTM_RUN = "bundle", "checkpoint", "dcae-run", "lstm-run"
HLS_PROJECT, POLICY_FOLDER, POLICY_PACK = "hls-project", "policy-folder", "policy-pack"
FLOAT_PACK = "float-pack"
FLOAT_PACK_ENCODER = "encoder.pt"
EXPECTED = "a bundle (.pbb), a checkpoint (.pt), a `train dcae` or `train lstm` run folder, or an exported project"


def _is_bundle(p: Path) -> bool:
    if not zipfile.is_zipfile(p):
        return False
    try:
        with zipfile.ZipFile(p) as zf:
            return "manifest.json" in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def identify(path: str | Path) -> str:
    p = Path(path)
    if p.is_dir():
        if (p / "project.json").is_file():
            return POLICY_FOLDER if (p / "host" / "lstm.npz").is_file() else HLS_PROJECT
        if (p / "bundle.pbb").is_file() and (p / "host" / "lstm.npz").is_file():
            return POLICY_PACK
        if (p / FLOAT_PACK_ENCODER).is_file() and (p / "host" / "lstm.npz").is_file():
            return FLOAT_PACK
        if (p / "lstm.pt").is_file():
            return LSTM_RUN
        if (p / "model.pt").is_file():
            return DCAE_RUN
        raise PbdcaeError(f"{path}: a folder that is none of {EXPECTED} (no project.json, lstm.pt or model.pt)")
    if not p.is_file():
        raise PbdcaeError(f"{path}: no such file or folder")
    if _is_bundle(p):
        return BUNDLE
    if p.name == "lstm.pt":
        return LSTM_RUN
    return CHECKPOINT          # load_checkpoint names what it found if it is not one


# ------------------------------------------------------------------ encoders
def open_encoder(path: str | Path):
    """(Bundle, source name) of anything that holds a binary encoder: a bundle, a checkpoint or
    DCAE run (exported on the fly), an LSTM run (the encoder it was trained on) or a project."""
    kind = identify(path)
    p = Path(path)
    if kind == BUNDLE:
        return read_bundle(str(p)), p.name
    if kind in (HLS_PROJECT, POLICY_FOLDER, POLICY_PACK):
        return read_bundle(str(project_bundle_path(p))), f"{p.name}/bundle.pbb"
    if kind == LSTM_RUN:
        return open_encoder(lstm_encoder_path(p))
    if kind == FLOAT_PACK:
        raise PbdcaeError(f"{path}: a float policy pack ({FLOAT_PACK_ENCODER}: an fp encoder), which has no binary "
                          f"encoder to export, report or run on hardware; it runs on the torch backend only")
    from .vision.checkpoint import load_checkpoint, resolve_model_path   # torch: checkpoints only
    from .vision.export import model_to_bundle
    ckpt = Path(resolve_model_path(str(p)))
    model, meta = load_checkpoint(str(ckpt))
    if not model.binary_encoder:      # named here, where the file is known
        raise PbdcaeError(f"{ckpt}: variant {model.cfg.variant}, a float encoder; only pb and fb models "
                          f"(binary encoders) have a bundle, a QONNX graph or hardware")
    source = {"checkpoint": ckpt.name, **{k: v for k, v in meta.items() if isinstance(v, (str, int, float))}}
    return model_to_bundle(model, source), ckpt.name


def open_model_config(path: str | Path):
    """(ModelConfig, Bundle or None): the architecture, and the bundle when the encoder is binary."""
    kind = identify(path)
    if kind in (BUNDLE, HLS_PROJECT, POLICY_FOLDER, POLICY_PACK):
        bundle, _ = open_encoder(path)
        return ModelConfig.from_dict(bundle.source.get("preset_config", {}),
                                     where=f"{path}: source.preset_config"), bundle
    if kind == LSTM_RUN:
        return open_model_config(lstm_encoder_path(path))
    if kind == FLOAT_PACK:
        return open_model_config(Path(path) / FLOAT_PACK_ENCODER)
    from .vision.checkpoint import load_checkpoint   # torch: checkpoints only
    from .vision.export import model_to_bundle
    model, _ = load_checkpoint(str(path))
    return model.cfg, (model_to_bundle(model) if model.binary_encoder else None)


# ------------------------------------------------------------------ projects
def project_bundle_path(project: str | Path) -> Path:
    p = Path(project) / "bundle.pbb"
    if not p.is_file():
        raise PbdcaeError(f"{project}: bundle.pbb missing (not a complete exported project)")
    return p


def open_project(project: str | Path) -> dict:
    """The checked project.json of an exported folder."""
    return read_manifest(project)


# ------------------------------------------------------------------ LSTM runs
@dataclass
class LstmRun:
    """A trained LSTM with the encoder it was trained on, checked to belong together."""
    path: str
    model: object           # lstm.model.MotionLSTM, eval mode
    norm: object            # lstm.model.Normalizer
    payload: dict           # the lstm.pt dict (dims, encoder record, meta)
    encoder: object         # vision.model.PBDCAE, eval mode; None for the oracle (synth/oracle.py)
    encoder_path: str

    def host_arrays(self) -> dict:
        """The policy's host files as arrays (golden/lstm.py documents them)."""
        return policy_arrays(self.model, self.norm, self.payload["encoder"], self.payload["dims"])


def open_lstm_run(path: str | Path) -> LstmRun:
    from .lstm.checkpoint import load_lstm           # torch: runs only
    from .vision.checkpoint import load_checkpoint, model_hash
    run = str(path)
    model, norm, payload = load_lstm(run)
    enc_path = payload["encoder"].get("run", "")
    if enc_path == "oracle" and payload["encoder"].get("variant") == "oracle":
        return LstmRun(run, model, norm, payload, None, "oracle")     # synth/oracle.py: no image encoder
    if not isinstance(enc_path, str) or not os.path.exists(enc_path):
        raise PbdcaeError(f"{run}: its encoder {enc_path!r} is missing (moved? the LSTM records its path)")
    encoder, _ = load_checkpoint(enc_path)
    check_pair(run, payload, encoder, model_hash(encoder))
    return LstmRun(run, model, norm, payload, encoder, enc_path)


def lstm_encoder_path(path: str | Path) -> str:
    """The image encoder an LSTM run was trained on; refused for an oracle LSTM, which has none."""
    run = open_lstm_run(path)
    if run.encoder is None:
        raise PbdcaeError(f"{path}: trained with `encoder` oracle (the demonstrator's towel state, no image "
                          f"encoder); there is no encoder to export, report or run, only rollout with `backend` oracle")
    return run.encoder_path


def check_pair(run: str, payload: dict, encoder, encoder_hash: str) -> None:
    """The LSTM of `run` was trained on exactly this encoder."""
    rec = payload["encoder"]
    proj = rec.get("projection")
    wants = int(payload["dims"]["features"]) if proj is None else int(np.asarray(proj["weight"]).shape[1])
    if wants != encoder.cfg.feature_size:
        raise PbdcaeError(f"{run}: the LSTM expects {wants} features, the encoder gives {encoder.cfg.feature_size}")
    scale, shift = encoder.fcs[-1].host_affine()
    if not (np.array_equal(np.asarray(rec["affine_scale"]), scale.numpy())
            and np.array_equal(np.asarray(rec["affine_shift"]), shift.numpy())):
        raise PbdcaeError(f"{run}: the encoder's host affine (feature normalization) differs from the one the "
                          f"LSTM was trained with (encoder retrained after the LSTM?)")
    if rec.get("hash") != encoder_hash:
        raise PbdcaeError(f"{run}: encoder weights changed since the LSTM was trained "
                          f"(hash {rec.get('hash')} recorded, {encoder_hash} found)")
