"""The error floor of the paper's multi-step test on synthetic demonstrations (an estimate).

Given only t=1, a predictor knows at best the scene (what frame 1 shows); the
scripted operator's random segment durations, hesitations, tremor and
left-arm drift are drawn afterwards and are not in frame 1.  The best
prediction in the mean-square sense is then the time-indexed mean of the
operator's joints over those draws for that scene, and its RMS error is the
floor that no multi-step prediction can beat on average.  We estimate it by
regenerating each validation episode's scene from its seed, drawing the
script `realizations` times with fresh random streams, and scoring each draw
against the mean of the draws, as eval lstm scores a prediction (steps 2..N,
an episode that ended held at its last step), with the n/(n-1) correction for
using the sample mean.  It is a slight overestimate of the true floor: the
joints at t=1 carry a little of the operator's noise, which is correlated over
the next few steps (the left-arm drift over ~25).

A scene is only regenerated when its seed reproduces the recorded joints
exactly with the recording's own random stream and hand start (the file's
`hand_start`, "grasp" where absent); otherwise the floor is not reported (the
file was not written by this version of `data synth`, or its operator missed
and retried: a recovery's draws come from a stream of their own).
"""
from __future__ import annotations

import numpy as np

from .scene import Demonstrator
from .script import NOMINAL_LENGTH, scripted_commands

RECORDED_STREAM = 0x5C21        # synthesize_episode's script stream: default_rng([seed, RECORDED_STREAM])
FLOOR_STREAM = 0xF100           # fresh draws: default_rng([seed, FLOOR_STREAM, r])


def held(runs: list[np.ndarray], t: int | None = None) -> np.ndarray:
    """(len(runs), t, dims): each run held at its last step up to t steps (default: the longest)."""
    t = t or max(len(j) for j in runs)
    return np.stack([np.concatenate([j, np.repeat(j[-1:], t - len(j), 0)]) for j in runs])


def reproduces(seed: int, length: int, recorded_joints: np.ndarray, hand_start: str = "grasp") -> bool:
    joints, _ = scripted_commands(Demonstrator(8, 8, seed), np.random.default_rng([seed, RECORDED_STREAM]), length,
                                  hand_start)
    return joints.shape == recorded_joints.shape and np.array_equal(joints, recorded_joints)


def operator_draws(seed: int, length: int, realizations: int, hand_start: str = "grasp") -> list[np.ndarray]:
    """The operator's joints (T_r, 12) float64 for the scene of `seed`, drawn `realizations` times
    with fresh random streams (FLOOR_STREAM): other demonstrations of the same scene."""
    return [scripted_commands(Demonstrator(8, 8, seed), np.random.default_rng([seed, FLOOR_STREAM, r]), length,
                              hand_start)[0].astype(np.float64) for r in range(realizations)]


def scene_floor_sq(seed: int, length: int = NOMINAL_LENGTH, realizations: int = 32,
                   hand_start: str = "grasp") -> tuple[float, int]:
    """(sum of squared joint errors over steps 2..N of all draws, number of terms), already
    scaled by n/(n-1) so that sum/count estimates the floor's mean square."""
    if realizations < 2:
        raise ValueError("realizations must be >= 2")
    runs = operator_draws(seed, length, realizations, hand_start)
    mean = held(runs).mean(0)
    sq = sum(float(np.sum((mean[1:len(j)] - j[1:]) ** 2)) for j in runs)
    count = sum((len(j) - 1) * j.shape[1] for j in runs)
    return sq * realizations / (realizations - 1), count
