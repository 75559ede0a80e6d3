"""Host threads that help: the LSTM step runs on one BLAS thread (its products are small; the
library's own count stays for everything else), and the CPU encoder takes more threads only
where they make a frame faster."""
from __future__ import annotations

import time

import numpy as np

from golden import LstmRuntime
from pbdcae_board import blas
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


class FakeEngine:
    """An encoder whose frame takes `seconds[n]` on n threads."""

    def __init__(self, seconds):
        self.seconds, self.runs = seconds, []

    def run(self, frame, all_layers, threads):
        self.runs.append(threads)
        time.sleep(self.seconds[threads])


class FakeBundle:
    input_shape = (8, 8, 3)


def test_more_threads_only_where_they_help():
    slow = FakeEngine({1: 0.001, 2: 0.003})                  # a second thread costs more than it gives
    assert cpu_encoder.helpful_threads(slow, FakeBundle(), 2)[0] == 1
    fast = FakeEngine({1: 0.004, 2: 0.002, 4: 0.0015})
    best, timings = cpu_encoder.helpful_threads(fast, FakeBundle(), 4)
    assert best == 4 and set(timings) == {1, 2, 4}
    marginal = FakeEngine({1: 0.0040, 2: 0.0039})            # under 10 % faster: not worth a thread
    assert cpu_encoder.helpful_threads(marginal, FakeBundle(), 2)[0] == 1
