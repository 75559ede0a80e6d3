"""`init`, `report`, `plan`, `export`, `deploy`, `dataflow`, `csim`, `hls-report`: the encoder as hardware."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from ..artefacts import (HLS_PROJECT, LSTM_RUN, POLICY_FOLDER, POLICY_PACK, identify, lstm_encoder_path,
                         open_encoder, open_lstm_run, open_model_config, open_project)
from ..common.errors import PbdcaeError
from ..common.options import FRACTION, POSITIVE, SEED, count, number
from ..common.outputs import check_output
from ..hls import csim, csynth, dataflow, planner
from ..hls.boards import BOARDS, DEFAULT_BOARD
from ..hls.plan import DEFAULT_CLOCK_MHZ, DEFAULT_TARGET_FPS
from ..hls.planner import DEFAULT_BUDGET, PlanRefused
from ..hls.project import project_plan, read_manifest, write_project
from ..hls.report import estimate_table, table_one
from ..hls.vectors import test_frames
from ..lstm.export import host_files
from ..runtime.deploy import deploy
from ..vision.config import PRESETS, VARIANTS, preset
from .honoured import PLAN_OPTIONS


def _plan(bundle, args):
    """(plan, hls.dataflow.Throughput, hls.planner.Planned) of the plan flags: hls.planner.plan_encoder
    (a project as the model keeps its plan when no plan flag is given)."""
    project = args.model if identify(args.model) in (HLS_PROJECT, POLICY_FOLDER) else None
    roms = [spec for spec in args.storage if spec.partition("=")[2].strip().lower() == "rom"]
    if args.weights == "runtime" and roms:     # the planner would keep the ROM and call it loaded
        raise PbdcaeError(f"--storage {roms[0]}: a ROM's weights are fixed in the bitstream, but --weights runtime "
                          f"loads every layer's at start (expected ram, uram or ddr there, or --weights constant)")
    planned = planner.plan_encoder(bundle, board=args.board, clock_mhz=args.clock_mhz, target_fps=args.target_fps,
                                   budget=args.budget, fold=args.fold, storage=args.storage, weights=args.weights,
                                   fifo_depth=args.fifo_depth, project=project)
    return planned.plan, planned.throughput, planned


def _refuse_existing(paths, force: bool) -> None:
    """A writer that would replace one of `paths` needs --force."""
    for p in paths:
        if os.path.exists(p) and not force:
            raise PbdcaeError(f"{p}: already exists (use --force to replace it)")


def cmd_init(args) -> None:
    from ..vision.checkpoint import save_checkpoint   # lazy: it loads torch
    from ..vision.random_model import random_model   # lazy: it loads torch
    out = Path(args.output)
    check_output(out, [])                     # a symlink loop is refused, not replaced
    if os.path.lexists(out) and not args.force:   # lexists: a dangling link is there too
        raise PbdcaeError(f"{out}: already exists (use --force to replace it)")
    cfg = preset(args.preset, args.variant)
    model = random_model(cfg, args.seed, negative_gamma=args.negative_gamma,
                         zero_gamma=args.zero_gamma, saturated=args.saturated)
    save_checkpoint(model, str(out), {"preset": args.preset, "seed": args.seed, "origin": "pbdcae-gen init (random)"},
                    replace=args.force)       # create-or-fail without --force, as exports
    print(f"wrote {out}: preset {args.preset}, variant {args.variant}, random weights and BN statistics (seed {args.seed})")


def cmd_report(args) -> None:
    cfg, bundle = open_model_config(args.model)
    given = [d for d in PLAN_OPTIONS if getattr(args, d) not in (None, [])]
    if bundle is None and given:            # a float encoder has Table I only: no plan to apply them to
        value = getattr(args, given[0])
        raise PbdcaeError(f"{given[0]} {value[0] if isinstance(value, list) else value}: a plan option, but "
                          f"{args.model} is variant "
                          f"{cfg.variant} (a float encoder: Table I only, no hardware plan)")
    print(f"Table I for {args.model} ({cfg.height}x{cfg.width}x3, conv {list(cfg.conv_channels)}, "
          f"fc {list(cfg.fc_widths)}, features {cfg.feature_size}, variant {cfg.variant})")
    print(table_one(cfg))
    if bundle is not None:
        print()
        plan, tp, planned = _plan(bundle, args)
        print(estimate_table(plan, tp, planned))


def cmd_export(args) -> None:
    from ..runtime.policy import pack_host_files, write_policy_pack   # lazy: it loads torch
    extra, encoder = None, args.model
    check_output(args.output, [args.model])
    kind = identify(args.model)
    if kind == LSTM_RUN:          # the encoder it was trained on, plus the host/ files
        run = open_lstm_run(args.model)
        extra, encoder = host_files(run.host_arrays()), lstm_encoder_path(args.model)
        check_output(args.output, [encoder])
    elif kind == POLICY_PACK:     # a shipped policy: its host/ files go into the project as they are
        extra = pack_host_files(args.model)
    if args.format == "qonnx":    # the binary encoder alone (an LSTM run's or pack's encoder)
        _export_qonnx(encoder, args)
        return
    if args.format == "policy":
        if extra is None:
            raise PbdcaeError(f"{args.model}: --format policy needs a `train lstm` run (or a policy pack): "
                              f"a policy is an encoder and its LSTM")
        bundle, source = open_encoder(encoder)
        out = write_policy_pack(args.output, bundle, extra, force=args.force)
        print(f"wrote {out}: policy pack (bundle.pbb from {source}, host/ LSTM files); `pbdcae-gen rollout --policy {out}` "
              f"runs it, `pbdcae-gen export {out} -o DIR --board B` makes its HLS project")
        return
    bundle, source = open_encoder(encoder)
    plan, tp, planned = _plan(bundle, args)
    # the Vivado block design comes with an explicit --board (or a project that had one)
    board_flow = args.board is not None or _project_had_board_flow(args.model)
    h, w, _ = bundle.input_shape
    frames = test_frames(args.vectors, h, w, args.seed)
    t0 = time.time()
    out = write_project(plan, args.output, source, force=args.force, frames=frames, extra=extra,
                        planned=planned.as_dict(), board_flow=board_flow)
    print(f"wrote {out} ({time.time() - t0:.1f} s): Vitis HLS project for {source}, "
          f"{args.vectors} test vector frame(s){', host/ policy files (LSTM)' if extra else ''}"
          + (f", Vivado block design for {plan.board} (vivado/build_bd.tcl)" if board_flow else
             "; no Vivado block design (give --board for make bitstream)"))
    print(estimate_table(plan, tp, planned))


def _export_qonnx(encoder, args) -> None:
    try:        # onnx and qonnx come with the `interop` extra, which `make install` installs
        from ..vision.qonnx_export import finn_folding, folding_path, write_qonnx   # lazy: an optional extra
    except ImportError as exc:
        raise PbdcaeError(f"--format qonnx needs onnx and qonnx ({exc.name} is missing): "
                          f"pip install 'pbdcae[interop]'") from None
    bundle, source = open_encoder(encoder)
    planned = planner.plan_encoder(bundle)      # the default plan's parallelism, for FINN too
    out = write_qonnx(bundle, args.output, force=args.force, folding=finn_folding(bundle, planned.plan))
    print(f"wrote {out}: QONNX graph of {source} in FINN's streamlined form (host affine in the metadata), "
          f"and {folding_path(out)}: the {planned.plan.board} plan's PE/SIMD for FINN; docs/qonnx.md")


def _project_had_board_flow(path) -> bool:
    if identify(path) != HLS_PROJECT:
        return False
    try:
        return read_manifest(path).get("board_flow") is True
    except PbdcaeError:
        return False


def cmd_deploy(args) -> None:
    if args.bitstream_from and args.no_bitstream:
        raise PbdcaeError(f"--bitstream-from {args.bitstream_from} takes that folder's fabric as it is (its overlay, "
                          f"or a dry run's C-sim module): drop --no-bitstream")
    out = deploy(args.project, args.output, no_bitstream=args.no_bitstream, force=args.force,
                 bitstream_from=args.bitstream_from)
    info = json.loads((out / "deploy.json").read_text())
    what = "bitstream + hwh" if info["bitstream"] else "no bitstream: the C-sim module for a dry run on this PC"
    if args.bitstream_from:
        what += f" of {args.bitstream_from} (arch id {info['arch_id']}; the weights load at start)"
    print(f"wrote {out}: run_policy.py, pbdcae_board/, golden/, host/, bundle.pbb, {what}")
    print(f"on the board: cd {out.name} && python3 run_policy.py --camera 0 --steps 500")


def cmd_plan(args) -> None:
    bundle, source = open_encoder(args.model)
    try:
        plan, tp, planned = _plan(bundle, args)
    except PlanRefused as exc:              # show what the goal would take, then refuse
        if exc.planned is not None:
            print(f"plan for {source} (does not fit; shown for what it would take):")
            print(estimate_table(exc.planned.plan, exc.planned.throughput, exc.planned))
            sys.stdout.flush()
        raise
    print(f"plan for {source}: {len(plan.matrices)} conv/dense layers")
    print(estimate_table(plan, tp, planned))
    goal = "max" if planned.goal == "max" else planned.goal.split()[0]
    words = [args.model, "-o", "OUT", "--board", planned.board.name, "--clock-mhz", f"{plan.clock_mhz:g}",
             "--target-fps", goal, "--budget", f"{planned.budget:g}"]
    words += [f"--fold {k}={f.pe}x{f.simd}" for k, f in plan.folding.items()]
    words += [f"--storage {k}={v}" for k, v in plan.storage.items() if v != "rom"]
    if planned.weights != "constant":
        words += ["--weights", planned.weights]
    words += [f"--fifo-depth {spec}" for spec in args.fifo_depth]
    print("export it: pbdcae-gen export " + " ".join(words))


def cmd_hls_report(args) -> None:
    plan = project_plan(args.project, open_project(args.project))
    path = args.report or csynth.find_top_report(args.project)
    rep = csynth.read_report(path, [s.name for s in plan.stages])
    for line in csynth.report_lines(rep, plan, dataflow.throughput(plan)):
        print(line)


def cmd_dataflow(args) -> None:
    if args.frames < 2:
        raise PbdcaeError(f"--frames {args.frames}: expected >= 2 (the period is measured between frames)")
    plan = project_plan(args.project, open_project(args.project))
    overrides = dataflow.parse_depth_overrides(args.fifo_depth, plan)
    run = dataflow.run_model(plan, overrides, frames=args.frames, overlap=not args.no_overlap)
    print(f"cycle model of {args.project}: {len(plan.stages)} stages, {args.frames} frames, "
          f"{'ap_ctrl_hs (no overlap)' if args.no_overlap else 'ap_ctrl_chain (frames overlap)'}")
    print(f"{'stage':16} {'busy':>11} {'wait input':>11} {'wait output':>12} {'wait region':>12}  (cycles per frame, cycle model)")
    for st in run.stages:
        per = lambda v: f"{v / args.frames:,.0f}"          # noqa: E731
        print(f"{st.name:16} {per(st.busy):>11} {per(st.read_stall):>11} {per(st.write_stall):>12} "
              f"{per(st.frame_stall):>12}")
    print(f"{'stream':20} {'bits':>5} {'depth':>6} {'high-water':>11}")
    for f in run.fifos:
        print(f"{f.name:20} {f.bits:>5} {f.depth if f.depth else 'inf':>6} {f.high_water:>11}")
    if run.deadlock:
        raise PbdcaeError(run.deadlock)
    for text in run.leftovers:
        print(f"warning: {text}")
    mhz = plan.clock_mhz
    print(f"first-frame latency: {run.latency:,} cycles ({run.latency / (mhz * 1e3):.2f} ms, cycle model)")
    print(f"frame period: {run.period:,.0f} cycles ({run.fps(mhz):.1f} fps at {mhz:g} MHz, cycle model)")


def cmd_csim(args) -> None:
    project = Path(args.project)
    h, w, _ = open_project(project)["input_shape"]
    b = csim.build(project)
    print(f"C-sim build: {'cached' if b.cached else f'{b.seconds:.1f} s'} ({b.module_path.name})")
    rc, out = csim.run_testbench(project)
    last = out.strip().splitlines()[-1] if out.strip() else "(no output)"
    print(f"testbench on tb/vectors: {last}")
    frames = test_frames(args.frames, h, w, args.seed)
    t0 = time.time()
    checks = csim.check_against_golden(project, frames)
    dt = time.time() - t0
    bad = 0
    print(f"golden vs C-sim, {args.frames} frame(s) (all-0, all-255, checkerboard, random), {dt:.1f} s:")
    for c in checks:
        status = "OK" if c.mismatches == 0 else "MISMATCH"
        print(f"  {c.name:10} {c.values:>10} values  {c.mismatches:>8} differ  {status}")
        bad += c.mismatches
    if rc != 0 or bad:
        raise PbdcaeError(f"C-sim does not match the golden model ({bad} differing values; testbench exit {rc})")
    print("bit-exact at every layer boundary")


def _target_fps(text: str):
    """--target-fps: a frame rate > 0, or 'max'."""
    if text.strip().lower() == "max":
        return "max"
    try:
        return POSITIVE(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a frame rate > 0 or 'max'") from None


def _fold_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", metavar="BOARD",
                   help=f"target board: {', '.join(BOARDS)} (default {DEFAULT_BOARD})")
    p.add_argument("--fold", action="append", default=[], metavar="LAYER=PExSIMD",
                   help="folding of one layer, e.g. conv2=4x32 (repeatable); the planner chooses the others "
                        "(a project as the model, with no plan option, keeps its own folding)")
    p.add_argument("--clock-mhz", type=number(0.0, 1000.0, above=True),
                   help=f"clock for estimates and csynth (MHz, default the board's: {DEFAULT_CLOCK_MHZ:g}, "
                        f"pynq-z2 {BOARDS['pynq-z2'].default_clock_mhz:g})")
    p.add_argument("--storage", action="append", default=[], metavar="LAYER=FORM",
                   help="weight storage of one layer: rom (constants in the bitstream), ram (block/LUT RAM loaded "
                        "at start), uram (UltraRAM loaded at start), ddr (streamed from DDR every frame; dense "
                        "layers); repeatable; the planner chooses the others")
    p.add_argument("--weights", choices=("constant", "runtime"),
                   help="constant (default): weights in ROMs where they fit; runtime: every layer's weights "
                        "loaded at start, so the bitstream depends on the architecture and folding only")
    p.add_argument("--target-fps", type=_target_fps,
                   help=f"frame rate the plan must reach by the cycle model, or 'max' (default {DEFAULT_TARGET_FPS:g})")
    p.add_argument("--budget", type=number(0.0, 1.0, above=True),
                   help=f"fraction of the board's LUT, FF, BRAM36 and DSP the plan may take, in (0, 1] "
                        f"(default {DEFAULT_BUDGET:g})")
    p.add_argument("--fifo-depth", action="append", default=[], metavar="STREAM=WORDS",
                   help="depth of one stream, e.g. pool1_out=64 (repeatable); the others are sized by the cycle model")


def register(groups: dict) -> None:
    """Adds this group's commands to the parsers in `groups` (top, data, train, eval, recipe, bench)."""
    sub = groups["top"]
    p = sub.add_parser("init", help="a random model (random weights and BN statistics) for tests and demos")
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    p.add_argument("--variant", default="pb", choices=VARIANTS)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--negative-gamma", type=FRACTION, default=0.1, help="fraction of channels with gamma < 0")
    p.add_argument("--zero-gamma", type=FRACTION, default=0.02, help="fraction of channels with gamma = 0")
    p.add_argument("--saturated", type=FRACTION, default=0.02, help="fraction of constant channels (huge |beta|)")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=cmd_init)

    p = sub.add_parser("report", help="Table I: per-layer float vs binarized size, and throughput estimates")
    p.add_argument("model", help="checkpoint (.pt) or bundle (.pbb)")
    _fold_options(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("deploy", help="one folder to copy to the board: bitstream, runtime, policy files, run_policy.py")
    p.add_argument("project", help="a project exported with --board from an LSTM run (host/ files)")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--no-bitstream", action="store_true",
                   help="without bitstream/pbdcae.bit: a dry run folder with the C-sim module (a PC)")
    p.add_argument("--bitstream-from", metavar="OTHER_DEPLOY",
                   help="reuse another deploy folder's overlay (bitstream + hwh, or a dry run's C-sim module) when "
                        "its arch id is this project's: a retrained bundle of the same architecture and folding, "
                        "exported with --weights runtime, needs no bitstream of its own")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=cmd_deploy)

    p = sub.add_parser("plan", help="fold the encoder to a board: the cheapest folding for a frame rate, or the fastest within a budget")
    p.add_argument("model", help="DCAE run folder, checkpoint (.pt), bundle (.pbb) or project")
    _fold_options(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("export", help="write a self-contained Vitis HLS project")
    p.add_argument("model", help="checkpoint (.pt), bundle (.pbb), `train lstm` run or policy pack")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--format", choices=("hls", "policy", "qonnx"), default="hls",
                   help="hls: the Vitis HLS project; policy: a policy pack (bundle + host/ LSTM files, "
                        "a few MB: what models/ ships) of an LSTM run; qonnx: the binary encoder as a "
                        "QONNX graph (.onnx) for FINN")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument("--vectors", type=count(1, 1000), default=4, help="test vector frames for tb/vectors")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the random test frames")
    _fold_options(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("dataflow", help="run the cycle model of an exported project: stalls, FIFO high-water, period")
    p.add_argument("project")
    p.add_argument("--frames", type=count(2, 100), default=3, help="frames in a row (the period is averaged over 2..N)")
    p.add_argument("--fifo-depth", action="append", default=[], metavar="STREAM=WORDS",
                   help="try another depth for one stream (repeatable); the project keeps its own")
    p.add_argument("--no-overlap", action="store_true", help="model ap_ctrl_hs: each frame waits for the region")
    p.set_defaults(func=cmd_dataflow)

    p = sub.add_parser("hls-report", help="csynth results brought back from the lab machine, beside the model")
    p.add_argument("project")
    p.add_argument("--report", help="the top's csynth XML (default: <project>/*/solution*/syn/report/)")
    p.set_defaults(func=cmd_hls_report)

    p = sub.add_parser("csim", help="build the project with g++ and check it against the golden model")
    p.add_argument("project")
    p.add_argument("--frames", type=count(1, 10000), default=8)
    p.add_argument("--seed", type=SEED, default=1)
    p.set_defaults(func=cmd_csim)
