"""Writes docs/reproduction.json's `rollout_success_mujoco` and `world_speed_mujoco` from the
outputs of `recipe run mujoco` (or the same commands run by hand) and of bench_world.py.

    python benchmarks/write_mujoco.py --root STUDY [--speed world_speed.json] [--wall wall.json]

Expects under STUDY: mj.h5 (the recordings: the operator's own outcome per scene), rollouts/NAME/
rollouts.json for NAME in pb, fp, oracle, mean_replay, constant_frame, first_frame_only, noise8,
bright0.8, bright1.2 (those present), eval-lstm/lstm.json if present.  --wall: a JSON object
{NAME: seconds} of the rollouts' wall times (from the run logs).  Everything written is read from
those files; nothing is typed in by hand.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pbdcae_gen.data.demofile import DemoFile          # noqa: E402

NAMES = ("pb", "fp", "oracle", "mean_replay", "constant_frame", "first_frame_only", "noise8", "bright0.8", "bright1.2")
REPRO = os.path.join(os.path.dirname(__file__), "..", "docs", "reproduction.json")


def operator_entry(path: str) -> dict:
    with DemoFile(path) as demos:
        attrs = [demos.attrs(n) for n in demos.names()]
    ok = [bool(a["fold_success"]) for a in attrs]
    rec = [bool(a["recovery"]) for a in attrs]
    corner = np.array([a["corner_error_m"] for a in attrs])
    mirror = np.array([a["mirror_error_m"] for a in attrs])
    return {"success_rate": round(float(np.mean(ok)), 4), "episodes": len(ok), "successes": int(sum(ok)),
            "seed": 1, "settings": {"recovery_rate": float(attrs[0]["recovery_rate"]), "length": int(attrs[0]["script_length"])},
            "recovered_episodes": int(sum(rec)), "recovered_successes": int(sum(o and r for o, r in zip(ok, rec))),
            "corner_error_cm": [round(100 * float(np.percentile(corner, q)), 2) for q in (0, 50, 100)],
            "mirror_error_cm": [round(100 * float(np.percentile(mirror, q)), 2) for q in (0, 50, 100)],
            "note": "the recordings of `data synth --world mujoco --episodes N --seed 1`: every scene's own fold, "
                    "by the physical success test; corner/mirror error as min, median, max"}


def rollout_entry(path: str, wall: float | None) -> dict:
    with open(path) as f:
        s = json.load(f)
    keep = ("backend", "view", "frame_noise_sigma", "brightness", "steps", "max_joint_step_deg", "gripper_rule")
    ok = [r for r in s["results"] if r["success"]]
    return {"success_rate": s["success_rate"], "episodes": s["episodes"], "successes": s["successes"],
            "seed": s["seed"], "settings": {k: s[k] for k in keep if k in s}, "wall_s": wall,
            "held_at_end": sum(bool(r.get("held")) for r in s["results"]),
            "median_corner_error_cm": round(100 * float(np.median([r["corner_error_m"] for r in s["results"]])), 2),
            "successes_median_mirror_cm": round(100 * float(np.median([r["mirror_error_m"] for r in ok])), 2) if ok else None}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--speed")
    ap.add_argument("--wall")
    a = ap.parse_args()
    walls = json.load(open(a.wall)) if a.wall else {}
    out = {"operator": operator_entry(os.path.join(a.root, "mj.h5"))}
    for name in NAMES:
        p = os.path.join(a.root, "rollouts", name, "rollouts.json")
        if os.path.exists(p):
            out[name] = rollout_entry(p, walls.get(name))
    ev = os.path.join(a.root, "eval-lstm", "lstm.json")
    if os.path.exists(ev):
        out["open_loop"] = json.load(open(ev))
    with open(REPRO) as f:
        repro = json.load(f)
    repro["rollout_success_mujoco"] = out
    if a.speed:
        repro["world_speed_mujoco"] = json.load(open(a.speed))
    with open(REPRO, "w") as f:
        json.dump(repro, f, indent=2)
        f.write("\n")
    print(json.dumps({k: v.get("success_rate") for k, v in out.items() if isinstance(v, dict)}, indent=1))


if __name__ == "__main__":
    main()
