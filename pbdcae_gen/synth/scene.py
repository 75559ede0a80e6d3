"""Demonstrator: the step API that the data synthesizer and closed-loop rollouts drive.

    demo = Demonstrator(height=142, width=142, seed=3)
    frame = demo.reset()                      # uint8 (H, W, 3), the robot at its home pose
    frame = demo.step(joints_deg, gripper)    # 12 joint angles (degrees), gripper 0 open .. 1 closed
    demo.towel.state()                        # grasped, phi, fold error, success
    demo.outcome()                            # the success test, as every world reports it (worlds/base.py)

A seed fixes everything random in a scene: towel pose, size and colours, table
and floor colours, lighting, camera jitter, noise level and the noise itself.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from ..common.errors import PbdcaeError
from ..robot import JOINT_NAMES
from .kinematics import both_arms, inverse
from .render import Camera, Painter, render_background
from .towel import Towel

HOME_TIP = {"r": np.array([0.22, -0.30, 0.13]), "l": np.array([0.22, 0.30, 0.13])}


def home_joints() -> np.ndarray:
    return np.concatenate([inverse("r", HOME_TIP["r"], 90.0), inverse("l", HOME_TIP["l"], 90.0)])


def _hsv(h, s, v):
    return tuple(255.0 * c for c in colorsys.hsv_to_rgb(h % 1.0, s, v))


@dataclass
class SceneParams:
    towel_center: tuple
    towel_yaw: float
    towel_size: tuple
    towel_front: tuple
    towel_back: tuple
    table_rgb: tuple
    floor_rgb: tuple
    arm_rgb: tuple
    light_xy: tuple
    light_dir: tuple
    gain: tuple
    vignette: float
    noise_sigma: float
    camera_jitter: tuple

    @classmethod
    def random(cls, rng: np.random.Generator) -> "SceneParams":
        hue = rng.random()
        front = _hsv(hue, rng.uniform(0.45, 0.9), rng.uniform(0.6, 0.95))
        back = tuple(c * rng.uniform(0.6, 0.8) for c in _hsv(hue + rng.uniform(-0.05, 0.05), 0.5, 0.9))
        light = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 1.0])
        warm = rng.uniform(-0.08, 0.08)
        return cls(
            towel_center=(rng.uniform(0.33, 0.40), rng.uniform(-0.05, 0.05)),
            towel_yaw=float(rng.uniform(-0.35, 0.35)),
            towel_size=(rng.uniform(0.20, 0.27), rng.uniform(0.20, 0.27)),
            towel_front=front, towel_back=back,
            table_rgb=_hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.5), rng.uniform(0.45, 0.75)),
            floor_rgb=_hsv(rng.random(), rng.uniform(0.0, 0.2), rng.uniform(0.15, 0.35)),
            arm_rgb=_hsv(0.6, rng.uniform(0.0, 0.08), rng.uniform(0.8, 0.95)),
            light_xy=(rng.uniform(0.1, 0.6), rng.uniform(-0.4, 0.4)),
            light_dir=tuple(light / np.linalg.norm(light)),
            gain=(1.0 + warm, 1.0, 1.0 - warm),
            vignette=float(rng.uniform(0.2, 0.6)),
            noise_sigma=float(rng.uniform(1.5, 5.0)),
            camera_jitter=(rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01)),
        )


SCENE_RNG_TAG = 0x70BD      # the scene's random stream: default_rng([seed, SCENE_RNG_TAG]), parameters first


def scene_towel(seed: int):
    """The towel of the scene of `seed` at rest, as the demonstrator builds it."""
    p = SceneParams.random(np.random.default_rng([seed, SCENE_RNG_TAG]))
    return Towel(np.array(p.towel_center), p.towel_yaw, p.towel_size)


def towel_step(towel, joints_deg: np.ndarray, gripper: float, was_closed: bool) -> bool:
    """The towel's response to one command, written once for Demonstrator.step and the oracle's
    replay of recorded episodes (synth/oracle.py): the right fingertip where the joint angles put
    it, the fingers closed at gripper >= 0.5 (clipped to 0..1).  Returns whether they are closed."""
    closed = float(np.clip(gripper, 0.0, 1.0)) >= 0.5
    towel.update(both_arms(joints_deg)["r"]["tip"], closed, was_closed)
    return closed


CRITERION = "towel folded and released, folded corner within 0.12 x diagonal of the opposite corner"


class Demonstrator:
    """One scene.  step() applies commanded joint angles and gripper, updates the
    towel, and returns the next head-camera frame.  The fold-line world of worlds/."""

    name = "fold-line"
    robot = "pbdcae-synth (Nextage-Open-like, 2x6 DoF)"
    criterion = CRITERION

    def __init__(self, height: int = 142, width: int = 142, seed: int = 0, params: SceneParams | None = None):
        if height < 8 or width < 8:
            raise PbdcaeError(f"demonstrator: frame size {height}x{width}, expected at least 8x8")
        self.height, self.width, self.seed = height, width, seed
        self.rng = np.random.default_rng([seed, SCENE_RNG_TAG])
        self.params = params or SceneParams.random(self.rng)
        p = self.params
        jx, jy, jz = p.camera_jitter
        self.camera = Camera(height, width, (-0.10 + jx, jy, 0.72 + jz), (0.36, 0.0, 0.0), fov_deg=62.0)
        bg = render_background(self.camera, p.table_rgb, p.floor_rgb, p.light_xy, p.gain, p.vignette)
        self.painter = Painter(self.camera, bg, p.noise_sigma, self.rng)
        self.reset()

    def reset(self) -> np.ndarray:
        p = self.params
        self.towel = Towel(np.array(p.towel_center), p.towel_yaw, p.towel_size)
        self.joints = home_joints()
        self.gripper = 0.0
        return self.render()

    def step(self, joints_deg, gripper: float) -> np.ndarray:
        j = np.asarray(joints_deg, dtype=np.float64).reshape(-1)
        if j.shape != (len(JOINT_NAMES),) or not np.all(np.isfinite(j)):
            raise PbdcaeError(f"demonstrator.step: joints must be {len(JOINT_NAMES)} finite angles in degrees, "
                              f"got shape {j.shape}")
        g = float(gripper)
        if not np.isfinite(g):
            raise PbdcaeError("demonstrator.step: gripper command is NaN/inf, expected 0 (open) .. 1 (closed)")
        was_closed = self.gripper >= 0.5
        self.joints, self.gripper = j, float(np.clip(g, 0.0, 1.0))
        towel_step(self.towel, self.joints, self.gripper, was_closed)
        return self.render()

    def tip(self, side: str = "r") -> np.ndarray:
        return both_arms(self.joints)[side]["tip"]

    def outcome(self) -> dict:
        """success, and the towel's own figures (fold error in m, folded, held at the end)."""
        s = self.towel.state()
        err = s["fold_error_m"]
        return {"success": bool(s["success"]), "fold_error_m": None if np.isinf(err) else round(float(err), 4),
                "folded": s["phi_deg"] >= 179.9, "grasped_at_end": bool(s["grasped"])}

    def hidden(self) -> dict:
        """What only the oracle, the expert and diagnostics may read: the towel's state."""
        return {"towel": self.towel.state()}

    def close(self) -> None:
        """Nothing to free (the MuJoCo world frees its renderer)."""

    def render(self) -> np.ndarray:
        p = self.params
        front = tuple(c * g for c, g in zip(p.towel_front, p.gain))
        back = tuple(c * g for c, g in zip(p.towel_back, p.gain))
        arm = tuple(c * g for c, g in zip(p.arm_rgb, p.gain))
        return self.painter.frame(self.towel.parts(), (front, back), both_arms(self.joints), self.gripper,
                                  np.asarray(p.light_dir), arm)
