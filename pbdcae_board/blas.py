"""BLAS threads for the LSTM step: one, for its small matrix-vector products.

numpy's BLAS (OpenBLAS on the PC and in PYNQ's numpy) splits every product over all cores.  For
an LSTM step -- a few matrix-vector products of at most a few million weights -- waking the
other threads costs more than it saves, and when another core is busy (a second rollout, a
training) the step waits for a thread that is not scheduled: measured on a 2-core AMD EPYC with
the other core busy, the paper's 500-unit LSTM step took 13 ms mean (24 ms median) with the
default threads and 0.18 ms with one.  So the step runs with one BLAS thread, and every other
product (the golden encoder's large float64 products) keeps the library's own count: the limit
is set around the step, not for the process.

How: threadpoolctl's controllers where it is installed; else the library's own setter, found
in the shared libraries this process has loaded (Linux: /proc/self/maps) -- OpenBLAS (numpy's
scipy-openblas and the system's), MKL, BLIS.  Where neither is found (another platform, a BLAS
without a setter) the step runs as before: nothing fails.  numpy only: the board runtime.
"""
from __future__ import annotations

import ctypes
import os
from contextlib import contextmanager, nullcontext

SMALL_MATRIX_WEIGHTS = 1 << 22   # up to 4 M weights per product (the paper's LSTM: 1.07 M): one thread
# (setter, getter) pairs in the order a library is tried
SETTERS = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
           ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
           ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
           ("openblas_set_num_threads", "openblas_get_num_threads"),
           ("MKL_Set_Num_Threads", "MKL_Get_Max_Threads"),
           ("bli_thread_set_num_threads", "bli_thread_get_num_threads"))
LIBRARY_WORDS = ("blas", "mkl", "blis")


class _Library:
    """One BLAS library's thread count: get() and set(n)."""

    def __init__(self, name: str, get, set_):
        self.name, self.get, self.set = name, get, set_


def _from_threadpoolctl() -> list[_Library]:
    try:
        from threadpoolctl import ThreadpoolController   # optional: a faster, wider search
    except ImportError:
        return []
    libs = []
    for ctl in ThreadpoolController().select(user_api="blas").lib_controllers:
        libs.append(_Library(f"threadpoolctl {ctl.internal_api} ({os.path.basename(ctl.filepath)})",
                             lambda ctl=ctl: ctl.get_num_threads(), ctl.set_num_threads))
    return libs


def _loaded_libraries() -> list[str]:
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "/" in line}
    except OSError:                       # not Linux: no search
        return []
    return sorted(p for p in paths if ".so" in os.path.basename(p)
                  and any(w in os.path.basename(p).lower() for w in LIBRARY_WORDS))


def _from_symbols() -> list[_Library]:
    libs = []
    for path in _loaded_libraries():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for setter, getter in SETTERS:
            if hasattr(lib, setter) and hasattr(lib, getter):
                set_fn, get_fn = getattr(lib, setter), getattr(lib, getter)
                set_fn.argtypes, set_fn.restype, get_fn.restype = [ctypes.c_int], None, ctypes.c_int
                libs.append(_Library(f"{setter} ({os.path.basename(path)})", get_fn, set_fn))
                break
    return libs


class BlasThreads:
    """with BlasThreads.shared().at_most(1): a small product; the count before is restored."""

    _shared: "BlasThreads | None" = None

    def __init__(self, libraries: list[_Library] | None = None):
        self.libraries = (_from_threadpoolctl() or _from_symbols()) if libraries is None else libraries

    @classmethod
    def shared(cls) -> "BlasThreads":
        """The search runs once per process (numpy's BLAS is loaded by then)."""
        if cls._shared is None:
            cls._shared = cls()
        return cls._shared

    def describe(self) -> str:
        return ", ".join(lib.name for lib in self.libraries) or "no BLAS thread setter found (left as it is)"

    @contextmanager
    def at_most(self, n: int):
        before = [lib.get() for lib in self.libraries]
        try:
            for lib, had in zip(self.libraries, before):
                if had > n:
                    lib.set(n)
            yield
        finally:
            for lib, had in zip(self.libraries, before):
                if had > n:
                    lib.set(had)


def small_products(matrices) -> bool:
    """Whether every product of a step is small enough to run on one BLAS thread."""
    return max((int(m.size) for m in matrices), default=0) <= SMALL_MATRIX_WEIGHTS


def step_context(small: bool):
    """The context one LSTM step runs in: one BLAS thread for small products, else as it is."""
    return BlasThreads.shared().at_most(1) if small else nullcontext()
