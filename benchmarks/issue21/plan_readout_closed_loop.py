"""Diagnostic (the vision policy study): the plan read-out a --plan-head policy sees in its own closed
loop.  Each of N rollout scenes is run for 12 steps; after 1, 5 and 12 steps the LSTM's input
features (the held read-out, golden.lstm.FeatureHold) are decoded as joints, and the grasp part's
tip (synth/kinematics.py, the arm nearer the corner) is compared with the corner the demonstrator
grasps (its hidden state: a diagnostic, not a recipe).  The grasp catches within 3.5 cm
(synth/towel.py GRASP_RADIUS).

    python benchmarks/issue21/plan_readout_closed_loop.py POLICY ROLLOUT_SEED N OUT.json [BACKEND]

POLICY: a `train lstm` run, a policy pack or folder, or a float pack (BACKEND torch); BACKEND
default cpu.
"""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.artefacts import LSTM_RUN, identify
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth import kinematics
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.synth.script import grasp_corner_index
from pbdcae_gen.synth.towel import GRASP_RADIUS

torch.set_num_threads(1)
run, seed, n, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
backend = sys.argv[5] if len(sys.argv) > 5 else "cpu"
t0 = time.time()
pol = Policy.from_run(run, backend) if identify(run) == LSTM_RUN else Policy.from_project(run, backend)
AT = (1, 5, 12)
errs = []
for i in range(n):
    demo = Demonstrator(142, 142, rollout_seed(seed, i))
    corner = demo.towel.corners()[grasp_corner_index(demo.towel.corners())]
    row = []
    for t, _ in enumerate(drive(pol, demo, max(AT))):
        if t in AT:
            est = pol.last_input[:24].astype(np.float64)
            row.append(100 * min(float(np.linalg.norm(kinematics.both_arms(est[:12])[s]["tip"][:2] - corner))
                                 for s in "rl"))
    errs.append(row)
e = np.array(errs)
summary = {"run": run, "backend": backend, "rollout_seed": seed, "scenes": n, "feature_hold": int(pol.loop.lstm.hold.k),
           "after_steps": list(AT), "mean_cm": e.mean(0).round(3).tolist(), "median_cm": np.median(e, 0).round(3).tolist(),
           "within_grasp_radius": (e < 100 * GRASP_RADIUS).mean(0).round(3).tolist(), "wall_s": round(time.time() - t0, 1)}
json.dump(summary, open(out, "w"), indent=1)
print(json.dumps(summary))
