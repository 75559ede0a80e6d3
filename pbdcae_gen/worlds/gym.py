"""The worlds as Gymnasium environments, for people who bring their own policies.

    import gymnasium as gym
    import pbdcae_gen.worlds.gym                       # registers the ids below
    env = gym.make("pbdcae/ClothFold-v0", render_mode="rgb_array")     # the MuJoCo world
    obs, info = env.reset(seed=3)                      # seed: the scene (towel, colours, light, noise)
    obs, reward, terminated, truncated, info = env.step(action)

ids: pbdcae/ClothFold-v0 (mujoco), pbdcae/FoldLine-v0 (fold-line).
Observation: {"pixels": (H, W, 3) uint8 head-camera frame, "joints": (12,) float32 degrees as
measured, "gripper": (1,) float32 command 0 open .. 1 closed}.  Action: 13 motor values, the
12 joint targets in degrees (right arm, then left, robot.JOINT_NAMES) and the gripper.  One step
is one 10 Hz control period.  Reward: 1.0 while the world's success test holds, else 0.0
(info["is_success"], and info["outcome"] with the test's figures); an episode is never
terminated by the world, it is truncated after max_episode_steps (480, the rollouts' length):
a fold is judged when the robot has let go and gone home.  reset(seed=None) draws the scene's
seed from the environment's np_random.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..robot import MOTOR_DIMS, NUM_JOINTS
from . import make_world

JOINT_LIMIT_DEG = 360.0        # joints wrap at a turn: the action space's bound, not the servos'
EPISODE_STEPS = 480


class FoldEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, world: str = "mujoco", height: int = 142, width: int = 142, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.world_name, self.height, self.width, self.render_mode = world, height, width, render_mode
        self.observation_space = spaces.Dict({
            "pixels": spaces.Box(0, 255, (height, width, 3), np.uint8),
            "joints": spaces.Box(-JOINT_LIMIT_DEG, JOINT_LIMIT_DEG, (NUM_JOINTS,), np.float32),
            "gripper": spaces.Box(0.0, 1.0, (1,), np.float32)})
        low = np.array([-JOINT_LIMIT_DEG] * NUM_JOINTS + [0.0], np.float32)
        high = np.array([JOINT_LIMIT_DEG] * NUM_JOINTS + [1.0], np.float32)
        self.action_space = spaces.Box(low, high, (MOTOR_DIMS,), np.float32)
        self.world, self.frame = None, None

    def _obs(self) -> dict:
        return {"pixels": self.frame, "joints": np.asarray(self.world.joints, np.float32),
                "gripper": np.array([self.world.gripper], np.float32)}

    def _info(self) -> dict:
        o = self.world.outcome()
        return {"is_success": bool(o["success"]), "outcome": o, "scene_seed": self.world.seed}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene = int(seed) if seed is not None else int(self.np_random.integers(0, 2 ** 31))
        if self.world is not None:
            self.world.close()
        self.world = make_world(self.world_name, self.height, self.width, scene)
        self.frame = self.world.reset()
        return self._obs(), self._info()

    def step(self, action):
        if self.world is None:
            raise RuntimeError("FoldEnv.step before reset()")
        a = np.asarray(action, np.float64).reshape(-1)
        if a.shape != (MOTOR_DIMS,):
            raise ValueError(f"action shape {a.shape}: expected ({MOTOR_DIMS},) = 12 joint angles (deg) + gripper")
        self.frame = self.world.step(a[:NUM_JOINTS], float(np.clip(a[NUM_JOINTS], 0.0, 1.0)))
        info = self._info()
        return self._obs(), float(info["is_success"]), False, False, info

    def render(self):
        return None if self.render_mode is None else self.frame

    def close(self):
        if self.world is not None:
            self.world.close()
            self.world = None


for _id, _world in (("pbdcae/ClothFold-v0", "mujoco"), ("pbdcae/FoldLine-v0", "fold-line")):
    if _id not in gym.registry:
        gym.register(_id, entry_point=FoldEnv, max_episode_steps=EPISODE_STEPS, kwargs={"world": _world})
