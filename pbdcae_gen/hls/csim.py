"""g++ C-simulation of a generated project: build the testbench and the pybind11
module from the project's own sources, run them, compare with the golden model.
No torch import."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from golden import read_bundle, run_encoder
from golden.encoder import FrameError
from pbdcae_board import params

from ..common.native import (WARNINGS, ap_types_include, cache_dir, compiler, compiler_id, digest,
                             extension_suffix, load_extension, python_includes, run_jobs)
from .project import read_manifest


# ------------------------------------------------------------------ build
@dataclass
class CsimBuild:
    testbench: Path
    module_path: Path
    module_name: str
    seconds: float
    cached: bool


GENERIC_TB = ("tb_api.h", "tb_main.cpp", "csim_binding.cpp")


def _flags(project: Path, manifest: dict, defines: tuple[str, ...] = ()) -> list[str]:
    """Flags of the project's own translation units (kernels, top, testbench chain); defines: extra
    -D macros (PBDCAE_AP_UINT_ROMS: the weight ROMs in their synthesis form, weight_storage.h)."""
    ap_inc, is_vitis = ap_types_include()
    tb = project / "tb"
    # -O1: tests/test_csim.py (21 C-sim builds) in 202 s against 238 s at -O2 on a 2-core AMD EPYC Zen 2 (the
    # builds dominate; the frames run slightly slower); -O0 takes 351 s (ap_int uninlined)
    flags = ["-std=c++14", "-O1", *WARNINGS, "-fPIC", "-fvisibility=hidden",
             f"-DAP_INT_MAX_W={int(manifest.get('ap_int_max_w', 4096))}", *(f"-D{d}" for d in defines),
             "-I", str(project / "src"), "-I", str(project / "src" / "kernels"), "-I", str(tb),
             # our checking hls_stream.h precedes every other copy
             "-isystem", str(tb / "sim_include")]
    if not is_vitis:
        flags += ["-isystem", str(tb / "compat")]
    flags += ["-isystem", str(ap_inc)]
    return flags


def _generic_objects(tb: Path, cxx: str) -> tuple[Path, Path]:
    """tb_main.o and csim_binding.o: the same for every project, compiled once per
    source/compiler/Python/pybind11 version and kept in cache_dir()."""
    flags = ["-std=c++14", "-O1", *WARNINGS, "-fPIC", "-fvisibility=hidden", *python_includes()]
    key = digest([*(tb.joinpath(f).read_bytes() for f in GENERIC_TB), " ".join(flags).encode(), compiler_id(cxx)])
    final = cache_dir() / f"csim-generic-{key[:16]}"
    if (final / "tb_main.o").is_file() and (final / "csim_binding.o").is_file():
        return final / "tb_main.o", final / "csim_binding.o"
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".csim-generic-", dir=final.parent))
    try:
        for f in GENERIC_TB:
            shutil.copyfile(tb / f, tmp / f)
        run_jobs([[cxx, *flags, "-I", str(tmp), "-c", str(tmp / f), "-o", str(tmp / f.replace(".cpp", ".o"))]
                  for f in ("tb_main.cpp", "csim_binding.cpp")], 2, tmp / "build.log")
        try:
            os.replace(tmp, final)
        except OSError:          # another process got there first
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final / "tb_main.o", final / "csim_binding.o"


def build(project_dir: str | Path, parallel: int | None = None, defines: tuple[str, ...] = ()) -> CsimBuild:
    """Compile the project's sources (kernels, top, testbench chain) with g++ and link
    them into tb_main and the pybind11 module; cached by a digest of the sources (the
    weights' .inc files too) and the flags."""
    project = Path(project_dir)
    cxx = compiler("C-sim")
    flags = _flags(project, read_manifest(project), defines)
    sources = sorted(p for sub in ("src", "tb") for p in (project / sub).rglob("*")
                     if p.is_file() and p.suffix in (".h", ".cpp", ".inc") and "vectors" not in p.parts)
    key = digest([" ".join(flags).encode(), compiler_id(cxx),
                  *(str(p.relative_to(project)).encode() + p.read_bytes() for p in sources)])
    out = project / "csim_build"
    tb_exe, mod = out / "tb_main", out / f"pbdcae_csim_{key[:16]}{extension_suffix()}"
    if tb_exe.is_file() and mod.is_file():
        return CsimBuild(tb_exe, mod, "pbdcae_csim", 0.0, True)
    t0 = time.time()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir()
    log = out / "build.log"
    tb_main_o, binding_o = _generic_objects(project / "tb", cxx)
    units = {"layers": project / "src" / "layers.cpp", "top": project / "src" / "pbdcae_encoder.cpp",
             "tb_chain": project / "tb" / "tb_chain.cpp"}
    run_jobs([[cxx, *flags, "-c", str(src), "-o", str(out / f"{k}.o")] for k, src in units.items()],
             parallel or os.cpu_count() or 2, log)
    objs = [str(out / f"{k}.o") for k in units]
    run_jobs([[cxx, "-o", str(tb_exe), str(tb_main_o), *objs],
              [cxx, "-shared", "-o", str(mod), str(binding_o), *objs]], parallel or 2, log)
    if os.environ.get("PBDCAE_CSIM_LOG"):
        with open(os.environ["PBDCAE_CSIM_LOG"], "a") as fh:
            fh.write(f"{key[:16]} {time.time() - t0:.1f} {os.environ.get('PYTEST_CURRENT_TEST', '')}\n")
    return CsimBuild(tb_exe, mod, "pbdcae_csim", time.time() - t0, False)


def build_warnings(project_dir: str | Path) -> list[str]:
    """g++ warnings of the last build of the project's own sources."""
    log = Path(project_dir) / "csim_build" / "build.log"
    return [ln for ln in log.read_text().splitlines() if "warning:" in ln] if log.is_file() else []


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

    def __init__(self, project_dir: str | Path, defines: tuple[str, ...] = ()):
        self.project = Path(project_dir)
        self.manifest = read_manifest(self.project)
        self.build = build(self.project, defines=defines)
        self.module = load_extension(self.build.module_path, "pbdcae_csim")
        self.input_shape = tuple(self.manifest["input_shape"])
        self.boundaries = self.manifest["boundaries"]
        self.layout = self.manifest.get("params") or []
        if self.layout:            # as the driver does at start: the image, then a load run
            self.set_params(params.image(read_bundle(str(self.project / "bundle.pbb")), self.layout))

    def set_params(self, image: np.ndarray) -> None:
        """Hand the fabric a parameter image; the next run loads its RAM layers (mode = load)."""
        self.module.set_params(np.ascontiguousarray(image, dtype=np.uint64))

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

    def record_schedules(self, frame: np.ndarray) -> list[dict]:
        """Each stage's loop on one frame as the kernels ran it: {name, trips, reads, writes}
        (iterations of its reads and writes), recorded by the stream stand-in."""
        self._check(frame)
        return self.module.record_schedules(np.ascontiguousarray(frame))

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
