"""An ensemble of LSTM runs as ONE LSTM (train ensemble): N members of H units become one
MotionLSTM of N*H units whose weights are block-diagonal, and whose output is the members' mean.

Why one LSTM rather than N: the policy's runtimes (torch, golden/lstm.py on the board's ARM, the
policy folder's host files) step one LSTM of any width unchanged, so an ensemble needs no new
format and no runtime change.  Exact: member k owns units k*H .. k*H+H-1 of every gate block
(torch's gate order i, f, g, o, each block N*H rows); its input weights are copied (layer 0:
every member reads the same x; layer l > 0: only its own units of layer l-1), its recurrent
weights sit on the diagonal, the zeros elsewhere keep members apart; the FC takes each member's
weights / N and the mean bias.  The output head z_{t+1} = r * z_t + a * y + b is linear in y, so
the mean of the members' y gives the mean of their predictions -- which is why the members must
share one normalization (the same data and normalization settings make it so: Normalizer.fit
does not depend on the seed).

Why an ensemble: the issue-21 recipe folds 15-38 of 50 new scenes by training seed alone, and
its four seeds merged fold 36/50 (docs/reproduction.md, "Issue 21", section 7); each seed's
closed loop errs in its own scenes, and the members' mean cancels part of it.

Cost: the block-diagonal matrices hold N^2 blocks of which N are the members', so a step costs
about N times the members' own work (numpy multiplies the zeros).
"""
from __future__ import annotations

import os

import numpy as np
import torch

from ..common.errors import PbdcaeError
from .checkpoint import load_lstm, resolve_lstm_path, save_lstm
from .model import MotionLSTM, Normalizer

MAX_MEMBERS = 16


def merge(members: list[MotionLSTM]) -> MotionLSTM:
    """The block-diagonal LSTM whose prediction is the members' mean (module docstring).  The
    output head is left to the caller (set_head with the shared normalizer)."""
    n = len(members)
    dim, hid, layers = members[0].dim, members[0].hidden, members[0].layers
    for m in members:
        if (m.dim, m.hidden, m.layers) != (dim, hid, layers):
            raise ValueError(f"members differ in shape: {(m.dim, m.hidden, m.layers)} vs {(dim, hid, layers)}")
    out = MotionLSTM(dim, n * hid, layers)
    nh = n * hid
    with torch.no_grad():
        for l in range(layers):
            big = out.lstms[l]
            for name in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
                getattr(big, name).zero_()
            for k, m in enumerate(members):
                small = m.lstms[l]
                rows_k = slice(k * hid, (k + 1) * hid)
                for q in range(4):                    # gate blocks i, f, g, o
                    dst = slice(q * nh + k * hid, q * nh + (k + 1) * hid)
                    src = slice(q * hid, (q + 1) * hid)
                    if l == 0:
                        big.weight_ih_l0[dst] = small.weight_ih_l0[src]
                    else:
                        big.weight_ih_l0[dst, rows_k] = small.weight_ih_l0[src]
                    big.weight_hh_l0[dst, rows_k] = small.weight_hh_l0[src]
                    big.bias_ih_l0[dst] = small.bias_ih_l0[src]
                    big.bias_hh_l0[dst] = small.bias_hh_l0[src]
        out.fc.weight.copy_(torch.cat([m.fc.weight for m in members], dim=1) / n)
        out.fc.bias.copy_(torch.stack([m.fc.bias for m in members]).mean(0))
    return out.eval()


def _same_normalizer(a: Normalizer, b: Normalizer) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("mean", "std", "out_mean", "out_std", "residual"))


def distinct_members(runs: list[str]) -> None:
    """A run named twice (or through a link) would weigh double in the mean, silently."""
    seen: dict[str, str] = {}
    for r in runs:
        key = os.path.realpath(resolve_lstm_path(r))
        if key in seen:
            again = "named twice" if r == seen[key] else f"{seen[key]} again"
            raise PbdcaeError(f"members: {r} is {again} (expected each LSTM run once)")
        seen[key] = r


def _distinct_weights(runs: list[str], models: list) -> None:
    """A copied run is the same LSTM: the ensemble's mean would weigh it double."""
    states = [{k: v for k, v in m.state_dict().items()} for m in models]
    for i in range(1, len(runs)):
        for j in range(i):
            if states[i].keys() == states[j].keys() and all(torch.equal(states[i][k], states[j][k]) for k in states[i]):
                raise PbdcaeError(f"members: {runs[i]} holds the same weights as {runs[j]} (a copy; expected "
                                  f"LSTMs trained apart, e.g. with other seeds)")


def merge_runs(runs: list[str], output: str, force: bool = False) -> dict:
    """Loads the member runs, checks that they can be merged exactly, writes OUTPUT/lstm.pt (a
    `train lstm` checkpoint without train_state: it is a policy, not a run to resume)."""
    if not 2 <= len(runs) <= MAX_MEMBERS:
        raise PbdcaeError(f"members {len(runs)}: expected 2 to {MAX_MEMBERS} LSTM runs")
    distinct_members(runs)
    loaded = [load_lstm(r) for r in runs]
    _distinct_weights(runs, [m for m, _, _ in loaded])
    model0, norm0, pay0 = loaded[0]
    for r, (model, norm, pay) in zip(runs[1:], loaded[1:]):
        if pay["encoder"].get("hash") != pay0["encoder"].get("hash"):
            raise PbdcaeError(f"{r}: trained on another encoder (hash {pay['encoder'].get('hash')}, "
                              f"{runs[0]} has {pay0['encoder'].get('hash')}); an ensemble shares one encoder")
        p, p0 = pay["encoder"].get("projection"), pay0["encoder"].get("projection")
        if (p is None) != (p0 is None) or (p is not None and not (torch.equal(torch.as_tensor(p["weight"]),
                                                                              torch.as_tensor(p0["weight"]))
                                                                  and torch.equal(torch.as_tensor(p["bias"]),
                                                                                  torch.as_tensor(p0["bias"]))
                                                                  and p.get("hold", 0) == p0.get("hold", 0)
                                                                  and bool(p.get("relative_joints"))
                                                                  == bool(p0.get("relative_joints")))):
            raise PbdcaeError(f"{r}: its feature projection (`feature_head`, `plan_head`, `feature_hold`, "
                              f"`relative_joints`) differs "
                              f"from {runs[0]}'s")
        if pay["dims"] != pay0["dims"]:
            raise PbdcaeError(f"{r}: dims {pay['dims']} differ from {runs[0]}'s {pay0['dims']}")
        if not _same_normalizer(norm, norm0):
            raise PbdcaeError(f"{r}: its normalization differs from {runs[0]}'s (train the members on the same "
                              f"data with the same joint_norm, feature_norm and head; only the seed may differ)")
    ckpt = os.path.join(output, "lstm.pt")
    if os.path.exists(ckpt) and not force:
        raise PbdcaeError(f"{ckpt}: already exists (replacing it needs `force`)")
    big = merge([m for m, _, _ in loaded]).set_head(norm0)
    dims = {**pay0["dims"], "hidden": big.hidden}
    members = [{"run": os.path.abspath(r), "epoch": p.get("meta", {}).get("epoch"),
                "val_joint_rmse_deg": p.get("meta", {}).get("val_joint_rmse_deg")} for r, (_, _, p) in zip(runs, loaded)]
    meta = {"origin": "pbdcae-gen train ensemble", "members": members, "combine": "mean of the members' predictions",
            "member_hidden": pay0["dims"]["hidden"], "data": pay0.get("meta", {}).get("data")}
    os.makedirs(output, exist_ok=True)
    save_lstm(ckpt, big, norm0, pay0["encoder"], dims, pay0.get("weights", {}), meta, replace=force)
    return {"members": len(runs), "hidden": big.hidden, "layers": big.layers, "checkpoint": ckpt}
