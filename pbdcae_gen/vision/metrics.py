"""Reconstruction quality as the paper measures it: PSNR = 10 log10(MAX^2 / MSE), MAX = 255,
per frame on the 8-bit reconstruction, averaged over frames."""
from __future__ import annotations

import numpy as np
import torch

from .model import PBDCAE, frames_to_tensor


def psnr_db(original: np.ndarray, reconstructed: np.ndarray) -> np.ndarray:
    """Per-frame PSNR (dB) of uint8 (N, H, W, 3) arrays; a perfect frame counts as 100 dB."""
    diff = original.astype(np.float64) - reconstructed.astype(np.float64)
    mse = np.mean(diff.reshape(len(diff), -1) ** 2, axis=1)
    return np.where(mse > 0, 10 * np.log10(255.0 ** 2 / np.maximum(mse, 1e-12)), 100.0)


@torch.no_grad()
def reconstruct(model: PBDCAE, frames: np.ndarray, device=None, batch: int = 64) -> np.ndarray:
    """uint8 (N, H, W, 3) -> the model's uint8 reconstruction, in eval mode."""
    model.eval()
    device = device or next(model.parameters()).device
    out = []
    for i in range(0, len(frames), batch):
        x = frames_to_tensor(frames[i:i + batch]).to(device)
        y, _ = model(x)
        out.append((y * 255.0).round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy())
    return np.concatenate(out)
