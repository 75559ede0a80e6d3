"""Diagnostic (the vision policy study): are two policies the same motion model?  Compares the host arrays
(golden/lstm.py) of two policies, each a `train lstm` run, an ensemble or a policy pack: the LSTM's own
arrays (normalization, gates, output layer) and, apart, the read-out (feature_proj_*) and host affine.
Prints one JSON record and writes it to OUT if given.

    python benchmarks/issue21/same_motion_model.py POLICY_A POLICY_B [OUT.json]

Used to check that the oracle's plan-teacher seeds, merged and given the PB encoder's read-out by
`train readout`, are models/pb-vision bit for bit (docs/reproduction.md, Issue 21 section 14).
"""
import json
import os
import sys

import numpy as np

from golden.lstm import load_arrays
from pbdcae_gen.artefacts import LSTM_RUN, identify, open_lstm_run

READ_OUT = ("feature_proj_w", "feature_proj_b", "feature_scale", "feature_shift")


def arrays(path):
    if identify(path) == LSTM_RUN:
        return open_lstm_run(path).host_arrays()
    return load_arrays(os.path.join(path, "host", "lstm.npz"))


a, b = arrays(sys.argv[1]), arrays(sys.argv[2])
motion = sorted(k for k in a if k not in READ_OUT and k != "policy_json")
rec = {"a": os.path.abspath(sys.argv[1]), "b": os.path.abspath(sys.argv[2]), "motion_model": {}, "read_out": {}}
for k in motion:
    same_shape = k in b and a[k].shape == b[k].shape
    rec["motion_model"][k] = {"identical": bool(same_shape and np.array_equal(a[k], b[k])),
                              "max_abs_diff": float(np.max(np.abs(a[k] - b[k]))) if same_shape else None}
for k in READ_OUT:
    if k in a and k in b:
        same_shape = a[k].shape == b[k].shape
        rec["read_out"][k] = {"shape": [list(a[k].shape), list(b[k].shape)],
                              "max_abs_diff": float(np.max(np.abs(a[k] - b[k]))) if same_shape else None}
rec["motion_model_identical"] = all(v["identical"] for v in rec["motion_model"].values()) and \
    set(motion) == {k for k in b if k not in READ_OUT and k != "policy_json"}
print(json.dumps(rec, indent=1))
if len(sys.argv) > 3:
    with open(sys.argv[3], "w") as f:
        json.dump(rec, f, indent=1)
