"""The scripted operator as an expert that answers from any state (issue 16: DAgger).

    expert = ScriptedExpert(seed)                  # the operator of the scene of `seed`
    expert.reset()
    joints_cmd, grip_cmd = expert.label(joints_now, gripper_now, demo.towel)

The operator of synth/script.py plays a fixed plan: joint angles plan[t] and gripper
commands grip[t], t = 0..T-1, the same arrays `data synth` records for that seed (and
`hand_start`: the expert is the operator that recorded the demonstrations, motion/dagger.py).  A policy
that drifts off the plan visits states the operator never saw; the expert says what the
operator would command there:

* Progress.  It tracks where on its plan the current state is: tau, the plan step whose
  fingertip position is nearest the current fingertip, searched from the last tau up to
  WINDOW steps ahead (the plan never runs backwards, and a slow policy is pulled forward, not
  reset).  Position, not joint angles: a policy whose wrist is a few degrees off would
  otherwise match the wrong part of the path (a first version matched joints, and its labels
  kept pulling a policy that hovered over the corner back up to the approach height).
* Joints.  It commands the plan's next step, approached from the current reading at a
  limited speed: q + clip(plan[tau+1] - q, -m, m), m = max(MAX_STEP_DEG, |plan[tau+1] -
  plan[tau]|) per joint.  On the plan (q = plan[tau]) that is exactly plan[tau+1]: the
  operator's own states get its own commands back.  Off it, the whole error is corrected at up
  to MAX_STEP_DEG per step (a first version removed only 30 % of the error per step; its
  labels mostly repeated what the policy did, and DAgger on them taught a policy that hovered).
* Gripper.  The plan's next command grip[tau+1], except near the grasp, where a command
  taken from the plan alone would close the fingers wherever they are:
  - the plan says closed but the towel is not held and the fingers are open: close only if
    the fingers are at the plan's corner (the towel would catch it), otherwise stay open and
    approach the grasp point (tau waits at the last open step before the close);
  - the plan says closed, the towel is not held and the fingers are closed (a missed grasp):
    open, and go back to the grasp point;
  - the towel is held while the plan is still before its close: tau jumps to the close.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..common.errors import PbdcaeError
from .kinematics import both_arms
from .scene import scene_towel
from .script import HAND_STARTS, NOMINAL_LENGTH, grasp_corner_index, scripted_commands

MAX_STEP_DEG = 3.0  # fastest correction per joint and step (the demonstrations: 99.9 % of steps <= 2.1 deg)
WINDOW = 60         # plan steps the progress may advance per call (6 s: past a hesitation over the corner)


def operator_plan(seed: int, length: int | None = None,
                  hand_start: str = "grasp") -> tuple[np.ndarray, np.ndarray, int]:
    """The operator's plan for the scene of `seed`: joints (T, 12) float32 degrees, gripper
    (T,) float32, and the index of the grasp corner, exactly as `data synth` records them."""
    if hand_start not in HAND_STARTS:
        raise PbdcaeError(f"expert: hand_start {hand_start!r}: expected one of {', '.join(HAND_STARTS)}")
    towel = scene_towel(seed)
    joints, grip = scripted_commands(SimpleNamespace(towel=towel), np.random.default_rng([seed, 0x5C21]),
                                     NOMINAL_LENGTH if length is None else int(length), hand_start)
    return joints, grip, grasp_corner_index(towel.corners())


class ScriptedExpert:
    def __init__(self, seed: int, length: int | None = None, max_step_deg: float = MAX_STEP_DEG,
                 window: int = WINDOW, hand_start: str = "grasp"):
        if not max_step_deg > 0 or window < 1:
            raise PbdcaeError(f"expert: max_step_deg must be > 0 and window >= 1 (got {max_step_deg}, {window})")
        self.seed, self.max_step, self.window = int(seed), float(max_step_deg), int(window)
        self.plan, self.grip, self.corner = operator_plan(seed, length, hand_start)
        self.plan64 = self.plan.astype(np.float64)
        self.plan_tips = np.array([both_arms(j)["r"]["tip"] for j in self.plan64])
        closed = np.nonzero(self.grip >= 0.5)[0]
        self.close_at = int(closed[0])          # first closed step of the plan
        self.reset()

    def reset(self) -> None:
        self.tau = 0

    def _track(self, tip: np.ndarray) -> int:
        last = len(self.plan) - 2
        lo = min(self.tau, last)
        hi = min(lo + self.window, last)
        d = np.sum((self.plan_tips[lo:hi + 1] - tip) ** 2, axis=1)
        return lo + int(np.argmin(d))

    def label(self, joints, gripper: float, towel) -> tuple[np.ndarray, float]:
        """(joints (12,) float32 degrees, gripper 0/1) the operator commands from this state:
        the joint reading, the gripper reading (>= 0.5 closed) and the demonstrator's towel."""
        q = np.asarray(joints, np.float64).reshape(-1)
        if q.shape != (12,) or not np.all(np.isfinite(q)):
            raise PbdcaeError(f"expert: joints must be 12 finite angles, got shape {q.shape}")
        tip = both_arms(q)["r"]["tip"]
        tau = self._track(tip)
        fingers_closed = float(gripper) >= 0.5
        if towel.grasped and tau < self.close_at:
            tau = self.close_at                              # grasped early: the plan's carry begins
        g = float(self.grip[tau + 1])
        now, nxt = self.plan64[tau], self.plan64[tau + 1]
        if g >= 0.5 and not towel.grasped:
            if fingers_closed:
                # a missed grasp (closed on nothing): open and return to the grasp point
                g, tau = 0.0, self.close_at - 1
                now = nxt = self.plan64[tau]
            else:
                if towel.graspable_corner(tip) != self.corner:
                    # not at the corner yet: stay open and approach the grasp point (the plan's last open
                    # step); progress waits there instead of running on into the carry
                    g, tau = 0.0, self.close_at - 1
                    now = nxt = self.plan64[tau]
        self.tau = tau
        m = np.maximum(self.max_step, np.abs(nxt - now))
        cmd = q + np.clip(nxt - q, -m, m)
        return cmd.astype(np.float32), g
