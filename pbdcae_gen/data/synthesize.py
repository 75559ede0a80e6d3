"""`pbdcae-gen data synth`: paper-shaped synthetic demonstrations into a demonstration file.

Episode i uses seed (seed, i), so any episode can be regenerated alone; every
val_every-th episode (i % val_every == val_every - 1) is validation: the default 3
gives the paper's 50 / 25 split for 75 episodes, a larger one keeps more scenes for
training (issue 16's many-scene recipe: 425 episodes, --val-every 17, 400 / 25).
--recovery-rate P: in a fraction P of the episodes the operator misses its first grasp,
reopens and retries (synth/script.py); each episode's attributes say whether it did.
--hand-start home: the operator's hand starts at the home posture's roll and turns during the
first approach, so frame 0 is the frame a rollout starts from (synth/script.py; attribute
hand_start; the default "grasp" is every earlier file's operator).
--world mujoco: the MuJoCo cloth world and its operator (worlds/mujoco/operator.py), whose hand
always starts at home; `workers` processes simulate episodes side by side (the writer keeps
their order, so a file does not depend on the number of workers).
"""
from __future__ import annotations

import multiprocessing
import time

import numpy as np
from tqdm import tqdm

from .demofile import DemoWriter
from ..common.errors import PbdcaeError
from ..synth.scene import Demonstrator
from ..synth.script import NOMINAL_LENGTH, RATE_HZ, synthesize_episode
from ..worlds import ClothWorld, check_world
from ..worlds.mujoco.operator import mujoco_episode


def episode_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _episode(job: tuple) -> dict:
    """One episode of either world, in the common form (a worker process's unit of work)."""
    world, height, width, seed, length, recovery_rate, hand_start = job
    if world == "mujoco":
        ep = mujoco_episode(height, width, seed, length, recovery_rate)
        o = ep["outcome"]
        return {"frames": ep["frames"], "joints": ep["joints"], "gripper": ep["gripper"], "success": o["success"],
                "oracle": ep["oracle"],
                "recovery": ep["recovery"], "robot": ClothWorld.robot,
                "extra": {"corner_error_m": o["corner_error_m"], "mirror_error_m": o["mirror_error_m"]}}
    ep = synthesize_episode(height, width, seed, length, recovery_rate, hand_start)
    return {"frames": ep["frames"], "joints": ep["joints"], "gripper": ep["gripper"],
            "success": bool(ep["towel"]["success"]), "recovery": bool(ep["recovery"]), "robot": Demonstrator.robot,
            "extra": {"fold_error_m": float(ep["towel"]["fold_error_m"])}}


def _episodes(jobs: list, workers: int):
    if workers <= 1:
        yield from map(_episode, jobs)
        return
    # spawn, not fork: a forked child inherits the parent's GL contexts and threads (a library
    # caller may hold both) and can hang; each worker builds its own world
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        yield from pool.imap(_episode, jobs)


def synthesize(path: str, episodes: int, seed: int, height: int = 142, width: int = 142,
               length: int = NOMINAL_LENGTH, progress: bool = True, force: bool = True,
               val_every: int = 3, recovery_rate: float = 0.0, hand_start: str = "grasp",
               world: str = "fold-line", workers: int = 1) -> dict:
    check_world(world)
    if world == "mujoco" and hand_start != "home":
        raise PbdcaeError(f"hand start {hand_start!r}: the mujoco world's operator starts at 'home' "
                          "(the robot's reset pose), expected home")
    if workers < 1:
        raise PbdcaeError(f"workers {workers}: expected >= 1")
    t0, frames, successes, recoveries = time.time(), 0, 0, 0
    jobs = [(world, height, width, episode_seed(seed, i), length, recovery_rate, hand_start) for i in range(episodes)]
    with DemoWriter(path, height, width, force=force) as w:
        done = _episodes(jobs, workers)
        for i, ep in enumerate(tqdm(done, total=episodes, desc="synth", unit="ep", disable=not progress)):
            s = jobs[i][3]
            w.add_episode(f"ep{i:04d}", ep["frames"], ep["joints"], ep["gripper"], rate_hz=RATE_HZ,
                          source="synthetic" if world == "fold-line" else f"synthetic:{world}", robot=ep["robot"],
                          split="val" if i % val_every == val_every - 1 else "train", seed=s, script_length=length,
                          fold_success=bool(ep["success"]), world=world, **ep["extra"], oracle=ep.get("oracle"),
                          recovery_rate=float(recovery_rate), recovery=bool(ep["recovery"]), hand_start=hand_start)
            frames += len(ep["frames"])
            successes += bool(ep["success"])
            recoveries += bool(ep["recovery"])
    return {"episodes": episodes, "frames": frames, "seconds": time.time() - t0, "fold_success": successes,
            "recoveries": recoveries}
