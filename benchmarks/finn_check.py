"""FINN's own build steps on `export --format qonnx`, step by step against golden.

    .venv/bin/python benchmarks/finn_check.py --finn-src FINN --qonnx-src QONNX --finn-python PY \
        [--presets tiny paper] [--frames 3] [-o DIR]

FINN is not on PyPI (the `finn` package there is an empty placeholder) and its main branch pins
an unpublished `pyverilator` fork, so neither CI nor the project's venv can hold it.  This
script takes a FINN source checkout (FINN), the qonnx sources FINN's fetch-repos.sh pins
(QONNX) and a Python (PY) with FINN's other requirements (onnx, onnxruntime, numpy < 2, ...,
docs/qonnx.md says which), never the project's venv.

Half one runs here: per preset a random model (seeded), its QONNX export, test frames and
golden's integers, and the planner's FINN folding config.  Half two runs under PY with FINN
on its path (`--stage finn`): FINN's build steps one after another as build_dataflow runs
them, and after each one that FINN executes in Python, the model's output on every frame
against golden's.  The steps after step_specialize_layers execute only with Vitis (cppsim or
rtlsim), so they are run but not executed.  A missing `pyverilator` (FINN main's HW layers
import it at module level), `torchvision` or `brevitas_examples` (finn.util.test, which FINN's
builder imports) is replaced by an empty module, and the output says so: no step run here
calls them.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
import types

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
STEPS = ["step_qonnx_to_finn", "step_tidy_up", "step_streamline", "step_convert_to_hw",
         "step_create_dataflow_partition", "step_specialize_layers", "step_target_fps_parallelization",
         "step_apply_folding_config", "step_generate_estimate_reports"]
EXECUTED_UP_TO = "step_create_dataflow_partition"   # later models hold specialized (Vitis-simulated) layers
FPGA_PART = "xczu9eg-ffvb1156-2-e"                  # the ZCU102's, the planner's default board


# ------------------------------------------------------------------ half one: the project's side
def prepare(presets: list[str], n_frames: int, out: str) -> list[str]:
    """Writes, per preset, DIR/<preset>/{encoder.onnx, golden.npz, folding_config.json, plan.json}."""
    # lazy: the same file runs as half two under FINN's Python, which has neither torch nor the project
    sys.path.insert(0, ROOT)
    from golden.encoder import run_encoder
    from pbdcae_gen.hls.vectors import test_frames
    from pbdcae_gen.vision.config import preset
    from pbdcae_gen.vision.export import model_to_bundle
    from pbdcae_gen.vision.qonnx_export import finn_folding, frame_to_input, write_qonnx
    from pbdcae_gen.vision.random_model import random_model
    from pbdcae_gen.hls.planner import plan_encoder
    dirs = []
    for name in presets:
        cfg = preset(name)
        bundle = model_to_bundle(random_model(cfg, seed=4))
        d = os.path.join(out, name)
        os.makedirs(d, exist_ok=True)
        write_qonnx(bundle, os.path.join(d, "encoder.onnx"), force=True)
        frames = test_frames(n_frames, cfg.height, cfg.width, seed=4)
        last = bundle.layers[-1].name
        np.savez(os.path.join(d, "golden.npz"), inputs=np.stack([frame_to_input(f) for f in frames]),
                 golden=np.stack([run_encoder(bundle, f)[last] for f in frames]))
        plans = {}
        for label, fps in (("default", None), ("max", "max")):
            planned = plan_encoder(bundle, target_fps=fps)
            with open(os.path.join(d, f"folding_config_{label}.json"), "w") as f:
                json.dump(finn_folding(bundle, planned.plan), f, indent=2)
            plans[label] = {m.layer.name: {"PE": m.fold.pe, "SIMD": m.fold.simd, "cycles": m.cycles}
                            for m in planned.plan.matrices}
        with open(os.path.join(d, "plan.json"), "w") as f:
            json.dump(plans, f, indent=2)
        dirs.append(d)
    return dirs


# ------------------------------------------------------------------ half two: under FINN's Python
# imported at module level by FINN, called by no step run here: pyverilator (main's HW layers; its
# fork is unpublished), torchvision and brevitas_examples (finn.util.test, which the builder imports
# for its verification helpers, unused with verify_steps=[])
STAND_INS = {"pyverilator": ["pyverilator.util", "pyverilator.util.axi_utils"],
             "torchvision": ["torchvision.transforms", "torchvision.transforms.functional"],
             "brevitas_examples": []}


class _StandIn(types.ModuleType):
    """An empty module whose every attribute is another empty module (nothing here calls them)."""
    def __getattr__(self, attr):
        if attr.startswith("__"):
            raise AttributeError(attr)
        sub = _StandIn(f"{self.__name__}.{attr}")
        setattr(self, attr, sub)
        return sub


def _stand_ins() -> list[str]:
    notes = []
    for top, subs in STAND_INS.items():
        try:
            importlib.import_module(top)
        except ImportError:
            for name in [top, *subs]:
                sys.modules[name] = _StandIn(name)
            for name in subs:
                parent, _, leaf = name.rpartition(".")
                setattr(sys.modules[parent], leaf, sys.modules[name])
            notes.append(f"{top} missing: an empty stand-in module (imported by FINN, called by no step run here)")
    return notes


def _equal_to_golden(model, data) -> str:
    from finn.core.onnx_exec import execute_onnx
    iname, oname = model.graph.input[0].name, model.graph.output[0].name
    worst = 0
    for x, want in zip(data["inputs"], data["golden"]):
        got = execute_onnx(model, {iname: x})[oname].reshape(-1)
        worst = max(worst, int(np.abs(got - want.reshape(-1)).max()))
    return "equal to golden" if worst == 0 else f"DIFFERS from golden (max |diff| {worst})"


def _ops(model) -> str:
    counts: dict[str, int] = {}
    for n in model.graph.node:
        counts[n.op_type] = counts.get(n.op_type, 0) + 1
    return ", ".join(f"{k} x{v}" if v > 1 else k for k, v in counts.items())


def _config(d: str, label: str):
    from finn.builder.build_dataflow_config import DataflowBuildConfig, DataflowOutputType
    return DataflowBuildConfig(output_dir=os.path.join(d, f"finn_{label}"), synth_clk_period_ns=10.0,
                               generate_outputs=[DataflowOutputType.ESTIMATE_REPORTS], fpga_part=FPGA_PART, verify_steps=[],
                               folding_config_file=os.path.join(d, f"folding_config_{label}.json"))


def run_finn(d: str, label: str) -> list[str]:
    """FINN's steps on DIR's export, one line each; the model after each step is saved beside."""
    from qonnx.core.modelwrapper import ModelWrapper
    steps_mod = importlib.import_module("finn.builder.build_dataflow_steps")
    data = np.load(os.path.join(d, "golden.npz"))
    model, cfg, lines = ModelWrapper(os.path.join(d, "encoder.onnx")), _config(d, label), []
    os.makedirs(cfg.output_dir, exist_ok=True)
    executed = True
    for name in STEPS:
        t0 = time.time()
        try:
            model = getattr(steps_mod, name)(model, cfg)
        except Exception as exc:    # FINN's asserts and errors: report the step and stop
            lines.append(f"  {name}: FAILED {type(exc).__name__}: {str(exc).strip().splitlines()[0][:200]}")
            traceback.print_exc(file=sys.stderr)
            break
        model.save(os.path.join(cfg.output_dir, f"{name}.onnx"))
        verdict = _equal_to_golden(model, data) if executed else "not executed (needs Vitis)"
        lines.append(f"  {name} ({time.time() - t0:.1f} s): {verdict}; {_ops(model)}")
        executed = executed and name != EXECUTED_UP_TO
    return lines


def estimates(d: str, label: str) -> list[str]:
    """FINN's per-layer cycle estimates next to the planner's cycle model."""
    path = os.path.join(d, f"finn_{label}", "report", "estimate_layer_cycles.json")
    if not os.path.exists(path):
        return [f"  (no {path})"]
    with open(path) as f:
        finn = json.load(f)
    with open(os.path.join(d, "plan.json")) as f:
        ours = json.load(f)[label]
    lines = [f"  FINN estimate_layer_cycles ({label} plan): " + ", ".join(f"{k} {v}" for k, v in finn.items()),
             f"  pbdcae cycle model ({label} plan): " + ", ".join(
                 f"{k} PE={v['PE']} SIMD={v['SIMD']} {v['cycles']}" for k, v in ours.items())]
    return lines


def finn_stage(dirs: list[str], labels: list[str]) -> None:
    for note in _stand_ins():
        print(note)
    for d in dirs:
        for label in labels:
            print(f"{os.path.basename(d)}, {label} plan:")
            for line in run_finn(d, label) + estimates(d, label):
                print(line, flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--finn-src", help="FINN source checkout (its src/ goes on the path)")
    p.add_argument("--qonnx-src", help="the qonnx sources FINN pins (its src/ goes on the path)")
    p.add_argument("--finn-python", help="a Python with FINN's requirements (not the project's venv)")
    p.add_argument("--presets", nargs="+", default=["tiny", "paper"])
    p.add_argument("--plans", nargs="+", default=["default", "max"], choices=("default", "max"))
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("-o", "--output", help="work folder (default: a new temporary one)")
    p.add_argument("--stage", choices=("all", "finn"), default="all", help=argparse.SUPPRESS)
    p.add_argument("dirs", nargs="*", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.stage == "finn":
        finn_stage(args.dirs, args.plans)
        return 0
    if not (args.finn_src and args.qonnx_src and args.finn_python):
        p.error("--finn-src, --qonnx-src and --finn-python are needed")
    out = args.output or tempfile.mkdtemp(prefix="finn-check-")
    dirs = prepare(args.presets, args.frames, out)
    commit = subprocess.run(["git", "-C", args.finn_src, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "(not a git checkout)"
    print(f"FINN {args.finn_src} {commit}, qonnx {args.qonnx_src}; work folder {out}", flush=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.join(args.finn_src, "src"), os.path.join(args.qonnx_src, "src")]),
        FINN_BUILD_DIR=os.path.join(out, "finn_build"), FINN_ROOT=os.path.abspath(args.finn_src))
    return subprocess.run([args.finn_python, os.path.abspath(__file__), "--stage", "finn", *dirs,
                           "--plans", *args.plans], env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
