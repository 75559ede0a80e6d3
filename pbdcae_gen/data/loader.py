"""Torch access to a demonstration file's frames, streamed from disk.

For data larger than RAM_CACHE_BYTES only the index (episode, step) lives in
memory; each worker process opens the HDF5 file itself on first use (h5py handles must not cross a fork)
and keeps one handle per episode's frames.  Frames are read one chunk (= one frame) at a time: h5py's
fancy indexing (ds[[i, j, ...]]) on a chunked, compressed dataset is two orders of magnitude slower
(~260 ms against ~1 ms for 32 frames at 142x142 in benchmarks/bench_data.py's setting).
Frames of another size than the model's are brought to it by the board's preprocessing
(pbdcae_board/preprocess.py), batched: the bytes a Policy gives the encoder for the same frame.
"""
from __future__ import annotations

import os

import h5py
import numpy as np
import torch

from pbdcae_board.preprocess import Resizer

from .demofile import DemoFile
from ..common.errors import PbdcaeError


RAM_CACHE_BYTES = 1 << 30      # a split whose frames fit in this many bytes is held in memory
RESIZE_CHUNK = 64              # frames resized at once (bounds the resize's int32 temporaries)


class FrameDataset(torch.utils.data.Dataset):
    def __init__(self, path: str, split: str | None, height: int, width: int, max_frames: int = 0,
                 ram_cache_bytes: int = RAM_CACHE_BYTES):
        self.path = str(path)
        with DemoFile(self.path) as demos:
            self._resize = None if (demos.height, demos.width) == (height, width) else Resizer(height, width)
            self.names = demos.names(split)
            if not self.names:
                raise PbdcaeError(f"{self.path}: no episodes in split {split!r}")
            lengths = [demos.episode(n).length for n in self.names]
        self.index = np.concatenate([np.column_stack([np.full(n, e), np.arange(n)])
                                     for e, n in enumerate(lengths)]).astype(np.int64)
        self.index = evenly_spaced(self.index, max_frames)
        self._file, self._pid, self._frames = None, None, None
        # small data (the tiny preset, tests) is read once into memory, where random access is cheap;
        # anything larger streams from disk
        self._ram = None
        if len(self.index) * height * width * 3 <= ram_cache_bytes:
            frames = [self._preprocess(ds[()]) for ds in self._episode_frames()]
            self._ram = np.stack([frames[e][t] for e, t in self.index])
            self._file.close()
            self._file, self._frames = None, None

    def __len__(self) -> int:
        return len(self.index)

    def restrict(self, keep: np.ndarray, max_frames: int = 0) -> None:
        """Keep the (episode, step) pairs of the index where `keep` holds, then at most `max_frames`
        of them, evenly spaced (the constructor's max_frames, applied after the selection, so that a
        subset is drawn from the frames that are wanted)."""
        keep = np.asarray(keep, bool)
        if keep.shape != (len(self.index),):
            raise ValueError(f"keep: {keep.shape}, expected ({len(self.index)},)")
        chosen = evenly_spaced(np.flatnonzero(keep), max_frames)
        self.index = self.index[chosen]
        if self._ram is not None:
            self._ram = self._ram[chosen]

    def _episode_frames(self) -> list:
        """The frames dataset of every episode, opened once per process."""
        if self._file is None or self._pid != os.getpid():
            self._file, self._pid = h5py.File(self.path, "r"), os.getpid()
            episodes = self._file["episodes"]
            self._frames = [episodes[n]["frames"] for n in self.names]
        return self._frames

    def _preprocess(self, frames: np.ndarray) -> np.ndarray:
        """A stack of the file's frames -> the model's input size (as they are where the sizes agree)."""
        if self._resize is None or not len(frames):
            return frames
        return np.concatenate([self._resize.batch(frames[i:i + RESIZE_CHUNK])
                               for i in range(0, len(frames), RESIZE_CHUNK)])

    def __getitem__(self, i: int) -> torch.Tensor:
        if self._ram is not None:
            return torch.from_numpy(self._ram[i])
        e, t = self.index[i]
        return torch.from_numpy(self._preprocess(self._episode_frames()[e][t][None])[0])

    def __getitems__(self, indices) -> list:
        if self._ram is not None:
            block = self._ram[np.asarray(indices, dtype=np.int64)]
            return [torch.from_numpy(f) for f in block]
        frames = self._episode_frames()
        block = [frames[e][t] for e, t in self.index[np.asarray(indices, dtype=np.int64)]]
        if self._resize is not None and block:
            block = self._preprocess(np.stack(block))
        return [torch.from_numpy(f) for f in block]


def evenly_spaced(rows: np.ndarray, max_frames: int) -> np.ndarray:
    """At most max_frames (0: all) of `rows`, evenly spaced and deterministic."""
    if max_frames and len(rows) > max_frames:
        return rows[np.linspace(0, len(rows) - 1, max_frames).round().astype(np.int64)]
    return rows


def stack_frames(batch: list) -> torch.Tensor:
    # np.stack, not torch.stack: torch's multi-threaded copy of small uint8 tensors took ~250 ms a batch
    # when the training used every core (OpenMP threads contending), np.stack takes ~0.4 ms.
    return torch.from_numpy(np.stack([f.numpy() for f in batch]))
