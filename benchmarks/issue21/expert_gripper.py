"""Diagnostic (the vision policy study): the oracle LSTM's joints with the scripted operator's gripper
decision at every visited state (synth/expert.py ScriptedExpert.label): how far a perfect close
and release decision takes this LSTM's arm.  Uses the demonstrator's hidden state; not a recipe."""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.synth.expert import ScriptedExpert
torch.set_num_threads(1)
run, out = sys.argv[1], sys.argv[2]
t0 = time.time()
pol = Policy.from_run(run, "oracle")
res = []
for i in range(50):
    demo = Demonstrator(142, 142, rollout_seed(0, i))
    expert = ScriptedExpert(demo.seed)
    def hook(demo, cmd, grip):
        _, g = expert.label(demo.joints, demo.gripper, demo.towel)
        return cmd, g
    for _ in drive(pol, demo, 480, hook):
        pass
    s = demo.towel.state()
    res.append({"episode": i, "success": bool(s["success"]), "folded": bool(s["phi_deg"] >= 179.9)})
summary = {"policy": run, "gripper": "scripted operator's label", "episodes": 50, "steps": 480, "seed": 0,
           "successes": sum(r["success"] for r in res), "folded": sum(r["folded"] for r in res),
           "wall_s": round(time.time() - t0, 1), "results": res}
json.dump(summary, open(out, "w"), indent=1)
print(summary["successes"], "/ 50, folded", summary["folded"])
