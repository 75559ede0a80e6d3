"""Diagnostic (the vision policy study): teacher-forced one-step joint error of LSTM runs.  On the
first 12 validation episodes of a demonstration file, each step's recorded x_t is fed to the
policy's LSTM (golden/lstm.py, as the board steps it; the state carried through the episode) and
its predicted joints are compared with the recorded x_{t+1}; beside it, the error of copying
x_t's joints.  An LSTM far above the copy runs its own trajectory rather than tracking its input.

    python benchmarks/issue21/onestep_error.py DATA.h5 RUN [RUN ...]
"""
import json, sys
import numpy as np
from golden.lstm import LstmRuntime
from pbdcae_gen.artefacts import open_lstm_run
from pbdcae_gen.motion.train import load_sequences

out = {}
for run in sys.argv[2:]:
    r = open_lstm_run(run)
    rt = LstmRuntime(r.host_arrays())
    enc = r.payload["encoder"]
    _, _, split = load_sequences(enc["run"], sys.argv[1], False, enc.get("projection") or False)
    nf = int(rt.info["features"])
    errs, copy = [], []
    for _, x in split["val"][:12]:
        if rt.relative:             # the sequences are relative (training's view); the runtime takes angles
            x = x.copy()
            x[:, nf:nf + 12] += x[:, :12]
        rt.reset()
        for t in range(len(x) - 1):
            errs.append(rt.step(x[t])[nf:nf + 12] - x[t + 1, nf:nf + 12])
            copy.append(x[t, nf:nf + 12] - x[t + 1, nf:nf + 12])
    out[run] = {"one_step_joint_rmse_deg": round(float(np.sqrt(np.mean(np.square(errs)))), 3),
                "copy_joint_rmse_deg": round(float(np.sqrt(np.mean(np.square(copy)))), 3), "steps": len(errs)}
    print(run, json.dumps(out[run]), flush=True)
