"""Diagnostic (the vision policy study): what limits the open-loop figure of a plan-conditioned pack.
The paper's multi-step test (eval lstm) feeds the LSTM its own predictions from x_1 for the whole
episode.  A plan-teacher LSTM's feature input is the episode's plan (the joints at the held grasp
and at the release, vision/motion_head.episode_plan); the pack reads it out of frame 0.  This runs
the same test (motion/evaluate.open_loop, the golden runtime) with three inputs:

    readout      the pack's read-out of frame 0 (eval lstm PACK's figure)
    exact plan   each validation episode's recorded plan: no read-out can do better
    mean plan    the training episodes' mean plan: the LSTM blind to the scene

and, without the LSTM, the mean recorded trajectory of the K training episodes whose plans are
nearest (z-scored) to each validation episode's recorded plan or to the pack's read-out of it:
a hedging predictor that knows the scene as the plan does.  If "exact plan" is not below the
goal while the nearest-plan mean is, the read-out (the features) is not what limits the figure;
the motion model's open-loop timing is (one sharp trajectory with its own timing, where the
test rewards the average over the operator's timings).  From frames, joints and gripper only.

    python benchmarks/issue21/open_loop_exact_plan.py PACK DATA [OUT.json]
"""
K = (5, 10, 20)
import json
import sys

import numpy as np

from golden.lstm import LstmRuntime, load_arrays
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.motion.evaluate import baselines, open_loop, pack_open_loop
from pbdcae_gen.motion.train import joint_rmse
from pbdcae_gen.vision.motion_head import episode_plan


def main(pack: str, data: str, out: str = "") -> dict:
    rt = LstmRuntime(load_arrays(f"{pack}/host/lstm.npz"), f"{pack}: host/lstm.npz")
    nf = int(rt.info["features"])
    names, val, preds, _, _ = pack_open_loop(pack, data, progress=False)
    readout = {n: p[0, :nf].astype(np.float64) for n, p in zip(names, preds)}
    res = {"readout": {"joint_rmse_deg": round(joint_rmse(preds, val, nf), 4), "episodes": len(val)}}
    with DemoFile(data) as demos:
        plans = {n: episode_plan(demos.joints[n], demos.gripper[n]) for n in demos.names()}
        train = [p for n, p in plans.items() if p is not None and n in set(demos.names("train"))]
        exact = {n: plans[n] for n in demos.names("val") if plans[n] is not None}
        mean = np.mean(train, axis=0)
        for key, first in (("exact plan", exact), ("mean plan", {n: mean for n in exact})):
            _, v, p = open_loop(rt, demos, first)
            res[key] = {"joint_rmse_deg": round(joint_rmse(p, v, nf), 4), "episodes": len(v)}
        tnames = [n for n in demos.names("train") if plans[n] is not None]
        tp = np.array([plans[n] for n in tnames])
        mu, sd = tp.mean(0), tp.std(0) + 1e-6
        tj = [np.asarray(demos.joints[n], np.float64) for n in tnames]
        for src, given in (("exact plan", exact), ("readout", readout)):
            for k in K:
                sq, cnt = 0.0, 0
                for n in exact:
                    d = np.linalg.norm((tp - mu) / sd - (given[n] - mu) / sd, axis=1)
                    rec = np.asarray(demos.joints[n], np.float64)
                    T = len(rec)
                    near = [np.concatenate([tj[i][:T], np.repeat(tj[i][-1:], max(0, T - len(tj[i])), 0)])
                            for i in np.argsort(d)[:k]]
                    err = np.mean(near, axis=0)[1:] - rec[1:]
                    sq, cnt = sq + float(np.sum(err ** 2)), cnt + err.size
                res[f"nearest-plan mean trajectory, {src}, K={k}"] = {
                    "joint_rmse_deg": round(float(np.sqrt(sq / cnt)), 4), "episodes": len(exact)}
    res["baselines_joint_rmse_deg"] = baselines(data)
    rec = {"pack": pack, "data": data, "split": "val", "metric": "eval lstm's multi-step joint RMSE (deg)",
           "results": res}
    for k, r in res.items():
        if "joint_rmse_deg" in r:
            print(f"{k:>11}: {r['joint_rmse_deg']:.3f} deg over {r['episodes']} validation episodes")
    b = res["baselines_joint_rmse_deg"]
    print(f"baselines: mean trajectory {b['mean_trajectory']:.3f}, floor estimate {b.get('scene_floor_estimate')}")
    if out:
        with open(out, "w") as f:
            json.dump(rec, f, indent=2)
    return rec


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.strip().splitlines()[-1].strip())
    main(*sys.argv[1:])
