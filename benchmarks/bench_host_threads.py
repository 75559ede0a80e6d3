"""The host loop's threads on this machine: the LSTM step with the BLAS library's own thread
count and with one (pbdcae_board/blas.py), and the CPU encoder's calibrated thread count.

    python benchmarks/bench_host_threads.py [--steps 400] [--busy] [--lstm models/pb-vision/host/lstm.npz]

--busy keeps one other core busy (a spinning process) while it measures, as a second rollout or
a training beside the loop would.  Mean, median and 90th percentile per LSTM step; then, for the
paper-preset encoder (random weights: timing does not depend on them), the CPU encoder's median
ms per frame at each thread count it tries and the count it keeps, per ISA path this CPU has.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from golden import LstmRuntime                                          # noqa: E402
from pbdcae_board.blas import BlasThreads, step_context                 # noqa: E402
from pbdcae_gen.runtime.cpu_encoder import CpuEncoder, available_paths  # noqa: E402
from pbdcae_gen.vision.export import model_to_bundle                    # noqa: E402
from pbdcae_gen.vision.config import preset                             # noqa: E402
from pbdcae_gen.vision.random_model import random_model                 # noqa: E402


def _spin() -> None:
    while True:
        pass


def lstm_rows(path: str, steps: int) -> list[str]:
    lstm = LstmRuntime.load(path)
    x = np.random.default_rng(0).standard_normal(lstm.dim).astype(np.float32)
    rows = [f"BLAS: {BlasThreads.shared().describe()}"]
    for label, one in (("library's own threads", False), ("one BLAS thread", True)):
        lstm.reset()
        seconds = []
        for k in range(steps + 50):
            t0 = time.perf_counter()
            with step_context(one):
                lstm.step(x)
            if k >= 50:                      # the first 50 warm the caches
                seconds.append(time.perf_counter() - t0)
        ms = np.array(seconds) * 1e3
        rows.append(f"LSTM step ({lstm.hidden} units), {label}: mean {ms.mean():.3f} ms, median "
                    f"{np.median(ms):.3f} ms, p90 {np.percentile(ms, 90):.3f} ms")
    return rows


def encoder_rows(threads: int) -> list[str]:
    bundle = model_to_bundle(random_model(preset("paper"), 0))
    rows = []
    for isa in available_paths():
        enc = CpuEncoder(bundle, threads=threads, isa=isa)
        timings = ", ".join(f"{n} thr {1e3 * t:.3f} ms" for n, t in sorted(enc.thread_timings.items()))
        rows.append(f"CPU encoder {isa}: asked {threads} thread(s), keeps {enc.threads} ({timings})")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--busy", action="store_true", help="keep one other core busy meanwhile")
    ap.add_argument("--lstm", default=os.path.join(os.path.dirname(__file__), "..", "models", "pb-vision",
                                                   "host", "lstm.npz"))
    args = ap.parse_args()
    spinner = multiprocessing.Process(target=_spin, daemon=True) if args.busy else None
    if spinner:
        spinner.start()
    try:
        print(f"{os.cpu_count()} cores{', one kept busy' if spinner else ''}")
        for line in lstm_rows(args.lstm, args.steps) + encoder_rows(max(2, args.threads)):
            print(line)
    finally:
        if spinner:
            spinner.terminate()


if __name__ == "__main__":
    main()
