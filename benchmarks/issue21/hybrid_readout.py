"""Diagnostic (the vision policy study): which part of the PB read-out costs the closed loop?  The PB pack's
LSTM (a --plan-teacher LSTM: the same weights as the oracle's of the same seeds, train readout) run on a
plan whose entries DIMS come from the oracle's read-out of frame 0 (the towel state's 7 numbers, the
demonstrator's hidden state: a diagnostic, not a policy) and the others from the PB encoder's read-out.
The encoder is the CPU encoder on the pack's bundle; the oracle read-out is ORACLE_RUN's projection (it is
the same for every oracle plan-recipe seed: a ridge fit on the same data).

    python benchmarks/issue21/hybrid_readout.py PB_PACK ORACLE_RUN DIMS SEED OUT_DIR [EPISODES]

DIMS: comma-separated plan entries (0-11 the joints at the grasp, 12-23 at the release; robot.JOINT_NAMES
order), or 'all', 'grasp', 'release'.  Writes OUT_DIR/rollouts.json (rollout's format) with "hybrid" added.
"""
import json
import os
import sys

import numpy as np

from golden.lstm import LstmRuntime, load_arrays
from pbdcae_gen.artefacts import open_encoder, open_lstm_run
from pbdcae_gen.runtime.encoders import feature_encoder
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import rollout
from pbdcae_gen.synth.oracle import OracleFeatures

pack, oracle_run, dims_arg, seed, out = sys.argv[1:6]
episodes = int(sys.argv[6]) if len(sys.argv) > 6 else 50
named = {"all": range(24), "grasp": range(12), "release": range(12, 24)}
dims = sorted(named[dims_arg]) if dims_arg in named else sorted(int(d) for d in dims_arg.split(","))

arrays = load_arrays(os.path.join(pack, "host", "lstm.npz"))
orc = open_lstm_run(oracle_run).host_arrays()
pw, pb_ = arrays["feature_proj_w"], arrays["feature_proj_b"]           # (24, 64), (24,)
ow, ob = orc["feature_proj_w"], orc["feature_proj_b"]                  # (24, 7), (24,)
w = np.concatenate([pw, np.zeros((24, ow.shape[1]), np.float32)], axis=1)
b = pb_.copy()
for d in dims:                       # entry d: the oracle's row on the last 7 inputs, nothing from PB
    w[d] = 0
    w[d, pw.shape[1]:] = ow[d]
    b[d] = ob[d]
info = json.loads(str(arrays["policy_json"]))
info["encoder_features"] = int(w.shape[1])
hyb = {**arrays, "feature_proj_w": w.astype(np.float32), "feature_proj_b": b.astype(np.float32),
       "feature_scale": np.ones(w.shape[1], np.float32), "feature_shift": np.zeros(w.shape[1], np.float32),
       "policy_json": np.array(json.dumps(info))}
lstm = LstmRuntime(hyb, "hybrid read-out")
bundle, _ = open_encoder(pack)
pb_fn, oracle_fn = feature_encoder("cpu", bundle=bundle), OracleFeatures()


class Both:
    """frame -> [the PB encoder's 64 features, the oracle's 7]."""
    path = "cpu + oracle"

    def bind(self, demo):
        oracle_fn.bind(demo)

    def __call__(self, frame):
        return np.concatenate([pb_fn(frame), oracle_fn(frame)]).astype(np.float32)


h, wd, _ = bundle.input_shape
policy = Policy(lstm, Both(), (h, wd), "rgb", "cpu")
r = rollout(policy, episodes, int(seed), 480, output=None, progress=False)
r["hybrid"] = {"pack": os.path.abspath(pack), "oracle_run": os.path.abspath(oracle_run), "oracle_dims": dims}
os.makedirs(out, exist_ok=True)
with open(os.path.join(out, "rollouts.json"), "w") as f:
    json.dump(r, f, indent=1)
print(f"{out}: oracle entries {dims_arg}: {r['successes']}/{episodes}")
