"""The scripted operator of the MuJoCo world: the fold-line operator's task and timing, on a
cloth that moves.

Like synth/script.py's operator it moves the right fingertip through the fold in Cartesian
space with minimum-jerk segments of random duration, occasional hesitations, hand tremor, a
placement error and a drifting left arm, and inverse kinematics (synth/kinematics.inverse:
the MuJoCo robot has the demonstrator's geometry) turns the path into joint commands.  It
differs where a physical cloth needs it: it plans each segment when it gets there, from
where the cloth is then (the world's hidden state: an operator sees the towel), and it checks
its grasp.  After closing it lifts the fingers a little; if the carried corner did not come
along into the hand (nothing between the pads, or a part of the towel further in, which it puts
back down first), it reopens, rises, moves over
the corner where it now lies, and grasps again, up to MAX_RETRIES times.

Recoveries on purpose (`recovery_rate`): in that fraction of episodes the first descent lands
4.5-6.5 cm off the corner, so the grasp misses or takes the wrong part of the towel, and the
operator's check sends it back, as in the fold-line world (synth/script.py MISS_OFFSET_M).
"""
from __future__ import annotations

import numpy as np

from ...synth.kinematics import inverse
from ...synth.scene import HOME_TIP
from ...synth.script import (HAND_STARTS, HOME_YAW_DEG, MISS_OFFSET_M, NOMINAL_LENGTH, RECOVERY_RNG_TAG,
                             SCRIPT_RNG_TAG, _min_jerk, _smooth_noise)
from .success import carried_corner, grid_corners
from .world import ClothWorld

MAX_RETRIES = 3
GRASP_Z = 0.006             # m: fingertip height when it closes on the towel
PLACE_Z = 0.012             # m: fingertip height when it lets the corner go over its target (the pads clear the towel)
PLACE_SIGMA = 0.005         # m: the operator's placement error (per axis)
OVERSHOOT = 0.012           # m past the target along the fold: the crease pulls a released corner back
CHECK_LIFT = 0.03           # m: the lift that shows whether the corner came along
CORNER_FOLLOWS = 0.012      # m: ... it did if the corner rose at least this much
CORNER_GRID = 1             # ... and the held vertex is the corner or a grid neighbour (not towel further in)
HORIZON = 4 * NOMINAL_LENGTH   # tremor and drift are drawn for this many steps


class ClothOperator:
    """Commands for one episode of `world`, one step at a time: step() -> (joints (12,), gripper).
    done is True once it is back home and has rested."""

    def __init__(self, world, rng: np.random.Generator, length: int = NOMINAL_LENGTH, recovery_rate: float = 0.0,
                 recovery_rng: np.random.Generator | None = None, hand_start: str = "home"):
        if hand_start not in HAND_STARTS:
            raise ValueError(f"hand_start {hand_start!r}: expected one of {', '.join(HAND_STARTS)}")
        self.world, self.rng = world, rng
        self.scale = length / NOMINAL_LENGTH * rng.uniform(0.88, 1.12)
        rest = world.hidden()["rest"].reshape(world.spec.grid, world.spec.grid, 3)
        self.corner_ij = grid_corners(rest.shape[0])[carried_corner(rest)]
        self.corner_v = self.corner_ij[0] * rest.shape[0] + self.corner_ij[1]
        self.rest_corner = rest[self.corner_ij][:2]
        k = carried_corner(rest)
        self.target_v = int(np.ravel_multi_index(grid_corners(rest.shape[0])[(k + 2) % 4], rest.shape[:2]))
        edge = rest[-1, 0, :2] - rest[0, 0, :2]
        self.yaw = float(np.degrees(np.arctan2(edge[1], edge[0]))) + 45.0 + rng.normal(0.0, 5.0)
        self.place_error = rng.normal(0.0, PLACE_SIGMA, size=2)
        self.lift = rng.uniform(0.09, 0.14)
        self.above_z = rng.uniform(0.07, 0.10)
        self.tremor = _smooth_noise(rng, HORIZON, 3, 0.004, 6.0)
        self.left = HOME_TIP["l"] + _smooth_noise(rng, HORIZON, 3, 0.012, 25.0)
        self.joint_noise = _smooth_noise(rng, HORIZON, 12, 0.25, 4.0)
        self.miss = None
        if recovery_rate > 0 and recovery_rng is not None and recovery_rng.random() < recovery_rate:
            ang = recovery_rng.uniform(0.0, 2 * np.pi)
            self.miss = recovery_rng.uniform(*MISS_OFFSET_M) * np.array([np.cos(ang), np.sin(ang)])
        self.hand_start = hand_start
        self.queue: list[tuple[np.ndarray, float, float, bool]] = []   # (tip, yaw, gripper, at the towel)
        self.tip, self.t, self.retries, self.done = HOME_TIP["r"].copy(), 0, 0, False
        self.retried = False
        self.phase = self._approach

    # ------------------------------------------------------------------ path pieces
    def _dur(self, n: float) -> int:
        return max(2, int(round(n * self.scale * self.rng.uniform(0.85, 1.15))))

    def _move(self, p1, n: int, grip: float, yaw0: float | None = None, near: bool = False) -> None:
        p0, tau = self.tip, _min_jerk(n)
        for s in tau:
            yaw = self.yaw if yaw0 is None else yaw0 + (self.yaw - yaw0) * s
            self.queue.append((p0 + (np.asarray(p1) - p0) * s, yaw, grip, near))
        self.tip = np.asarray(p1, np.float64).copy()

    def _hold(self, n: int, grip: float, near: bool = False) -> None:
        self.queue.extend([(self.tip.copy(), self.yaw, grip, near)] * n)

    def _hesitate(self, grip: float) -> None:
        if self.rng.random() < 0.35:
            self._hold(int(self.rng.integers(3, 15)), grip)

    def _corner(self) -> np.ndarray:
        return self.world.vertices()[self.corner_v]

    # ------------------------------------------------------------------ phases: each plans the next piece
    def _approach(self):
        c = self._corner()
        aim = c[:2] + (self.miss if self.miss is not None else 0.0)
        yaw0 = HOME_YAW_DEG if self.hand_start == "home" else None
        self._move([*aim, self.above_z], self._dur(90), 0.0, yaw0=yaw0)
        self._hesitate(0.0)
        self._descend_close(aim)

    def _descend_close(self, aim) -> None:
        self._move([*aim, GRASP_Z], self._dur(35), 0.0, near=True)
        self._hold(self._dur(12), 1.0, near=True)
        self.phase = self._check

    def _check(self):
        self._corner_z0 = float(self._corner()[2])
        self._move(self.tip + [0.0, 0.0, CHECK_LIFT], self._dur(10), 1.0)
        self.phase = self._judge

    def _judge(self):
        c = self._corner()
        held = self.world.held
        n = self.world.spec.grid
        near = held is not None and max(abs(held // n - self.corner_ij[0]), abs(held % n - self.corner_ij[1])) <= CORNER_GRID
        followed = near and c[2] - self._corner_z0 >= CORNER_FOLLOWS
        if followed:
            self._carry()
        elif self.retries < MAX_RETRIES:
            self.retries += 1
            self.retried = True
            if self.world.held is not None:       # the wrong part of the towel: put it back down first
                self._move(self.tip - [0.0, 0.0, CHECK_LIFT], self._dur(10), 1.0, near=True)
            self._hold(int(self.rng.integers(4, 10)), 0.0)                  # sees the miss, reopens
            self._move(self.tip + [0.0, 0.0, self.rng.uniform(0.02, 0.04)], self._dur(15), 0.0)
            self.phase = self._reapproach
        else:
            self._home()

    def _reapproach(self):
        c = self._corner()                      # where the corner lies now that the hand let go
        self._move([*c[:2], self.above_z], self._dur(30), 0.0)
        self._descend_close(c[:2])

    def _carry(self):
        # the operator puts the corner it holds (not its fingertip) on the target: the held
        # vertex sits a little off the pinch point
        v = self.world.vertices()
        held = v[self.corner_v][:2] - self.world.tip()[:2]
        along = v[self.target_v][:2] - self.rest_corner
        b = v[self.target_v][:2] + OVERSHOOT * along / np.linalg.norm(along) + self.place_error - held
        a = self.tip.copy()
        goal = np.array([*b, PLACE_Z])
        n = self._dur(140)
        tau = _min_jerk(n)
        for s in tau:
            p = a + (goal - a) * s
            p[2] = a[2] + (goal[2] - a[2]) * s + self.lift * np.sin(np.pi * s)
            self.queue.append((p, self.yaw, 1.0, s > 0.8))                 # steady over the target
        self.tip = goal
        self._hesitate(1.0)
        # steady hands while letting go: a pad pressed into the towel lifts the corner with it
        self._hold(self._dur(12), 0.0, near=True)                          # open
        self._move(self.tip + [0.0, 0.0, 0.09], self._dur(25), 0.0, near=True)
        self._home()

    def _home(self):
        self._move(HOME_TIP["r"], self._dur(80), 0.0)
        self._hold(self._dur(20), 0.0)
        self.phase = self._finish

    def _finish(self):
        self.done = True

    # ------------------------------------------------------------------ the step
    def step(self) -> tuple[np.ndarray, float]:
        while not self.queue and not self.done:
            self.phase()
        if not self.queue:                                   # done: stay where it ended
            self.queue.append((self.tip.copy(), self.yaw, 0.0, False))
        tip, yaw, grip, near = self.queue.pop(0)
        t = min(self.t, HORIZON - 1)
        tremor = self.tremor[t] * (0.3 if near else 1.0)     # steady hands at the towel: grasps stay clean
        q = np.concatenate([inverse("r", tip + tremor, yaw), inverse("l", self.left[t], 90.0)])
        self.t += 1
        return (q + self.joint_noise[t]).astype(np.float32), float(grip)


def operator_episode(world, rng, length: int = NOMINAL_LENGTH, recovery_rate: float = 0.0,
                     recovery_rng=None, hand_start: str = "home", max_steps: int | None = None,
                     on_step=None) -> dict:
    """One demonstration in `world` (reset here): frames (T, H, W, 3) uint8, the measured joints
    (T, 12) float32 and gripper commands (T, 1) at each frame, the oracle's features (T, 7, the
    hidden state: diagnostics only), the outcome, whether it retried.
    on_step(world, t) is called after every step (diagnostics)."""
    frame = world.reset()
    op = ClothOperator(world, rng, length, recovery_rate, recovery_rng, hand_start)
    frames, joints, grip, hidden = [], [], [], []
    limit = max_steps or 3 * NOMINAL_LENGTH
    while not op.done and len(frames) < limit:
        q, g = op.step()
        frame = world.step(q, g)
        frames.append(frame)
        joints.append(world.joints.astype(np.float32))
        grip.append([world.gripper])
        hidden.append(world.oracle_features())
        if on_step is not None:
            on_step(world, len(frames))
    return {"frames": np.stack(frames), "joints": np.stack(joints), "gripper": np.array(grip, np.float32),
            "oracle": np.stack(hidden),
            "outcome": world.outcome(), "recovery": bool(op.retried), "injected_miss": op.miss is not None}


def mujoco_episode(height: int, width: int, seed: int, length: int = NOMINAL_LENGTH,
                   recovery_rate: float = 0.0) -> dict:
    """One recorded demonstration of scene `seed`, its streams drawn as synth/script.py draws
    the fold-line operator's ((seed, SCRIPT_RNG_TAG), (seed, RECOVERY_RNG_TAG))."""
    world = ClothWorld(height, width, seed)
    try:
        ep = operator_episode(world, np.random.default_rng([seed, SCRIPT_RNG_TAG]), length, recovery_rate,
                              np.random.default_rng([seed, RECOVERY_RNG_TAG]))
    finally:
        world.close()
    return ep
