"""What the policy is shown in a rollout, and the controls built from it.

    camera        the world's frame as rendered (the default)
    grey          a constant mid-grey frame every step (control `constant_frame`: what the
                  motion model does from joints alone)
    first         every frame after the first replaced by the first (control `first_frame_only`:
                  a policy that uses later frames must fall short with it)
and, on top of camera or first, a camera's imperfections: brightness x GAIN, then Gaussian noise
of SIGMA grey levels per pixel and channel (seeded per episode), clipped to 0..255.

The recorded frames and the sheets keep the world's own frames: the view changes only the
policy's input.  MeanReplay is the other control (`mean_replay`): the training episodes' mean
trajectory, time-normalised to their median length, replayed without looking.
"""
from __future__ import annotations

import numpy as np

from ..common.errors import PbdcaeError
from ..data.demofile import DemoFile
from ..robot import NUM_JOINTS

VIEWS = ("camera", "grey", "first")
GREY = 128


def check_view(view: str, noise_sigma: float, brightness: float) -> None:
    if view not in VIEWS:
        raise PbdcaeError(f"view {view!r}: expected one of {', '.join(VIEWS)}")
    if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
        raise PbdcaeError(f"frame noise {noise_sigma!r}: expected a number of grey levels >= 0")
    if not (np.isfinite(brightness) and brightness > 0):
        raise PbdcaeError(f"brightness {brightness!r}: expected a gain > 0")
    if view == "grey" and (noise_sigma or brightness != 1.0):
        raise PbdcaeError("view grey: a constant frame takes no noise or brightness")


class ViewedPolicy:
    """`policy` shown the frames of `view`, with brightness and noise: the rollout's policy."""

    def __init__(self, policy, view: str = "camera", noise_sigma: float = 0.0, brightness: float = 1.0,
                 seed: int = 0):
        check_view(view, noise_sigma, brightness)
        self.policy, self.view, self.sigma, self.gain, self.seed = policy, view, noise_sigma, brightness, seed
        self.first, self.rng = None, np.random.default_rng(seed)

    def __getattr__(self, name):            # backend, timing, max_joint_step_deg, gripper_rule, ...
        return getattr(self.policy, name)

    def bind_scene(self, world) -> None:
        self.rng = np.random.default_rng([self.seed, int(world.seed)])
        if hasattr(self.policy, "bind_scene"):
            self.policy.bind_scene(world)

    def reset(self) -> None:
        self.first = None
        self.policy.reset()

    def shown(self, frame: np.ndarray) -> np.ndarray:
        if self.view == "grey":
            return np.full_like(frame, GREY)
        if self.view == "first":
            if self.first is None:
                self.first = frame.copy()
            frame = self.first
        if self.gain == 1.0 and not self.sigma:
            return frame
        out = frame.astype(np.float32) * self.gain
        if self.sigma:
            out += self.rng.normal(0.0, self.sigma, size=frame.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def step(self, frame, joints, gripper):
        return self.policy.step(self.shown(np.asarray(frame)), joints, gripper)

    def settings(self) -> dict:
        return {"view": self.view, "frame_noise_sigma": self.sigma, "brightness": self.gain}


class MeanReplay:
    """The control `mean_replay`: the mean of a file's training episodes, each resampled to their
    median length, commanded step by step whatever the frames show."""

    backend = "mean-replay"
    max_joint_step_deg = 0.0
    gripper_rule = None

    def __init__(self, data: str):
        with DemoFile(data) as demos:
            names = demos.names("train")
            if not names:
                raise PbdcaeError(f"{data}: no training episodes to average")
            tracks = [np.concatenate([demos.joints[n], demos.gripper[n]], axis=1) for n in names]
            self.height, self.width = demos.height, demos.width
        length = int(np.median([len(t) for t in tracks]))
        grid = np.linspace(0.0, 1.0, length)
        resampled = [np.stack([np.interp(grid, np.linspace(0.0, 1.0, len(t)), t[:, k]) for k in range(t.shape[1])], 1)
                     for t in tracks]
        self.track = np.mean(resampled, axis=0)
        self.t = 0

    def reset(self) -> None:
        self.t = 0

    def step(self, frame, joints, gripper):
        row = self.track[min(self.t + 1, len(self.track) - 1)]     # step t commands the next row
        self.t += 1
        return row[:NUM_JOINTS].astype(np.float32), float(row[NUM_JOINTS])
