"""Random PB-DCAE models with random but non-degenerate BN statistics (for tests and demos).

BN running statistics are calibrated on random frames, layer by layer, so that
about half of each channel's bits are set; then chosen fractions of channels
get the edge cases the threshold folding must handle: gamma < 0, gamma = 0,
and |beta| so large that the channel is constant (threshold outside the range).
"""
from __future__ import annotations

import numpy as np
import torch

from .config import ModelConfig
from .model import PBDCAE


def random_frames(n: int, height: int, width: int, seed: int) -> np.ndarray:
    """uint8 (n, H, W, 3): smooth random blobs plus noise, a rough stand-in for camera frames."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    frames = np.empty((n, height, width, 3), dtype=np.float64)
    for k in range(n):
        img = np.full((height, width, 3), rng.uniform(40, 200, size=3))
        for _ in range(4):
            cy, cx = rng.uniform(0, height), rng.uniform(0, width)
            r = rng.uniform(0.1, 0.5) * max(height, width)
            blob = np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
            img += blob[..., None] * rng.uniform(-120, 120, size=3)
        img += rng.normal(0, 12, size=img.shape)
        frames[k] = img
    return np.clip(np.rint(frames), 0, 255).astype(np.uint8)


def randomize(model: PBDCAE, seed: int, negative_gamma: float = 0.1, zero_gamma: float = 0.02,
              saturated: float = 0.02, calibration_frames: int = 8) -> PBDCAE:
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed + 1)
    cfg: ModelConfig = model.cfg
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.rand(p.shape, generator=gen) * 2 - 1)
        bns = [m.bn for m in [*model.convs, *model.fcs]]
        for bn in bns:
            n = bn.num_features
            bn.weight.copy_(torch.from_numpy(rng.uniform(0.5, 1.5, n)).float())
            bn.bias.copy_(torch.from_numpy(rng.normal(0, 0.3, n)).float())
        # calibrate running stats on random frames (train-mode forward, momentum 1)
        frames = torch.from_numpy(random_frames(calibration_frames, cfg.height, cfg.width, seed + 2))
        x = frames.permute(0, 3, 1, 2).float()
        for bn in bns:
            bn.momentum = 1.0
        model.train()
        model.encode(x)
        for bn in bns:
            bn.momentum = 0.1
            bn.running_var.clamp_(min=1e-3)
        # edge cases of the threshold folding
        for m in [*model.convs, *model.fcs[:-1]]:
            bn, n = m.bn, m.bn.num_features
            pick = rng.random(n)
            neg = pick < negative_gamma
            zero = (pick >= negative_gamma) & (pick < negative_gamma + zero_gamma)
            sat = (pick >= negative_gamma + zero_gamma) & (pick < negative_gamma + zero_gamma + saturated)
            g = bn.weight.numpy()
            b = bn.bias.numpy()
            g[neg] = -g[neg]
            g[zero] = 0.0
            fan_in = m.weight[0].numel()
            acc_max = fan_in * (255 if getattr(m, "first", False) else 1)
            sigma = np.sqrt(bn.running_var.numpy() + bn.eps)
            mu = bn.running_mean.numpy()
            # tau = mu - beta*sigma/gamma lands beyond +-2*acc_max: the channel is constant
            b[sat] = rng.choice([-1.0, 1.0], sat.sum()) * (2 * acc_max + np.abs(mu[sat])) * np.abs(g[sat]) / sigma[sat]
            bn.weight.copy_(torch.from_numpy(g))
            bn.bias.copy_(torch.from_numpy(b))
    model.eval()
    return model


def random_model(cfg: ModelConfig, seed: int, **kwargs) -> PBDCAE:
    torch.manual_seed(seed)
    return randomize(PBDCAE(cfg), seed, **kwargs)
