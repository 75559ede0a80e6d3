"""Writing a file so that it appears complete or not at all: into a temporary name
beside it, then rename.  The one place for that pattern."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager


def usual_mode(path: str) -> None:
    """mkstemp creates 0600 files; results get the mode the user's umask gives a new file."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextmanager
def atomic_path(path: str, prefix: str = ".tmp-", suffix: str = ""):
    """with atomic_path("out.json", suffix=".json") as tmp: write tmp  -> renamed to out.json on
    success, removed on any exception (a kill leaves at most a dot-file, never a partial `path`)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    os.close(fd)
    try:
        yield tmp
        usual_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str, data, sort_keys: bool = True) -> None:
    with atomic_path(path, suffix=".json") as tmp, open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=sort_keys)
        f.write("\n")


def save_figure_atomic(fig, path: str) -> None:
    """A matplotlib figure as PNG."""
    with atomic_path(path, prefix=".fig-", suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
