"""Render a HardwarePlan into a self-contained Vitis HLS project folder (no torch)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import jinja2
import numpy as np

from golden.bundle import CONV, write_bundle

from .. import __version__
from ..common.errors import PbdcaeError
from .plan import HardwarePlan, MatrixLayer

PART = "xczu9eg-ffvb1156-2-e"
PROJECT_FORMAT = "pbdcae-hls-project"
PROJECT_VERSION = 1
KERNEL_HEADERS = ("pbdcae_types.h", "lane_mac.h", "sliding_window.h", "mvau.h", "maxpool.h", "stream_adapters.h")
TB_STATIC = ("tb_main.cpp", "tb_api.h", "tb_common.h", "csim_binding.cpp", "sim_include/hls_stream.h",
             "compat/ap_axi_sdata.h")


def hw_dir() -> Path:
    """hw/ of the source tree (editable install), else the copy inside the wheel."""
    repo = Path(__file__).resolve().parents[2] / "hw"
    if (repo / "hls_templates").is_dir():
        return repo
    return Path(__file__).resolve().parents[1] / "_hw"


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader([str(hw_dir() / "hls_templates"), str(hw_dir() / "tb")]),
                              undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                              trim_blocks=False, lstrip_blocks=False)


def _c_rows(values: np.ndarray, fmt) -> str:
    """Nested C initializer of a 2-D or 3-D array, one line per innermost row group."""
    if values.ndim == 2:
        return ",\n".join("    {" + ", ".join(fmt(v) for v in row) + "}" for row in values.tolist())
    lines = []
    for plane in values.tolist():
        inner = ",".join("{" + ",".join(fmt(v) for v in word) + "}" for word in plane)
        lines.append("    {" + inner + "}")
    return ",\n".join(lines)


def weights_header(env, m: MatrixLayer, source: str) -> str:
    ctype, _, limbs = m.limb
    rom = m.rom_limbs()
    acc_type = f"ap_{'u' if m.lane_bits == 1 else ''}int<{m.acc_bits}>"
    thresholds = None
    if not m.integer_output:
        thresholds = _c_rows(m.hw_thresholds(), str)
    domain = ("popcount domain: popcount(XNOR) >= ceil((T + fan_in) / 2) for the +-1 threshold T"
              if m.lane_bits == 1 else "signed sum of +-pixel, the +-1 threshold T itself")
    return env.get_template("weights.h.j2").render(
        version=__version__, name=m.name, pe=m.fold.pe, simd=m.fold.simd, sf=m.sf, nf=m.nf,
        words=m.nf * m.sf, limbs=limbs, limb_type=ctype, acc_type=acc_type,
        fan_in_order="(ky, kx, in_channel)" if m.layer.kind == CONV else "(row, col, channel) of the input",
        summary=f"{m.matrix_h} channels x {m.matrix_w} lanes, {m.fold}, from {source}",
        weight_rows=_c_rows(rom, hex), thresholds=thresholds, threshold_domain=domain)


def _stage_views(plan: HardwarePlan) -> list[dict]:
    """Stages with the stream names the top and the testbench chain connect."""
    views = []
    n = len(plan.stages)
    for i, s in enumerate(plan.stages):
        v = dict(vars(s))
        v["in_stream"] = "pixels_in" if i == 0 else f"{plan.stages[i - 1].name}_out"
        v["out_stream"] = "features_out" if i == n - 1 else f"{s.name}_out"
        v["tap"] = None
        if s.boundary:
            v["tap"] = (f"tap_stream<{s.word_bits}, {s.boundary_fields}, {s.boundary_bits}, "
                        f"{'true' if s.boundary_signed else 'false'}>({v['out_stream']}, {s.boundary_words}, "
                        f"b[\"{s.boundary}\"]);")
        views.append(v)
    return views


def boundary_specs(plan: HardwarePlan) -> list[dict]:
    """Golden layer outputs the C-sim reports: name, shape, size, kind."""
    specs = []
    for lay in plan.bundle.layers:
        kind = "integer" if lay.output == "integer" and lay.kind != "maxpool3x3s2" else "bits"
        specs.append({"name": lay.name, "shape": list(lay.out_shape), "size": int(np.prod(lay.out_shape)),
                      "kind": kind})
    return specs


def project_manifest(plan: HardwarePlan, source: str, bundle_sha: str) -> dict:
    h, w, _ = plan.bundle.input_shape
    return {
        "format": PROJECT_FORMAT, "version": PROJECT_VERSION, "generator": __version__,
        "source": source, "bundle": "bundle.pbb", "bundle_sha256": bundle_sha,
        "input_shape": [h, w, 3], "features": plan.bundle.feature_size,
        "part": PART, "clock_mhz": plan.clock_mhz,
        "folding": {k: {"pe": f.pe, "simd": f.simd} for k, f in plan.folding.items()},
        "estimates": {"note": "II=1 loop-trip-count estimates, not synthesis results",
                      "layers": plan.estimate_rows(), "fps": plan.fps_estimate(),
                      "bottleneck": plan.bottleneck.name},
        "boundaries": boundary_specs(plan),
        "stages": [s.name for s in plan.stages],
    }


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def render_project(plan: HardwarePlan, folder: Path, source: str) -> None:
    """Write every file of the project into folder (which must exist and be empty)."""
    env = _env()
    hw = hw_dir()
    src, kernels, wdir, tb = folder / "src", folder / "src" / "kernels", folder / "src" / "weights", folder / "tb"
    for d in (src, kernels, wdir, tb / "sim_include", tb / "compat", tb / "vectors"):
        d.mkdir(parents=True, exist_ok=True)
    for k in KERNEL_HEADERS:
        shutil.copyfile(hw / "hls_templates" / k, kernels / k)
    for t in TB_STATIC:
        shutil.copyfile(hw / "tb" / t, tb / t)
    headers = []
    for m in plan.matrices:
        (wdir / f"{m.name}.h").write_text(weights_header(env, m, source))
        headers.append(f"weights/{m.name}.h")
    stages = _stage_views(plan)
    h, w, _ = plan.bundle.input_shape
    ctx = dict(version=__version__, source=source, stages=stages, weight_headers=headers,
               height=h, width=w, features=plan.bundle.feature_size,
               bottleneck=plan.bottleneck.name, bottleneck_cycles=plan.bottleneck.cycles)
    for name in ("layers.h", "layers.cpp", "pbdcae_encoder.h", "pbdcae_encoder.cpp"):
        (src / name).write_text(env.get_template(name + ".j2").render(**ctx))
    (tb / "tb_chain.cpp").write_text(env.get_template("tb_chain.cpp.j2").render(
        boundaries=boundary_specs(plan), **ctx))
    clock_ns = 1000.0 / plan.clock_mhz
    common = dict(version=__version__, source=source, part=PART, clock_ns=f"{clock_ns:g}",
                  clock_mhz=f"{plan.clock_mhz:g}", height=h, width=w, features=plan.bundle.feature_size,
                  estimates=plan.estimate_rows(), fps=plan.fps_estimate(), bottleneck=plan.bottleneck.name)
    (folder / "run_hls.tcl").write_text(env.get_template("run_hls.tcl.j2").render(**common))
    (folder / "README.md").write_text(env.get_template("README.md.j2").render(**common))
    write_bundle(plan.bundle, str(folder / "bundle.pbb"))
    manifest = project_manifest(plan, source, _sha256(folder / "bundle.pbb"))
    (folder / "project.json").write_text(json.dumps(manifest, indent=1))


def write_project(plan: HardwarePlan, out_dir: str, source: str, force: bool = False,
                  frames: np.ndarray | None = None, extra: dict | None = None) -> Path:
    """Render into a temp folder beside out_dir, then rename: never a half-written project.
    frames: test vectors for tb/vectors (uint8 (N, H, W, 3)), run through the golden model.
    extra: {relative path: bytes} written into the project too (the host/ policy files)."""
    out = Path(out_dir)
    if out.exists() and not force:
        raise PbdcaeError(f"{out}: already exists (use --force to replace it)")
    if out.exists() and not out.is_dir():
        raise PbdcaeError(f"{out}: exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        render_project(plan, tmp, source)
        if frames is not None:
            from .vectors import write_vectors
            write_vectors(tmp, plan.bundle, frames)
        for rel, data in (extra or {}).items():
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
