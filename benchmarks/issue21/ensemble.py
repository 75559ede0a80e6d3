"""Diagnostic (the vision policy study): an ensemble of LSTM policies on one encoder backend.  Every
step each member sees the same frame, joints and gripper and keeps its own LSTM state; the
executed command is the members' mean (joints and gripper).  Why: the shipped recipe folds 24-44
of 50 by training seed alone, so the closed loop of one LSTM is brittle; averaging members of
different seeds cancels part of what each seed gets wrong.  Not a recipe yet.

    python benchmarks/issue21/ensemble.py OUT.json BACKEND RUN [RUN ...]      (PBDCAE_ROLL_SEED: scene seed, 0)
"""
import json, os, sys, time
import numpy as np, torch
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth.scene import Demonstrator

torch.set_num_threads(1)


class Ensemble:
    def __init__(self, members):
        self.members = members
        self.backend = members[0].backend

    def bind_scene(self, demo):
        for m in self.members:
            if hasattr(m, "bind_scene"):
                m.bind_scene(demo)

    def reset(self):
        for m in self.members:
            m.reset()

    def step(self, frame, joints, gripper):
        outs = [m.step(frame, joints, gripper) for m in self.members]
        return np.mean([j for j, _ in outs], axis=0), float(np.mean([g for _, g in outs]))


def main():
    out, backend, runs = sys.argv[1], sys.argv[2], sys.argv[3:]
    seed = int(os.environ.get("PBDCAE_ROLL_SEED", "0"))
    t0 = time.time()
    pol = Ensemble([Policy.from_run(r, backend) for r in runs])
    res = []
    for i in range(50):
        demo = Demonstrator(142, 142, rollout_seed(seed, i))
        for _ in drive(pol, demo, 480):
            pass
        s = demo.towel.state()
        res.append({"episode": i, "success": bool(s["success"]), "folded": bool(s["phi_deg"] >= 179.9)})
    summary = {"members": runs, "backend": backend, "combine": "mean of joints and gripper", "episodes": 50,
               "steps": 480, "seed": seed, "successes": sum(r["success"] for r in res),
               "folded": sum(r["folded"] for r in res), "wall_s": round(time.time() - t0, 1), "results": res}
    with open(out, "w") as f:
        json.dump(summary, f, indent=1)
    print(summary["successes"], "/ 50, folded", summary["folded"], "in", summary["wall_s"], "s")


if __name__ == "__main__":
    main()
