"""Diagnostic (the vision policy study): does the PB encoder's corner read-back hold over the approach,
and with as few scenes as the LSTM is fit on?  Ridge fits from an encoder's 64 features to the
grasped corner (the demonstrator's hidden state: a diagnostic, not a recipe), on 4/5 of a
demonstration file's episodes (frame 0 only, or every frame before the first closing, while the
corner lies still), evaluated on the other 1/5 at fractions of the approach; and the decoded
corner's frame-to-frame jitter over frames 0-19.

    python benchmarks/issue21/temporal_readback.py ENCODER_RUN DATA.h5 OUT.json
"""
import json, sys, time
import numpy as np, torch
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.motion.features import extract
from pbdcae_gen.synth.oracle import dataset_features
from pbdcae_gen.vision.checkpoint import load_checkpoint

torch.set_num_threads(1)
enc, data, out = sys.argv[1:4]
t0 = time.time()
model, _ = load_checkpoint(enc)
F = extract(model, data, progress=False)
with DemoFile(data) as d:
    O = dataset_features(d)
    names = sorted(d.names())
    grip = {n: np.asarray(d.gripper[n]).reshape(-1) for n in names}
np.random.default_rng(0).shuffle(names)
tr, va = names[:len(names) * 4 // 5], names[len(names) * 4 // 5:]


def ridge(X, Y, alpha):
    mu, sd = X.mean(0), X.std(0) + 1e-6
    Xn = (X - mu) / sd
    W = np.linalg.solve(Xn.T @ Xn + alpha * np.eye(X.shape[1]), Xn.T @ (Y - Y.mean(0)))
    return lambda Z: ((Z - mu) / sd) @ W + Y.mean(0)


def approach(n):                      # steps before the first closing: the corner lies still
    c = np.flatnonzero(grip[n] >= 0.5)
    return int(c[0]) if len(c) else len(grip[n])


def err_cm(f, n, t):
    return 100 * float(np.linalg.norm(f(F[n][t]) - O[n][t, :2]))


frame0 = ridge(np.stack([F[n][0] for n in tr]), np.stack([O[n][0, :2] for n in tr]), 10.0)
allpre = ridge(np.concatenate([F[n][:approach(n)] for n in tr]), np.concatenate([O[n][:approach(n), :2] for n in tr]), 10.0)
rows = []
for frac in (0.0, 0.25, 0.5, 0.75, 0.9, 1.0):
    ts = {n: min(int(frac * approach(n)), approach(n) - 1) for n in va}
    rows.append({"fraction_of_approach": frac,
                 "frame0_probe_cm": round(float(np.mean([err_cm(frame0, n, ts[n]) for n in va])), 3),
                 "approach_probe_cm": round(float(np.mean([err_cm(allpre, n, ts[n]) for n in va])), 3)})
    print(rows[-1], flush=True)
jitter = 100 * float(np.mean([np.std(allpre(F[n][:20]), 0).mean() for n in va]))
summary = {"encoder": enc, "data": data, "train_scenes": len(tr), "val_scenes": len(va), "alpha": 10.0,
           "rows": rows, "jitter_cm_per_axis_frames_0_19": round(jitter, 3), "wall_s": round(time.time() - t0, 1)}
json.dump(summary, open(out, "w"), indent=1)
print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))
