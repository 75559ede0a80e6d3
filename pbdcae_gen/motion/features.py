"""Image features for the LSTM: what the exported encoder computes, then the host affine.

Binary encoders (pb, fb): the torch model in eval mode yields the feature
layer's integers (the same integers as the FPGA); features = scale * a + shift
is then computed as the host does it (golden.features, float32 numpy).  At
extraction time a sample of frames also goes through the golden model, and any
differing integer stops the extraction.  The fp variant has no hardware path:
its features are the float encoder's output.

Features are cached in the user's cache folder ($PBDCAE_CACHE, default
~/.cache/pbdcae), in features/<key>.npz, where the key hashes the encoder's
weights and the dataset file's path, size and mtime -- not beside the data, whose
folder may be read-only or someone else's.  A cache that cannot be written is skipped.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

import golden
from golden import features, run_encoder

from ..common.atomic import atomic_path
from ..common.errors import PbdcaeError
from ..common.native import cache_dir, file_digest, source_digest
from ..data.demofile import DemoFile
from ..runtime.encoders import integer_encoder
from ..vision.checkpoint import model_hash
from ..vision.export import model_to_bundle
from ..vision.model import PBDCAE, encode_frames


def check_against_golden(integers_fn, bundle, frames: np.ndarray, where: str, backend: str = "torch") -> None:
    ints = integers_fn(frames)
    name = bundle.layers[-1].name
    for k, frame in enumerate(frames):
        ref = run_encoder(bundle, frame)[name]
        if not np.array_equal(ints[k], ref):
            n = int(np.sum(ints[k] != ref))
            raise PbdcaeError(f"{where}: frame {k} of the check sample: {backend} and golden feature integers differ "
                              f"in {n} of {ref.size} values; refusing to train on features the FPGA would not produce")


def integer_backend(model: PBDCAE, bundle, backend: str = "auto"):
    """(name, frames -> feature integers) for a binary encoder, from the backend registry
    (runtime/encoders.py): the bit-packed CPU encoder ('auto' takes it when it builds here), else torch."""
    if backend not in ("auto", "cpu", "torch"):
        raise PbdcaeError(f"feature backend {backend!r}: expected auto, cpu or torch")
    if backend != "torch":
        try:
            enc = integer_encoder("cpu", bundle, threads=max(1, min(4, os.cpu_count() or 1)))
        except PbdcaeError:
            if backend == "cpu":
                raise
        else:
            return "cpu", enc.batch
    return "torch", integer_encoder("torch", bundle, model=model).batch


def extract(model: PBDCAE, data: str, batch: int = 64, check_frames: int = 8, progress: bool = True,
            cache: bool = True, backend: str = "auto", first: int = 0) -> dict[str, np.ndarray]:
    """Features of every episode of `data`: {episode name: (T, features) float32}.  Binary
    encoders run on `backend` (integer_backend), every one checked against golden on a sample.
    first > 0: each episode's first `first` frames only ((min(first, T), features)): what an LSTM
    whose input is held from its first frames reads (golden.lstm.hold_rows), at a fraction of the
    cost (a float encoder in torch takes ~10 ms a frame on one core, 30 min for 190,000 frames)."""
    bundle = model_to_bundle(model) if model.binary_encoder else None

    def encoder():
        if bundle is None:
            return lambda frames: encode_frames(model, frames)
        name, integers = integer_backend(model, bundle, backend)
        return integers, name
    return _extract(encoder, bundle, data, (model.cfg.height, model.cfg.width), model_hash(model), batch,
                    check_frames, progress, cache, first)


def extract_bundle(bundle, data: str, batch: int = 64, progress: bool = True, cache: bool = True,
                   first: int = 0) -> dict[str, np.ndarray]:
    """extract's features for an encoder known only by its bundle (a policy pack's, `train readout`):
    the bit-packed CPU encoder where it builds, else golden; no torch model.  The features are those
    the board's host computes from the FPGA's integers, bit for bit."""
    def encoder():
        try:
            enc = integer_encoder("cpu", bundle, threads=max(1, min(4, os.cpu_count() or 1)))
        except PbdcaeError:
            return integer_encoder("golden", bundle).batch, None        # golden: nothing to check against
        return enc.batch, "cpu"
    return _extract(encoder, bundle, data, tuple(bundle.input_shape[:2]), "bundle-" + bundle.digest(), batch,
                    8, progress, cache, first)


def held_to_length(feats: dict[str, np.ndarray], demos: DemoFile, hold: int) -> dict[str, np.ndarray]:
    """extract(..., first=hold)'s rows with each episode's last one repeated to the episode's length:
    a held input never reads the later frames (golden.lstm.hold_rows holds the first `hold`), so they
    stand in as copies.  hold 0: unchanged (every frame was read)."""
    if not hold:
        return feats
    return {n: np.concatenate([f, np.repeat(f[-1:], demos.episode(n).length - len(f), 0)]) for n, f in feats.items()}


def feature_cache_key(encoder_key: str, data: str, first: int = 0) -> str:
    """The features cache's key: the encoder's digest, the data file's content (not its name or
    time: a file rewritten in the same second, or copied, is keyed by what it holds) and the
    code that turns frames into features (golden/, this module)."""
    code = source_digest(Path(golden.__file__).parent, Path(__file__))
    return hashlib.sha256((f"{encoder_key}:{file_digest(data)}:{code}"
                           + (f":first{first}" if first else "")).encode()).hexdigest()[:20]


def _extract(encoder, bundle, data: str, hw: tuple, encoder_key: str, batch: int, check_frames: int,
             progress: bool, cache: bool, first: int) -> dict[str, np.ndarray]:
    """The one extraction loop, its cache and its golden check.  encoder(): for a binary encoder
    (integers of frames, the backend's name to check against golden or None), for a float one
    frames -> features; called only when the cache has no entry."""
    if first < 0:
        raise PbdcaeError(f"first {first}: expected a frame count >= 0 (0: every frame)")
    key = feature_cache_key(encoder_key, data, first)
    cache_path = os.path.join(cache_dir(), "features", f"{key}.npz")
    if cache and os.path.isfile(cache_path):
        try:
            with np.load(cache_path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except Exception:                   # a damaged cache entry (zip, npy or OS errors): computed again
            pass
    out = {}
    with DemoFile(data) as demos:
        if (demos.height, demos.width) != tuple(hw):
            raise PbdcaeError(f"{data}: frames are {demos.height}x{demos.width}, the encoder expects "
                              f"{hw[0]}x{hw[1]}")
        if bundle is not None:
            integers, name = encoder()
            if name is not None and check_frames > 0:
                names = demos.names()
                sample = np.stack([demos.frames(names[i % len(names)],
                                                (demos.episode(names[i % len(names)]).length * (i + 1))
                                                // (check_frames + 1)) for i in range(check_frames)])
                check_against_golden(integers, bundle, sample, f"{data}: feature extraction", name)
            encode = lambda frames: features(bundle, integers(frames))        # noqa: E731
        else:
            encode = encoder()
        lengths = {e.name: min(e.length, first) if first else e.length for e in demos.episodes}
        bar = tqdm(total=sum(lengths.values()), desc="features", unit="frame", disable=not progress, leave=False)
        for e in demos.episodes:
            feats = []
            for i in range(0, lengths[e.name], batch):
                frames = demos.frames(e.name, slice(i, min(i + batch, lengths[e.name])))
                feats.append(encode(frames))
                bar.update(len(frames))
            out[e.name] = np.concatenate(feats)
        bar.close()
    if cache:
        try:
            with atomic_path(cache_path, prefix=".feat-", suffix=".npz") as tmp:   # .npz: savez adds none
                np.savez(tmp, **out)
        except (OSError, PbdcaeError):      # a full or read-only cache: the features are computed anyway
            pass
    return out
