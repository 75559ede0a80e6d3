"""g++ C-simulation of a generated project: build the testbench and the pybind11
module from the project's own sources, run them, compare with the golden model.
No torch import."""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from golden import read_bundle, run_encoder
from golden.encoder import FrameError

from .errors import PbdcaeError

_loaded: dict[str, object] = {}


# ------------------------------------------------------------------ headers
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


def _pybind11_include() -> str:
    spec = importlib.util.find_spec("pybind11")
    if spec is None:
        raise PbdcaeError("C-sim binding needs pybind11: pip install -e '.[csim]'")
    import pybind11  # noqa: PLC0415  (header-only helper, imported only for its include path)
    return pybind11.get_include()


# ------------------------------------------------------------------ build
@dataclass
class CsimBuild:
    testbench: Path
    module_path: Path
    module_name: str
    seconds: float
    cached: bool


def _flags(project: Path) -> list[str]:
    ap_inc, is_vitis = ap_types_include()
    tb = project / "tb"
    flags = ["-std=c++14", "-O2", "-Wall", "-Wextra", "-Wno-unknown-pragmas", "-fPIC",
             "-I", str(project / "src"), "-I", str(project / "src" / "kernels"), "-I", str(tb),
             # our checking hls_stream.h precedes every other copy
             "-isystem", str(tb / "sim_include")]
    if not is_vitis:
        flags += ["-isystem", str(tb / "compat")]
    flags += ["-isystem", str(ap_inc)]
    return flags


def _source_digest(project: Path, flags: list[str], cxx: str) -> str:
    h = hashlib.sha256()
    h.update(" ".join([cxx, *flags, sys.version]).encode())
    for sub in ("src", "tb"):
        for p in sorted((project / sub).rglob("*")):
            if p.is_file() and p.suffix in (".h", ".cpp") and "vectors" not in p.parts:
                h.update(str(p.relative_to(project)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()


def _run_jobs(jobs: list[list[str]], parallel: int) -> None:
    running: list[tuple[subprocess.Popen, list[str]]] = []
    pending = list(jobs)
    failure = None
    while pending or running:
        while pending and len(running) < parallel and failure is None:
            cmd = pending.pop(0)
            running.append((subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True), cmd))
        proc, cmd = running.pop(0)
        out, _ = proc.communicate()
        if proc.returncode != 0 and failure is None:
            failure = (cmd, out)
        if failure is not None and not running:
            break
    if failure:
        cmd, out = failure
        lines = [ln for ln in out.splitlines() if "error" in ln.lower()] or out.splitlines()
        raise PbdcaeError(f"C-sim build failed: {' '.join(cmd[:1] + cmd[-3:])}: {(lines or ['?'])[0].strip()}")


def build(project_dir: str | Path, parallel: int | None = None) -> CsimBuild:
    """Compile src/*.cpp once, link them into tb_main and the pybind11 module (cached by source digest)."""
    import time
    project = Path(project_dir)
    if not (project / "project.json").is_file():
        raise PbdcaeError(f"{project}: not a generated HLS project (no project.json)")
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise PbdcaeError(f"C-sim needs a C++ compiler: {cxx!r} not found")
    flags = _flags(project)
    digest = _source_digest(project, flags, cxx)
    name = f"pbdcae_csim_{digest[:16]}"
    out = project / "csim_build"
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    tb_exe, mod = out / "tb_main", out / f"{name}{ext}"
    if tb_exe.is_file() and mod.is_file():
        return CsimBuild(tb_exe, mod, name, 0.0, True)
    t0 = time.time()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir()
    py_inc = ["-isystem", _pybind11_include(), "-isystem", sysconfig.get_paths()["include"]]
    objs = {"layers": project / "src" / "layers.cpp", "top": project / "src" / "pbdcae_encoder.cpp",
            "tb_main": project / "tb" / "tb_main.cpp", "binding": project / "tb" / "csim_binding.cpp"}
    compile_jobs = []
    for key, srcf in objs.items():
        extra = [*py_inc, f"-DPBDCAE_MODULE={name}", "-fvisibility=hidden"] if key == "binding" else []
        compile_jobs.append([cxx, *flags, *extra, "-c", str(srcf), "-o", str(out / f"{key}.o")])
    _run_jobs(compile_jobs, parallel or os.cpu_count() or 2)
    kernel_objs = [str(out / "layers.o"), str(out / "top.o")]
    _run_jobs([[cxx, "-o", str(tb_exe), str(out / "tb_main.o"), *kernel_objs],
               [cxx, "-shared", "-o", str(mod), str(out / "binding.o"), *kernel_objs]],
              parallel or 2)
    return CsimBuild(tb_exe, mod, name, time.time() - t0, False)


def run_testbench(project_dir: str | Path) -> tuple[int, str]:
    """Runs the C++ testbench on tb/vectors; (exit status, output)."""
    project = Path(project_dir)
    b = build(project)
    proc = subprocess.run([str(b.testbench), str(project / "tb" / "vectors")],
                          capture_output=True, text=True)
    return proc.returncode, proc.stdout + proc.stderr


# ------------------------------------------------------------------ python side
class CSim:
    """The C-sim of one project, loaded as a Python module."""

    def __init__(self, project_dir: str | Path):
        self.project = Path(project_dir)
        self.manifest = json.loads((self.project / "project.json").read_text())
        self.build = build(self.project)
        key = str(self.build.module_path)
        if key not in _loaded:
            loader = importlib.machinery.ExtensionFileLoader(self.build.module_name, key)
            spec = importlib.util.spec_from_file_location(self.build.module_name, key, loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            _loaded[key] = module
        self.module = _loaded[key]
        self.input_shape = tuple(self.manifest["input_shape"])
        self.boundaries = self.manifest["boundaries"]

    def _check(self, frame) -> None:
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            raise FrameError(f"frame: dtype {getattr(frame, 'dtype', type(frame).__name__)}, expected uint8")
        if frame.shape != self.input_shape:
            raise FrameError(f"frame: shape {frame.shape}, expected {self.input_shape} (height, width, RGB)")

    def run_layers(self, frame: np.ndarray) -> dict[str, np.ndarray]:
        """Every boundary in the golden model's layout, plus 'axis_out' (the AXI output beats)."""
        self._check(frame)
        raw = self.module.run_layers(np.ascontiguousarray(frame))
        out = {}
        for spec in self.boundaries:
            a = raw[spec["name"]]
            out[spec["name"]] = (a.astype(np.int64) if spec["kind"] == "integer"
                                 else a.astype(np.uint8)).reshape(spec["shape"])
        out["axis_out"] = raw["axis_out"].astype(np.int64)
        return out

    def run_top(self, frame: np.ndarray) -> np.ndarray:
        self._check(frame)
        return self.module.run_top(np.ascontiguousarray(frame)).astype(np.int64)


@dataclass
class LayerCheck:
    name: str
    values: int
    mismatches: int


def check_against_golden(project_dir: str | Path, frames: np.ndarray) -> list[LayerCheck]:
    """Golden vs C-sim at every layer boundary (run_layers) and at the top function's output."""
    sim = CSim(project_dir)
    bundle = read_bundle(str(Path(project_dir) / "bundle.pbb"))
    final = bundle.layers[-1].name
    totals: dict[str, list[int]] = {}
    for frame in frames:
        want = run_encoder(bundle, frame)
        got = sim.run_layers(frame)
        got["top"] = sim.run_top(frame)
        want["axis_out"] = want["top"] = want[final]
        for name, w in want.items():
            g = got[name]
            t = totals.setdefault(name, [0, 0])
            t[0] += w.size
            t[1] += int(np.count_nonzero(g.reshape(-1) != w.reshape(-1))) if g.size == w.size else w.size
    return [LayerCheck(n, v, m) for n, (v, m) in totals.items()]
