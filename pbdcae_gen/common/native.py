"""Everything that compiles C++ on the host: the compiler, the Xilinx ap_types and pybind11
headers, parallel compile jobs, the build cache and loading a built pybind11 module.  The C-sim
(hls/csim.py), the cycle model (hls/dataflow.py) and the CPU encoder (runtime/cpu_encoder.py)
build through it; hw_dir() finds the C++ sources they compile.  No torch import."""
from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from .errors import PbdcaeError

_loaded: dict[str, object] = {}


def hw_dir() -> Path:
    """hw/ of the source tree (editable install), else the copy inside the wheel."""
    repo = Path(__file__).resolve().parents[2] / "hw"
    if (repo / "hls_templates").is_dir():
        return repo
    return Path(__file__).resolve().parents[1] / "_hw"


def compiler(what: str) -> str:
    """$CXX (default g++); a one-line error naming `what` needs it when it is missing."""
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise PbdcaeError(f"{what} needs a C++ compiler: {cxx!r} not found (set CXX)")
    return cxx


def python_includes() -> list[str]:
    """-isystem flags of pybind11 and of this Python's headers (every pybind11 module)."""
    return ["-isystem", pybind11_include(), "-isystem", sysconfig.get_paths()["include"]]


def extension_suffix() -> str:
    return sysconfig.get_config_var("EXT_SUFFIX") or ".so"


def ap_types_include() -> tuple[Path, bool]:
    """(folder with ap_int.h, is_vitis).  $XILINX_HLS/include when set, else the
    Apache-2.0 ap_types copy inside the hls4ml wheel, found without importing hls4ml."""
    xilinx = os.environ.get("XILINX_HLS")
    if xilinx:
        inc = Path(xilinx) / "include"
        if not (inc / "ap_int.h").is_file():
            raise PbdcaeError(f"XILINX_HLS={xilinx}: no include/ap_int.h there")
        return inc, True
    spec = importlib.util.find_spec("hls4ml")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            inc = Path(loc) / "templates" / "vivado" / "ap_types"
            if (inc / "ap_int.h").is_file():
                return inc, False
    raise PbdcaeError("C-sim needs the Xilinx ap_types headers: set XILINX_HLS, or install the csim extra "
                      "(pip install -e '.[csim]', which brings the hls4ml wheel that carries them)")


def pybind11_include() -> str:
    spec = importlib.util.find_spec("pybind11")
    if spec is None:
        raise PbdcaeError("C-sim binding needs pybind11: pip install -e '.[csim]'")
    import pybind11  # noqa: PLC0415  (header-only helper, imported only for its include path)
    return pybind11.get_include()


# -Wall -Wextra stay on for our code.  The two uninitialized warnings are off:
# at -O2 g++ reports the default constructor of Xilinx's ap_private (it masks
# the unused bits of a value it has not set yet) at every inlining site.
WARNINGS = ["-Wall", "-Wextra", "-Wno-unknown-pragmas", "-Wno-uninitialized", "-Wno-maybe-uninitialized"]


def digest(parts: list[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()


SOURCE_SUFFIXES = (".py", ".h", ".hpp", ".cpp", ".j2", ".tcl")


@functools.lru_cache(maxsize=None)
def source_digest(*roots: Path) -> str:
    """sha256 over the names and bytes of the source files under `roots` (folders or files): a cache entry made by
    other generator code or templates is another entry (once per process: sources do not change
    under a running command)."""
    parts = []
    for root in map(Path, roots):
        files = [root] if root.is_file() else sorted(root.rglob("*"))
        for f in files:
            if f.is_file() and f.suffix in SOURCE_SUFFIXES and "__pycache__" not in f.parts:
                parts += [f.name.encode() if f == root else str(f.relative_to(root)).encode(), f.read_bytes()]
    return digest(parts)


def file_digest(path: str, chunk: int = 1 << 20) -> str:
    """sha256 of a file's bytes, read in pieces (demonstration files run to gigabytes)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def compiler_id(cxx: str) -> bytes:
    return subprocess.run([cxx, "--version"], capture_output=True).stdout + sys.version.encode()


def run_jobs(jobs: list[list[str]], parallel: int, log: Path | None = None, what: str = "C-sim build") -> None:
    """Run compiler commands, at most `parallel` at once; output appended to log."""
    running: list[tuple[subprocess.Popen, list[str]]] = []
    pending = list(jobs)
    failure = None
    outputs = []
    while pending or running:
        while pending and len(running) < parallel and failure is None:
            cmd = pending.pop(0)
            running.append((subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True), cmd))
        if not running:
            break
        proc, cmd = running.pop(0)
        out, _ = proc.communicate()
        outputs.append(f"$ {' '.join(cmd)}\n{out}")
        if proc.returncode != 0 and failure is None:
            failure = (cmd, out)
    if log is not None:
        with open(log, "a") as fh:
            fh.write("\n".join(outputs))
    if failure:
        cmd, out = failure
        lines = [ln for ln in out.splitlines() if "error" in ln.lower()] or out.splitlines()
        where = f" (full log: {log})" if log else ""
        raise PbdcaeError(f"{what} failed: {cmd[-1]}: {(lines or ['?'])[0].strip()}{where}")


def cache_dir() -> Path:
    return Path(os.environ.get("PBDCAE_CACHE") or Path.home() / ".cache" / "pbdcae")


def load_extension(path: Path, name: str):
    """Import a compiled pybind11 module from a file (once per file and process)."""
    key = str(path)
    if key not in _loaded:
        # Every file defines PyInit_<name>.  pybind11 caches modules by spec name, so each file
        # gets its own dotted name ending in <name>.
        dotted = f"{path.name.split('.')[0]}.{name}"
        loader = importlib.machinery.ExtensionFileLoader(dotted, key)
        spec = importlib.util.spec_from_file_location(dotted, key, loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        _loaded[key] = module
    return _loaded[key]


def host_extension(source: Path, name: str, extra_flags: tuple = (), depends: tuple = ()):
    """A host-side pybind11 module (the cycle model, the CPU encoder) compiled once per
    source/compiler/Python/pybind11 version into cache_dir(), then imported.  depends: the
    headers it includes (their bytes are part of the cache key)."""
    cxx = compiler(source.name)
    flags = ["-std=c++14", "-O2", *WARNINGS, *extra_flags, "-fPIC", "-fvisibility=hidden", "-shared",
             *python_includes()]
    key = digest([source.read_bytes(), *(Path(d).read_bytes() for d in depends), " ".join(flags).encode(),
                   compiler_id(cxx)])
    final = cache_dir() / f"{name}-{key[:16]}{extension_suffix()}"
    if not final.is_file():
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=final.parent))
        log = cache_dir() / f"{name}-build.log"          # kept: the error names it
        log.unlink(missing_ok=True)
        try:
            run_jobs([[cxx, *flags, str(source), "-o", str(tmp / final.name)]], 1, log, f"build of {source.name}")
            os.replace(tmp / final.name, final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return load_extension(final, name)
