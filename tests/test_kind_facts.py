"""A stage kind's facts live in its class (pbdcae_gen/hls/kinds.py): no other module of the hardware
generator (pbdcae_gen/hls/) compares a stage's kind with a name or keys a table by kind names."""
from __future__ import annotations

import re
from pathlib import Path

from pbdcae_gen.hls import kinds

ROOT = Path(kinds.__file__).resolve().parent          # pbdcae_gen/hls/
NAMES = "|".join(kinds.KINDS)
QUOTED = rf"""["']({NAMES})["']"""
# `== "mvau"`, `"pool" !=`, `in ("window", ...)`, and a dict literal keyed by a kind name
BRANCH = re.compile(rf"""(==|!=)\s*{QUOTED}|{QUOTED}\s*(==|!=)|\bin\s*[(\[{{]\s*{QUOTED}|[{{,]\s*{QUOTED}\s*:""")


def test_no_kind_name_is_branched_on_outside_the_kinds_module():
    hits = []
    for path in sorted(ROOT.rglob("*.py")):
        if path == Path(kinds.__file__).resolve():
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if BRANCH.search(line.split("#")[0]):
                hits.append(f"{path.name}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_every_kind_states_its_pipeline_depth_and_the_resource_model_counts_at_it():
    # the resource model has no table of its own: a kind's loop control is counted at its latency
    assert all(isinstance(k.latency, int) and k.latency >= 1 for k in kinds.KINDS.values())
    shallow = kinds.R.window_cost(6, 10, 4, 1, 2, depth=kinds.Window.latency)["control"]
    deeper = kinds.R.window_cost(6, 10, 4, 1, 2, depth=kinds.Window.latency + 1)["control"]
    assert (deeper.lut - shallow.lut, deeper.ff - shallow.ff) == (1, 1)
