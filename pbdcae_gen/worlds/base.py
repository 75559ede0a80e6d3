"""The world interface: what the recorder, `rollout`, `run`, DAgger's expert and the
Gymnasium environment drive, whichever world is behind it.

    world = make_world("mujoco", height=142, width=142, seed=3)   # worlds/__init__.py
    frame = world.reset()                      # uint8 (H, W, 3): the robot at its home pose
    frame = world.step(joints_deg, gripper)    # 12 joint angles in degrees, gripper 0 open .. 1 closed
    world.joints, world.gripper                # where the robot is now (deg) and its gripper command
    world.outcome()                            # {"success": bool, ...the world's own figures}
    world.hidden()                             # the world's state: oracle, expert, diagnostics only
    world.close()

A step is one 10 Hz control period.  A seed fixes everything random in a scene (towel pose,
size, colours, light, camera jitter, sensor noise), the same SceneParams in both worlds.
Deployable recipes read only frames, joints and gripper: hidden() is never a policy input.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class World(Protocol):
    name: str                  # "fold-line" | "mujoco"
    robot: str                 # recorded with every episode
    criterion: str             # the success test, in words
    height: int
    width: int
    seed: int

    def reset(self) -> np.ndarray: ...

    def step(self, joints_deg, gripper: float) -> np.ndarray: ...

    @property
    def joints(self) -> np.ndarray: ...

    def tip(self, side: str = "r") -> np.ndarray: ...

    def outcome(self) -> dict: ...

    def hidden(self) -> dict: ...

    def close(self) -> None: ...
