"""The bundle's binary encoder on the CPU: bit-packed, XNOR-popcount, bit-exact with the
golden model (hw/cpu/cpu_encoder.cpp documents the representation).  For robots without an
FPGA and for every loop that encodes many frames (feature extraction, eval, the policy).

    enc = CpuEncoder(bundle, threads=1)            # isa="auto" | "avx512" | "avx2" | "neon" | "portable"
    ints = enc.integers(frame)                     # the feature layer's integers (int64)
    enc.run_layers(frame)                          # every layer boundary, golden's layout
    enc.isa, enc.path                              # the path taken, e.g. "neon", "neon (conv1 by sdot)"
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from golden.bundle import CONV, POOL, Bundle
from golden.encoder import FrameError, check_frame
from pbdcae_board.cpu import helpful_threads

from ..common.errors import PbdcaeError
from ..common.native import host_extension, hw_dir
from ..common.options import CPU_ISAS

ISAS = CPU_ISAS
LACKS = {"avx512": "AVX-512 with VPOPCNTDQ and VNNI", "avx2": "AVX2", "neon": "NEON (it is not an AArch64 CPU)"}
KIND = {"conv_pixel": 0, "conv_binary": 1, "pool": 2, "dense_binary": 3, "dense_integer": 4}


def _engine():
    src = hw_dir() / "cpu"
    return host_extension(src / "cpu_encoder.cpp", "pbdcae_cpu_encoder", ("-O3", "-fopenmp"),
                          depends=(src / "cpu_encoder.h",))


def cpu_features() -> dict:
    """{"avx2", "avx512", "neon", "dotprod"}: what this CPU can run."""
    return dict(_engine().features())


def available_paths() -> list[str]:
    """The paths this CPU runs, fastest first, then portable."""
    have = cpu_features()
    return [isa for isa in ("avx512", "avx2", "neon") if have[isa]] + ["portable"]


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
            raise PbdcaeError(f"isa {isa!r}: expected one of {', '.join(ISAS)}")
        if not isinstance(threads, int) or threads < 1:
            raise PbdcaeError(f"threads {threads!r}: the CPU encoder needs at least 1")
        self.bundle, self.threads = bundle, threads
        mod = _engine()
        if isa in LACKS and not mod.features()[isa]:
            have = [p for p in ("avx512", "avx2", "neon") if mod.features()[p]] + ["portable"]
            raise PbdcaeError(f"isa {isa}: this CPU lacks {LACKS[isa]} (it runs auto, {', '.join(have)})")
        self._enc = mod.Encoder(layer_specs(bundle), isa)
        self.isa = self._enc.isa                    # the path taken
        self.path = self._enc.describe()            # ... with its variant (NEON: conv1 by sdot or not)
        self.threads_asked = threads
        self.thread_timings: dict[int, float] = {}
        if threads > 1:        # the board's rule (pbdcae_board/cpu.py), on this machine's engine
            self.threads, self.thread_timings = helpful_threads(
                lambda frame, n: self._enc.run(frame, False, n), tuple(bundle.input_shape), threads)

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
        return golden_layout(self.bundle, self._enc.run(self._frame(frame), True, self.threads))


def _integer_layer(lay) -> bool:
    return lay.output == "integer" and lay.kind != POOL


def golden_layout(bundle: Bundle, outs) -> dict[str, np.ndarray]:
    """Each layer's raw output (packed uint64 words; the feature layer's int32) -> golden's layout."""
    result = {}
    for lay, raw in zip(bundle.layers, outs):
        if _integer_layer(lay):
            result[lay.name] = np.asarray(raw).astype(np.int64)
            continue
        shape = lay.out_shape
        c = shape[-1]
        packed = np.asarray(raw).reshape(tuple(shape[:-1]) + (words(c),))
        result[lay.name] = unpack_pixels(packed, c).reshape(shape)
    return result


def split_driver_output(bundle: Bundle, raw: bytes) -> list[dict[str, np.ndarray]]:
    """The output file of hw/cpu/cpu_encoder_capi.cpp's driver (per frame, every layer back to
    back) -> one golden-layout dict per frame."""
    sizes = []
    for lay in bundle.layers:
        if _integer_layer(lay):
            sizes.append((np.dtype("<i4"), int(lay.out_shape[0])))
        else:
            sizes.append((np.dtype("<u8"), int(np.prod(lay.out_shape[:-1])) * words(lay.out_shape[-1])))
    per_frame = sum(dt.itemsize * n for dt, n in sizes)
    if per_frame == 0 or len(raw) % per_frame:
        raise PbdcaeError(f"CPU encoder driver: {len(raw)} bytes of output, not a whole number of frames")
    frames, at = [], 0
    for _ in range(len(raw) // per_frame):
        outs = []
        for dt, n in sizes:
            outs.append(np.frombuffer(raw, dt, n, at))
            at += dt.itemsize * n
        frames.append(golden_layout(bundle, outs))
    return frames


def capi_sources() -> list[Path]:
    """The C ABI / driver source and the header it includes."""
    return [hw_dir() / "cpu" / "cpu_encoder_capi.cpp", hw_dir() / "cpu" / "cpu_encoder.h"]


def driver_command(cxx: str, output: str, static: bool = False) -> list[str]:
    """The compile line of the command-line driver (static: for qemu-user, no target libraries)."""
    return [cxx, "-std=c++14", "-O3", "-fopenmp", "-DPBDCAE_CPU_MAIN", *(["-static"] if static else []),
            str(capi_sources()[0]), "-o", output]


def write_specs(specs: list[dict]) -> bytes:
    """layer_specs as the byte string cpu_encoder.h parse_specs reads (docs/format.md): for the
    C ABI of hw/cpu/cpu_encoder_capi.cpp (the board's ctypes runtime, the NEON test driver)."""
    out = [b"PBCE", struct.pack("<II", 1, len(specs))]
    for s in specs:
        out.append(struct.pack("<8i", *(int(s[k]) for k in ("kind", "h", "w", "cin", "cout", "wc_in", "wc_out", "k"))))
        w = b""
        if s["kind"] == KIND["conv_pixel"]:
            w = np.ascontiguousarray(s["weights"], np.int8).tobytes()
        elif s["kind"] != KIND["pool"]:
            w = np.ascontiguousarray(s["weights"], "<u8").tobytes()
        thr = np.ascontiguousarray(s["thr"], "<i4")
        out += [struct.pack("<I", len(w)), w, struct.pack("<I", thr.size), thr.tobytes()]
    return b"".join(out)


__all__ = ["CpuEncoder", "FrameError", "ISAS", "available_paths", "cpu_features", "driver_command", "golden_layout",
           "layer_specs", "split_driver_output", "write_specs"]
