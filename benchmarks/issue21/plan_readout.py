"""Diagnostic (the vision policy study): how precisely does a linear read-out of an encoder's features
give the episode's plan (train lstm --plan-head: the joints at the grasp that held and at its
release)?  The read-out is motion/plan_head.plan_projection, fit on a demonstration file's training
episodes with the features held over K frames (golden.lstm.FeatureHold); scored on its validation
episodes as the distance (cm, in the table plane) between the tips that the read-out's joints and
the recorded joints put the moving arm's gripper at (synth/kinematics.py).

    python benchmarks/issue21/plan_readout.py ENCODER_RUN DATA.h5 OUT.json
"""
import json, sys, time
import numpy as np, torch
from golden.lstm import hold_rows
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.motion.features import extract
from pbdcae_gen.motion.plan_head import plan_projection
from pbdcae_gen.vision.motion_head import episode_plan
from pbdcae_gen.synth import kinematics
from pbdcae_gen.vision.checkpoint import load_checkpoint

torch.set_num_threads(1)
enc, data, out = sys.argv[1:4]
t0 = time.time()
model, _ = load_checkpoint(enc)
F = extract(model, data, progress=False)


def tip_cm(q_a, q_b, side):
    return 100 * float(np.linalg.norm(kinematics.both_arms(q_a)[side]["tip"][:2] - kinematics.both_arms(q_b)[side]["tip"][:2]))


rows = []
with DemoFile(data) as d:
    tr, va = d.names("train"), d.names("val")
    for hold in (1, 5, 10, 20):
        for ridge in (0.02, 0.1, 0.5):
            p = plan_projection(F, d, tr, hold, ridge)
            w, b = p["weight"], p["bias"]
            grasp, release = [], []
            for n in va:
                y = episode_plan(d.joints[n], d.gripper[n])
                if y is None:
                    continue
                est = hold_rows(F[n] @ w.T + b, hold)[-1]
                home = kinematics.both_arms(np.asarray(d.joints[n][0], np.float64))
                side = max("rl", key=lambda s: np.linalg.norm(kinematics.both_arms(y[:12])[s]["tip"] - home[s]["tip"]))
                grasp.append(tip_cm(est[:12], y[:12], side))
                release.append(tip_cm(est[12:], y[12:], side))
            rows.append({"hold_frames": hold, "ridge": ridge, "grasp_cm": round(float(np.mean(grasp)), 3),
                         "release_cm": round(float(np.mean(release)), 3), "val_episodes": len(grasp)})
            print(rows[-1], flush=True)
summary = {"encoder": enc, "data": data, "train_episodes": len(tr), "rows": rows, "wall_s": round(time.time() - t0, 1)}
json.dump(summary, open(out, "w"), indent=1)
