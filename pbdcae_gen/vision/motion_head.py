"""The motion head's targets (train dcae --aux-weight, vision/train.py and vision/dense_tune.py):
what the recording says the arm does next, from frames' own episode only (joints and gripper)."""
from __future__ import annotations

import numpy as np

from ..common.errors import PbdcaeError
from ..data.demofile import DemoFile
from ..robot import JOINT_NAMES, NUM_JOINTS
from ..synth.kinematics import forward


AUX_TARGETS = ("next", "held", "plan")
HELD_FRACTION = 1 / 3    # "held": a closing held < this x the episode's longest hold did not hold
# the plan's coordinates: "joints", the 12 joints at the grasp and at the release (24); "task", where
# those joints put the right fingertip (synth/kinematics.py, the robot's forward kinematics: 2 x 3)
PLAN_SPACES = ("joints", "task")


def gripper_changes(closed: np.ndarray, target: str) -> np.ndarray:
    """Steps where the gripper command changes.  target "next": every change.  "held": without the
    closings that did not hold (the gripper reopened after less than HELD_FRACTION of the episode's
    longest closed run) and their reopenings, so that before a missed and retried grasp the target
    is the grasp that held, not the miss.  Why a fraction of the longest hold: it needs no time
    scale (a miss is held 2 of ~15 steps in short episodes, 9-14 of 130-200 in long ones)."""
    edges = np.diff(np.r_[0, closed.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)     # closed on [start, end)
    if target == "held" and len(starts) > 1:
        keep = (ends - starts) >= HELD_FRACTION * (ends - starts).max()
        starts, ends = starts[keep], ends[keep]
    changes = np.concatenate([starts, ends])
    return np.sort(changes[(changes > 0) & (changes < len(closed))])


def episode_plan(joints: np.ndarray, gripper: np.ndarray, space: str = "joints") -> np.ndarray | None:
    """float64: the joints at the episode's first held closing and at the reopening after it
    (gripper_changes "held"), (24,); space "task": the right fingertip's position (m) at each of
    the two, (6,) (plan_in_space).  None when the recording has no closing followed by a reopening."""
    if space not in PLAN_SPACES:
        raise PbdcaeError(f"plan_space {space!r}: expected one of {', '.join(PLAN_SPACES)}")
    closed = np.asarray(gripper).reshape(-1) >= 0.5
    changes = gripper_changes(closed, "held")
    starts = [c for c in changes if closed[c]]
    if not starts:
        return None
    ends = [c for c in changes if c > starts[0] and not closed[c]]
    if not ends:
        return None
    j = np.asarray(joints, np.float64)
    return plan_in_space(np.concatenate([j[starts[0]], j[ends[0]]]), space)


def miss_spans(gripper: np.ndarray) -> list[tuple[int, int, int]]:
    """(begin, reopen, closing) of each missed grasp, in order: every closing before the one that
    held (gripper_changes "next" against "held"), from `begin` (0, or the previous miss's
    reopening) to its own reopening, the span in which the operator's hand was going to the miss.
    [] without a held grasp.  From the recorded gripper only."""
    closed = np.asarray(gripper).reshape(-1) >= 0.5
    held = [c for c in gripper_changes(closed, "held") if closed[c]]
    if not held:
        return []
    every = gripper_changes(closed, "next")
    out, begin = [], 0
    for c in [c for c in every if closed[c] and c < held[0]]:
        reopen = next((e for e in every if e > c and not closed[e]), held[0])
        out.append((begin, reopen, c))
        begin = reopen
    return out


def step_plans(joints: np.ndarray, gripper: np.ndarray, space: str = "joints") -> np.ndarray | None:
    """(T, P) float64: episode_plan at every step, except that before a missed grasp is reopened the
    grasp part is the miss, where the operator's hand was going (miss_spans).  The teacher of
    `train lstm --teacher-misses`.  Why: a held plan tells the LSTM nothing of a miss the operator
    chose at random, so taught the held grasp through a miss it learns a first approach that is
    the average of the corner and the misses around it.  None where episode_plan is None."""
    plan = episode_plan(joints, gripper, "joints")
    if plan is None:
        return None
    j = np.asarray(joints, np.float64)
    out = np.broadcast_to(plan, (len(j), len(plan))).copy()
    for begin, reopen, c in miss_spans(gripper):
        out[begin:reopen, :len(plan) // 2] = j[c]
    return np.stack([plan_in_space(r, space) for r in out]) if space != "joints" else out


def plan_in_space(plan: np.ndarray, space: str) -> np.ndarray:
    """A joint plan (24,) in `space`: unchanged for "joints"; for "task" the right fingertip at the
    grasp and at the release (6,) (`train lstm --plan-space task`; measured no better than joints,
    docs/reproduction.md Issue 21 section 11).  The right arm is the gripper's arm (robot.GRIPPER_NAME)."""
    plan = np.asarray(plan, np.float64)
    if space == "joints":
        return plan
    half = NUM_JOINTS // 2                  # the right arm's joints lead each 12 (robot.JOINT_NAMES)
    return np.concatenate([forward("r", plan[k * NUM_JOINTS:k * NUM_JOINTS + half])["tip"] for k in (0, 1)])


def motion_targets(data: str, names: list[str], ahead: int, target: str = "next",
                   first: int = 0) -> list[np.ndarray]:
    """Per episode (T, 2 * joints) float32: the joints at the next change of the gripper command
    after each step (the last step's where none follows; `target` "held" skips grasps that did not
    hold, gripper_changes), and the joints `ahead` steps later (clamped to the last step).
    `target` "plan": the episode's plan at every step (episode_plan: the joints at the held grasp
    and at its release; `ahead` unused), NaN for an episode without one.  `first` > 0: steps from
    `first` on are NaN, i.e. not targets (the head is taught on each episode's first frames only,
    the ones a plan read-out of frame 0 sees).  NaN rows are left out of the loss.  From the
    recording only."""
    if target not in AUX_TARGETS:
        raise PbdcaeError(f"aux_target {target!r}: expected one of {', '.join(AUX_TARGETS)}")
    if first < 0:
        raise PbdcaeError(f"aux_frames {first}: expected a step count >= 0 (0: every step)")
    out = []
    with DemoFile(data) as demos:
        for n in names:
            j = np.asarray(demos.joints[n], np.float32)
            g = np.asarray(demos.gripper[n], np.float32).reshape(-1) >= 0.5
            t = len(j)
            if target == "plan":
                plan = episode_plan(j, g)
                rows = np.full((t, 2 * j.shape[1]), np.nan, np.float32) if plan is None else \
                    np.broadcast_to(plan.astype(np.float32), (t, 2 * j.shape[1])).copy()
            else:
                changes = gripper_changes(g, target)
                # index of the first change strictly after each step, else the last step
                pos = np.searchsorted(changes, np.arange(t), side="right")
                nxt = np.append(changes, t - 1)[pos]
                later = np.minimum(np.arange(t) + ahead, t - 1)
                rows = np.concatenate([j[nxt], j[later]], axis=1)
            if first:
                rows[first:] = np.nan
            out.append(rows)
    if not any(np.isfinite(e[:, 0]).any() for e in out):
        raise PbdcaeError(f"{data}: no training step has a motion-head target (aux_target {target!r}"
                          + (f", aux_frames {first}" if first else "")
                          + ("; `plan` needs episodes with a closing of the gripper and a reopening after it"
                             if target == "plan" else "") + ")")
    return out


def joint_weights(spec: str) -> np.ndarray:
    """(2 * joints,) loss weights of the motion head's targets from `aux_joint_weight` ("NAME=W,..."):
    each named joint's two columns (both halves of the target) weigh W, the others 1, scaled to a mean
    of 1 so that aux_weight keeps its meaning.  "" : all 1.  Why: the closed loop does not need every
    joint of the plan alike; the right hand's roll at the grasp and the release carries half of what
    the PB read-out costs (docs/reproduction.md, Issue 21 section 14)."""
    w = np.ones(NUM_JOINTS)
    for item in filter(None, (t.strip() for t in spec.split(","))):
        name, eq, value = item.partition("=")
        if not eq or name.strip() not in JOINT_NAMES:
            raise PbdcaeError(f"aux_joint_weight {spec!r}: expected NAME=W[,NAME=W...] with NAME one of "
                              f"{', '.join(JOINT_NAMES)}, got {item!r}")
        try:
            v = float(value)
        except ValueError:
            v = float("nan")
        if not (v > 0 and np.isfinite(v)):
            raise PbdcaeError(f"aux_joint_weight {spec!r}: {name.strip()}'s weight {value!r}: expected a finite "
                              f"number > 0")
        w[JOINT_NAMES.index(name.strip())] = v
    w = np.concatenate([w, w])
    return w / w.mean()


def target_normalization(per_episode: list[np.ndarray], weights: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of the targets over all steps; each of the two groups of joints shares one
    std (their RMS), so that the head's loss weighs degrees alike within a group.  weights
    (joint_weights): a column's std is divided by the root of its weight, so that the head's plain
    MSE on the normalized targets weighs that column's squared degrees W times (one place for both
    trainers; without weights the normalization is what it always was, bit for bit)."""
    flat = np.concatenate(per_episode).astype(np.float64)
    flat = flat[np.isfinite(flat[:, 0])]             # steps without a target (motion_targets)
    half = flat.shape[1] // 2
    sd = np.array([np.sqrt(np.mean(flat[:, k * half:(k + 1) * half].std(0) ** 2)) for k in (0, 1)])
    sd = np.maximum(np.repeat(sd, half), 1e-3)
    if weights is not None:
        sd = sd / np.sqrt(weights)
    return flat.mean(0), sd
