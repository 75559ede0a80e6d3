"""The paper's open-loop test (`eval lstm`: only x_1 given, x_2..x_N predicted by feeding each
normalized prediction back; RMS joint error in degrees over 12 joints and all predicted steps of the
validation episodes) for a policy pack, which `eval lstm` does not take (it reads a `train lstm`
run): x_1 = [the pack's projection of frame 0's features (golden/lstm.py LstmRuntime.project),
joints, gripper], the LSTM stepped by the golden runtime (numpy).  Same test as motion/evaluate.py
but for the numeric path (float32 numpy against torch); checked on a pack whose run `eval lstm`
measured (docs/reproduction.md, Issue 21 section 16).

    python benchmarks/issue21/pack_open_loop.py PACK DATA [OUT.json]
"""
import json
import math
import os
import sys

import numpy as np

from golden.lstm import LstmRuntime, load_arrays
from pbdcae_gen.artefacts import open_encoder
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.motion.evaluate import baselines
from pbdcae_gen.motion.features import extract_bundle
from pbdcae_gen.robot import NUM_JOINTS


def main():
    pack, data = sys.argv[1:3]
    out = sys.argv[3] if len(sys.argv) > 3 else None
    bundle, _ = open_encoder(pack)
    rt = LstmRuntime(load_arrays(os.path.join(pack, "host", "lstm.npz")))
    feats = extract_bundle(bundle, data, progress=False, first=1)
    nf = int(rt.info["features"])
    sq, count = 0.0, 0
    with DemoFile(data) as demos:
        names = demos.names("val")
        for n in names:
            j = np.asarray(demos.joints[n], np.float64)
            g = np.asarray(demos.gripper[n], np.float64).reshape(len(j), -1)
            rt.reset()
            x1 = np.concatenate([rt.project(feats[n][0]), j[0], g[0]]).astype(np.float32)
            z = (x1 - rt.mean) / rt.std
            for t in range(1, len(j)):
                z = rt.step_normalized(z)
                pred = z * rt.std + rt.mean
                err = pred[nf:nf + NUM_JOINTS].astype(np.float64) - j[t]
                sq += float(np.sum(err ** 2))
                count += err.size
    rmse = math.sqrt(sq / count)
    result = {"pack": pack, "data": data, "episodes": len(names), "joint_rmse_deg": round(rmse, 4),
              "metric": "multi-step prediction from t=1, RMS joint error in degrees over 12 joints and all steps",
              "baselines_joint_rmse_deg": baselines(data)}
    print(f"{pack}: open-loop joint RMSE {rmse:.4f} deg on {len(names)} validation episodes of {data} "
          f"(mean trajectory {result['baselines_joint_rmse_deg']['mean_trajectory']:.4f})")
    if out:
        with open(out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
