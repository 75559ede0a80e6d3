"""Diagnostic (the vision policy study): the ceiling of a --plan-head policy's read-out.  The closed loop of
`rollout` (50 new scenes), but the LSTM is given the scene's own plan in place of the read-out it would
decode from frame 0: the joints at the grasp that held and at its release of the scripted operator's
demonstration of that scene (synth/script.scripted_plan, vision.motion_head.episode_plan).  The operator's
plan is its hidden state: a diagnostic, not a recipe.  A success rate here far above the policy's own
says the read-out limits it; one near it says the motion model does.  Each scene also records where
the policy first closed the gripper: the fingertip's distance from the folded corner in the table plane
and its height (cm); the operator closes at 0 and 0.8 cm.  The plan is given in the LSTM's own plan
space (24 features: the joints; 6: the fingertip at the grasp and at the release).

    python benchmarks/issue21/plan_given_rollout.py LSTM_RUN ROLLOUT_SEED N STEPS OUT.json
"""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.synth.script import grasp_corner_index, scripted_plan
from pbdcae_gen.vision.motion_head import episode_plan

torch.set_num_threads(1)
run, seed, n, steps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
t0 = time.time()
pol = Policy.from_run(run, "cpu")
lstm = pol.loop.lstm
space = {24: "joints", 6: "task"}.get(int(lstm.info["features"]))
if space is None:
    raise SystemExit(f"{run}: not a --plan-head policy (its LSTM sees {lstm.info['features']} features, not the "
                     f"24 joints or 6 fingertip coordinates of a plan)")
results = []
for i in range(n):
    s = rollout_seed(seed, i)
    planner = Demonstrator(142, 142, s)
    joints, grip = scripted_plan(planner, np.random.default_rng([s, 0x5C21]))[:2]
    plan = episode_plan(joints, grip, space).astype(np.float32)
    lstm.project = lambda f, plan=plan: plan            # the read-out replaced by the operator's plan
    demo = Demonstrator(142, 142, s)
    corner = demo.towel.corners()[grasp_corner_index(demo.towel.corners())]
    close, was = None, 0.0
    for _ in drive(pol, demo, steps):
        if close is None and demo.gripper >= 0.5 > was:
            tip = demo.tip()
            close = {"close_xy_cm": round(float(np.hypot(*(tip[:2] - corner))) * 100, 2),
                     "close_z_cm": round(float(tip[2]) * 100, 2)}
        was = demo.gripper
    st = demo.towel.state()
    results.append({"episode": i, "success": bool(st["success"]), "folded": bool(st["phi_deg"] >= 179.9),
                    **(close or {"close_xy_cm": None, "close_z_cm": None})})
xy = [r["close_xy_cm"] for r in results if r["close_xy_cm"] is not None]
summary = {"run": run, "plan_space": space, "rollout_seed": seed, "scenes": n, "steps": steps,
           "closed": len(xy), "close_xy_cm_median": round(float(np.median(xy)), 2) if xy else None,
           "successes": sum(r["success"] for r in results), "folded": sum(r["folded"] for r in results),
           "success_rate": sum(r["success"] for r in results) / n, "wall_s": round(time.time() - t0, 1),
           "results": results}
json.dump(summary, open(out, "w"), indent=1)
print(json.dumps({k: v for k, v in summary.items() if k != "results"}))
