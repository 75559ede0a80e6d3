"""Speed and memory of the core generator on the paper preset (prints numbers; not a test).

    python benchmarks/bench_core.py [--frames 5]

Measures: golden model per frame, export (bundle + HLS project + vectors), C-sim
build from scratch (empty compiler cache), C-sim per frame (top function, and all
layer boundaries), and the peak resident memory of this process and of the
compiler processes.
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import tempfile
import time
from pathlib import Path


def peak_mb(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=5)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="pbdcae-bench-"))
    os.environ["PBDCAE_CACHE"] = str(work / "cache")      # build from scratch, generic objects included

    from golden import run_encoder
    from pbdcae_gen.hls import csim
    from pbdcae_gen.vision.config import preset
    from pbdcae_gen.vision.export import model_to_bundle
    from pbdcae_gen.hls.project import write_project
    from pbdcae_gen.hls.plan import make_plan
    from pbdcae_gen.vision.random_model import random_model
    from pbdcae_gen.hls.vectors import test_frames

    cfg = preset("paper")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    model = random_model(cfg, 0)
    frames = test_frames(args.frames, cfg.height, cfg.width, 1)

    t0 = time.perf_counter()
    bundle = model_to_bundle(model)
    plan = make_plan(bundle)
    project = write_project(plan, str(work / "hls"), "bench", frames=frames[:4])
    t_export = time.perf_counter() - t0

    t0 = time.perf_counter()
    for f in frames:
        run_encoder(bundle, f)
    t_golden = (time.perf_counter() - t0) / len(frames)

    t0 = time.perf_counter()
    b = csim.build(project)
    t_build = time.perf_counter() - t0
    sim = csim.CSim(project)
    sim.run_top(frames[0])                      # warm-up
    t0 = time.perf_counter()
    for f in frames:
        sim.run_top(f)
    t_top = (time.perf_counter() - t0) / len(frames)
    t0 = time.perf_counter()
    for f in frames:
        sim.run_layers(f)
    t_layers = (time.perf_counter() - t0) / len(frames)

    print(f"export (bundle + project + 4 vector frames): {t_export:.2f} s")
    print(f"golden model per paper frame:                {1000 * t_golden:.1f} ms   (goal <= 100 ms)")
    print(f"C-sim build from scratch:                    {t_build:.1f} s    (goal <= 120 s)")
    print(f"C-sim per frame, top function:               {t_top:.3f} s   (goal <= 1 s)")
    print(f"C-sim per frame, all layer boundaries:       {t_layers:.3f} s")
    print(f"peak memory: this process {peak_mb(resource.RUSAGE_SELF):.0f} MB, "
          f"compilers {peak_mb(resource.RUSAGE_CHILDREN):.0f} MB   (goal < 4096 MB)")
    print(f"folding: {', '.join(f'{k} {v}' for k, v in plan.folding.items())}; "
          f"{plan.fps_estimate():.1f} fps at {plan.clock_mhz:g} MHz (trip count)")
    print(f"(module {b.module_path.name}; work dir {work})")


if __name__ == "__main__":
    main()
