"""`pbdcae-gen bench cpu`: the CPU encoder's ms per frame and per layer, with the golden model
and the torch encoders (FP and the binary one as float ops) timed in the same run."""
from __future__ import annotations

import time

import numpy as np
import torch

from golden import run_encoder

from ..artefacts import CHECKPOINT, DCAE_RUN, identify
from ..common.errors import PbdcaeError
from ..hls.vectors import test_frames
from ..vision.checkpoint import load_checkpoint
from ..vision.config import ModelConfig
from ..vision.model import PBDCAE, frames_to_tensor
from ..vision.random_model import random_model
from .cpu_encoder import CpuEncoder


def _ms(fn, frames, repeat: int) -> float:
    fn(frames[0])                                  # warm-up (caches, lazy init)
    t0 = time.perf_counter()
    for i in range(repeat):
        fn(frames[i % len(frames)])
    return 1e3 * (time.perf_counter() - t0) / repeat


def bench_cpu(bundle, source: str, model_path: str, frames: int = 50, threads: int = 1, isa: str = "auto",
              torch_reference: bool = True) -> list[str]:
    h, w, _ = bundle.input_shape
    batch = test_frames(8, h, w, seed=7)
    enc = CpuEncoder(bundle, threads=threads, isa=isa)
    final = bundle.layers[-1].name
    for f in batch:                                 # a timing of wrong results is worth nothing
        if not np.array_equal(enc.integers(f), run_encoder(bundle, f)[final]):
            raise PbdcaeError(f"{source}: the CPU encoder differs from the golden model; not timing it")
    used = (f"{enc.threads} thread(s)" if threads == 1 else
            f"{enc.threads} of the {threads} thread(s) asked (calibrated, median ms per frame: "
            + ", ".join(f"{n} thr {1e3 * t:.3f}" for n, t in sorted(enc.thread_timings.items())) + ")")
    lines = [f"CPU encoder on {source} ({h}x{w}, {len(bundle.layers)} layers), {used}, "
             f"path {enc.path}, {frames} frames, batch 1 (measured):"]
    cpu_ms = _ms(enc.integers, batch, frames)
    per_layer = np.mean([enc.layer_seconds(f) for f in batch], axis=0) * 1e3
    lines.append("  " + ", ".join(f"{lay.name} {t:.3f}" for lay, t in zip(bundle.layers, per_layer)) + "  (ms per layer)")
    rows = [("cpu (bit-packed)", cpu_ms)]
    rows.append(("golden (numpy)", _ms(lambda f: run_encoder(bundle, f), batch, max(2, frames // 25))))
    if torch_reference:
        rows += _torch_rows(bundle, model_path, batch, frames, threads)
    for name, ms in rows:
        lines.append(f"  {name:28} {ms:9.3f} ms/frame   {ms / cpu_ms:7.1f} x the cpu encoder's time")
    return lines


def _torch_rows(bundle, model_path, batch, frames, threads):
    torch.set_num_threads(threads)
    rows = []
    if identify(model_path) in (CHECKPOINT, DCAE_RUN):
        pb, _ = load_checkpoint(model_path)
    else:
        pb = random_model(ModelConfig.from_dict(bundle.source.get("preset_config", {}), where="bundle"), 0)
    fp = PBDCAE(pb.cfg.with_variant("fp")).eval()
    for name, model in ((f"torch {pb.cfg.variant.upper()} (binary as float)", pb.eval()), ("torch FP", fp)):
        with torch.no_grad():
            fn = lambda f, m=model: m.encode(frames_to_tensor(f[None]))     # noqa: E731
            rows.append((f"{name}, {threads} thr", _ms(fn, batch, max(3, frames // 5))))
    return rows
