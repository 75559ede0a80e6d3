"""The bundle's binary encoder on the CPU: bit-packed, XNOR-popcount, bit-exact with the
golden model (hw/cpu/cpu_encoder.cpp documents the representation).  For robots without an
FPGA and for every loop that encodes many frames (feature extraction, eval, the policy).

    enc = CpuEncoder(bundle, threads=1)            # isa="auto" | "avx512" | "portable"
    ints = enc.integers(frame)                     # the feature layer's integers (int64)
    enc.run_layers(frame)                          # every layer boundary, golden's layout
"""
from __future__ import annotations

import numpy as np

from golden.bundle import CONV, POOL, Bundle
from golden.encoder import FrameError, check_frame

from ..common.errors import PbdcaeError

ISAS = ("auto", "avx512", "portable")
KIND = {"conv_pixel": 0, "conv_binary": 1, "pool": 2, "dense_binary": 3, "dense_integer": 4}


def _engine():
    from ..hls.csim import host_extension
    from ..hls.render import hw_dir
    return host_extension(hw_dir() / "cpu" / "cpu_encoder.cpp", "pbdcae_cpu_encoder", ("-O3", "-fopenmp"))


def words(channels: int) -> int:
    return -(-channels // 64)


def pack_pixels(bits: np.ndarray) -> np.ndarray:
    """(..., C) of 0/1 -> (..., ceil(C/64)) uint64, channel c in bit c % 64 of word c // 64."""
    c = bits.shape[-1]
    padded = np.zeros(bits.shape[:-1] + (words(c) * 64,), dtype=np.uint8)
    padded[..., :c] = bits
    return np.packbits(padded, axis=-1, bitorder="little").view("<u8")


def unpack_pixels(packed: np.ndarray, channels: int) -> np.ndarray:
    return np.unpackbits(packed.view(np.uint8), axis=-1, bitorder="little")[..., :channels]


def _binary_weights(lay) -> np.ndarray:
    """+-1 rows (out, fan_in) -> (out, ceil(fan_in / 64)) uint64: the fan-in packed densely, in
    the bundle's order (conv: (ky, kx, c); dense: (row, col, c) of its input)."""
    return np.ascontiguousarray(pack_pixels((lay.weights > 0).astype(np.uint8)))


def layer_specs(bundle: Bundle) -> list[dict]:
    specs = []
    prev_c = 3
    for lay in bundle.layers:
        if lay.kind == CONV:
            h, w, cin = lay.in_shape
            cout = lay.out_shape[2]
            if lay.input == "uint8":
                w8 = np.zeros((cout, 32), np.int8)
                w8[:, :27] = lay.weights
                specs.append({"kind": KIND["conv_pixel"], "h": h, "w": w, "cin": cin, "cout": cout, "wc_in": 0,
                              "wc_out": words(cout), "k": 32, "weights": w8, "thr": lay.thresholds.astype(np.int32)})
            else:
                n = lay.fan_in
                dmax = np.floor_divide(n - lay.thresholds, 2).astype(np.int32)   # d <= dmax  <=>  n - 2d >= T
                wmat = _binary_weights(lay)
                specs.append({"kind": KIND["conv_binary"], "h": h, "w": w, "cin": cin, "cout": cout,
                              "wc_in": words(cin), "wc_out": words(cout), "k": wmat.shape[1],
                              "weights": wmat, "thr": dmax})
            prev_c = cout
        elif lay.kind == POOL:
            h, w, c = lay.in_shape
            specs.append({"kind": KIND["pool"], "h": h, "w": w, "cin": c, "cout": c, "wc_in": words(c),
                          "wc_out": words(c), "k": 0, "thr": np.zeros(1, np.int32)})
        else:
            n, cout = lay.in_shape[0], lay.out_shape[0]
            c = prev_c if len(specs) and specs[-1]["kind"] == KIND["pool"] else n
            if c % 64:                              # the map's pixels are word-padded: weights likewise
                pixels = (lay.weights > 0).astype(np.uint8).reshape(cout, n // c, c)
                wmat = np.ascontiguousarray(pack_pixels(pixels).reshape(cout, -1))
            else:
                wmat = _binary_weights(lay)
            if lay.output == "integer":
                specs.append({"kind": KIND["dense_integer"], "h": 1, "w": 1, "cin": n, "cout": cout,
                              "wc_in": wmat.shape[1], "wc_out": 0, "k": wmat.shape[1], "weights": wmat,
                              "thr": np.array([n], np.int32)})
            else:
                dmax = np.floor_divide(n - lay.thresholds, 2).astype(np.int32)
                specs.append({"kind": KIND["dense_binary"], "h": 1, "w": 1, "cin": n, "cout": cout,
                              "wc_in": wmat.shape[1], "wc_out": words(cout), "k": wmat.shape[1], "weights": wmat,
                              "thr": dmax})
            prev_c = cout
    return specs


class CpuEncoder:
    def __init__(self, bundle: Bundle, threads: int = 1, isa: str = "auto"):
        if isa not in ISAS:
            raise PbdcaeError(f"--isa {isa!r}: expected one of {', '.join(ISAS)}")
        if not isinstance(threads, int) or threads < 1:
            raise PbdcaeError(f"--threads {threads!r}: the CPU encoder needs at least 1")
        self.bundle, self.threads = bundle, threads
        mod = _engine()
        if isa == "avx512" and not mod.has_avx512():
            raise PbdcaeError("--isa avx512: this CPU lacks AVX-512 with VPOPCNTDQ and VNNI (use auto or portable)")
        self._enc = mod.Encoder(layer_specs(bundle), isa)
        self.isa = "avx512" if self._enc.avx512 else "portable"

    def _frame(self, frame) -> np.ndarray:
        check_frame(self.bundle, frame)
        return np.ascontiguousarray(frame)

    def integers(self, frame: np.ndarray) -> np.ndarray:
        """The feature layer's +-1 dot products, as the FPGA sends them."""
        return self._enc.run(self._frame(frame), False, self.threads)[-1].astype(np.int64)

    def layer_seconds(self, frame: np.ndarray) -> list[float]:
        """Wall time of each layer on one frame (measured, for `pbdcae-gen bench cpu`)."""
        return list(self._enc.layer_seconds(self._frame(frame), self.threads))

    def run_layers(self, frame: np.ndarray) -> dict[str, np.ndarray]:
        """Every layer's output in the golden model's layout (bits uint8 0/1, integers int64)."""
        outs = self._enc.run(self._frame(frame), True, self.threads)
        result = {}
        for lay, raw in zip(self.bundle.layers, outs):
            if lay.output == "integer" and lay.kind != POOL:
                result[lay.name] = raw.astype(np.int64)
                continue
            shape = lay.out_shape
            c = shape[-1]
            packed = raw.reshape(tuple(shape[:-1]) + (words(c),))
            result[lay.name] = unpack_pixels(packed, c).reshape(shape)
        return result


__all__ = ["CpuEncoder", "FrameError"]
