"""pbdcae-gen: init, report, export, csim, data, train, eval, run, rollout.

Every user error ends as one line on stderr, 'pbdcae-gen: error: ...', exit status 2.

One module per command group (data, vision, motion, policy, hardware, recipe); each registers
its own parsers and calls library functions.  This module builds the parser from them and is
the error boundary."""
from __future__ import annotations

import argparse
import os
import re
import sys
import traceback

from golden.bundle import BundleError
from golden.encoder import FrameError
from golden.lstm import LstmFileError

from ..common.errors import NothingToDo, PbdcaeError
from . import demos, hardware, motion, policy, recipe, vision
from .honoured import refuse_unused


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line (the error contract), naming the subcommand."""

    def error(self, message):
        sub = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        self.exit(2, f"pbdcae-gen: error: {sub}{message} (see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="pbdcae-gen", description="PB-DCAE encoder -> Vitis HLS C++ generator")
    ap.add_argument("--debug", action="store_true", help="show the traceback of an internal error (or PBDCAE_DEBUG=1)")
    sub = ap.add_subparsers(dest="command", required=True)
    data = sub.add_parser("data", help="demonstration files: synthesize, import, show").add_subparsers(
        dest="data_command", required=True)
    tr = sub.add_parser("train", help="training").add_subparsers(dest="train_command", required=True)
    ev = sub.add_parser("eval", help="evaluation").add_subparsers(dest="eval_command", required=True)
    rc = sub.add_parser("recipe", help="named recipes: the whole study in one command (pbdcae_gen/recipes.py)"
                        ).add_subparsers(dest="recipe_command", required=True)
    bench = sub.add_parser("bench", help="speed measurements").add_subparsers(dest="bench_command", required=True)
    groups = {"top": sub, "data": data, "train": tr, "eval": ev, "recipe": rc, "bench": bench}
    for group in (hardware, demos, vision, motion, recipe, policy):
        group.register(groups)
    ap.set_defaults(runner=run_step)  # the command runner recipes are given (cli/recipe.py)
    return ap


def _one_line(text: str) -> str:
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _option(name: str, ap: argparse.ArgumentParser):
    """The option of some subcommand whose dest is `name` (dests are unique across subcommands)."""
    todo = [ap]
    while todo:
        for action in todo.pop()._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo.extend(action.choices.values())
            elif action.dest == name and action.option_strings:
                return action
    return None


def _as_flags(message: str, ap: argparse.ArgumentParser) -> str:
    """A library error names the setting ("backend 'x': expected ..."); the user typed a flag, so
    one that begins with a setting of some subcommand is shown with that flag (--backend 'x': ...).
    A switch's value is the flag itself ("force True: ..." -> "--force: ...").  A hint names a
    setting in backquotes ("(`resume` continues it)"), shown as its flag too (--resume)."""
    m = re.match(r"([a-z][a-z_]*)(?= ['\"\d/-]| [\w./=-]+:|=)", message)     # a name, then its value
    action = _option(m.group(1), ap) if m else None
    if action is not None:
        rest = message[m.end():]
        if isinstance(action, argparse._StoreTrueAction) and rest.startswith(" True:"):
            rest = rest[len(" True"):]
        message = max(action.option_strings, key=len) + rest

    def hint(h: re.Match) -> str:
        named = _option(h.group(1), ap)
        return max(named.option_strings, key=len) if named is not None else h.group(0)
    return re.sub(r"`([a-z][a-z_]*)`", hint, message)


def run_step(argv: list[str]) -> int:
    """One command for a recipe: its errors are raised, not printed, so that the recipe ends with
    one line naming the step and the error (main printed the step's line and then the recipe's)."""
    ap = parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:                   # the recipe's own argv is wrong: a bug, not the user's
        raise RuntimeError(f"pbdcae-gen {' '.join(argv)}: usage error {exc.code}") from None
    try:
        refuse_unused(args, ap)
        args.func(args)
    except NothingToDo as exc:                  # a finished step resumed: done
        print(f"pbdcae-gen: {_as_flags(_one_line(exc), ap)}")
    except (PbdcaeError, BundleError, FrameError, LstmFileError) as exc:
        raise PbdcaeError(_as_flags(_one_line(exc), ap) or type(exc).__name__) from None
    return 0


def main(argv: list[str] | None = None) -> int:
    """The error boundary: user and environment errors end as one line on stderr, exit 2;
    anything else as one line naming an internal error, exit 3 (--debug: the traceback)."""
    ap = parser()
    args = ap.parse_args(argv)
    try:
        refuse_unused(args, ap)                 # an option the chosen mode would ignore (cli/honoured.py)
        args.func(args)
    except NothingToDo as exc:                  # a finished run resumed: not an error
        print(f"pbdcae-gen: {_as_flags(_one_line(exc), ap)}")
        return 0
    except (PbdcaeError, BundleError, FrameError, LstmFileError) as exc:
        print(f"pbdcae-gen: error: {_as_flags(_one_line(exc), ap) or type(exc).__name__}", file=sys.stderr)
        return 2
    except OSError as exc:                      # permissions, missing folders, a full disk, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pbdcae-gen: error: {where}{exc.strerror or _one_line(exc) or type(exc).__name__}", file=sys.stderr)
        return 2
    except MemoryError:
        print("pbdcae-gen: error: out of memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pbdcae-gen: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:                    # a bug: say so in one line, trace on request
        if args.debug or os.environ.get("PBDCAE_DEBUG"):
            traceback.print_exc()
        print(f"pbdcae-gen: internal error: {type(exc).__name__}: {_one_line(exc)[:300]} "
              f"(run with --debug for the traceback; please report it)", file=sys.stderr)
        return 3
    return 0
