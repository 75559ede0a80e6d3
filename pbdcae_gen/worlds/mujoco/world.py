"""ClothWorld: the MuJoCo towel-folding world behind the World interface (worlds/base.py).

    world = ClothWorld(height=142, width=142, seed=3)
    frame = world.reset()                     # uint8 (H, W, 3), the robot at its home pose, towel settled
    frame = world.step(joints_deg, gripper)   # 12 joint angles (degrees), gripper 0 open .. 1 closed
    world.joints, world.gripper               # measured joints (deg) and the gripper command now
    world.outcome()                           # the physical success test (success.py)

A step is one 10 Hz control period: the joint servos' targets move linearly from the last
command to the new one over the period (a trajectory controller's interpolation), the fingers'
targets follow the gripper command, and MuJoCo integrates the robot and the cloth.

Grasp: finger contact alone does not hold a flex cloth in MuJoCo (a towel slides out of
two boxes), so a closing gripper also attaches the one cloth vertex between its pads with a
connect constraint, at the offset it has when the pads close, and lets it go when the gripper
opens.  The vertex must lie between the pads (along the fingers, across the gap, within the
pads' depth); nothing between them, nothing held.  Everything else -- the cloth's drape and
slip, its contact with table, fingers and arm, its fall after release -- is MuJoCo's.

Rendering goes through MuJoCo's offscreen renderer (EGL by default, MUJOCO_GL=osmesa also
works); then the demonstrator's vignette and sensor noise, from the scene's seed.
"""
from __future__ import annotations

import os

import numpy as np

from ...common.errors import PbdcaeError
from ...robot import ARM_JOINTS, NUM_JOINTS
from ...synth.scene import SCENE_RNG_TAG, SceneParams, home_joints
from ...synth.script import RATE_HZ
from .scene import FINGER_LENGTH, FINGER_TRAVEL, ClothSpec, scene_xml
from .success import CRITERION, fold_outcome, oracle_features

SETTLE_S = 0.3              # the towel drops onto the table before frame 0
PINCH_DEPTH = 0.016         # m: a vertex this far off the pads' plane is not between them
PINCH_SPAN = 0.026          # m: ... nor this far across the gap (the open gap's half, + the pad)


def load_mujoco():
    """MuJoCo, imported here only (a heavy optional dependency): EGL unless MUJOCO_GL says
    otherwise, so that rendering works headless."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco  # noqa: PLC0415 -- heavy, lazy on purpose
    except ImportError as e:
        raise PbdcaeError("world mujoco: the mujoco package is not installed (make install puts it in .venv), "
                          f"expected mujoco 4.0: {e}") from None
    return mujoco


class ClothWorld:
    """One scene of the MuJoCo world; `seed` fixes everything random, as in the demonstrator."""

    name = "mujoco"
    robot = "pbdcae-mujoco (Nextage-Open-like, 2x6 DoF, flex cloth)"
    criterion = CRITERION

    def __init__(self, height: int = 142, width: int = 142, seed: int = 0, spec: ClothSpec | None = None,
                 params: SceneParams | None = None):
        if height < 8 or width < 8:
            raise PbdcaeError(f"world mujoco: frame size {height}x{width}, expected at least 8x8")
        self.mj = load_mujoco()
        self.height, self.width, self.seed = height, width, seed
        self.spec = spec or ClothSpec()
        self.rng = np.random.default_rng([seed, SCENE_RNG_TAG])
        self.params = params or SceneParams.random(self.rng)
        self.model = self.mj.MjModel.from_xml_string(scene_xml(self.params, self.spec, height, width))
        self.data = self.mj.MjData(self.model)
        self._index()
        self._noise = np.round(self.rng.normal(0.0, self.params.noise_sigma, size=height * width * 3 + 8191))
        self._noise = self._noise.astype(np.int16)
        v, u = np.mgrid[0:height, 0:width]
        r2 = ((u - (width - 1) / 2) / width) ** 2 + ((v - (height - 1) / 2) / height) ** 2
        self._vignette = (1.0 - self.params.vignette * r2)[..., None].astype(np.float32)
        self._renderer = None
        self.substeps = max(1, int(round(1.0 / (RATE_HZ * self.model.opt.timestep))))
        self.reset()

    def _index(self) -> None:
        m, mj = self.model, self.mj
        names = [f"{s}_{j}" for s in ("r", "l") for j in ARM_JOINTS]
        self._qadr = np.array([m.joint(n).qposadr[0] for n in names])
        self._hand = m.body("r_hand").id
        self._pinch = m.site("pinch").id
        self._vbody = np.array(m.flex_vertbodyid[m.flex_vertadr[0]:m.flex_vertadr[0] + m.flex_vertnum[0]])
        self._grasp_eq = None
        for i in range(m.neq):
            if m.eq_type[i] == mj.mjtEq.mjEQ_CONNECT and mj.mj_id2name(m, mj.mjtObj.mjOBJ_EQUALITY, i) == "grasp":
                self._grasp_eq = i
        if self._grasp_eq is None:
            raise PbdcaeError("world mujoco: the scene has no 'grasp' connect constraint")

    # ------------------------------------------------------------------ the step API
    def reset(self) -> np.ndarray:
        mj, m, d = self.mj, self.model, self.data
        mj.mj_resetData(m, d)
        home = np.radians(home_joints())
        d.qpos[self._qadr] = home
        d.ctrl[:NUM_JOINTS] = home
        d.ctrl[NUM_JOINTS:] = FINGER_TRAVEL
        d.eq_active[self._grasp_eq] = 0
        self.held = None
        self.command = home_joints()
        self.gripper = 0.0
        self.steps = 0
        mj.mj_forward(m, d)
        for _ in range(int(round(SETTLE_S / m.opt.timestep))):
            mj.mj_step(m, d)
        self.rest = self.vertices()          # the towel as it lies before the robot moves
        self.grid_rest = self.rest.reshape(self.spec.grid, self.spec.grid, 3)
        return self.render()

    def step(self, joints_deg, gripper: float) -> np.ndarray:
        j = np.asarray(joints_deg, dtype=np.float64).reshape(-1)
        if j.shape != (NUM_JOINTS,) or not np.all(np.isfinite(j)):
            raise PbdcaeError(f"world mujoco step: joints must be {NUM_JOINTS} finite angles in degrees, "
                              f"got shape {j.shape}")
        g = float(gripper)
        if not np.isfinite(g):
            raise PbdcaeError("world mujoco step: gripper command is NaN/inf, expected 0 (open) .. 1 (closed)")
        g = float(np.clip(g, 0.0, 1.0))
        was_closed, closed = self.gripper >= 0.5, g >= 0.5
        start, goal = np.radians(self.command), np.radians(j)
        d = self.data
        d.ctrl[NUM_JOINTS:] = FINGER_TRAVEL * (1.0 - g)
        if was_closed and not closed:
            self._release()
        for k in range(1, self.substeps + 1):
            d.ctrl[:NUM_JOINTS] = start + (goal - start) * (k / self.substeps)
            self.mj.mj_step(self.model, d)
        if closed and not was_closed:
            self._grasp()
        if not np.all(np.isfinite(d.qpos)):
            raise PbdcaeError(f"world mujoco (seed {self.seed}): the simulation diverged at step {self.steps}")
        self.command, self.gripper = j, g
        self.steps += 1
        return self.render()

    @property
    def joints(self) -> np.ndarray:
        """The robot's measured joint angles (degrees), what a real robot's encoders report."""
        return np.degrees(self.data.qpos[self._qadr])

    # ------------------------------------------------------------------ grasp
    def _between_pads(self) -> int | None:
        """The cloth vertex between the right gripper's pads nearest to the pinch point, or None."""
        d = self.data
        rot = d.xmat[self._hand].reshape(3, 3)
        local = (self.vertices() - d.xpos[self._hand]) @ rot          # hand frame: x along the fingers
        tip = self.model.site_pos[self._pinch][0]
        inside = ((local[:, 0] > tip - FINGER_LENGTH) & (local[:, 0] < tip + 0.012)
                  & (np.abs(local[:, 1]) < PINCH_SPAN) & (np.abs(local[:, 2]) < PINCH_DEPTH))
        if not inside.any():
            return None
        dist = np.linalg.norm(local - [tip, 0.0, 0.0], axis=1)
        return int(np.argmin(np.where(inside, dist, np.inf)))

    def _grasp(self) -> None:
        v = self._between_pads()
        if v is None:
            return
        m, d, e = self.model, self.data, self._grasp_eq
        rot = d.xmat[self._hand].reshape(3, 3)
        m.eq_obj2id[e] = self._vbody[v]
        m.eq_data[e, 0:3] = (self.vertices()[v] - d.xpos[self._hand]) @ rot   # the offset it has now
        m.eq_data[e, 3:6] = 0.0
        d.eq_active[e] = 1
        self.held = v

    def _release(self) -> None:
        self.data.eq_active[self._grasp_eq] = 0
        self.held = None

    # ------------------------------------------------------------------ what the world shows and knows
    def vertices(self) -> np.ndarray:
        """The cloth's vertex positions (grid*grid, 3), row-major over the flexcomp grid."""
        return np.array(self.data.flexvert_xpos, dtype=np.float64)

    def tip(self, side: str = "r") -> np.ndarray:
        if side != "r":
            raise PbdcaeError("world mujoco: only the right hand has a pinch site")
        return np.array(self.data.site_xpos[self._pinch])

    def hidden(self) -> dict:
        """What only the operator, the oracle and diagnostics may read."""
        return {"vertices": self.vertices(), "rest": self.rest, "held": self.held, "tip": self.tip(),
                "grid": self.spec.grid}

    def outcome(self) -> dict:
        return fold_outcome(self.vertices().reshape(self.spec.grid, self.spec.grid, 3), self.grid_rest,
                            self.held is not None)

    def oracle_features(self) -> np.ndarray:
        """The oracle diagnostic's 7 numbers now (success.oracle_features): hidden state."""
        return oracle_features(self.vertices().reshape(self.spec.grid, self.spec.grid, 3), self.grid_rest,
                               self.held is not None)

    def render(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = self.mj.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera="head")
        img = self._renderer.render().astype(np.float32) * self._vignette
        flat = img.reshape(-1)
        start = int(self.rng.integers(0, 8192))
        out = np.rint(flat) + self._noise[start:start + flat.size]
        return np.clip(out, 0, 255).astype(np.uint8).reshape(self.height, self.width, 3)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):
        try:
            self.close()
        except Exception:   # noqa: BLE001 -- interpreter shutdown: the GL context may be gone already
            pass
