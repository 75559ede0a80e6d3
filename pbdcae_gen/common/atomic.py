"""Writing a file so that it appears complete or not at all: into a temporary name
beside it, then rename.  The one place for that pattern."""
from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import os
import re
import shutil
import socket
import tempfile
from contextlib import contextmanager

from .errors import PbdcaeError


def usual_mode(path: str) -> None:
    """mkstemp creates 0600 files; results get the mode the user's umask gives a new file."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


# ------------------------------------------------------------------ errors of an output
# errno values that are the output's (its file system), whichever file the OSError names: a
# copy that fills the disk names its *source*, shutil.copytree a list of them.
_OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}


def _errno_of(exc: OSError) -> tuple[int | None, str | None]:
    if isinstance(exc, shutil.Error) and exc.args and isinstance(exc.args[0], list):
        for entry in exc.args[0]:           # (src, dst, "[Errno 28] No space left on device: ...")
            m = re.search(r"\[Errno (\d+)\]", str(entry[-1]) if isinstance(entry, tuple) else str(entry))
            if m:
                return int(m.group(1)), str(entry[1]) if isinstance(entry, tuple) and len(entry) > 1 else None
        return None, None
    return exc.errno, (str(exc.filename) if exc.filename is not None else None)


def _inside(path: str | None, folder: str | None) -> bool:
    if not path or not folder:
        return False
    p, f = os.path.abspath(path), os.path.abspath(folder)
    return p == f or p.startswith(f.rstrip(os.sep) + os.sep)


@contextmanager
def naming_output(out: str, what: str, tmp_of=lambda: None):
    """An OSError of writing `out` (a full disk, a read-only file system, or any error on its
    temporary `tmp_of()`) becomes one PbdcaeError naming `out` -- not the temporary, nor the
    input file a copy was reading.  Other OSErrors (an unreadable input) pass unchanged."""
    try:
        yield
    except FileExistsError:
        raise
    except OSError as exc:
        code, name = _errno_of(exc)
        if code in _OUTPUT_ERRNOS or _inside(name, tmp_of()) or (name is not None and _inside(name, str(out))):
            reason = os.strerror(code) if code else (exc.strerror or str(exc))
            raise PbdcaeError(f"{out}: cannot write the {what}: {reason}") from None
        raise


# ------------------------------------------------------------------ temporaries of a writer
def _host_tag() -> str:
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def temporary_prefix(out: str) -> str:
    """The name every writer's temporary beside `out` starts with: `.NAME.tmp-p<pid>h<host>-`.
    The writer's process id and host let the next writer of `out` tell one that is still running
    from one that a kill left (temporaries_of)."""
    return f".{os.path.basename(out)}.tmp-p{os.getpid()}h{_host_tag()}-"


_TAG = re.compile(r"\.tmp-p(\d+)h([0-9a-f]{8})-")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                  # another user's: it is there
        return True
    return True


def temporaries_of(out: str) -> tuple[list[str], list[str], list[str]]:
    """(live, dead, unknown) temporaries beside `out`: of a writer still running on this host,
    of one that is gone (a kill), and ones whose writer cannot be told (another host, an older
    version's name, a replaced folder's `.old-`)."""
    live, dead, unknown = [], [], []
    for path in stale_temporaries(out):
        m = _TAG.search(os.path.basename(path))
        if m is None or m.group(2) != _host_tag():
            unknown.append(path)
        elif _alive(int(m.group(1))):
            live.append(path)
        else:
            dead.append(path)
    return live, dead, unknown


def clear_temporaries(out: str, what: str, echo=print) -> None:
    """Before writing `out`: a temporary a killed writer left is removed (and named), one of a
    writer still running is named as such, one that cannot be told is named."""
    live, dead, unknown = temporaries_of(out)
    for path in dead:
        try:
            shutil.rmtree(path) if os.path.isdir(path) and not os.path.islink(path) else os.unlink(path)
        except FileNotFoundError:
            continue
        except OSError as exc:
            echo(f"note: {path} is left from an earlier interrupted {what} and could not be removed "
                 f"({exc.strerror or exc})")
            continue
        echo(f"note: removed {path}, left from an earlier interrupted {what}")
    for path in live:
        echo(f"note: another {what} of {out} is in progress (its temporary {path})")
    for path in unknown:
        echo(f"note: {path} is left from an earlier {what} (its writer cannot be told); "
             f"remove it when no {what} is running")


@contextmanager
def atomic_path(path: str, prefix: str = ".tmp-", suffix: str = "", replace: bool = True, what: str = "file"):
    """with atomic_path("out.json", suffix=".json") as tmp: write tmp  -> renamed to out.json on
    success, removed on any exception (a kill leaves at most a dot-file, never a partial `path`).
    replace=False publishes create-or-fail (a hard link: FileExistsError if `path` appeared).
    A full disk or a read-only folder is one PbdcaeError naming `path` (as the `what`)."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = None
    with naming_output(path, what, lambda: tmp):
        try:
            os.makedirs(folder, exist_ok=True)
        except FileExistsError:             # not another writer's file: a file where the folder should be
            raise PbdcaeError(f"{path}: {folder} is a file, not a folder (expected a folder to write into)") from None
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
        os.close(fd)
        try:
            yield tmp
            usual_mode(tmp)
            if replace:
                os.replace(tmp, path)
            else:
                publish_file(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def publish_file(tmp: str, path: str) -> None:
    """Create-or-fail: `path` appears complete, or FileExistsError if another writer made it."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise
    except OSError:                  # a file system without hard links: the plain rename
        if os.path.exists(path):
            raise FileExistsError(17, "already exists", path) from None
        os.rename(tmp, path)
        return
    os.unlink(tmp)


def read_json(path, expected: str = ""):
    """A JSON file's value; unreadable or malformed, one PbdcaeError naming the file (and, where
    given, what the reader expected there)."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PbdcaeError(f"{path}: not readable JSON ({exc}){'; ' + expected if expected else ''}") from None


def write_json_atomic(path: str, data, sort_keys: bool = True) -> None:
    with atomic_path(path, suffix=".json") as tmp, open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=sort_keys)
        f.write("\n")


def save_figure_atomic(fig, path: str, replace: bool = True) -> None:
    """A matplotlib figure as PNG."""
    with atomic_path(path, prefix=".fig-", suffix=".png", replace=replace) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


# ------------------------------------------------------------------ folders
_RENAME_NOREPLACE, _RENAME_EXCHANGE, _AT_FDCWD = 1, 2, -100


def _renameat2(src: str, dst: str, flags: int) -> bool:
    """Linux renameat2(2); False where the C library or file system lacks it."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL):          # no renameat2, or not on this file system
        return False
    raise OSError(err, os.strerror(err), dst)


def usual_dir_mode(path: str) -> None:
    """mkdtemp makes 0700 folders; published ones get the mode the umask gives a new folder."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o777 & ~umask)


def publish_dir(tmp: str, out: str, replace: bool) -> None:
    """Moves the finished folder tmp to out in one step.  Without `replace`, out must not exist
    (create-or-fail: of two writers, one wins and the other gets FileExistsError); with it, the
    old folder and the new swap places atomically and the old one is then deleted, so out holds
    the old or the new folder at every instant.  Falls back to rename where renameat2 is missing."""
    usual_dir_mode(tmp)
    if not os.path.lexists(out):         # lexists: a dangling link is there, not "created meanwhile"
        if _renameat2(tmp, out, _RENAME_NOREPLACE):
            return
        if os.path.lexists(out):                    # the fallback's check-then-rename window
            raise FileExistsError(17, "already exists", out)
        os.rename(tmp, out)
        return
    if not replace:
        raise FileExistsError(17, "already exists", out)
    if _renameat2(tmp, out, _RENAME_EXCHANGE):      # tmp now holds the old folder (or the old link)
        _remove(tmp)
        return
    old = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.old-", dir=os.path.dirname(os.path.abspath(out)))
    os.replace(out, os.path.join(old, "x"))
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def _remove(path: str) -> None:
    """A replaced output: a folder is deleted, a link (or file) unlinked, never what it points to."""
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    elif os.path.lexists(path):
        os.unlink(path)


@contextmanager
def staged_dir(out: str, replace: bool, what: str = "folder", echo=print):
    """with staged_dir(out, replace) as tmp: fill the folder tmp -> published as out (publish_dir)
    when the block ends, removed if it raises.  Another writer's out appearing meanwhile is one
    PbdcaeError naming out (create-or-fail without `replace`); a full disk or a read-only folder
    is one naming out (as the `what`).  Temporaries an earlier writer left: clear_temporaries."""
    parent = os.path.dirname(os.path.abspath(out))
    tmp = None
    with naming_output(out, what, lambda: tmp):
        os.makedirs(parent, exist_ok=True)
        clear_temporaries(out, what, echo)
        tmp = tempfile.mkdtemp(prefix=temporary_prefix(out), dir=parent)
        try:
            yield tmp
            try:
                publish_dir(tmp, out, replace=replace)
            except FileExistsError:
                raise PbdcaeError(f"{out}: already exists (created meanwhile; use `force` to replace it)") from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def stale_temporaries(out: str) -> list[str]:
    """Dot-folders an earlier, killed writer of `out` left beside it."""
    folder = os.path.dirname(os.path.abspath(out))
    base = os.path.basename(out)
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return sorted(os.path.join(folder, n) for n in names
                  if n.startswith(f".{base}.tmp-") or n.startswith(f".{base}.old-"))


@contextmanager
def output_folder(path: str | None, what: str):
    """with output_folder(out, "evaluation"): write files into the folder `out`  -> if the block
    fails, the files it added are removed again, and the folder if it made it, so a failed command
    leaves no half-written result (each file is itself written atomically: one that replaced an
    older one with --force is complete).  A full disk is one PbdcaeError naming `out`."""
    if path is None:
        yield
        return
    if os.path.lexists(path) and not os.path.isdir(path):      # said before any work, not as "File exists"
        raise PbdcaeError(f"{path}: exists and is not a folder (expected a folder for the {what}; "
                          f"`force` replaces files inside a folder, never a file by a folder)")
    existed = os.path.isdir(path)
    before = set(os.listdir(path)) if existed else set()
    try:
        with naming_output(path, what):
            yield
    except BaseException:
        if os.path.isdir(path) and not os.path.islink(path):
            for name in set(os.listdir(path)) - before:
                p = os.path.join(path, name)
                try:
                    shutil.rmtree(p) if os.path.isdir(p) and not os.path.islink(p) else os.unlink(p)
                except OSError:
                    pass
            if not existed:
                try:
                    os.rmdir(path)
                except OSError:
                    pass
        raise


@contextmanager
def resumable_folder(folder: str, state_file: str):
    """with resumable_folder(dir, "recipe.json"): the steps of a resumable command (a recipe,
    DAgger) -> a folder this call made that fails while it holds nothing but its state file is
    removed again (a failed start leaves nothing, as a training run's does); one with work in it
    stays for --resume."""
    existed = os.path.exists(folder)
    try:
        yield
    except BaseException:
        if not existed and os.path.isdir(folder) and not os.path.islink(folder):
            held = [os.path.relpath(os.path.join(dp, f), folder) for dp, _, fs in os.walk(folder) for f in fs]
            if held in ([], [state_file]):
                shutil.rmtree(folder, ignore_errors=True)
        raise
