"""Golden model of the PB-DCAE encoder: plain integer semantics, numpy only.

Written to be checked against the paper by reading it, not to be fast:

* a binary value is +1 or -1; bit 1 stands for +1 (sign(x) = +1 for x >= 0);
* conv1 multiplies camera pixels (0..255) by +-1 weights; later convolutions
  multiply +-1 activations by +-1 weights (the XNOR-popcount of the hardware);
* batch norm followed by sign is one integer comparison per channel,
  ``bit = (acc >= threshold)`` (see pbdcae_gen.folding.fold_bn_sign);
* a 3x3/2 max-pool of +-1 values is +1 when any input is +1;
* padding: conv1 pads with pixel value 0, binary convolutions pad with -1
  (the value a zero bit stands for), in training and in hardware alike.

Sums are formed as float64 matrix products of small integers: every partial
sum is an integer far below 2**53, so the result is exact (checked below).
"""
from __future__ import annotations

import numpy as np

from .bundle import CONV, DENSE, POOL, Bundle, Layer


class FrameError(ValueError):
    pass


def check_frame(bundle: Bundle, frame: np.ndarray) -> None:
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
        got = getattr(frame, "dtype", type(frame).__name__)
        raise FrameError(f"frame: dtype {got}, expected uint8")
    if frame.shape != tuple(bundle.input_shape):
        raise FrameError(f"frame: shape {frame.shape}, expected {tuple(bundle.input_shape)} (height, width, RGB)")


def conv3x3_same(values: np.ndarray, weights: np.ndarray, pad_value: int) -> np.ndarray:
    """acc[y, x, o] = sum over ky, kx, c of values[y+ky-1, x+kx-1, c] * weights[o, (ky, kx, c)].

    values: (H, W, C) integers; weights: (O, 9*C) of +-1 in (ky, kx, c) order.
    Taps outside the map read pad_value.
    """
    h, w, c = values.shape
    padded = np.full((h + 2, w + 2, c), pad_value, dtype=np.float64)
    padded[1:-1, 1:-1] = values
    taps = [padded[ky:ky + h, kx:kx + w] for ky in range(3) for kx in range(3)]
    patches = np.concatenate(taps, axis=2)                     # (H, W, 9*C), (ky, kx, c) order
    return exact_matmul(patches.reshape(h * w, 9 * c), weights.T).reshape(h, w, -1)


def maxpool3x3s2(bits: np.ndarray) -> np.ndarray:
    """out[i, j, c] = max over the 3x3 window at (2i, 2j): on bits, an OR."""
    h, w, c = bits.shape
    ho, wo = (h - 3) // 2 + 1, (w - 3) // 2 + 1
    out = np.zeros((ho, wo, c), dtype=np.uint8)
    for ky in range(3):
        for kx in range(3):
            out = np.maximum(out, bits[ky:ky + 2 * ho - 1:2, kx:kx + 2 * wo - 1:2])
    return out


def exact_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Integer matrix product through float64 BLAS, exact because |sums| < 2**53."""
    bound = np.abs(a).max(initial=0) * np.abs(b).max(initial=0) * a.shape[-1]
    assert bound < 2 ** 53, "integer sums would not be exact in float64"
    return np.rint(np.asarray(a, np.float64) @ np.asarray(b, np.float64)).astype(np.int64)


def plus_minus(bits: np.ndarray) -> np.ndarray:
    """bit 1 -> +1, bit 0 -> -1"""
    return bits.astype(np.int64) * 2 - 1


def run_layer(layer: Layer, x: np.ndarray) -> np.ndarray:
    """x: pixels (uint8) for conv1, otherwise bits (uint8 0/1). Returns bits, or integers."""
    if layer.kind == POOL:
        return maxpool3x3s2(x)
    if layer.input == "uint8":
        values, pad = x.astype(np.int64), 0
    else:
        values, pad = plus_minus(x), -1
    if layer.kind == CONV:
        acc = conv3x3_same(values, layer.weights, pad)
    elif layer.kind == DENSE:
        acc = exact_matmul(values.reshape(1, -1), layer.weights.T)[0]  # (row, col, channel) flatten
    else:
        raise ValueError(f"layer {layer.name}: unknown kind {layer.kind}")
    if layer.output == "integer":
        return acc
    return (acc >= layer.thresholds).astype(np.uint8)


def run_encoder(bundle: Bundle, frame: np.ndarray) -> dict[str, np.ndarray]:
    """Every layer's output, by layer name: bit maps (H, W, C) / (N,) of 0/1, then the final integers."""
    check_frame(bundle, frame)
    outputs: dict[str, np.ndarray] = {}
    x = frame
    for layer in bundle.layers:
        x = run_layer(layer, x)
        outputs[layer.name] = x
    return outputs


def features(bundle: Bundle, integers: np.ndarray) -> np.ndarray:
    """The host affine: float features = scale * integers + shift (what the LSTM consumes)."""
    return (bundle.affine_scale * integers.astype(np.float32) + bundle.affine_shift).astype(np.float32)
