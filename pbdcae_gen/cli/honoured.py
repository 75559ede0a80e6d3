"""Which options each mode of a command honours, in one table, checked in one place.

A command whose one option picks what it does (`export --format`, `run`/`rollout --backend`,
`data import KIND`, `train ensemble --select`) takes options that only some of those modes use.
An option given (a value other than its default) to a mode that does not use it is refused in
one line naming the option, its value and the modes that use it: it would otherwise be ignored
without a word (`export --format qonnx --board nope` wrote a graph and never read the board).

For each such command: the selector (the option's dest, or a function of the parsed arguments
for a mode that is no single option's value), the options every mode honours, and for the rest
the modes that honour each.  tests/test_fuzz.py checks that the table names every option of
these commands, and tries every option that some mode does not honour with that mode.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Callable

from ..common.errors import PbdcaeError

PLAN_OPTIONS = ("board", "fold", "clock_mhz", "storage", "weights", "target_fps", "budget", "fifo_depth")
IMAGE_BACKENDS = frozenset({"torch", "golden", "cpu", "csim", "fpga"})


@dataclass(frozen=True)
class Modes:
    name: Callable[[str], str]             # a mode as the user typed it ("--format qonnx")
    mode: Callable[[argparse.Namespace], str]
    everywhere: frozenset[str]             # dests every mode honours
    only: dict[str, frozenset[str]] = field(default_factory=dict)    # dest -> the modes honouring it
    modes: tuple[str, ...] = ()            # every mode (tests try each)


def _value(dest: str) -> Callable[[argparse.Namespace], str]:
    return lambda args: str(getattr(args, dest))


def _flag_value(flag: str) -> Callable[[str], str]:
    return lambda mode: f"{flag} {mode}"


_POLICY_COMMON = frozenset({"policy", "backend", "threads", "max_joint_step", "gripper_rule"})

TABLE: dict[tuple[str, ...], Modes] = {
    ("export",): Modes(
        _flag_value("--format"), _value("format"), frozenset({"model", "output", "format", "force"}),
        {d: frozenset({"hls"}) for d in PLAN_OPTIONS + ("vectors", "seed")}, ("hls", "policy", "qonnx")),
    ("run",): Modes(
        _flag_value("--backend"), _value("backend"), _POLICY_COMMON | {"data", "episode"},
        {"isa": frozenset({"cpu"}), "color": IMAGE_BACKENDS}, tuple(sorted(IMAGE_BACKENDS))),
    ("rollout",): Modes(
        _flag_value("--backend"), _value("backend"),
        frozenset({"policy", "backend", "episodes", "steps", "seed", "world", "output", "record", "force", "quiet"}),
        {"isa": frozenset({"cpu"}), "color": IMAGE_BACKENDS,
         # what the policy is shown: an image encoder's input (runtime/views.py); the oracle ignores frames
         **{d: IMAGE_BACKENDS for d in ("view", "frame_noise", "brightness")},
         # an LSTM's threads and how its command is applied: the mean-trajectory control has neither
         **{d: IMAGE_BACKENDS | {"oracle"} for d in ("threads", "max_joint_step", "gripper_rule")}},
        tuple(sorted(IMAGE_BACKENDS | {"oracle", "mean-replay"}))),
    ("data", "synth"): Modes(
        _flag_value("--world"), _value("world"),
        frozenset({"output", "episodes", "seed", "size", "preset", "length", "val_every", "recovery_rate",
                   "hand_start", "world", "force", "quiet"}),
        {"workers": frozenset({"mujoco"})}, ("fold-line", "mujoco")),
    ("data", "import"): Modes(
        lambda kind: f"data import {kind}", _value("kind"),
        frozenset({"kind", "sources", "output", "size", "preset", "val_every", "rate_hz", "force"}),
        {**{d: frozenset({"rosbag"}) for d in ("image_topic", "joint_topic", "gripper_topic")},
         "joint_names": frozenset({"rosbag", "lerobot"}),
         **{d: frozenset({"lerobot"}) for d in ("camera", "state_key", "gripper_name", "joint_units",
                                                 "gripper_range")}}, ("frames", "rosbag", "lerobot")),
    ("train", "ensemble"): Modes(
        lambda m: "--select K" if m == "select" else "a plain merge (no --select)",
        lambda args: "select" if args.select else "merge",
        frozenset({"members", "output", "select", "quiet", "force"}),
        {d: frozenset({"select"}) for d in ("select_episodes", "select_seed", "steps", "backend")},
        ("merge", "select")),
}


def command_path(args: argparse.Namespace) -> tuple[str, ...]:
    """("data", "import") for `data import ...`: the command and its group's subcommand."""
    sub = getattr(args, f"{args.command}_command", None)
    return (args.command,) if sub is None else (args.command, sub)


def _flag(action: argparse.Action) -> str:
    return max(action.option_strings, key=len) if action.option_strings else action.dest.upper()


def _shown(action: argparse.Action, value) -> str:
    if isinstance(action, argparse._StoreTrueAction):
        return _flag(action)
    if isinstance(value, list):
        return " ".join(f"{_flag(action)} {v}" for v in value)
    return f"{_flag(action)} {value}"


def subparser_of(ap: argparse.ArgumentParser, path: tuple[str, ...]) -> argparse.ArgumentParser:
    for word in path:
        action = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
        ap = action.choices[word]
    return ap


def refuse_unused(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """Raises for the first option given that the chosen mode does not honour."""
    path = command_path(args)
    modes = TABLE.get(path)
    if modes is None:
        return
    mode = modes.mode(args)
    for action in subparser_of(ap, path)._actions:
        honouring = modes.only.get(action.dest)
        if honouring is None or mode in honouring:
            continue
        value = getattr(args, action.dest, action.default)
        if value == action.default:
            continue
        raise PbdcaeError(f"{_shown(action, value)}: used only with "
                          f"{' or '.join(modes.name(m) for m in sorted(honouring))}, not with {modes.name(mode)} "
                          f"(expected it left out)")
