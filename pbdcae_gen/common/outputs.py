"""An output never destroys an input: refused when it is, contains or lies inside one."""
from __future__ import annotations

from pathlib import Path

from .errors import PbdcaeError


def check_output(output, inputs, option: str = "-o") -> None:
    """Raises if `output` is one of `inputs`, holds one of them, or lies inside an input folder."""
    if output is None:
        return
    out = Path(output).resolve()
    for inp in inputs:
        if inp is None:
            continue
        src = Path(inp).resolve()
        if out == src:
            raise PbdcaeError(f"{option} {output}: is the input {inp}; writing it would destroy it")
        if out in src.parents:
            raise PbdcaeError(f"{option} {output}: contains the input {inp}; replacing it would destroy it")
        if src.is_dir() and src in out.parents:
            raise PbdcaeError(f"{option} {output}: lies inside the input {inp}; write outside it")
