"""Diagnostic (issue 21, session 7): the ceiling of a --plan-head policy's read-out.  The closed loop of
`rollout` (50 new scenes), but the LSTM is given the scene's own plan in place of the read-out it would
decode from frame 0: the joints at the grasp that held and at its release of the scripted operator's
demonstration of that scene (synth/script.scripted_plan, vision.motion_head.episode_plan).  The operator's
plan is its hidden state: a diagnostic, not a recipe.  A success rate here far above the policy's own
says the read-out limits it; one near it says the motion model does.

    python benchmarks/issue21/plan_given_rollout.py LSTM_RUN ROLLOUT_SEED N STEPS OUT.json
"""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.synth.script import scripted_plan
from pbdcae_gen.vision.motion_head import episode_plan

torch.set_num_threads(1)
run, seed, n, steps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
t0 = time.time()
pol = Policy.from_run(run, "cpu")
lstm = pol.loop.lstm
if int(lstm.info["features"]) != 24:
    raise SystemExit(f"{run}: not a --plan-head policy (its LSTM sees {lstm.info['features']} features, not the 24 of a plan)")
results = []
for i in range(n):
    s = rollout_seed(seed, i)
    planner = Demonstrator(142, 142, s)
    joints, grip = scripted_plan(planner, np.random.default_rng([s, 0x5C21]))[:2]
    plan = episode_plan(joints, grip).astype(np.float32)
    lstm.project = lambda f, plan=plan: plan            # the read-out replaced by the operator's plan
    demo = Demonstrator(142, 142, s)
    for _ in drive(pol, demo, steps):
        pass
    st = demo.towel.state()
    results.append({"episode": i, "success": bool(st["success"]), "folded": bool(st["phi_deg"] >= 179.9)})
summary = {"run": run, "rollout_seed": seed, "scenes": n, "steps": steps,
           "successes": sum(r["success"] for r in results), "folded": sum(r["folded"] for r in results),
           "success_rate": sum(r["success"] for r in results) / n, "wall_s": round(time.time() - t0, 1),
           "results": results}
json.dump(summary, open(out, "w"), indent=1)
print(json.dumps({k: v for k, v in summary.items() if k != "results"}))
