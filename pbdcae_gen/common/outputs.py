"""An output never destroys an input: refused when it is, contains or lies inside one.  An
output that is itself a symbolic link is refused too: writing through it would change the
folder or file it points to (which may be anything), and replacing it would surprise whoever
made it; the user names the target, or removes the link."""
from __future__ import annotations

import errno
import os
from pathlib import Path

from .errors import PbdcaeError


def resolved(path, what: str) -> Path:
    """Path(path).resolve(), with a symlink loop (A -> B -> A) refused in one line: resolve()
    raises RuntimeError for it, which is no user error to the CLI."""
    try:
        return Path(path).resolve()
    except RuntimeError:
        raise PbdcaeError(f"{what}: a symbolic link loop (expected a file or folder, or a link to one)") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise PbdcaeError(f"{what}: a symbolic link loop (expected a file or folder, "
                              f"or a link to one)") from None
        raise


def check_output(output, inputs, option: str = "-o") -> None:
    """Raises if `output` is one of `inputs`, holds one of them, or lies inside an input folder
    (or if either is a symbolic link loop)."""
    if output is None:
        return
    out = resolved(output, f"{option} {output}")
    if os.path.islink(output):
        raise PbdcaeError(f"{option} {output}: a symbolic link (to {os.readlink(output)}); expected a path of its "
                          f"own (writing would go through the link or replace it: give the target, or remove the link)")
    for inp in inputs:
        if inp is None:
            continue
        src = resolved(inp, str(inp))
        if out == src:
            raise PbdcaeError(f"{option} {output}: is the input {inp}; writing it would destroy it")
        if out in src.parents:
            raise PbdcaeError(f"{option} {output}: contains the input {inp}; replacing it would destroy it")
        if src.is_dir() and src in out.parents:
            raise PbdcaeError(f"{option} {output}: lies inside the input {inp}; write outside it")
