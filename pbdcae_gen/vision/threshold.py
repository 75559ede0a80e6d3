"""Batch norm + sign -> one integer threshold per channel (Sec. II-C).  numpy only.
(The hardware compares binary layers in the popcount domain: hls/plan.py:popcount_threshold.)

For an integer accumulator a, batch norm followed by sign gives

    sign(gamma * (a - mu) / sigma + beta) = +1  <=>  gamma * (a - mu) / sigma + beta >= 0,
    sigma = sqrt(var + eps).

* gamma > 0:  a >= tau, tau = mu - beta * sigma / gamma;  a integer, so a >= ceil(tau).
  (The paper writes floor; ceil is the exact integer form of a >= tau.)
* gamma < 0:  a <= tau  <=>  a <= floor(tau)  <=>  -a >= -floor(tau).  The channel's
  weights are negated (so the hardware accumulates -a) and every channel then
  compares the same way: bit = (acc >= T).
* gamma = 0:  the output is sign(beta) whatever a is: a constant channel.
* thresholds outside [acc_min, acc_max] are clamped to acc_min (always +1) or
  acc_max + 1 (always -1), so they fit the accumulator width.

tau is computed in float64 from the float32 parameters; torch evaluates batch
norm in float32, so an accumulator whose tau is within float32 rounding of an
integer may be decided differently (the 'float ties' measured in the tests).
"""
from __future__ import annotations

import numpy as np


def fold_bn_sign(mean, var, gamma, beta, eps: float, acc_max: int):
    """Returns (thresholds int64, flip bool): output bit = ((-1 if flip else 1) * a >= T).

    acc_max bounds |a| (the accumulator range is [-acc_max, acc_max]).
    """
    mean, var, gamma, beta = (np.asarray(v, dtype=np.float64) for v in (mean, var, gamma, beta))
    sigma = np.sqrt(var + eps)
    always, never = -acc_max, acc_max + 1
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tau = mean - beta * sigma / gamma
    thresholds = np.empty(mean.shape, dtype=np.int64)
    flip = gamma < 0
    pos, neg, zero = gamma > 0, gamma < 0, gamma == 0
    # clamp before converting so that huge taus (tiny |gamma|) do not overflow int64
    bound = float(acc_max + 2)
    thresholds[pos] = np.ceil(np.clip(tau[pos], -bound, bound))
    thresholds[neg] = -np.floor(np.clip(tau[neg], -bound, bound))
    thresholds[zero] = np.where(beta[zero] >= 0, always, never)
    return np.clip(thresholds, always, never), flip
