"""Speed of the data side (issue 3): demonstrator, loader, training, per preset.

    python benchmarks/bench_data.py [--quick]

Prints frames/s of: the synthetic demonstrator on one core (rendering through
the step API, 142x142), the streaming loader (random batches of 32 from an
HDF5 file on disk), and DCAE training steps (batch 32) for each preset and
variant on this machine's CPU.  Numbers depend on what else the machine is
doing; run it on an idle machine.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pbdcae_gen.vision.config import preset                      # noqa: E402
from pbdcae_gen.data.loader import FrameDataset, stack_frames   # noqa: E402
from pbdcae_gen.vision.model import PBDCAE                       # noqa: E402
from pbdcae_gen.synth.script import synthesize_episode    # noqa: E402
from pbdcae_gen.data.synthesize import synthesize              # noqa: E402


def bench_demonstrator(episodes: int) -> float:
    t0, frames = time.perf_counter(), 0
    for s in range(episodes):
        frames += len(synthesize_episode(142, 142, 1000 + s)["frames"])
    return frames / (time.perf_counter() - t0)


def bench_loader(path: str, h: int, w: int, batches: int, ram: bool = False) -> float:
    ds = FrameDataset(path, "train", h, w, ram_cache_bytes=(1 << 30) if ram else 0)
    order = np.random.default_rng(0).permutation(len(ds))[: batches * 32]
    loader = torch.utils.data.DataLoader(ds, batch_sampler=[order[i:i + 32] for i in range(0, len(order), 32)],
                                         collate_fn=stack_frames)
    t0, n = time.perf_counter(), 0
    for b in loader:
        n += len(b)
    return n / (time.perf_counter() - t0)


def bench_training(name: str, variant: str, steps: int) -> float:
    cfg = preset(name, variant)
    torch.manual_seed(0)
    model = PBDCAE(cfg)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    x = torch.randint(0, 256, (32, 3, cfg.height, cfg.width)).float()
    def step():
        y, _ = model(x)
        loss = ((y - x / 255) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        model.clip_latent_weights()
    step()                                                 # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return 32 * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(int(os.environ.get("BENCH_THREADS", "0")) or torch.get_num_threads())
    print(f"machine: {os.cpu_count()} CPU(s), torch {torch.__version__}, {torch.get_num_threads()} threads")
    fps = bench_demonstrator(2 if a.quick else 6)
    print(f"demonstrator (142x142, one core, step API + scripted operator): {fps:.0f} frames/s  (goal >= 200)")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "d.h5")
        synthesize(path, 6, seed=0, length=220, progress=False)
        lfps = bench_loader(path, 142, 142, 10 if a.quick else 40)
        print(f"loader (streamed from HDF5, random batches of 32, 142x142): {lfps:.0f} frames/s")
        synthesize(path, 6, seed=0, height=23, width=21, length=220, progress=False, force=True)
        tiny_stream = bench_loader(path, 23, 21, 10 if a.quick else 40)
        tiny_lfps = bench_loader(path, 23, 21, 10 if a.quick else 40, ram=True)
        print(f"loader (23x21, tiny preset): streamed {tiny_stream:.0f} frames/s, "
              f"held in RAM (splits < 1 GiB) {tiny_lfps:.0f} frames/s")
    print("DCAE training (batch 32, CPU):")
    for name, steps in (("tiny", 40), ("small", 40), ("paper", 2 if a.quick else 4)):
        for variant in ("pb", "fp", "fb"):
            t = bench_training(name, variant, steps)
            loader = lfps if name == "paper" else tiny_lfps     # paper-size data streams, tiny/small fit in RAM
            print(f"  {name:<6} {variant}: {t:8.1f} frames/s   loader / training = {loader / t:6.1f}x (goal >= 5)")


if __name__ == "__main__":
    main()
