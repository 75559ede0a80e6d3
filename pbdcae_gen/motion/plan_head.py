"""train lstm --plan-head: a linear read-out of the episode's plan from the encoder's features, as the
LSTM's features (issue 21, docs/training.md).

The plan is what the recording says the arm will do with the towel: the 12 joints at the grasp that
held and the 12 at its release (vision.motion_head.episode_plan: its first held closing and the
reopening after it; `train dcae --aux-target plan` teaches the encoder the same target).  From
the recording only (joints, gripper), so the recipe is deployable.  The read-out is a ridge
regression from the features the LSTM is fed (held over the first frames when `feature_hold` > 0,
golden.lstm.FeatureHold) to the plan, fit on the training episodes; the host runs it as the
policy's feature projection (golden/lstm.py), so the encoder and its hardware are unchanged.

Why not the encoder's motion head (--feature-head): that head predicts the next gripper change from
each frame, so its target jumps from the grasp to the release mid-episode and its read-out drifts as
the arm enters the view; the plan is one constant per episode, the counterpart of the oracle's corner
and target (synth/oracle.py), which folds 45/50 with the corner known and 35/50 with it 2.2 cm off.
"""
from __future__ import annotations

import numpy as np

from golden.lstm import hold_rows

from ..common.errors import PbdcaeError
from ..vision.motion_head import episode_plan

PLAN_OUTPUTS = 24          # 12 joints at the held grasp, 12 at its release
PLAN_OUTPUTS_TASK = 6      # --plan-space task: the fingertip's xyz at each (vision.motion_head.plan_in_space)


def plan_projection(features: dict, demos, names: list[str], hold: int, ridge: float,
                    space: str = "joints") -> dict:
    """The projection record (weight (P, E), bias (P,), hold, source) of a ridge fit from every step
    of the training episodes' features, held as the LSTM will see them, to each episode's plan.
    The features are standardized for the fit; `ridge` is the penalty against the mean squared error
    over the fitted steps (scale-free in the episode count); the standardization is folded into
    weight and bias.  `space`: the plan's coordinates (vision.motion_head.PLAN_SPACES; P = 24 joints
    or 6 fingertip coordinates)."""
    if not (ridge >= 0 and np.isfinite(ridge)):
        raise PbdcaeError(f"plan_ridge {ridge}: expected a finite number >= 0")
    xs, ys = [], []
    for n in names:
        plan = episode_plan(demos.joints[n], demos.gripper[n], space)
        if plan is None:
            continue
        x = hold_rows(features[n], hold).astype(np.float64)
        xs.append(x)
        ys.append(np.broadcast_to(plan, (len(x), len(plan))))
    if len(xs) < 2:
        raise PbdcaeError(f"{demos.path}: plan_head needs at least 2 training episodes with a grasp and a "
                          f"release (a closing of the gripper followed by a reopening); {len(xs)} found")
    x, y = np.concatenate(xs), np.concatenate(ys)
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 1e-9, sd, 1.0)          # constant features: no weight, no division by zero
    xn = (x - mu) / sd
    ym = y.mean(0)
    a = np.linalg.solve(xn.T @ xn + ridge * len(x) * np.eye(x.shape[1]), xn.T @ (y - ym))   # (E, 24)
    w = (a / sd[:, None]).T
    b = ym - w @ mu
    return {"weight": w.astype(np.float32), "bias": b.astype(np.float32), "hold": int(hold),
            "source": f"plan head: ridge {ridge:g} from the features held over {hold} frame(s) "
                      f"to the {'joints' if space == 'joints' else 'fingertip'} at the held grasp and its "
                      f"release, {len(xs)} training episodes"}
