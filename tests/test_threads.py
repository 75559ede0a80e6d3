"""Host threads that help: the LSTM step runs on one BLAS thread (its products are small; the
library's own count stays for everything else), and the CPU encoder takes more threads only
where they make a frame faster."""
from __future__ import annotations

import time

import numpy as np

from golden import LstmRuntime
from pbdcae_board import blas
from pbdcae_board.cpu import helpful_threads
from pbdcae_board.loop import BoardPolicy, lstm_matrices
from pbdcae_gen.runtime import cpu_encoder

PACK_LSTM = "models/pb-vision/host/lstm.npz"


class FakeLibrary(blas._Library):
    def __init__(self, threads: int):
        self.threads, self.calls = threads, []
        super().__init__("fake", lambda: self.threads, self._set)

    def _set(self, n: int) -> None:
        self.calls.append(n)
        self.threads = n


def test_at_most_sets_and_restores_the_count():
    lib = FakeLibrary(8)
    limiter = blas.BlasThreads([lib])
    with limiter.at_most(1):
        assert lib.threads == 1
    assert lib.threads == 8 and lib.calls == [1, 8]
    one = FakeLibrary(1)
    with blas.BlasThreads([one]).at_most(1):       # already 1: left alone
        pass
    assert one.calls == []


def test_the_lstm_step_runs_on_one_blas_thread_and_the_rest_keeps_its_count(monkeypatch):
    lib = FakeLibrary(4)
    monkeypatch.setattr(blas.BlasThreads, "_shared", blas.BlasThreads([lib]))
    lstm = LstmRuntime.load(PACK_LSTM)
    assert blas.small_products(lstm_matrices(lstm))          # the paper's 500-unit LSTM: 1.07 M weights
    seen = []
    real = lstm.step
    monkeypatch.setattr(lstm, "step", lambda x: (seen.append(lib.threads), real(x))[1])
    pol = BoardPolicy(lstm, lambda x: np.zeros(lstm.encoder_features, np.float32), lambda f: f)
    pol.step(np.zeros((2, 2, 3), np.uint8), np.zeros(12, np.float32), 0.0)
    assert seen == [1] and lib.threads == 4
    assert not blas.small_products([np.zeros((4096, 2048), np.float32)])   # 8 M weights: left to the library


def test_this_machine_s_blas_is_found_and_limited():
    """numpy's OpenBLAS here (scipy-openblas): found through its own setter, or threadpoolctl."""
    import numpy  # noqa: F401  (its BLAS must be loaded before the search)
    limiter = blas.BlasThreads()
    assert limiter.libraries, limiter.describe()
    before = [lib.get() for lib in limiter.libraries]
    with limiter.at_most(1):
        assert all(lib.get() == 1 for lib in limiter.libraries)
    assert [lib.get() for lib in limiter.libraries] == before


def _engine(seconds):
    """run(frame, n) of an encoder whose frame takes seconds[n] on n threads."""
    def run(frame, n):
        time.sleep(seconds[n])
    return run


def test_more_threads_only_where_they_help():
    shape = (8, 8, 3)
    assert helpful_threads(_engine({1: 0.001, 2: 0.003}), shape, 2)[0] == 1   # a second thread costs more
    best, timings = helpful_threads(_engine({1: 0.004, 2: 0.002, 4: 0.0015}), shape, 4)
    assert best == 4 and set(timings) == {1, 2, 4}
    assert helpful_threads(_engine({1: 0.0040, 2: 0.0039}), shape, 2)[0] == 1  # under 10 % faster: not worth it


def test_both_cpu_encoders_calibrate(monkeypatch):
    """The PC's (pybind11) and the board's (C ABI) encoder keep the calibrated count."""
    from conftest import get_model
    from pbdcae_gen.vision.export import model_to_bundle
    bundle = model_to_bundle(get_model("tiny"))
    monkeypatch.setattr(cpu_encoder, "helpful_threads", lambda run, shape, asked: (1, {1: 0.1, asked: 0.2}))
    enc = cpu_encoder.CpuEncoder(bundle, threads=2)
    assert (enc.threads, enc.threads_asked) == (1, 2)
    monkeypatch.setattr(cpu_encoder, "helpful_threads", lambda run, shape, asked: (asked, {1: 0.2, asked: 0.1}))
    assert cpu_encoder.CpuEncoder(bundle, threads=2).threads == 2
