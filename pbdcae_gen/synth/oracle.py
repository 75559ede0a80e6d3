"""The oracle: the towel state the demonstrator knows, in place of the 64 image features.

Issue 16 asks where the closed loop loses its precision.  An LSTM trained and run on these
few numbers instead of the encoder's features answers it: if the oracle folds, the image
features are the bottleneck; if it does not, the motion model or its training is.  It is a
diagnostic of the synthetic demonstrator only (a real robot has no such state) and has no
hardware path: `train lstm --encoder oracle`, then `rollout --backend oracle`.

The features, per step, after that step's command (what the frame of that step shows):
    corner_x, corner_y, corner_z   the corner the operator folds (synth/script.py:
                                   grasp_corner_index), where it is now (m; it moves while held)
    target_x, target_y             the diagonally opposite corner, where it must go (m)
    grasped                        1 while the fingers hold the towel, else 0
    fold                           the flap angle phi / 180 deg (0 flat .. 1 folded)
"""
from __future__ import annotations

import numpy as np

from ..common.errors import PbdcaeError
from .kinematics import forward
from .scene import scene_towel, towel_step
from .script import grasp_corner_index

ORACLE = "oracle"                   # the --encoder / --backend value, and the encoder record's variant
ORACLE_VERSION = "oracle-v1"        # the encoder record's hash: changes when the features change
FEATURE_NAMES = ("corner_x", "corner_y", "corner_z", "target_x", "target_y", "grasped", "fold")


def towel_features(towel, corner: int) -> np.ndarray:
    """The oracle's features (float32, FEATURE_NAMES) of `towel` whose corner `corner` is folded."""
    rest = towel.corners()
    if towel.corner == corner and (towel.grasped or towel.phi > 0):
        pos = np.asarray(towel.corner_pos, np.float64)
    else:
        pos = np.array([*rest[corner], 0.0])
    target = rest[(corner + 2) % 4]
    return np.array([pos[0], pos[1], pos[2], target[0], target[1], float(towel.grasped),
                     towel.phi / np.pi], np.float32)


def episode_features(seed: int, joints: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """(T, 7) oracle features of a recorded synthetic episode: its commands replayed through the
    scene's towel (no rendering), as Demonstrator.step applies them."""
    towel = scene_towel(seed)
    corner = grasp_corner_index(towel.corners())
    out = np.empty((len(joints), len(FEATURE_NAMES)), np.float32)
    was_closed = False                      # the demonstrator starts open
    for t, (j, g) in enumerate(zip(np.asarray(joints, np.float64), np.asarray(gripper, np.float64).reshape(-1))):
        was_closed = towel_step(towel, j, g, was_closed)
        out[t] = towel_features(towel, corner)
    return out


def aim_at_misses(features: np.ndarray, joints: np.ndarray, spans) -> np.ndarray:
    """A copy of an episode's oracle features (T, 7) whose corner, in each span (begin, reopen,
    closing) of `spans` (vision.motion_head.miss_spans), is where the operator aimed instead: the
    right fingertip's table position at that closing (z 0, as a corner at rest).  The oracle's
    teacher of `train lstm --encoder oracle --teacher-misses`: fed the true corner through a miss
    the operator chose at random, the LSTM learns the blur of the corner and the misses around it
    (docs/reproduction.md, Issue 21 section 11); in the closed loop the oracle reads the true
    corner as before.  Measured worse (section 12: seeds 0 and 1 fold 10 and 2/50 against 38 and 29
    without): taught a corner that jumps at each reopening, the oracle retries only when its
    corner moves, and in the closed loop it does not.  Kept as that measurement, not a recipe."""
    out = np.array(features, np.float32, copy=True)
    half = np.asarray(joints).shape[1] // 2          # the right arm's joints lead (robot.JOINT_NAMES)
    for begin, reopen, c in spans:
        tip = forward("r", np.asarray(joints[c], np.float64)[:half])["tip"]
        out[begin:reopen, 0:3] = (tip[0], tip[1], 0.0)
    return out


def dataset_features(demos) -> dict[str, np.ndarray]:
    """{episode: (T, 7)} for every episode of an open demonstration file (synthetic ones only): a
    world's stored features where the file has them (the MuJoCo world records its own), else the
    fold-line scene's commands replayed."""
    out = {}
    for name in demos.names():
        attrs = demos.attrs(name)
        stored = demos.oracle(name)
        if stored is not None:
            out[name] = stored
            continue
        if attrs.get("source") != "synthetic" or "seed" not in attrs:
            raise PbdcaeError(f"{demos.path}: episode {name} is not a synthetic one with a 'seed' attribute "
                              f"(the oracle needs the demonstrator's scenes)")
        out[name] = episode_features(int(attrs["seed"]), demos.joints[name], demos.gripper[name])
    return out


class OracleFeatures:
    """The Policy's 'oracle' encoder: ignores the frame, reads the bound demonstrator's towel."""

    def __init__(self):
        self.demo, self.corner = None, None

    def bind(self, demo) -> None:
        self.demo = demo
        # a world with its own hidden-state features (worlds/mujoco) answers for itself
        self.corner = None if hasattr(demo, "oracle_features") else grasp_corner_index(demo.towel.corners())

    def __call__(self, frame) -> np.ndarray:
        if self.demo is None:
            raise PbdcaeError("backend oracle: the oracle reads the world's hidden state; it runs only in "
                              "`rollout` (closed loop in a world), not on recorded frames")
        if self.corner is None:
            return self.demo.oracle_features()
        return towel_features(self.demo.towel, self.corner)
