"""Diagnostic (the vision policy study): the oracle LSTM's arm with a separate gripper decision.
A feed-forward classifier on the current state -- oracle features, joints, joint change since the
last step, gripper -- predicts the gripper state with closings moved K_CLOSE steps and openings
K_OPEN steps earlier (BCE); in the closed loop the gripper command is its decision (p >= 0.5), the
joints are the LSTM's.  Not a product recipe: it tests whether a state-based close decision fixes
the oracle's grasp timing.  DAgger rounds: 50 rollouts on other scenes, every visited state
labelled with the scripted operator's gripper decision, the classifier fine-tuned on all of them.
Per evaluated episode it records the classifier's largest p and the fingertip's lowest height
while within 3.5 cm (the grasp radius) of the corner in the table plane.

    cd DIR_WITH_many_rec.h5 && python close_classifier.py ORACLE_LSTM_RUN K_CLOSE K_OPEN OUT.json ROUNDS
"""
import json
import sys
import time

import numpy as np
import torch
from torch import nn

from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import drive, rollout_seed
from pbdcae_gen.synth.expert import ScriptedExpert
from pbdcae_gen.synth.kinematics import both_arms
from pbdcae_gen.synth.oracle import dataset_features
from pbdcae_gen.synth.scene import Demonstrator

torch.set_num_threads(1)
run, k_close, k_open, out, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
t0 = time.time()

def led(g, kc, ko):
    b = (g >= 0.5).astype(np.float32)
    y = b.copy()
    for t in np.flatnonzero(b[1:] > b[:-1]) + 1:
        y[max(0, t - kc):t] = 1
    for t in np.flatnonzero(b[1:] < b[:-1]) + 1:
        y[max(0, t - ko):t] = 0
    return y

def inputs(f, j, g):
    dj = np.diff(j, axis=0, prepend=j[:1])
    return np.concatenate([f, j, dj, g.reshape(-1, 1)], 1).astype(np.float32)

X, Y = {}, {}
with DemoFile("many_rec.h5") as d:
    feats = dataset_features(d)
    for split in ("train", "val"):
        xs, ys = [], []
        for n in d.names(split):
            j, g = np.asarray(d.joints[n], np.float32), np.asarray(d.gripper[n], np.float32).reshape(-1)
            x = inputs(feats[n], j, (g >= 0.5).astype(np.float32))
            y = led(g, k_close, k_open)
            xs.append(x[:-1]); ys.append(y[1:])      # state at t -> decision for the command at t+1
        X[split], Y[split] = np.concatenate(xs), np.concatenate(ys)
mu, sd = X["train"].mean(0), X["train"].std(0) + 1e-3
torch.manual_seed(0)
net = nn.Sequential(nn.Linear(X["train"].shape[1], 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 1))
opt = torch.optim.Adam(net.parameters(), 1e-3)
xt, yt = torch.from_numpy((X["train"] - mu) / sd), torch.from_numpy(Y["train"])
xv, yv = torch.from_numpy((X["val"] - mu) / sd), torch.from_numpy(Y["val"])
lossf = nn.BCEWithLogitsLoss()
def fit(epochs):
  for ep in range(epochs):
    perm = torch.randperm(len(xt))
    for i in range(0, len(xt), 2048):
        b = perm[i:i + 2048]
        loss = lossf(net(xt[b])[:, 0], yt[b])
        opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        pv = net(xv)[:, 0] >= 0
    print(f"epoch {ep}: train bce {loss.item():.4f}, val accuracy {(pv == (yv >= 0.5)).float().mean():.4f}", flush=True)
fit(8)

class Wrapped:
    backend = "oracle"
    def __init__(self, pol): self.pol, self.prev = pol, None
    def bind_scene(self, demo): self.pol.bind_scene(demo)
    def reset(self): self.pol.reset(); self.prev = None
    def step(self, frame, joints, gripper):
        cmd, _ = self.pol.step(frame, joints, gripper)
        x = self.pol.last_input
        f, j = x[:7], np.asarray(joints, np.float32)
        dj = np.zeros_like(j) if self.prev is None else j - self.prev
        self.prev = j.copy()
        z = (np.concatenate([f, j, dj, [1.0 if gripper >= 0.5 else 0.0]]).astype(np.float32) - mu) / sd
        self.last_z = z
        with torch.no_grad():
            p = torch.sigmoid(net(torch.from_numpy(z)[None]))[0, 0].item()
        self.pmax = max(getattr(self, "pmax", 0.0), p)
        return cmd, 1.0 if p >= 0.5 else 0.0

pol = Wrapped(Policy.from_run(run, "oracle"))

def episodes(seed, n, label):
    res, vx, vy = [], [], []
    for i in range(n):
        demo = Demonstrator(142, 142, rollout_seed(seed, i))
        expert = ScriptedExpert(demo.seed) if label else None
        pol.pmax, low = 0.0, [99.0]
        def hook(demo, cmd, grip):
            if expert is not None:
                _, lg = expert.label(demo.joints, demo.gripper, demo.towel)
                vx.append(pol.last_z.copy()); vy.append(1.0 if lg >= 0.5 else 0.0)
            return cmd, grip
        for _ in drive(pol, demo, 480, hook):
            tip, corner = both_arms(demo.joints)["r"]["tip"], pol.pol.last_input
            if corner is not None and np.linalg.norm(tip[:2] - corner[:2]) < 0.035:
                low.append(float(tip[2]) * 100)
        s = demo.towel.state()
        res.append({"episode": i, "success": bool(s["success"]), "folded": bool(s["phi_deg"] >= 179.9),
                    "p_max": round(pol.pmax, 3), "min_tip_z_cm_near_corner": round(min(low), 2)})
    return res, vx, vy

summary = {"policy": run, "k_close": k_close, "k_open": k_open, "rounds": []}
for r in range(rounds + 1):
    res, _, _ = episodes(0, 50, False)
    fails = [x for x in res if not x["success"]]
    row = {"round": r, "successes": sum(x["success"] for x in res), "folded": sum(x["folded"] for x in res),
           "failures_p_max_median": float(np.median([x["p_max"] for x in fails])) if fails else None,
           "failures_min_tip_z_cm_near_corner_median":
               float(np.median([x["min_tip_z_cm_near_corner"] for x in fails])) if fails else None,
           "wall_s": round(time.time() - t0, 1)}
    summary["rounds"].append(row); print(row, flush=True)
    json.dump(summary, open(out, "w"), indent=1)
    if r == rounds:
        break
    _, vx, vy = episodes(1000 + r, 50, True)
    xt = torch.cat([xt, torch.from_numpy(np.array(vx))]); yt = torch.cat([yt, torch.tensor(vy)])
    print(f"round {r + 1}: {len(vx)} visited states, {int(sum(vy))} labelled closed", flush=True)
    net.train(); fit(3); net.eval()
