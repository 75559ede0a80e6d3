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
"""
from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from .demofile import DemoWriter
from ..synth.script import NOMINAL_LENGTH, RATE_HZ, synthesize_episode


def episode_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def synthesize(path: str, episodes: int, seed: int, height: int = 142, width: int = 142,
               length: int = NOMINAL_LENGTH, progress: bool = True, force: bool = True,
               val_every: int = 3, recovery_rate: float = 0.0, hand_start: str = "grasp") -> dict:
    t0, frames, successes, recoveries = time.time(), 0, 0, 0
    with DemoWriter(path, height, width, force=force) as w:
        for i in tqdm(range(episodes), desc="synth", unit="ep", disable=not progress):
            s = episode_seed(seed, i)
            ep = synthesize_episode(height, width, s, length, recovery_rate, hand_start)
            w.add_episode(f"ep{i:04d}", ep["frames"], ep["joints"], ep["gripper"], rate_hz=RATE_HZ,
                          source="synthetic", robot="pbdcae-synth (Nextage-Open-like, 2x6 DoF)",
                          split="val" if i % val_every == val_every - 1 else "train", seed=s, script_length=length,
                          fold_success=bool(ep["towel"]["success"]),
                          fold_error_m=float(ep["towel"]["fold_error_m"]),
                          recovery_rate=float(recovery_rate), recovery=bool(ep["recovery"]), hand_start=hand_start)
            frames += len(ep["frames"])
            successes += bool(ep["towel"]["success"])
            recoveries += bool(ep["recovery"])
    return {"episodes": episodes, "frames": frames, "seconds": time.time() - t0, "fold_success": successes,
            "recoveries": recoveries}
