"""Scripted demonstrations that look like teleoperation.

The 'operator' moves the right gripper through the fold in Cartesian space:
over the corner nearest to the right arm, down, close, carry the corner on an
arc over the towel to the diagonally opposite corner, down, open, up, home.
Segments follow minimum-jerk profiles with random durations and occasional
hesitations; the path carries slow hand tremor, the placement a small error,
the left arm drifts near its rest pose.  Inverse kinematics turns the path into
joint angles, which get a little low-pass joint noise: those recorded angles
are what the demonstrator renders, so frames and joints always agree.

Recoveries (`recovery_rate` > 0, `data synth --recovery-rate`): in that fraction of
episodes the first descent lands 4.5-6.5 cm off the corner, beyond the towel's 3.5 cm
catch radius, so the closing grasps nothing; the operator then reopens, rises, moves
back over the true corner and grasps it, as a human operator retries.  Why: a policy
trained only on clean grasps never saw a miss and closes once, then carries nothing
(the oracle's failures of issue 16); these episodes show it what follows a miss.

The hand's roll (`hand_start`, `data synth --hand-start`): "grasp", the default and every file
before the option, gives every step the roll of the grasp, the first one included, so a
recording's frame 0 shows the hand already turned to the towel's yaw (+ the operator's noise)
where a rollout starts at the home posture (Demonstrator.reset): an encoder can read the grasp's
roll off the arm, and in the closed loop it is not there (benchmarks/issue21/frame0_shift.py: a
float encoder's read-out errs 3.0 deg on recorded frames, 27 deg on the reset frame of the same
scenes).  "home" starts at the home posture's roll and turns the hand during the first approach,
with the same minimum-jerk profile, as an operator would; the rest of the episode is unchanged.
"""
from __future__ import annotations

import numpy as np

from .kinematics import inverse
from .scene import HOME_TIP, Demonstrator, scene_towel

NOMINAL_LENGTH = 440        # steps per episode (the paper: ~22k steps / 50 episodes)
HAND_STARTS = ("grasp", "home")
HOME_YAW_DEG = 90.0         # the right fingers' yaw at the home posture (scene.home_joints)
RATE_HZ = 10.0
MISS_OFFSET_M = (0.045, 0.065)   # a missed descent lands this far from the corner (catch radius 0.035)


def _min_jerk(n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, max(n, 1))
    return 10 * t ** 3 - 15 * t ** 4 + 6 * t ** 5


def _smooth_noise(rng, n: int, dims: int, sigma: float, width: float) -> np.ndarray:
    """Low-pass Gaussian noise (n, dims) with standard deviation ~sigma, correlation ~width steps."""
    half = int(3 * width) + 1
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / width) ** 2)
    k /= np.sqrt(np.sum(k ** 2))
    white = rng.normal(size=(n + 2 * half, dims))
    return sigma * np.stack([np.convolve(white[:, d], k, mode="valid") for d in range(dims)], axis=1)[:n]


def grasp_corner_index(corners: np.ndarray) -> int:
    """The corner the operator folds: the one nearest to the right arm's reach (0.22, -0.25) m."""
    return int(np.argmin(np.hypot(corners[:, 0] - 0.22, corners[:, 1] + 0.25)))


def grasp_corner(seed: int) -> np.ndarray:
    """Table position (x, y) in metres of the corner the operator grasps in the scene of `seed`,
    at the start of the episode (the scene parameters only, nothing rendered)."""
    corners = scene_towel(seed).corners()
    return corners[grasp_corner_index(corners)].astype(np.float64)


def scripted_commands(demo: Demonstrator, rng: np.random.Generator, length: int = NOMINAL_LENGTH,
                      hand_start: str = "grasp"):
    """Joint angles (T, 12) in degrees and gripper commands (T,) for one fold of demo's towel."""
    joints, grip, _ = scripted_plan(demo, rng, length, hand_start=hand_start)
    return joints, grip


def scripted_plan(demo: Demonstrator, rng: np.random.Generator, length: int = NOMINAL_LENGTH,
                  recovery_rate: float = 0.0, recovery_rng: np.random.Generator | None = None,
                  hand_start: str = "grasp"):
    """scripted_commands, and whether the first grasp missed and was retried: with probability
    recovery_rate, drawn from recovery_rng so that episodes without a recovery are the very
    ones recovery_rate 0 gives.  hand_start: the module docstring's; "home" draws nothing more
    from rng, so only the right hand's roll during the first approach differs."""
    if hand_start not in HAND_STARTS:
        raise ValueError(f"hand_start {hand_start!r}: expected one of {', '.join(HAND_STARTS)}")
    towel = demo.towel
    corners = towel.corners()
    k = grasp_corner_index(corners)
    a = corners[k]
    b = corners[(k + 2) % 4] + rng.normal(0.0, 0.01, size=2)         # placement error
    scale = length / NOMINAL_LENGTH * rng.uniform(0.88, 1.12)
    dur = lambda n: max(2, int(round(n * scale * rng.uniform(0.85, 1.15))))   # noqa: E731
    yaw = float(np.degrees(towel.yaw)) + 45.0 + rng.normal(0.0, 5.0)

    home = HOME_TIP["r"]
    above_a = np.array([*a, rng.uniform(0.07, 0.10)])
    at_a = np.array([*a, 0.008])
    at_b = np.array([*b, 0.012])
    lift = rng.uniform(0.09, 0.14)

    path, grip = [], []

    def move(p0, p1, n, g):
        tau = _min_jerk(n)[:, None]
        path.extend(p0 + (p1 - p0) * tau)
        grip.extend([g] * n)

    def hold(p, n, g):
        path.extend([p] * n)
        grip.extend([g] * n)

    def hesitate(p, g):
        if rng.random() < 0.35:
            hold(p, int(rng.integers(3, 15)), g)

    miss = None
    if recovery_rate > 0 and recovery_rng is not None and recovery_rng.random() < recovery_rate:
        ang = recovery_rng.uniform(0.0, 2 * np.pi)
        miss = a + recovery_rng.uniform(*MISS_OFFSET_M) * np.array([np.cos(ang), np.sin(ang)])
    first = a if miss is None else miss
    above_first = np.array([*first, above_a[2]])
    approach = dur(90)
    move(home, above_first, approach, 0.0)
    hesitate(above_first, 0.0)
    if miss is not None:
        at_miss = np.array([*miss, 0.008])
        move(above_first, at_miss, dur(35), 0.0)
        hold(at_miss, dur(12), 1.0)                      # closes on nothing
        hold(at_miss, int(recovery_rng.integers(4, 10)), 0.0)     # sees the miss, reopens
        retry = np.array([*miss, recovery_rng.uniform(0.04, 0.07)])
        move(at_miss, retry, dur(15), 0.0)
        move(retry, above_a, dur(30), 0.0)
    move(above_a, at_a, dur(35), 0.0)
    hold(at_a, dur(12), 1.0)                             # close: the gripper command steps to 1
    n = dur(140)
    tau = _min_jerk(n)
    carry = at_a + (at_b - at_a) * tau[:, None]
    carry[:, 2] = at_a[2] + (at_b[2] - at_a[2]) * tau + lift * np.sin(np.pi * tau)
    path.extend(carry)
    grip.extend([1.0] * n)
    hesitate(at_b, 1.0)
    hold(at_b, dur(12), 0.0)                             # open
    up = at_b + np.array([0.0, 0.0, 0.09])
    move(at_b, up, dur(25), 0.0)
    move(up, home, dur(80), 0.0)
    hold(home, dur(20), 0.0)

    path = np.array(path)
    t = len(path)
    # hand tremor, faded out while the fingers are at the towel so that grasps stay reliable
    near = np.hypot(*(path[:, :2] - a).T) < 0.03
    if miss is not None:                                 # the miss is clean too: it must stay a miss
        near |= np.hypot(*(path[:, :2] - miss).T) < 0.03
    tremor = _smooth_noise(rng, t, 3, 0.004, 6.0) * np.where(near & (path[:, 2] < 0.03), 0.3, 1.0)[:, None]
    path = path + tremor
    left = HOME_TIP["l"] + _smooth_noise(rng, t, 3, 0.012, 25.0)
    yaws = np.full(t, yaw)
    if hand_start == "home":        # from the home roll to the grasp's along the first approach
        yaws[:approach] = HOME_YAW_DEG + (yaw - HOME_YAW_DEG) * _min_jerk(approach)
    joints = np.array([np.concatenate([inverse("r", p, y), inverse("l", q, 90.0)])
                       for p, q, y in zip(path, left, yaws)])
    joints += _smooth_noise(rng, t, 12, 0.25, 4.0)
    return joints.astype(np.float32), np.array(grip, dtype=np.float32), miss is not None


RECOVERY_RNG_TAG = 0x2EC0
SCRIPT_RNG_TAG = 0x5C21          # the operator's own stream: default_rng([seed, SCRIPT_RNG_TAG])


def synthesize_episode(height: int, width: int, seed: int, length: int = NOMINAL_LENGTH,
                       recovery_rate: float = 0.0, hand_start: str = "grasp") -> dict:
    """One demonstration through the step API: frames (T, H, W, 3) uint8, joints (T, 12)
    float32 degrees, gripper (T, 1) float32, the final towel state, and whether the
    operator missed and retried its first grasp."""
    demo = Demonstrator(height, width, seed)
    joints, grip, recovered = scripted_plan(demo, np.random.default_rng([seed, SCRIPT_RNG_TAG]), length,
                                                recovery_rate, np.random.default_rng([seed, RECOVERY_RNG_TAG]),
                                                hand_start)
    frames = np.empty((len(joints), height, width, 3), dtype=np.uint8)
    for i, (j, g) in enumerate(zip(joints, grip)):
        frames[i] = demo.step(j, g)
    return {"frames": frames, "joints": joints, "gripper": grip[:, None], "towel": demo.towel.state(),
            "params": demo.params, "recovery": recovered}
