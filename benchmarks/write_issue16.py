"""Adds issue 16's measurements to docs/reproduction.json, read from the run folders (nothing typed in).

    python benchmarks/write_issue16.py --root /path/to/study [--out docs/reproduction.json]

Expects under ROOT (the layout of the commands in docs/reproduction.md, "Issue 16"):
  rollouts/<name>/rollouts.json   closed-loop rollouts, names listed in ROLLOUTS below
  readback/readback.json          eval readback -o readback (the corner read-back)
  eval-paper/lstm.json            eval lstm of the improved policies on the paper's 75-scene set
  <run>/log.csv, <run>/run.json   the training runs named in RUNS, for their budgets and wall times
Missing pieces are left out of the JSON, not invented.
"""
from __future__ import annotations

import argparse
import csv
import json
import os

# rollouts/<folder>: what each one measured
ROLLOUTS = {
    "oracle-paper": "oracle LSTM, paper recipe (50 training scenes, 100 epochs, batch 8)",
    "oracle-paper-hysteresis": "the same, --gripper-rule hysteresis",
    "oracle-many": "oracle LSTM, 400 training scenes (40 epochs, batch 32)",
    "oracle-many-e100": "oracle LSTM, 400 training scenes, 100 epochs (batch 32)",
    "oracle-dagger-r1": "oracle, 400 scenes + DAgger round 1 (--expert-mix 0.5)",
    "oracle-dagger-r2": "oracle, 400 scenes + DAgger round 2",
    "oracle-dagger-r3": "oracle, 400 scenes + DAgger round 3",
    "oracle-dagger-r4": "oracle, 400 scenes + DAgger round 4",
    "oracle-dagger-r2-hysteresis": "oracle DAgger round 2, --gripper-rule hysteresis",
    "pb-many": "PB policy, 400 training scenes (enc_pb), 40 epochs, batch 32",
    "pb-many-dagger": "PB policy, 400 scenes + DAgger, 2 rounds (--expert-mix 0.5): the beyond-paper recipe",
}
RUNS = ("enc_pb", "enc_pb_fg", "oracle50", "oracle400", "oracle400e100", "pb400")


def _read(path):
    with open(path) as f:
        return json.load(f)


def _log(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "reproduction.json"))
    ap.add_argument("--improved", default="pb-many-dagger", help="the rollouts folder of the improved PB policy")
    a = ap.parse_args()
    out = _read(a.out) if os.path.isfile(a.out) else {}
    i16 = {}
    rolls = {}
    for name, what in ROLLOUTS.items():
        p = os.path.join(a.root, "rollouts", name, "rollouts.json")
        if os.path.isfile(p):
            r = _read(p)
            rolls[name] = {"what": what, "success_rate": r["success_rate"], "successes": r["successes"],
                           "episodes": r["episodes"], "steps": r["steps"], "seed": r["seed"],
                           "backend": r["backend"], "gripper_rule": r.get("gripper_rule", "raw"),
                           "folded": sum(x["folded"] for x in r["results"])}
    i16["rollouts"] = rolls
    if "oracle-paper" in rolls or "oracle-many" in rolls or "oracle-dagger" in rolls:
        out["oracle_rollout_success"] = {k.split("-", 1)[1]: v["success_rate"] for k, v in rolls.items()
                                         if k.startswith("oracle-")}
    improved = {}
    if a.improved in rolls:
        improved["pb"] = rolls[a.improved]["success_rate"]
    if improved:
        out["rollout_success_improved"] = improved
        out["rollout_success_improved_note"] = ("PB: 400 training scenes + 2 DAgger rounds, 50 new scenes; fp not "
                                                "rerun (CPU budget, docs/reproduction.md 'Issue 16')")
    p = os.path.join(a.root, "readback", "readback.json")
    if os.path.isfile(p):
        rb = _read(p)
        def name(r):    # encoders outside ROOT: the 1-epoch x 4,000-frame runs on demos.h5 of docs/reproduction.md
            rel = os.path.relpath(r["encoder"], a.root)
            return f"{r['variant']}-1x4000-demos" if rel.startswith("..") else rel
        out["corner_readback_cm"] = {
            f"{name(r)}:{r['probe']}": {
                "variant": r["variant"], "val_error_cm": round(r["val_error_cm"], 3),
                "mean_baseline_cm": round(r["mean_baseline_cm"], 3), "train_episodes": r["train_episodes"],
                "val_episodes": r["val_episodes"]} for r in rb["results"]}
    p = os.path.join(a.root, "eval-paper", "lstm.json")
    if os.path.isfile(p):
        ev = _read(p)
        # the improved PB policy is the DAgger one; the others (oracles, PB without DAgger) are kept beside it
        out["joint_err_deg_improved"] = {"pb": next(m["joint_rmse_deg"] for k, m in ev["models"].items()
                                                    if "dag_pb" in m["run"])}
        out["joint_err_deg_improved_note"] = ("fp and fb were not rerun at 400 scenes (CPU budget: the float "
                                              "encoder's features of many.h5 take ~66 min in torch on one core)")
        out["issue16_joint_err_deg"] = {os.path.relpath(m["run"], a.root): m["joint_rmse_deg"]
                                        for m in ev["models"].values()}
        out["joint_err_improved_baselines_deg"] = ev["baselines_joint_rmse_deg"]
    budgets = {}
    for run in RUNS:
        d = os.path.join(a.root, run)
        if os.path.isfile(os.path.join(d, "log.csv")) and os.path.isfile(os.path.join(d, "run.json")):
            last = _log(os.path.join(d, "log.csv"))[-1]
            rj = _read(os.path.join(d, "run.json"))
            keep = {k: rj.get(k) for k in ("data", "epochs", "batch_size", "lr", "lr_schedule", "lr_min",
                                           "frames_per_epoch", "init_from", "foreground_weight", "encoder")
                    if rj.get(k) not in (None, "")}
            budgets[run] = {**keep, "steps": int(last["global_step"]), "wall_s": float(last["wall_s"])}
    for dag in ("dag_oracle3", "dag_pb"):
        p = os.path.join(a.root, dag, "dagger.json")
        if os.path.isfile(p):
            dj = _read(p)
            budgets[dag] = {"settings": {k: v for k, v in dj["settings"].items() if k not in ("policy", "data")},
                            "rounds": dj["rounds"]}
    i16["budgets"] = budgets
    i16["machine"] = "2-core x86_64 (AVX-512), 24 GiB, CPU only; no GPU was lent to the session"
    out["issue16"] = i16
    with open(a.out, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(json.dumps({k: out[k] for k in out if k in ("oracle_rollout_success", "rollout_success_improved",
                                                       "corner_readback_cm", "joint_err_deg_improved")}, indent=2))


if __name__ == "__main__":
    main()
