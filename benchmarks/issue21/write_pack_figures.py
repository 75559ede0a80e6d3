"""Puts a newly shipped models/pb-vision's figures at the top of docs/reproduction.json (issue 21's
keys `rollout_success_vision.pb` and `corner_readback_cm_vision.pb`), read from its run folders
(nothing typed in); the figures they replace move under the entry's "before".  For a pack made by
`train readout` (the LSTM kept, a new encoder's read-out), which benchmarks/write_issue21.py's
recipe layout does not describe.  --variant fp: the same for the float pack of the same recipe
(`rollout_success_vision.fp`, ...; `train readout --encoder FP_RUN`).

    python benchmarks/issue21/write_pack_figures.py --study DIR --what TEXT [--variant pb|fp] \
        --test ROLL --val ROLL [--scenes1 ROLL] --stages RUN[,RUN...] --readback DIR [--yaw JSON] [--out JSON]

ROLL: rollout folders (rollouts.json; test: seed 0, val: seed 100, scenes1: seed 1); RUN: the encoder's
training stages in order (run.json, log.csv); readback: an `eval readback -o` folder of the pack's
encoder; yaw: benchmarks/issue21/yaw_probe.py's JSON; open-loop: an `eval lstm PACK --data demos.h5 -o DIR`
folder (`joint_err_deg_vision.pb`).  Paths relative to DIR.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from write_issue21 import _budget, _cpu, _read, _rollout  # noqa: E402  (the same readers as the recipe's)


def _short(r):
    return {k: r[k] for k in ("successes", "episodes", "seed", "success_rate", "folded")}


def main():
    ap = argparse.ArgumentParser()
    for name in ("study", "what", "test", "val", "stages", "readback"):
        ap.add_argument(f"--{name}", required=True)
    ap.add_argument("--scenes1", default="")
    ap.add_argument("--variant", default="pb", choices=("pb", "fp"))
    ap.add_argument("--yaw", default="")
    ap.add_argument("--open-loop", default="", help="an `eval lstm PACK -o DIR` folder")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "..", "docs", "reproduction.json"))
    a = ap.parse_args()
    at = lambda p: os.path.join(a.study, p)        # noqa: E731
    top = _read(a.out)
    test = _rollout(at(os.path.join(a.test, "rollouts.json")), a.what, None)
    test.pop("training")
    v = a.variant
    entry = {**test,
             "validation": _short(_rollout(at(os.path.join(a.val, "rollouts.json")), "", None)),
             **({"scenes1": _short(_rollout(at(os.path.join(a.scenes1, "rollouts.json")), "", None))}
                if a.scenes1 else {}),
             "encoder_training": {os.path.basename(s): _budget(at(s)) for s in a.stages.split(",")},
             "machine": _cpu()}
    old = top["rollout_success_vision"].get(v)
    if old:
        entry["before"] = {k: x for k, x in old.items() if k != "before"}
    top["rollout_success_vision"][v] = entry
    rb = _read(at(os.path.join(a.readback, "readback.json")))
    mine = {r["probe"]: round(r["val_error_cm"], 3) for r in rb["results"]}
    cr = top["corner_readback_cm_vision"]
    new = {**mine, "encoder": os.path.relpath(rb["results"][0]["encoder"], a.study),
           "train_episodes": rb["results"][0]["train_episodes"], "val_episodes": rb["results"][0]["val_episodes"],
           "machine": _cpu()}
    if a.yaw:
        y = _read(at(a.yaw))
        new["towel_yaw_probe_deg"] = {k: round(x["yaw_rms_deg"], 3) for k, x in y["layers"].items()}
        new["towel_yaw_std_deg"] = round(y["yaw_std_deg"], 3)
    if v in cr:
        new["before"] = {k: x for k, x in cr[v].items() if k != "before"}
    cr[v] = new
    if a.open_loop:
        ol = next(iter(_read(at(os.path.join(a.open_loop, "lstm.json")))["models"].values()))
        je = top["joint_err_deg_vision"]
        old_pb = je.get(v)
        je[v] = {"joint_rmse_deg": ol["joint_rmse_deg"], "episodes": ol["episodes"], "run": ol["run"],
                    "how": "eval lstm PACK (motion/evaluate.pack_open_loop: the test as the board runs the pack; "
                    "it gives the previous pack's run figure to the last digit)", "machine": _cpu()}
        if old_pb:
            je[v]["before"] = {k: x for k, x in old_pb.items() if k != "before"}
        je.pop("note", None)
    with open(a.out, "w") as f:
        json.dump(top, f, indent=2)
        f.write("\n")
    print(json.dumps({f"rollout_success_vision.{v}": {k: entry[k] for k in ("successes", "episodes", "validation",
                                                                           "scenes1") if k in entry},
                      f"corner_readback_cm_vision.{v}": {k: x for k, x in new.items() if k != "before"}}, indent=1))


if __name__ == "__main__":
    main()
