"""Binarization with straight-through estimators (Courbariaux et al.), as Sec. II-B.

sign(x) = +1 for x >= 0 else -1, never 0: the same rule as the hardware, where
bit 1 stands for +1.
"""
from __future__ import annotations

import torch


def hard_sign(x: torch.Tensor) -> torch.Tensor:
    return torch.where(x >= 0, torch.ones_like(x), -torch.ones_like(x))


class _SignActivation(torch.autograd.Function):
    """Forward sign; backward the hard-tanh gradient: passed where |x| <= 1, cancelled where |x| > 1."""

    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return hard_sign(x)

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        return grad * (x.abs() <= 1).to(grad.dtype)


class _SignWeight(torch.autograd.Function):
    """Forward sign of the latent float weight; backward identity (the latent
    weights are clipped to [-1, 1] after each optimizer step, see clip_latent_weights)."""

    @staticmethod
    def forward(ctx, w):
        return hard_sign(w)

    @staticmethod
    def backward(ctx, grad):
        return grad


def sign_activation(x: torch.Tensor) -> torch.Tensor:
    return _SignActivation.apply(x)


def sign_weight(w: torch.Tensor) -> torch.Tensor:
    return _SignWeight.apply(w)
