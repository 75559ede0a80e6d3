"""Frame -> the feature layer's integers, by backend name: the board's half of the one encoder
registry (numpy only).  pbdcae_gen/runtime/encoders.py registers the PC's backends (torch, the
CPU encoder through pybind11, the C-sim of a project, the oracle) beside these.

    enc = make("fpga", bundle, bitstream="overlay/pbdcae.bit")
    a = enc.integers(frame)          # int64 (features,), what golden.run_encoder gives
    enc.name, enc.path               # the backend, and the code path it took (cpu: "neon", ...)

A backend that cannot start here raises EncoderError with one line saying why.
"""
from __future__ import annotations

import importlib
import os
import sys

import numpy as np

from golden import Bundle, run_encoder

from . import params
from .cpu import CpuEncoder, CpuEncoderError
from .fpga import FpgaEncoder, FpgaError          # pynq itself is imported when an overlay loads


class EncoderError(RuntimeError):
    """A backend that does not start on this machine (no overlay, no compiler, no C-sim module)."""


class Encoder:
    """integers(frame) for one backend; batch(frames) stacks them (a backend with a faster batch
    path, torch, overrides it); path: the code path taken where a backend has several (cpu)."""

    def __init__(self, name: str, integers, path: str | None = None):
        self.name, self.integers, self.path = name, integers, path

    def batch(self, frames: np.ndarray) -> np.ndarray:
        return np.stack([self.integers(f) for f in frames])


REGISTRY: dict = {}


def register(name: str):
    """Adds a factory (bundle, **options) -> Encoder under `name`."""
    def add(factory):
        REGISTRY[name] = factory
        return factory
    return add


def make(name: str, bundle: Bundle, **options) -> Encoder:
    if name not in REGISTRY:
        raise EncoderError(f"backend {name!r}: expected one of {', '.join(REGISTRY)}")
    return REGISTRY[name](bundle, **options)


@register("golden")
def golden(bundle: Bundle, **_) -> Encoder:
    last = bundle.layers[-1].name
    return Encoder("golden", lambda frame: run_encoder(bundle, frame)[last].reshape(-1))


def _image(bundle: Bundle, layout) -> np.ndarray | None:
    """The parameter image of the deployed bundle (deploy.json "params"), or None when every weight is a ROM."""
    if not layout:
        return None
    try:
        return params.image(bundle, layout)
    except (ValueError, KeyError, TypeError) as exc:
        raise EncoderError(f"deploy.json params: {exc}") from None


@register("fpga")
def fpga(bundle: Bundle, bitstream: str, params_layout=None, arch_id=None, beat_pixels=1, **_) -> Encoder:
    """beat_pixels: deploy.json's, the pixels per MM2S beat the overlay's DMA and encoder take."""
    h, w, _ = bundle.input_shape
    image = _image(bundle, params_layout)
    try:
        enc = FpgaEncoder(bitstream, h, w, bundle.feature_size, param_image=image, arch_id=arch_id,
                          beat_pixels=beat_pixels)
    except (FpgaError, ImportError) as exc:
        raise EncoderError(str(exc)) from None
    return Encoder("fpga", enc.integers)


@register("cpu")
def cpu(bundle: Bundle, folder: str, isa: str = "auto", threads: int = 1, **_) -> Encoder:
    """The CPU encoder through its C ABI (deploy's cpu/ folder: the sources and layers.pbce)."""
    try:
        enc = CpuEncoder(folder, isa, threads)
    except (CpuEncoderError, OSError) as exc:
        raise EncoderError(str(exc)) from None
    return Encoder("cpu", enc.integers, enc.path)


@register("csim")
def csim(bundle: Bundle, folder: str, module: str, params_layout=None, **_) -> Encoder:
    """A prebuilt C-sim module in `folder` (deploy --no-bitstream copies the project's); a project
    that loads its weights gets the bundle's parameter image first, as the fpga backend does."""
    sys.path.insert(0, folder)
    try:
        mod = importlib.import_module(module)
    except (ImportError, ValueError) as exc:       # ValueError: no module named in the manifest
        raise EncoderError(f"{os.path.basename(folder)}/: no C-sim module for this machine ({exc}); "
                           f"deploy with --no-bitstream on a PC") from None
    image = _image(bundle, params_layout)
    if image is not None:
        if int(getattr(mod, "param_words", 0)) != image.size:
            raise EncoderError(f"{os.path.basename(folder)}/: the C-sim reads {getattr(mod, 'param_words', 0)} "
                               f"parameter words, deploy.json's layout makes {image.size}")
        mod.set_params(image)
    return Encoder("csim", lambda frame: np.asarray(mod.run_top(np.ascontiguousarray(frame)), np.int64))
