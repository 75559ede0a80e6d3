"""`train ensemble --select K`: the K members that fold most often on validation scenes, merged.

Why: one recipe's seeds fold 15-38 of 50 scenes (docs/reproduction.md, "Issue 21", section 7),
and a merge of all of them is pulled toward the weak ones.  Choosing members by closed-loop
success is model selection, as robomimic picks checkpoints by rollouts; to keep the reported
figure honest the validation scenes must be others than the test scenes: rollout seeds give
disjoint scene sets (runtime/rollout.rollout_seed), so `select_seed` must differ from the seed a
later `rollout` reports (the default 100 differs from every seed the docs report).  What it
writes beside the merged lstm.pt: selection.json, each candidate's validation successes and the
members kept.
"""
from __future__ import annotations

import os

from ..common.atomic import write_json_atomic
from ..common.errors import PbdcaeError
from ..lstm.ensemble import distinct_members, merge_runs
from ..runtime.policy import Policy
from ..runtime.rollout import rollout

SELECTION = "selection.json"


def select_and_merge(runs: list[str], output: str, keep: int, episodes: int = 50, seed: int = 100,
                     steps: int = 480, backend: str = "cpu", force: bool = False, echo=None) -> dict:
    """Rolls each run out on `episodes` scenes of rollout seed `seed`, merges the `keep` that
    succeed most often (ties: the earlier run), writes OUTPUT/lstm.pt and OUTPUT/selection.json."""
    if len(runs) < 3:
        raise PbdcaeError(f"select {keep}: choosing among {len(runs)} runs keeps them all (expected 3 or more "
                          f"runs to choose 2 or more of, or no `select`)")
    if not 2 <= keep < len(runs):
        raise PbdcaeError(f"select {keep}: expected 2 to {len(runs) - 1} (fewer than the {len(runs)} runs given)")
    distinct_members(runs)
    for path in (os.path.join(output, "lstm.pt"), os.path.join(output, SELECTION)):
        if os.path.exists(path) and not force:
            raise PbdcaeError(f"{path}: already exists (replacing it needs `force`)")
    scores = []
    for r in runs:
        pol = Policy.from_run(r, backend=backend)
        s = rollout(pol, episodes, seed, steps, pol.height, pol.width, None, progress=False)
        scores.append({"run": os.path.abspath(r), "successes": s["successes"]})
        if echo:
            echo(f"{r}: {s['successes']}/{episodes} on the validation scenes (rollout seed {seed})")
    ranked = sorted(range(len(runs)), key=lambda i: -scores[i]["successes"])[:keep]
    chosen = [runs[i] for i in sorted(ranked)]
    result = merge_runs(chosen, output, force=force)
    write_json_atomic(os.path.join(output, SELECTION), {
        "select": keep, "episodes": episodes, "seed": seed, "steps": steps, "backend": backend,
        "candidates": scores, "members": [os.path.abspath(r) for r in chosen],
        "note": "validation scenes: report the ensemble on another rollout seed"})
    return {**result, "candidates": scores, "chosen": chosen}
