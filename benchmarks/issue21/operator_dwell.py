"""Diagnostic (the vision policy study): the operator's approach to the grasp in the recorded
demonstrations (val episodes of many_rec.h5): median fingertip-to-corner distance in the table
plane, largest joint step and fingertip height, from 20 steps before the closing to 2 after.

    cd DIR_WITH_many_rec.h5 && python operator_dwell.py
"""
import numpy as np
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.synth.oracle import episode_features
from pbdcae_gen.synth.kinematics import both_arms
with DemoFile("many_rec.h5") as d:
    names = d.names("val")[:40]
    D, V = [], []
    for n in names:
        j, g = np.asarray(d.joints[n]), np.asarray(d.gripper[n]).reshape(-1)
        f = episode_features(d.attrs(n)["seed"], j, g.reshape(-1,1))
        gb = g >= 0.5
        ch = np.flatnonzero(gb[1:] & ~gb[:-1]) + 1
        if len(ch) == 0:
            print(n, "no close; g range", g.min(), g.max(), len(g)); continue
        c = ch[-1]
        ks = range(-20, 3)
        tips = np.array([both_arms(j[c + k])["r"]["tip"] for k in ks])
        D.append(np.linalg.norm(tips[:, :2] - f[c - 1, :2], axis=1) * 100)
        V.append(np.array([np.abs(j[c + k] - j[c + k - 1]).max() for k in ks]))
        V[-1] = np.c_[V[-1], tips[:, 2] * 100]
    D, V = np.array(D), np.array(V)
    print("steps rel. close:", list(range(-20, 3)))
    print("tip-corner xy dist cm (median):", np.round(np.median(D, 0), 1))
    print("max joint step deg (median):", np.round(np.median(V[:, :, 0], 0), 2))
    print("tip z cm (median):", np.round(np.median(V[:, :, 1], 0), 1))
