"""Camera frame -> encoder input, numpy only: the one preprocessing of the importers, training's
loader, the PC's Policy and the board's loop.  Centre-crop to the model's aspect ratio, then
Pillow's BILINEAR resize of the crop (a triangle filter widened by the scale when shrinking)
computed the way Pillow computes it: taps in double precision, quantized to PRECISION_BITS fixed
point, a horizontal then a vertical pass, each rounded to uint8.  All arithmetic after the taps is
on integers (int32, which Pillow's bounds keep from overflowing), so the bytes do not depend on
the machine, the summation order or how many frames are resized at once: the PC's training data
and the board's live frames are the same function of the camera image
(tests/test_preprocess.py checks it, and checks the bytes against Pillow's own resize)."""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

# Pillow's 8-bit resampling precision (Resample.c: 32 bits - 8 bits of pixel - 2 of headroom):
# a weight is an integer out of 2**22, a pixel times its weights sums below 2**31
PRECISION_BITS = 22


def center_crop_box(h: int, w: int, out_h: int, out_w: int) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) of the largest centred window with aspect out_w:out_h."""
    if w * out_h > h * out_w:                  # too wide: crop columns
        cw = max(1, round(h * out_w / out_h))
        left = (w - cw) // 2
        return left, 0, left + cw, h
    ch = max(1, round(w * out_h / out_w))
    top = (h - ch) // 2
    return 0, top, w, top + ch


def _triangle(x: float) -> float:
    x = abs(x)
    return 1.0 - x if x < 1.0 else 0.0


def _taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """(indices (n_out, K), int32 weights (n_out, K)) of one axis, as Pillow's precompute_coeffs and
    normalize_coeffs_8bpc compute them (the same double operations in the same order, so the
    quantized weights are Pillow's); unused taps have weight 0."""
    scale = n_in / n_out
    filterscale = max(1.0, scale)
    support = filterscale                      # the triangle's support (1) widened by the scale
    inv = 1.0 / filterscale
    k = int(math.ceil(support)) * 2 + 1
    idx = np.zeros((n_out, k), np.int64)
    weights = np.zeros((n_out, k), np.int32)
    for o in range(n_out):
        centre = (o + 0.5) * scale
        lo = max(int(centre - support + 0.5), 0)          # int(): C's truncation, as Pillow
        n = min(int(centre + support + 0.5), n_in) - lo
        w = [_triangle((x + lo - centre + 0.5) * inv) for x in range(n)]
        total = 0.0
        for v in w:                                       # summed in order: Pillow's double
            total += v
        w = [v / total for v in w] if total != 0.0 else w
        weights[o, :n] = [int(0.5 + v * (1 << PRECISION_BITS)) for v in w]
        idx[o, :n] = np.arange(lo, lo + n)
        idx[o, n:] = lo
    return idx, weights


def _pass(x: np.ndarray, axis: int, taps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """One axis of the resize of uint8 x (..., H, W, C) along `axis` (-3 rows, -2 columns)."""
    idx, w = taps
    # the resized axis first and contiguous: each tap then gathers whole rows of memory (gathering
    # across a strided view took ~8x longer on a 480x640 frame)
    g = np.ascontiguousarray(np.moveaxis(x, axis, 0))[idx].astype(np.int32)      # (n_out, K, ...)
    acc = np.einsum("ok,ok...->o...", w, g) + np.int32(1 << (PRECISION_BITS - 1))
    return np.moveaxis(np.clip(acc >> PRECISION_BITS, 0, 255).astype(np.uint8), 0, axis)


@lru_cache(maxsize=64)
def _plan(h: int, w: int, out_h: int, out_w: int):
    """The crop box and the two axes' taps for one frame size (None where an axis keeps its size:
    Pillow skips that pass, and its taps would be the identity anyway)."""
    left, top, right, bottom = center_crop_box(h, w, out_h, out_w)
    rows = _taps(bottom - top, out_h) if bottom - top != out_h else None
    cols = _taps(right - left, out_w) if right - left != out_w else None
    return (left, top, right, bottom), rows, cols


def resize_frames(frames: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """uint8 (..., H, W, >=3) -> uint8 (..., out_h, out_w, 3): any number of leading axes, the same
    bytes per frame as one at a time."""
    f = np.asarray(frames)
    if f.dtype != np.uint8 or f.ndim < 3 or f.shape[-1] < 3:
        raise ValueError(f"frame: {f.dtype} {f.shape}, expected uint8 (H, W, 3)")
    h, w = f.shape[-3:-1]
    if (h, w) == (out_h, out_w):
        return np.array(f[..., :3])            # a copy, as every other size gets
    (left, top, right, bottom), rows, cols = _plan(h, w, out_h, out_w)
    x = f[..., top:bottom, left:right, :3]
    if cols is not None:                       # Pillow's order: horizontal first, rounded to uint8
        x = _pass(x, -2, cols)
    if rows is not None:
        x = _pass(x, -3, rows)
    return np.ascontiguousarray(x)


class Resizer:
    """to_input(frame) -> uint8 (out_h, out_w, 3) of one frame; batch(frames) of a stack."""

    def __init__(self, out_h: int, out_w: int):
        self.out_h, self.out_w = out_h, out_w

    def to_input(self, frame: np.ndarray) -> np.ndarray:
        f = np.asarray(frame)
        if f.ndim != 3:
            raise ValueError(f"frame: {f.dtype} {f.shape}, expected uint8 (H, W, 3)")
        return resize_frames(f, self.out_h, self.out_w)

    def batch(self, frames: np.ndarray) -> np.ndarray:
        f = np.asarray(frames)
        if f.ndim != 4:
            raise ValueError(f"frames: {f.dtype} {f.shape}, expected uint8 (N, H, W, 3)")
        return resize_frames(f, self.out_h, self.out_w)
