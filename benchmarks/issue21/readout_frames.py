"""Diagnostic (the vision policy study): how much a plan read-out moves from one of an episode's first
frames to the next, against its error.  The towel does not move before the grasp, so frame-to-frame
changes of the read-out are the encoder's answer to the sensor noise and the arms' first motion;
their mean over the first K frames (what `--feature-hold K` feeds the LSTM) is what averaging can win.

    python benchmarks/issue21/readout_frames.py POLICY DATA [K]

POLICY: a --plan-head policy pack (its bundle and its read-out, host/lstm.npz); DATA: recordings.
Prints, for the training and validation episodes, per plan joint of the gripper's arm, the RMS error
of frame t's read-out (t < K), of the mean of the first k read-outs, and the spread (RMS over episodes
of the std over the first 4 frames).  Degrees, against the recorded plan (vision.motion_head.episode_plan).
"""
import os
import sys

import numpy as np

from golden.lstm import load_arrays
from pbdcae_gen.artefacts import open_encoder
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.motion.features import extract_bundle
from pbdcae_gen.robot import JOINT_NAMES
from pbdcae_gen.vision.motion_head import episode_plan

policy, data = sys.argv[1:3]
K = int(sys.argv[3]) if len(sys.argv) > 3 else 8
bundle, _ = open_encoder(policy)
arr = load_arrays(os.path.join(policy, "host", "lstm.npz"))
w, b = arr["feature_proj_w"].astype(np.float64), arr["feature_proj_b"].astype(np.float64)
feats = extract_bundle(bundle, data, progress=False, first=K)
print(f"{policy} on {data}, first {K} frames (degrees RMS against the recorded plan)")
with DemoFile(data) as demos:
    for split in ("train", "val"):
        pred, want = [], []
        for n in demos.names(split):
            plan = episode_plan(demos.joints[n], demos.gripper[n])
            if plan is not None and len(feats[n]) >= K:
                pred.append(feats[n][:K].astype(np.float64) @ w.T + b)
                want.append(plan)
        pred, want = np.array(pred), np.array(want)
        print(f"{split}: {len(pred)} episodes")
        for part, j0 in (("grasp", 0), ("release", len(JOINT_NAMES))):
            for j in range(j0, j0 + len(JOINT_NAMES) // 2):          # the gripper's arm: robot.JOINT_NAMES leads with it
                per = np.sqrt(np.mean((pred[:, :, j] - want[:, None, j]) ** 2, axis=0))
                means = [np.sqrt(np.mean((pred[:, :k, j].mean(1) - want[:, j]) ** 2)) for k in (1, 2, 4, K)]
                spread = np.sqrt(np.mean(pred[:, :4, j].std(1) ** 2))
                print(f"  {part:7s} {JOINT_NAMES[j - j0]:16s} frames {np.array2string(per, precision=2)}"
                      f"  mean of 1/2/4/{K}: {' / '.join(f'{m:.2f}' for m in means)}  spread {spread:.2f}")
