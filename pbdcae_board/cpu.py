"""The CPU encoder on the board's ARM (the NEON path), for when no overlay is loaded
(`run_policy.py --backend cpu`, or `--backend fpga --fallback cpu`).

The deploy folder's cpu/ holds the C ABI source (cpu_encoder_capi.cpp, cpu_encoder.h, as in
hw/cpu) and layers.pbce, the encoder's layer description written by `pbdcae-gen deploy`.  The
library is compiled with the board's g++ at first use (PYNQ images ship one) into cpu/, keyed
by the sources and the machine, and loaded with ctypes: numpy only, no pybind11.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import time

import numpy as np


class CpuEncoderError(RuntimeError):
    pass


SOURCES = ("cpu_encoder_capi.cpp", "cpu_encoder.h")


def library(folder: str) -> str:
    """cpu/libpbdcae_cpu-<key>.so, compiled here the first time."""
    try:
        blobs = [open(os.path.join(folder, f), "rb").read() for f in SOURCES]
    except OSError as exc:
        raise CpuEncoderError(f"{folder}: the CPU encoder's sources are missing ({exc}); re-run pbdcae-gen deploy")
    key = hashlib.sha256(b"".join(blobs) + platform.machine().encode()).hexdigest()[:16]
    lib = os.path.join(folder, f"libpbdcae_cpu-{key}.so")
    if os.path.isfile(lib):
        return lib
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise CpuEncoderError(f"--backend cpu needs a C++ compiler on this machine once ({cxx!r} not found; set CXX)")
    tmp = f"{lib}.tmp{os.getpid()}"
    cmd = [cxx, "-std=c++14", "-O3", "-fopenmp", "-fPIC", "-shared", os.path.join(folder, SOURCES[0]), "-o", tmp]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        lines = (proc.stderr.strip().splitlines() or ["(no output)"])
        raise CpuEncoderError(f"compiling the CPU encoder failed: {lines[0]}")
    os.replace(tmp, lib)
    return lib


THREAD_GAIN = 1.1          # more threads only when they make a frame at least 10 % faster
CALIBRATION_RUNS = 7


def helpful_threads(run, shape: tuple, asked: int) -> tuple[int, dict[int, float]]:
    """The thread count, of 1, 2, 4, ... up to `asked`, that encodes a frame fastest: run(frame, n)
    encodes one frame on n threads.  A larger count is kept only when it beats the smaller by
    THREAD_GAIN (median of CALIBRATION_RUNS frames each, interleaved so that a load arriving
    meanwhile weighs on all alike): a small encoder's layers are done before a second thread has
    started, and a busy core makes its rows wait (measured: 2 threads 1.76 ms against 1 thread's
    0.79 ms per paper frame on an idle 2-core Zen 5).  Returns (count, {count: median seconds})."""
    frame = np.ascontiguousarray(np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8))
    counts = sorted({1, asked} | {2 ** k for k in range(1, asked.bit_length()) if 2 ** k < asked})
    seconds: dict[int, list[float]] = {n: [] for n in counts}
    for n in counts:                       # warm-up: thread pools started, caches filled
        run(frame, n)
    for _ in range(CALIBRATION_RUNS):
        for n in counts:
            t0 = time.perf_counter()
            run(frame, n)
            seconds[n].append(time.perf_counter() - t0)
    median = {n: float(np.median(v)) for n, v in seconds.items()}
    best = 1
    for n in counts[1:]:
        if median[n] * THREAD_GAIN <= median[best]:
            best = n
    return best, median


class CpuEncoder:
    """frame (h, w, 3) uint8 RGB -> the feature layer's integers, as the FPGA sends them; asked
    for several threads, it keeps the count that helps (helpful_threads)."""

    def __init__(self, folder: str, isa: str = "auto", threads: int = 1):
        lib = ctypes.CDLL(library(folder))
        lib.pbdcae_cpu_open.restype = ctypes.c_void_p
        lib.pbdcae_cpu_open.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_int,
                                        ctypes.c_char_p, ctypes.c_size_t]
        lib.pbdcae_cpu_path.restype = ctypes.c_char_p
        lib.pbdcae_cpu_path.argtypes = [ctypes.c_void_p]
        lib.pbdcae_cpu_shape.argtypes = [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_int)] * 3
        lib.pbdcae_cpu_integers.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p,
                                            ctypes.c_size_t]
        lib.pbdcae_cpu_close.argtypes = [ctypes.c_void_p]
        with open(os.path.join(folder, "layers.pbce"), "rb") as fh:
            blob = fh.read()
        err = ctypes.create_string_buffer(512)
        handle = lib.pbdcae_cpu_open(blob, len(blob), isa.encode(), 0, err, len(err))
        if not handle:
            raise CpuEncoderError(f"--isa {isa}: {err.value.decode()}")
        self._lib, self._h, self.threads = lib, handle, int(threads)
        h, w, n = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        lib.pbdcae_cpu_shape(handle, ctypes.byref(h), ctypes.byref(w), ctypes.byref(n))
        self.shape, self.n_out = (h.value, w.value, 3), n.value
        self.path = lib.pbdcae_cpu_path(handle).decode()
        self.threads_asked, self.thread_timings = self.threads, {}
        if self.threads > 1:
            self.threads, self.thread_timings = helpful_threads(self._run, self.shape, self.threads)

    def _run(self, frame: np.ndarray, threads: int) -> np.ndarray:
        out = np.empty(self.n_out, np.int32)
        if self._lib.pbdcae_cpu_integers(self._h, frame.ctypes.data, threads, out.ctypes.data, out.size) != 0:
            raise CpuEncoderError("the CPU encoder failed on a frame")
        return out

    def integers(self, frame: np.ndarray) -> np.ndarray:
        frame = np.ascontiguousarray(frame, np.uint8)
        if frame.shape != self.shape:
            raise CpuEncoderError(f"frame: shape {frame.shape}, expected {self.shape}")
        return self._run(frame, self.threads).astype(np.int64)

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._lib.pbdcae_cpu_close(h)
