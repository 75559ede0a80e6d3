"""Puts a diagnostic's results into docs/reproduction.json under one key, read from the
files the diagnostics wrote (nothing typed in): a rollout folder gives its summary (rollouts.json
without the per-episode results), a readout.json its fit, any other JSON file itself.

    python benchmarks/issue21/write_diagnostics.py --key issue21_session14 [--study DIR] NAME=PATH ...

NAME may be dotted (frame0_shift.pb) to nest entries; PATH is relative to --study.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from write_issue21 import _cpu, _read  # noqa: E402  (the same readers as the recipe's)


def _load(path: str):
    if os.path.isdir(path):
        if os.path.isfile(os.path.join(path, "rollouts.json")):
            r = _read(os.path.join(path, "rollouts.json"))
            return {k: v for k, v in r.items() if k != "results"} | {
                "folded": sum(x["folded"] for x in r["results"]), "folder": os.path.basename(path)}
        if os.path.isfile(os.path.join(path, "readout.json")):
            r = _read(os.path.join(path, "readout.json"))
            return {"data": os.path.basename(r["data"]), "fit": r["fit"], "encoder": r["encoder"]}
        raise SystemExit(f"{path}: a folder without rollouts.json or readout.json")
    return _read(path)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--key", required=True)
    ap.add_argument("--study", default=".")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "..", "docs", "reproduction.json"))
    ap.add_argument("entries", nargs="+", help="NAME=PATH")
    a = ap.parse_args()
    top = _read(a.out)
    block = {"machine": _cpu()}
    for e in a.entries:
        name, sep, path = e.partition("=")
        if not sep:
            raise SystemExit(f"{e}: expected NAME=PATH")
        node = block
        *parents, leaf = name.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = _load(os.path.join(a.study, path))
    top[a.key] = block
    with open(a.out, "w") as f:
        json.dump(top, f, indent=2)
        f.write("\n")
    print(f"{a.out}: {a.key} with {', '.join(e.partition('=')[0] for e in a.entries)}")


if __name__ == "__main__":
    main()
