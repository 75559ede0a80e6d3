"""Speed of the MuJoCo world on one core: real-time factor with rendering, CPU s per episode.

    python benchmarks/bench_world.py [--episodes 3] [--size 142] [--json out.json]

Each episode is a scripted-operator demonstration of the paper's length (440 nominal steps at
10 Hz) at the given frame size, in this process alone (one core: OMP/MKL threads set to 1).
realtime_factor = simulated seconds / this process's CPU seconds on its one core (MuJoCo stepping,
the operator's IK and the 142x142 EGL render of every step: what one idle core gives, and a
figure that other load on the machine does not change much); realtime_factor_wall divides by
wall time instead (equal on an idle core).  cpu_s_per_episode is the CPU time per episode.  The split
(physics, rendering) is timed on the same episodes.  Run it on an idle machine; the figure is
this machine's (the CPU model is printed with it).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pbdcae_gen.synth.script import NOMINAL_LENGTH, RATE_HZ             # noqa: E402
from pbdcae_gen.worlds.mujoco.operator import operator_episode          # noqa: E402
from pbdcae_gen.worlds.mujoco.scene import ClothSpec                    # noqa: E402
from pbdcae_gen.worlds.mujoco.world import ClothWorld                   # noqa: E402


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


class Timed(ClothWorld):
    """The world with its render time counted apart."""
    render_s = 0.0

    def render(self):
        t = time.perf_counter()
        out = super().render()
        Timed.render_s += time.perf_counter() - t
        return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--size", type=int, default=142)
    ap.add_argument("--seed", type=int, default=900)
    ap.add_argument("--json")
    a = ap.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})          # one core
    steps = wall = cpu = 0.0
    Timed.render_s = 0.0
    for k in range(a.episodes):
        t0, c0 = time.perf_counter(), time.process_time()
        w = Timed(a.size, a.size, seed=a.seed + k)
        ep = operator_episode(w, np.random.default_rng(a.seed + k), NOMINAL_LENGTH)
        w.close()
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        steps += len(ep["frames"])
    out = {"realtime_factor": round(steps / RATE_HZ / cpu, 2), "realtime_factor_wall": round(steps / RATE_HZ / wall, 2),
           "cpu_s_per_episode": round(cpu / a.episodes, 2),
           "steps_per_s": round(steps / wall, 1), "render_ms_per_frame_wall": round(1e3 * Timed.render_s / steps, 2),
           "load_average_1min": round(os.getloadavg()[0], 2),
           "episodes": a.episodes, "steps_per_episode": round(steps / a.episodes, 1), "frame": f"{a.size}x{a.size}",
           "grid": ClothSpec().grid, "cpu": cpu_model(), "cores": 1}
    print(json.dumps(out, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
