"""Writes docs/reproduction.json and the figures table of docs/reproduction.md from a
reproduction run's outputs (run folders, eval outputs, rollouts).

    python benchmarks/write_reproduction.py --root /path/to/repro [--phases 'runs6/{v}:3'] [--eval eval6]
        [--lstm 'runs7/{v}-lstm-cos'] [--lstm-eval eval7] [--rollouts rollouts7]
        [--rollouts-limited rollouts7-lim3]

(the defaults are the layout of the commands in docs/reproduction.md)

Expects under ROOT: demos.h5, the DCAE phase folders, EVAL/psnr.json, the LSTM
run folders, LSTM_EVAL/lstm.json, ROLLOUTS/{fp,pb}/rollouts.json and, if there,
ROLLOUTS_LIMITED/{fp,pb}/rollouts.json.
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

from pbdcae_gen.data.demofile import DemoFile          # noqa: E402


def read_log(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _under(path: str, root: str) -> str:
    """A run's path relative to ROOT (run.json keeps it as typed, relative to where the run started)."""
    return os.path.relpath(path, root) if os.path.isabs(path) else path


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, CPU only (no GPU)"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--phases", default="runs6/{v}:3",
                    help="DCAE training phases, folder pattern:epochs each, in order (the last phase's "
                         "epoch snapshot is the evaluated model)")
    ap.add_argument("--eval", default="eval6", help="folder of psnr.json under ROOT")
    ap.add_argument("--lstm-eval", default="eval7", help="folder of lstm.json under ROOT")
    ap.add_argument("--lstm", default="runs7/{v}-lstm-cos", help="LSTM run folder pattern under ROOT")
    ap.add_argument("--rollouts", default="rollouts7", help="rollout folder under ROOT")
    ap.add_argument("--rollouts-limited", default="rollouts7-lim3",
                    help="rollout folder of the same policies with --max-joint-step (optional)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "reproduction.json"))
    a = ap.parse_args()
    root = a.root
    with DemoFile(os.path.join(root, "demos.h5")) as d:
        train_steps = sum(e.length for e in d.episodes if e.split == "train")
        val_steps = sum(e.length for e in d.episodes if e.split == "val")
        episodes = len(d.episodes)
    phases = [(p.split(":")[0], int(p.split(":")[1])) for p in a.phases.split(",")]
    frames_seen, wall, first, phase_settings = {}, {}, None, []
    for v in ("fp", "fb", "pb"):
        frames_seen[v], wall[v] = 0, 0.0
        for pattern, ep in phases:
            folder = os.path.join(root, pattern.format(v=v))
            run = json.load(open(os.path.join(folder, "run.json")))
            first = first or run
            if v == "pb":
                phase_settings.append({"folder": pattern, "epochs": ep, "lr": run["lr"],
                                       "lr_schedule": run.get("lr_schedule", "constant"),
                                       "lr_min": run.get("lr_min", 0.0),
                                       "frames_per_epoch": run["frames_per_epoch"],
                                       "init_from": _under(run.get("init_from", ""), root)})
            row = next(r for r in read_log(os.path.join(folder, "log.csv")) if int(r["epoch"]) == ep)
            frames_seen[v] += int(row["frames_seen"])
            wall[v] += float(row["wall_s"])
    psnr = json.load(open(os.path.join(root, a.eval, "psnr.json")))["models"]
    out = {
        "preset": first["preset"], "episodes": episodes, "train_steps": train_steps, "val_steps": val_steps,
        "epochs": sum(ep for _, ep in phases), "frames_per_epoch": first["frames_per_epoch"],
        "batch_size": first["batch_size"], "lr": first["lr"], "frames_seen": frames_seen["pb"],
        "phases": phase_settings,
        "wall_s": {v: round(w, 1) for v, w in wall.items()}, "device": "cpu",
        "machine": machine(),
        "psnr_db": {v: psnr[v]["psnr_db"] for v in ("fp", "fb", "pb")},
        "psnr_frames": psnr["pb"]["frames"],
        "paper_psnr_db": {"fp": 21.85, "fb": 7.164, "pb": 20.78},
    }
    lstm_path = os.path.join(root, a.lstm_eval, "lstm.json")
    if os.path.isfile(lstm_path):
        lj = json.load(open(lstm_path))["models"]
        out["joint_err_deg"] = {v: lj[v]["joint_rmse_deg"] for v in ("fp", "fb", "pb") if v in lj}
        out["joint_err_metric"] = "RMS over 12 joints and all steps of the multi-step prediction from t=1, degrees"
        out["paper_joint_err_deg"] = {"fp": 2.98, "fb": 6.32, "pb": 3.43}
        baselines = json.load(open(lstm_path)).get("baselines_joint_rmse_deg")
        if baselines:
            out["baseline_joint_err_deg"] = baselines
        lstm_dir = {v: os.path.join(root, a.lstm.format(v=v)) for v in ("fp", "fb", "pb")}
        lstm_runs = {v: json.load(open(os.path.join(lstm_dir[v], "run.json")))
                     for v in ("fp", "fb", "pb") if os.path.isdir(lstm_dir[v])}
        if lstm_runs:
            r = next(iter(lstm_runs.values()))
            v0 = next(iter(lstm_runs))
            last = read_log(os.path.join(lstm_dir[v0], "log.csv"))[-1]   # run.json keeps the first --epochs
            out["lstm_budget"] = {"epochs": int(last["epoch"]), "steps": int(last["global_step"]),
                                  "batch_size": r["batch_size"], "lr": r["lr"],
                                  "lr_schedule": r.get("lr_schedule", "constant"), "lr_min": r.get("lr_min", 0.0),
                                  "init": r.get("init", "torch"), "joint_norm": r.get("joint_norm", "per-joint"),
                                  "alpha": r["alpha"], "beta": r["beta"], "gamma": r["gamma"],
                                  "wall_s": {v: float(read_log(os.path.join(lstm_dir[v], "log.csv"))[-1]["wall_s"])
                                             for v in lstm_runs}}
    for folder, key, detail in ((a.rollouts, "rollout_success", "rollout"),
                                (a.rollouts_limited, "rollout_success_joint_step_limited", "rollout_joint_step_limited")):
        succ = {}
        for v in ("fp", "pb"):
            p = os.path.join(root, folder, v, "rollouts.json")
            if os.path.isfile(p):
                rj = json.load(open(p))
                succ[v] = rj["success_rate"]
                out.setdefault(detail, {})[v] = {"episodes": rj["episodes"], "steps": rj["steps"],
                                                 "successes": rj["successes"], "backend": rj["backend"],
                                                 "folded": sum(r["folded"] for r in rj["results"]),
                                                 "max_joint_step_deg": rj.get("max_joint_step_deg", 0.0)}
        if succ:
            out[key] = succ
    with open(a.out, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
