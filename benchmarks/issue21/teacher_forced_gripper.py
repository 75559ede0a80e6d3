"""Diagnostic (the vision policy study): an oracle LSTM's teacher-forced prediction of the next gripper
command around the last closing (the grasp) (val episodes of many_rec.h5; truth: 0 before, 1 from the closing).

    cd DIR_WITH_many_rec.h5 && python teacher_forced_gripper.py LSTM_RUN
"""
import sys, numpy as np, torch
from pbdcae_gen.artefacts import open_lstm_run
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.synth.oracle import episode_features
torch.set_num_threads(1)
run = open_lstm_run(sys.argv[1])
with DemoFile("many_rec.h5") as d:
    names = d.names("val")[:40]
    rows = []
    for n in names:
        j, g = np.asarray(d.joints[n]), np.asarray(d.gripper[n]).reshape(-1, 1)
        f = episode_features(d.attrs(n)["seed"], j, g)
        x = np.concatenate([f, j, g], 1).astype(np.float32)
        z = torch.from_numpy(run.norm.encode(x))[None]
        with torch.no_grad():
            y, _ = run.model.sequence(z)
        p = run.norm.decode(y[0].numpy())[:, -1]       # prediction of g[t+1]
        gb = g[:, 0] >= 0.5
        ch = np.flatnonzero(gb[1:] & ~gb[:-1]) + 1
        if len(ch) == 0: continue
        c = ch[-1]            # the successful close
        rows.append([p[c - 1 - k] for k in (5, 3, 2, 1, 0)] + [p[c], p[c + 2]])
r = np.array(rows)
print("teacher-forced prediction of g at steps close-5, -3, -2, -1, close (=1), +1, +3 (mean over", len(r), "val eps):")
print(np.round(r.mean(0), 3), " min at close:", np.round(r[:, 4].min(), 3), " frac >=0.5 at close:", np.mean(r[:, 4] >= 0.5))
