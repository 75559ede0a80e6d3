"""What the two trainers (vision.train, motion.train) share: the checks of their
common settings, the learning-rate schedule, and how a run folder is started
or resumed."""
from __future__ import annotations

import dataclasses
import fcntl
import math
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass

from .errors import PbdcaeError
from .atomic import write_json_atomic
from .runlog import check_resume_settings

LR_SCHEDULES = ("constant", "cosine")


@dataclass(kw_only=True)
class RunSettings:
    """The settings both trainers take; each trainer's dataclass adds its own (keywords only)."""
    data: str
    output: str                      # the run folder
    epochs: int
    batch_size: int
    lr: float = 1e-3
    lr_schedule: str = "constant"    # or "cosine": lr -> lr_min over all epochs, per step
    lr_min: float = 0.0
    seed: int = 0
    device: str = "auto"
    threads: int = 0                 # torch CPU threads; 0: torch's default
    resume: bool = False             # continue the run in `output`
    force: bool = False              # restart, replacing an existing run
    progress: bool = True


def check_common_settings(s, min_batch: int = 1) -> None:
    """epochs, batch_size, lr, lr_schedule, lr_min, seed, threads of a settings dataclass.  Like
    every library error about a setting, each message begins with the setting's field name and
    value; the CLI shows that name as its flag (cli/__init__.py: _as_flags)."""
    if s.epochs < 1:
        raise PbdcaeError(f"epochs {s.epochs}: expected >= 1")
    if s.batch_size < min_batch:
        raise PbdcaeError(f"batch_size {s.batch_size}: expected >= {min_batch}")
    if not s.lr > 0:
        raise PbdcaeError(f"lr {s.lr}: expected > 0")
    if s.lr_schedule not in LR_SCHEDULES:
        raise PbdcaeError(f"lr_schedule {s.lr_schedule!r}: expected one of {', '.join(LR_SCHEDULES)}")
    if not 0 <= s.lr_min <= s.lr:
        raise PbdcaeError(f"lr_min {s.lr_min}: expected 0 <= lr_min <= lr ({s.lr})")
    refuse_unused_settings(s, [("lr_min", s.lr_schedule == "cosine", "`lr_schedule` cosine (a constant rate "
                                                                        "has no minimum)")])
    if s.seed < 0:
        raise PbdcaeError(f"seed {s.seed}: expected >= 0")
    if s.threads < 0:
        raise PbdcaeError(f"threads {s.threads}: expected >= 0 (0: torch's default)")


def scheduled_lr(lr: float, lr_min: float, schedule: str, step: int, total_steps: int) -> float:
    """The learning rate of a step: a function of the step alone, so --resume continues it exactly.
    constant: lr; cosine: lr -> lr_min over total_steps, per step."""
    if schedule == "constant":
        return lr
    t = min(step / max(total_steps, 1), 1.0)
    return lr_min + 0.5 * (lr - lr_min) * (1.0 + math.cos(math.pi * t))


def check_run_start(s, checkpoint: str, settings: dict, must_match: tuple) -> None:
    """--resume: the run folder's run.json must agree with `settings` on `must_match` (and on
    epochs under a cosine schedule, which spans the run's epochs: more epochs would bend the
    part already trained).  Otherwise an existing checkpoint needs --force."""
    if s.resume:
        defaults = {f.name: f.default for f in dataclasses.fields(s) if f.default is not dataclasses.MISSING}
        check_resume_settings(s.output, settings, must_match + (("epochs",) if s.lr_schedule == "cosine" else ()),
                              defaults)
        remove_stale_checkpoint_temporaries(s.output)
        return
    if os.path.exists(checkpoint) and not s.force:
        raise PbdcaeError(f"{checkpoint}: already exists (use `resume` to continue the run or `force` to restart)")


def checkpoint_replacing(s):
    """The `replace` flag of a run's successive checkpoint saves: a new run's first one is
    create-or-fail (a checkpoint another writer made after check_run_start is refused, not
    replaced, as exports are); --resume, --force and the run's own later saves replace."""
    yield bool(s.resume or s.force)
    while True:
        yield True


def remove_stale_checkpoint_temporaries(run_dir: str) -> list[str]:
    """Partial `.ckpt-*.pt` files a killed save left in the run folder (only a training run
    writes there, and one at a time), removed before this run saves its own."""
    removed = []
    if os.path.isdir(run_dir):
        for name in os.listdir(run_dir):
            if name.startswith(".ckpt-") and name.endswith(".pt"):
                os.unlink(os.path.join(run_dir, name))
                removed.append(name)
    return removed


def write_run_settings(s, settings: dict) -> None:
    """run.json of a new run: the settings a later --resume must agree with."""
    os.makedirs(s.output, exist_ok=True)
    write_json_atomic(os.path.join(s.output, "run.json"), settings)


RUN_LOCK = ".run.lock"


@contextmanager
def cleanup_failed_start(s, checkpoint: str, lock: bool = True):
    """The whole of one training run in its folder.  It holds an exclusive lock on the folder's
    `.run.lock` (flock: the kernel drops it when the process dies, so a killed run leaves no
    stale lock), so that a second run started in the same folder -- fresh, --force or --resume --
    is refused at once instead of both writing run.json and the loser failing at its first
    checkpoint.  A new run that fails before its first checkpoint leaves no run folder behind
    (a failure later keeps the folder: its last checkpoint resumes).  lock=False: a rank of a
    distributed run other than the first (the first one holds the lock for all)."""
    existed = os.path.exists(s.output)
    fd = None
    try:
        if lock:
            fd = _lock_run_folder(s.output)
        yield
    except BaseException:
        # a folder this run made goes again (a --resume of a folder that was not there too)
        if fd is not None and not existed and not os.path.exists(checkpoint):
            shutil.rmtree(s.output, ignore_errors=True)
        raise
    finally:
        if fd is not None:
            _unlock_run_folder(s.output, fd)


def _lock_run_folder(run_dir: str) -> int:
    """The locked descriptor of run_dir/.run.lock.  The holder unlinks the file when it ends (a
    run leaves its folder as it found it), so a lock taken on a file that was unlinked meanwhile
    is let go and taken again on the new one (the inode check)."""
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise PbdcaeError(f"{run_dir}: exists and is not a folder (expected a run folder)")
    path = os.path.join(run_dir, RUN_LOCK)
    for _ in range(100):
        try:
            os.makedirs(run_dir, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise PbdcaeError(f"{path}: cannot open the run folder's lock ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise PbdcaeError(f"{run_dir}: another training run is in progress in this folder "
                              f"(it holds {RUN_LOCK}); wait for it to end or train into another folder") from None
        try:
            same = os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)
    raise PbdcaeError(f"{path}: the lock file keeps being replaced; is another program writing there?")


def _unlock_run_folder(run_dir: str, fd: int) -> None:
    try:
        os.unlink(os.path.join(run_dir, RUN_LOCK))
    except OSError:
        pass                        # the folder went (a failed start removed it) or is read-only now
    os.close(fd)


def restore_train_state(ckpt: str, ts, opt, state: dict, epochs: int, steps_per_epoch: int | None = None) -> None:
    """--resume: the checkpoint's train_state into the optimizer and `state` (the trainer's
    counters, as defaults), every field checked first, so that a malformed one is a line naming
    it rather than an error inside torch (or an epoch silently skipped)."""
    if not isinstance(ts, dict):
        raise PbdcaeError(f"{ckpt}: train_state is a {type(ts).__name__}, expected a dict")
    for key, default in state.items():
        v = ts.get(key)
        if isinstance(default, int):
            ok = isinstance(v, int) and not isinstance(v, bool) and v >= 0
            expected = "an integer >= 0"
        else:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            expected = "a finite number"
        if not ok:
            raise PbdcaeError(f"{ckpt}: train_state.{key} is {v!r}, expected {expected}")
    if steps_per_epoch is not None and "step_in_epoch" in state and ts["step_in_epoch"] >= steps_per_epoch:
        raise PbdcaeError(f"{ckpt}: train_state.step_in_epoch is {ts['step_in_epoch']}, expected < "
                          f"{steps_per_epoch} (the steps of one epoch)")
    if ts["epoch"] > epochs:
        raise PbdcaeError(f"epochs {epochs}: the run in {os.path.dirname(ckpt) or '.'} has already trained "
                          f"{ts['epoch']} epochs; nothing to do (give `epochs` > {ts['epoch']} to continue it)")
    optim = ts.get("optimizer")
    groups = optim.get("param_groups") if isinstance(optim, dict) else None
    if not (isinstance(groups, list) and groups and isinstance(optim.get("state"), dict)):
        raise PbdcaeError(f"{ckpt}: train_state.optimizer is not an optimizer state (expected a dict with "
                          f"'state' and a non-empty list 'param_groups')")
    try:
        opt.load_state_dict(optim)
    except (ValueError, KeyError, TypeError, AttributeError, IndexError, RuntimeError) as exc:
        raise PbdcaeError(f"{ckpt}: train_state.optimizer does not fit this run's parameters "
                          f"({(str(exc).splitlines() or [type(exc).__name__])[0][:160]})") from None
    state.update({k: ts[k] for k in state})
    if ts["epoch"] == epochs:               # finished: training zero epochs would report a NaN PSNR/loss
        from .errors import NothingToDo
        raise NothingToDo(f"{os.path.dirname(ckpt) or '.'}: already trained its {epochs} epochs; nothing to do "
                          f"(give `epochs` > {epochs} to continue it)")


def refuse_unused_settings(s, rules) -> None:
    """rules: (field, whether the run uses it, what it needs).  A field set to other than its
    default that the run would not use is refused, naming it and what it needs: a setting that
    does nothing is a mistake the user should hear of (`--chunk-weight 2` without `--chunk`)."""
    defaults = {f.name: f.default for f in dataclasses.fields(s)}
    for name, used, needs in rules:
        value = getattr(s, name)
        if not used and value != defaults[name]:
            raise PbdcaeError(f"{name} {value!r}: used only with {needs}; expected it left out")
