"""Checkpoint files as data: written atomically with torch.save, read with
torch.load(weights_only=True), which refuses any pickle that would execute code.
The DCAE (vision.checkpoint) and LSTM (motion.checkpoint) formats build on these."""
from __future__ import annotations

import io
import os
import pickle
import re
import warnings

import torch

from .atomic import atomic_path
from .errors import PbdcaeError


def atomic_torch_save(payload, path: str, replace: bool = True) -> None:
    """replace=False: create-or-fail (FileExistsError if `path` appeared meanwhile)."""
    # Serialized in memory and written by Python: torch.save's own writer turns a full disk
    # into "RuntimeError: [enforce fail at inline_container.cc] unexpected pos", without errno.
    buf = io.BytesIO()
    torch.save(payload, buf)
    try:
        with atomic_path(path, prefix=".ckpt-", suffix=".pt", replace=replace, what="checkpoint") as tmp:
            with open(tmp, "wb") as f:
                f.write(buf.getbuffer())
                f.flush()
                os.fsync(f.fileno())        # delayed allocation reports ENOSPC here, not at write
    except FileExistsError:
        raise PbdcaeError(f"{path}: already exists (another writer created it meanwhile; use `force` to "
                          f"replace it)") from None
    except OSError as exc:                  # named as the checkpoint, not its temporary
        raise PbdcaeError(f"{path}: cannot write the checkpoint: {exc.strerror or exc}") from None


def resolve_run_file(path: str, name: str, what: str) -> str:
    """A run folder stands for its checkpoint file `name`."""
    if os.path.isdir(path):
        inner = os.path.join(path, name)
        if not os.path.isfile(inner):
            raise PbdcaeError(f"{path}: a folder without {name} (expected {what})")
        return inner
    return path


KNOWN_MAGICS = ((b"\x89HDF\r\n\x1a\n", "an HDF5 file (a demonstration file?)"),
                (b"{", "a JSON file"), (b"\x1aE\xdf\xa3", "a video"),
                (b"PAR1", "a parquet table"))


def _sniff(path: str, fmt: str) -> None:
    """A file whose first bytes say what else it is is named as that: torch.load would call any
    non-checkpoint a pickle that could execute code."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return                                   # torch.load names the error below
    for magic, what in KNOWN_MAGICS:
        if head.startswith(magic):
            raise PbdcaeError(f"{path}: {what}, not a checkpoint (expected a {fmt} file written by pbdcae-gen)")


def read_payload(path: str, fmt: str) -> dict:
    """The checkpoint's dict, loaded as data only; its 'format' must be `fmt`."""
    if not os.path.isfile(path):
        raise PbdcaeError(f"{path}: no such file")
    _sniff(path, fmt)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # torch's pickle-protocol notes are not for the user
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        detail = next((ln.strip() for ln in str(exc).splitlines() if "GLOBAL" in ln), "")
        detail = re.sub(r"\s*was not an allowed global.*", "", detail)
        raise PbdcaeError(f"{path}: refused, the pickle holds more than plain data and could execute code "
                          f"(expected a pbdcae checkpoint){': ' + detail if detail else ''}") from None
    except Exception as exc:     # torch.load fails on foreign bytes in many ways (KeyError, EOFError, ...)
        raise PbdcaeError(f"{path}: not a checkpoint torch can read as data ({(str(exc).splitlines() or [type(exc).__name__])[0][:160]})") from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise PbdcaeError(f"{path}: not a {fmt} file (expected a dict with format={fmt!r}, "
                          f"found {payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})")
    return payload
