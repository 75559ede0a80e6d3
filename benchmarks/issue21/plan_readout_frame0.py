"""Diagnostic (the vision policy study): how well does each layer of a PB encoder give the episode's plan
from the first frame alone (the frame a --feature-hold 1 read-out sees)?  Ridge read-outs of the
grasp joints (vision.motion_head.episode_plan) from frame 0's 64 features (fc2), FC1's bits and the
last pool's bits (dual form), fit on the first frame of every training episode of FIT files and
scored on every episode of TEST (tip distance in the table plane, synth/kinematics.py; the share
within the 3.5 cm grasp radius of synth/towel.py).  Frames, joints and gripper only.

    python benchmarks/issue21/plan_readout_frame0.py ENCODER_RUN TEST.h5 OUT.json FIT.h5 [FIT.h5 ...]
"""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.runtime.cpu_encoder import CpuEncoder
from pbdcae_gen.synth import kinematics
from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.vision.export import model_to_bundle
from pbdcae_gen.vision.motion_head import episode_plan

torch.set_num_threads(1)
enc_run, test, out, fits = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
t0 = time.time()
model, _ = load_checkpoint(enc_run)
bundle = model_to_bundle(model)
enc = CpuEncoder(bundle, threads=1)
pool = [lay.name for lay in bundle.layers if lay.name.startswith("pool")][-1]
fc1, fc2 = bundle.layers[-2].name, bundle.layers[-1].name


def first_frames(path, splits):
    rows = {"pool": [], "fc1": [], "fc2": [], "plan": [], "home": []}
    with DemoFile(path) as d:
        for n in [n for s in splits for n in d.names(s)]:
            plan = episode_plan(d.joints[n], d.gripper[n])
            if plan is None:
                continue
            r = enc.run_layers(d.frames(n, slice(0, 1))[0])
            for k, layer in (("pool", pool), ("fc1", fc1)):
                rows[k].append(np.asarray(r[layer]).reshape(-1) > 0)
            rows["fc2"].append(np.asarray(r[fc2], np.float64).reshape(-1))
            rows["plan"].append(plan)
            rows["home"].append(np.asarray(d.joints[n][0], np.float64))
    return {k: np.array(v) for k, v in rows.items()}


fit = [first_frames(f, ["train"]) for f in fits]
fit = {k: np.concatenate([f[k] for f in fit]) for k in fit[0]}
te = first_frames(test, ["train", "val"])


def tip(q, side):
    return kinematics.both_arms(np.asarray(q, np.float64))[side]["tip"][:2]


def score(pred):
    err = []
    for p, y, h in zip(pred, te["plan"], te["home"]):
        home = kinematics.both_arms(h)
        side = max("rl", key=lambda s: np.linalg.norm(kinematics.both_arms(y[:12])[s]["tip"] - home[s]["tip"]))
        err.append(100 * np.linalg.norm(tip(p[:12], side) - tip(y[:12], side)))
    err = np.array(err)
    return {"grasp_cm": round(float(err.mean()), 3), "within_3_5cm": round(float((err < 3.5).mean()), 3)}


y, ym = fit["plan"], fit["plan"].mean(0)
rows = [{"input": "mean plan", **score(np.broadcast_to(ym, te["plan"].shape))}]
for key, lams in (("fc2", (1, 10, 100)), ("fc1", (10, 100, 1000)), ("pool", (300, 1000, 3000))):
    x, xt = fit[key].astype(np.float64), te[key].astype(np.float64)
    mu, sd = x.mean(0), x.std(0)
    keep = sd > 1e-9
    x, xt = (x[:, keep] - mu[keep]) / sd[keep], (xt[:, keep] - mu[keep]) / sd[keep]
    k, kt = x @ x.T, xt @ x.T      # dual ridge (the same fit as the primal one; the pool has ~10k inputs)
    for lam in lams:
        a = np.linalg.solve(k + lam * np.eye(len(k)), y - ym)
        rows.append({"input": key, "inputs": int(keep.sum()), "ridge": lam, **score(kt @ a + ym)})
        print(rows[-1], flush=True)
json.dump({"encoder": enc_run, "fit": fits, "fit_episodes": len(y), "test": test, "test_episodes": len(te["plan"]),
           "rows": rows, "wall_s": round(time.time() - t0, 1)}, open(out, "w"), indent=1)
