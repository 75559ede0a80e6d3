"""Writes docs/reproduction.json and the figures table of docs/reproduction.md from a
reproduction run's outputs (run folders, eval outputs, rollouts).

    python benchmarks/write_reproduction.py --root /path/to/repro --epoch 5

Expects under ROOT: demos.h5, runs/{fp,fb,pb}/ (DCAE), eval/psnr.json,
runs/{fp,fb,pb}-lstm/, eval/lstm.json, rollouts/{fp,pb}/rollouts.json.
Everything it writes is read from those files; nothing is typed in by hand.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pbdcae_gen.dataset import DemoFile          # noqa: E402


def read_log(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, CPU only (no GPU lent to this session)"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--epoch", type=int, required=True, help="the DCAE epoch evaluated for all three variants")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "reproduction.json"))
    a = ap.parse_args()
    root = a.root
    with DemoFile(os.path.join(root, "demos.h5")) as d:
        train_steps = sum(e.length for e in d.episodes if e.split == "train")
        val_steps = sum(e.length for e in d.episodes if e.split == "val")
        episodes = len(d.episodes)
    runs = {v: json.load(open(os.path.join(root, "runs", v, "run.json"))) for v in ("fp", "fb", "pb")}
    logs = {v: read_log(os.path.join(root, "runs", v, "log.csv")) for v in ("fp", "fb", "pb")}
    rows = {v: next(r for r in logs[v] if int(r["epoch"]) == a.epoch) for v in logs}
    psnr = json.load(open(os.path.join(root, "eval", "psnr.json")))["models"]
    out = {
        "preset": runs["pb"]["preset"], "episodes": episodes, "train_steps": train_steps, "val_steps": val_steps,
        "epochs": a.epoch, "frames_per_epoch": runs["pb"]["frames_per_epoch"], "batch_size": runs["pb"]["batch_size"],
        "lr": runs["pb"]["lr"], "frames_seen": int(rows["pb"]["frames_seen"]),
        "wall_s": {v: float(rows[v]["wall_s"]) for v in rows}, "device": "cpu",
        "machine": machine(),
        "psnr_db": {v: psnr[v]["psnr_db"] for v in ("fp", "fb", "pb")},
        "psnr_frames": psnr["pb"]["frames"],
        "paper_psnr_db": {"fp": 21.85, "fb": 7.164, "pb": 20.78},
    }
    lstm_path = os.path.join(root, "eval", "lstm.json")
    if os.path.isfile(lstm_path):
        lj = json.load(open(lstm_path))["models"]
        out["joint_err_deg"] = {v: lj[v]["joint_rmse_deg"] for v in ("fp", "fb", "pb") if v in lj}
        out["joint_err_metric"] = "RMS over 12 joints and all steps of the multi-step prediction from t=1, degrees"
        out["paper_joint_err_deg"] = {"fp": 2.98, "fb": 6.32, "pb": 3.43}
        lstm_runs = {v: json.load(open(os.path.join(root, "runs", f"{v}-lstm", "run.json")))
                     for v in ("fp", "fb", "pb") if os.path.isdir(os.path.join(root, "runs", f"{v}-lstm"))}
        if lstm_runs:
            r = next(iter(lstm_runs.values()))
            out["lstm_budget"] = {"epochs": r["epochs"], "batch_size": r["batch_size"], "lr": r["lr"],
                                  "alpha": r["alpha"], "beta": r["beta"], "gamma": r["gamma"]}
    succ = {}
    for v in ("fp", "pb"):
        p = os.path.join(root, "rollouts", v, "rollouts.json")
        if os.path.isfile(p):
            rj = json.load(open(p))
            succ[v] = rj["success_rate"]
            out.setdefault("rollout", {})[v] = {"episodes": rj["episodes"], "steps": rj["steps"],
                                                "successes": rj["successes"], "backend": rj["backend"]}
    if succ:
        out["rollout_success"] = succ
    with open(a.out, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
