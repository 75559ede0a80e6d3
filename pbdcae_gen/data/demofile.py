"""The demonstration file: one chunked HDF5 file (docs/format.md, 'Demonstrations').

    /                      attrs: format='pbdcae-demos', version=1, height, width,
                                  joint_names (12), gripper_name
    /episodes/<name>       attrs: rate_hz, source, robot, split ('train' | 'val'), + free-form extras
        frames   uint8   (T, H, W, 3)  RGB, chunked one frame per chunk, lzf-compressed
        joints   float32 (T, 12)       degrees, in joint_names order
        gripper  float32 (T, 1)        0 open .. 1 closed

Writers build the file under a temporary name and rename it when complete, so
an interrupted import or synthesis never leaves a half-written file behind.
open_demos() checks everything a reader relies on and names the file, episode
and field of the first problem.
"""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
from dataclasses import dataclass

import h5py
import numpy as np

from pbdcae_board.episode import episode_problem, whole_attribute

from ..common.atomic import clear_temporaries, naming_output, publish_file, temporary_prefix, usual_mode
from ..common.errors import PbdcaeError
from ..robot import GRIPPER_NAME, JOINT_NAMES

FORMAT = "pbdcae-demos"
ORACLE_DATASET = "oracle"      # a world's hidden state for the oracle diagnostic, never a policy input
VERSION = 1
SPLITS = ("train", "val")


class DemoWriter:
    """with DemoWriter(path, height, width) as w: w.add_episode(...)  -> path appears complete or not at all."""

    def __init__(self, path: str, height: int, width: int, force: bool = True):
        self.path, self.height, self.width, self.force = str(path), int(height), int(width), force
        if os.path.exists(self.path) and not force:
            raise PbdcaeError(f"{self.path}: already exists (use `force` to replace it)")
        if os.path.isdir(self.path):          # checked first: the rename at the end would fail on the .part
            raise PbdcaeError(f"{self.path}: is a folder (expected a .h5 file name; `force` replaces files only)")
        folder = os.path.dirname(os.path.abspath(self.path))
        self.tmp = None
        with naming_output(self.path, "demonstration file", lambda: self.tmp):
            os.makedirs(folder, exist_ok=True)
            # Named after the output and its writer's process: the next writer of this file removes
            # the .part of one that was killed, and names one that is still running.
            clear_temporaries(self.path, "data synth/import")
            fd, self.tmp = tempfile.mkstemp(prefix=temporary_prefix(self.path), suffix=".part", dir=folder)
            os.close(fd)
            try:
                self.file = h5py.File(self.tmp, "w")
            except BaseException:
                os.unlink(self.tmp)
                raise
        a = self.file.attrs
        a["format"], a["version"] = FORMAT, VERSION
        a["height"], a["width"] = self.height, self.width
        a["joint_names"] = np.array(JOINT_NAMES, dtype=h5py.string_dtype())
        a["gripper_name"] = GRIPPER_NAME
        self.episodes = self.file.create_group("episodes")
        self.count = 0

    def add_episode(self, name: str, frames: np.ndarray, joints: np.ndarray, gripper: np.ndarray, *,
                    rate_hz: float, source: str, robot: str, split: str, oracle: np.ndarray | None = None,
                    **extra) -> None:
        """oracle: a synthetic world's hidden state per frame (T, 7) for the oracle diagnostic
        (synth/oracle.py FEATURE_NAMES), stored apart from what a recording holds."""
        where = f"{self.path}: episode {name}"
        frames = np.asarray(frames)
        joints = np.asarray(joints, dtype=np.float32)
        gripper = np.asarray(gripper, dtype=np.float32).reshape(-1, 1)
        check_episode_arrays(where, frames, joints, gripper, self.height, self.width)
        # HDF5 reports a full disk only when its caches are written back, and then from
        # destructors (or not at all, ending in a crash): check the room first (the frames
        # uncompressed, an upper bound of what lzf stores), flush after each episode.
        need = frames.nbytes + joints.nbytes + gripper.nbytes + (1 << 20)
        free = shutil.disk_usage(os.path.dirname(os.path.abspath(self.tmp))).free
        if free < need:
            raise OSError(errno.ENOSPC, f"No space left on device (episode {name} needs up to {need >> 20} MiB, "
                          f"{free >> 20} MiB free)", self.path)
        if split not in SPLITS:
            raise PbdcaeError(f"{where}: split {split!r}, expected one of {SPLITS}")
        g = self.episodes.create_group(name)
        g.create_dataset("frames", data=frames, chunks=(1, self.height, self.width, 3), compression="lzf")
        g.create_dataset("joints", data=joints)
        g.create_dataset("gripper", data=gripper)
        if oracle is not None:
            g.create_dataset(ORACLE_DATASET, data=np.asarray(oracle, np.float32).reshape(len(frames), -1))
        g.attrs.update({"rate_hz": float(rate_hz), "source": source, "robot": robot, "split": split})
        for k, v in extra.items():
            g.attrs[k] = v
        self.file.flush()
        self.count += 1

    def close(self, ok: bool = True) -> None:
        with naming_output(self.path, "demonstration file", lambda: self.tmp):
            self._close(ok)

    def _close(self, ok: bool) -> None:
        try:
            self.file.close()
        except (OSError, RuntimeError):
            if ok:
                os.unlink(self.tmp)
                raise
        if ok and self.count:
            usual_mode(self.tmp)
            if self.force:
                os.replace(self.tmp, self.path)
            else:                                   # create-or-fail: a concurrent writer may have won
                try:
                    publish_file(self.tmp, self.path)
                except FileExistsError:
                    os.unlink(self.tmp)
                    raise PbdcaeError(f"{self.path}: already exists (written meanwhile; use `force` to replace it)") from None
        else:
            os.unlink(self.tmp)
            if ok:
                raise PbdcaeError(f"{self.path}: no episodes to write; nothing written")

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(ok=exc_type is None)
        return False


def check_episode_arrays(where: str, frames, joints, gripper, height: int, width: int) -> None:
    """The board's checks (pbdcae_board/episode.py), which run_policy.py applies too."""
    problem = episode_problem(frames, joints, gripper, height, width, len(JOINT_NAMES))
    if problem:
        raise PbdcaeError(f"{where}: {problem}")


def attr_text(v):
    """An HDF5 string attribute as str: other tools write fixed-length (numpy bytes_) or
    variable-length strings, h5py reads them as bytes or str."""
    if isinstance(v, bytes):                 # numpy.bytes_ too
        return v.decode("utf-8", "replace")
    return str(v) if isinstance(v, str) else v


def attr_int(v, path: str, field: str, minimum: int) -> int:
    """An integer attribute (a Python or numpy integer, or a whole float) >= minimum."""
    try:
        return whole_attribute(v, field, minimum)
    except ValueError as exc:
        raise PbdcaeError(f"{path}: {exc}") from None


@dataclass
class EpisodeInfo:
    name: str
    length: int
    split: str
    rate_hz: float
    source: str
    robot: str


class DemoFile:
    """A checked, open demonstration file.  Frames stay on disk; joints and gripper are small."""

    def __init__(self, path: str):
        self.path = str(path)
        if not os.path.isfile(self.path):
            raise PbdcaeError(f"{self.path}: no such file")
        if os.path.getsize(self.path) == 0:
            raise PbdcaeError(f"{self.path}: empty file, expected a {FORMAT} HDF5 file")
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as exc:
            raise PbdcaeError(f"{self.path}: not a readable HDF5 file (truncated or another format?): "
                              f"{str(exc).splitlines()[0][:120]}") from None
        try:
            self._check()
        except PbdcaeError:
            self.file.close()
            raise
        except (OSError, KeyError, ValueError, RuntimeError) as exc:
            self.file.close()
            raise PbdcaeError(f"{self.path}: unreadable HDF5 content (truncated?): "
                              f"{str(exc).splitlines()[0][:120]}") from None

    def _check(self) -> None:
        a = self.file.attrs
        if attr_text(a.get("format")) != FORMAT:
            raise PbdcaeError(f"{self.path}: attribute 'format' is {a.get('format')!r}, expected {FORMAT!r} "
                              f"(not a pbdcae demonstration file)")
        if attr_int(a.get("version"), self.path, "version", 0) != VERSION:
            raise PbdcaeError(f"{self.path}: version {a.get('version')!r}, expected {VERSION}")
        self.height = attr_int(a.get("height"), self.path, "height", 1)
        self.width = attr_int(a.get("width"), self.path, "width", 1)
        raw = a.get("joint_names", [])
        if not (isinstance(raw, (list, tuple)) or (isinstance(raw, np.ndarray) and raw.ndim == 1)):
            raise PbdcaeError(f"{self.path}: attribute 'joint_names' is {raw!r}, expected a list of "
                              f"{len(JOINT_NAMES)} names")
        names = [attr_text(n) for n in raw]
        if tuple(names) != JOINT_NAMES:
            raise PbdcaeError(f"{self.path}: joint_names {names}, expected {list(JOINT_NAMES)}")
        if "episodes" not in self.file or not len(self.file["episodes"]):
            raise PbdcaeError(f"{self.path}: no episodes (group /episodes missing or empty)")
        self.episodes: list[EpisodeInfo] = []
        self.joints: dict[str, np.ndarray] = {}
        self.gripper: dict[str, np.ndarray] = {}
        for name in sorted(self.file["episodes"]):
            g = self.file["episodes"][name]
            where = f"{self.path}: episode {name}"
            for field in ("frames", "joints", "gripper"):
                if field not in g or not isinstance(g[field], h5py.Dataset):
                    raise PbdcaeError(f"{where}: dataset '{field}' missing")
            frames, joints, gripper = g["frames"], g["joints"][()], g["gripper"][()]
            check_episode_arrays(where, frames, joints, gripper, self.height, self.width)
            split = attr_text(g.attrs.get("split", ""))
            if split not in SPLITS:
                raise PbdcaeError(f"{where}: attribute 'split' is {split!r}, expected one of {SPLITS}")
            rate = g.attrs.get("rate_hz", 0.0)
            if not (isinstance(rate, (int, float, np.integer, np.floating)) and not isinstance(rate, (bool, np.bool_))
                    and np.isfinite(rate) and rate >= 0):
                raise PbdcaeError(f"{where}: attribute 'rate_hz' is {rate!r}, expected a number >= 0")
            self.episodes.append(EpisodeInfo(name, frames.shape[0], split, float(rate),
                                             attr_text(g.attrs.get("source", "")), attr_text(g.attrs.get("robot", ""))))
            self.joints[name], self.gripper[name] = joints.astype(np.float32), gripper.astype(np.float32)

    def names(self, split: str | None = None) -> list[str]:
        return [e.name for e in self.episodes if split in (None, e.split)]

    def episode(self, key) -> EpisodeInfo:
        """By name or by index in sorted order."""
        if isinstance(key, int):
            if not 0 <= key < len(self.episodes):
                raise PbdcaeError(f"{self.path}: episode {key} out of range (0..{len(self.episodes) - 1})")
            return self.episodes[key]
        for e in self.episodes:
            if e.name == key:
                return e
        raise PbdcaeError(f"{self.path}: no episode {key!r}")

    def attrs(self, name: str) -> dict:
        """The episode group's attributes (rate_hz, source, split and the free-form extras)."""
        return {k: (attr_text(v) if isinstance(v, (bytes, str)) else v)
                for k, v in self.file["episodes"][name].attrs.items()}

    def oracle(self, name: str) -> np.ndarray | None:
        """The episode's stored oracle features (T, 7), None where the file has none."""
        g = self.file["episodes"][name]
        return g[ORACLE_DATASET][()].astype(np.float32) if ORACLE_DATASET in g else None

    def frames(self, name: str, index=slice(None)) -> np.ndarray:
        """Frames of one episode by int, slice or list of steps."""
        ds = self.file["episodes"][name]["frames"]
        if isinstance(index, (int, np.integer, slice)):
            return ds[index]
        # a list: one chunk read per frame; h5py's fancy indexing is ~100x slower on chunked data
        steps = [int(t) for t in index]
        out = np.empty((len(steps), *ds.shape[1:]), ds.dtype)
        for k, t in enumerate(steps):
            out[k] = ds[t]
        return out

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_demos(path: str) -> DemoFile:
    return DemoFile(path)
