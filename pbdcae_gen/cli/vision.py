"""`train dcae`, `eval dcae`, `eval readback`: the PB-DCAE."""
from __future__ import annotations

import os

from ..common.atomic import output_folder, write_json_atomic
from ..common.errors import PbdcaeError
from ..common.options import NONNEGATIVE, POSITIVE, SEED, THREADS, count, number
from ..common.outputs import check_output
from ..motion.readback import readback_runs
from ..vision.config import PRESETS, VARIANTS
from ..vision.motion_head import AUX_TARGETS
from .hardware import _refuse_existing
from .settings import settings_from


def cmd_train_dcae(args) -> None:
    from ..vision.train import TrainSettings, train   # lazy: it loads torch
    check_output(args.output, [args.data, args.init_from])
    s = settings_from(TrainSettings, args, init_from=args.init_from or "", progress=not args.quiet)
    if args.dense_only:
        from ..motion.dense_tune import train_dense   # lazy: it loads torch
        if args.foreground_weight or args.checkpoint_every or args.workers or args.camera_augment:
            raise PbdcaeError("--dense-only trains the motion head alone on cached convolution outputs: "
                              "--foreground-weight, --checkpoint-every, --workers and --camera-augment do not apply")
        r = train_dense(s)
        print(f"{args.output}: {r.get('epoch', 0)} epoch(s) of the dense layers, motion-head loss "
              f"{r.get('aux_loss', float('nan')):.4f} (normalized MSE; convolutions of {args.init_from} kept)")
        return
    r = train(s)
    if int(os.environ.get("RANK", "0")) == 0:            # under torchrun only rank 0 reports
        print(f"{args.output}: {r.get('epoch', 0)} epoch(s), {r.get('global_step', 0)} steps, "
              f"val PSNR {r.get('val_psnr_db', float('nan')):.2f} dB on the per-epoch validation subset")


def cmd_eval_dcae(args) -> None:
    from ..vision.evaluate import evaluate   # lazy: it loads torch
    check_output(args.output, [*args.runs, args.data])
    _refuse_existing([os.path.join(args.output, f) for f in ("psnr.json", "reconstructions.png")], args.force)
    with output_folder(args.output, "evaluation"):        # a failure leaves no half of it
        evaluate(args.runs, args.data, args.output, max_frames=args.max_frames, figure_frames=args.figure_frames)


def cmd_eval_readback(args) -> None:
    if args.output:
        check_output(args.output, [*args.runs, args.data])
        _refuse_existing([os.path.join(args.output, "readback.json")], args.force)
    probes = ("ridge", "mlp") if args.probe == "both" else (args.probe,)
    results = []
    print(f"corner read-back from frame {args.frame} of each episode of {args.data} "
          f"({' and '.join(probes)} probe; errors on the validation episodes, cm):")
    print(f"{'encoder':30} {'variant':>7} {'probe':>6} {'error':>7} {'max':>7} {'mean-baseline':>14} {'corner spread':>14}")
    for run, variant, probe, r in readback_runs(args.runs, args.data, args.frame, probes):
        results.append({"encoder": os.path.abspath(run), "variant": variant, "probe": probe, **r})
        extra = f"alpha {r['alpha']:g}" if probe == "ridge" else f"stopped at step {r['best_step']}"
        print(f"{run:30} {variant:>7} {probe:>6} {r['val_error_cm']:>7.2f} {r['val_error_cm_max']:>7.2f} "
              f"{r['mean_baseline_cm']:>14.2f} {r['corner_spread_cm']:>14.2f}   "
              f"({r['train_episodes']} train / {r['val_episodes']} val episodes, {r['features']} features, {extra})")
    if args.output:
        with output_folder(args.output, "read-back"):      # a failure leaves no folder it made
            os.makedirs(args.output, exist_ok=True)
            write_json_atomic(os.path.join(args.output, "readback.json"),
                              {"data": os.path.abspath(args.data), "frame": args.frame, "unit": "cm",
                               "target": "table position of the corner the operator grasps", "results": results})
        print(f"wrote {args.output}/readback.json")


def register(groups: dict) -> None:
    """Adds this group's commands to the parsers in `groups` (top, data, train, eval, recipe, bench)."""
    tr = groups["train"]
    ev = groups["eval"]
    p = tr.add_parser("dcae", help="train a PB/FP/FB DCAE on a demonstration file")
    p.add_argument("--data", required=True)
    p.add_argument("-o", "--output", required=True, help="run folder (model.pt, log.csv, tb/, run.json)")
    p.add_argument("--variant", default="pb", choices=VARIANTS)
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    p.add_argument("--epochs", type=count(1, 1_000_000), default=10, help="total epochs (also with --resume)")
    p.add_argument("--batch-size", type=count(2, 65536), default=32, help="per process")
    p.add_argument("--lr", type=POSITIVE, default=1e-3)
    p.add_argument("--lr-schedule", default="constant", choices=("constant", "cosine"),
                   help="cosine: decay per step from --lr to --lr-min over all epochs")
    p.add_argument("--lr-min", type=NONNEGATIVE, default=0.0)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--frames-per-epoch", type=count(0, 10 ** 9), default=0, help="0: the whole training split")
    p.add_argument("--val-frames", type=count(1, 10 ** 6), default=256, help="validation frames for the per-epoch PSNR")
    p.add_argument("--checkpoint-every", type=count(0, 10 ** 9), default=0, help="also checkpoint every N steps")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--workers", type=count(0, 64), default=0, help="DataLoader worker processes")
    p.add_argument("--threads", type=THREADS, default=0, help="torch CPU threads (0: default)")
    p.add_argument("--init-from", help="start from this checkpoint's weights (fine-tune; fresh optimizer)")
    p.add_argument("--foreground-weight", type=number(0.0, 1e6), default=0.0,
                   help="pixels off the scene's static background (towel, arms) weigh 1 + this in the loss "
                        "(0: the paper's plain MSE; synthetic data only)")
    p.add_argument("--camera-augment", type=number(0.0, 64.0), default=0.0, metavar="SIGMA",
                   help="show each training frame as a camera might: brightness x 0.8..1.2 and Gaussian noise of "
                        "up to SIGMA grey levels, the reconstruction target clean (0: off, the paper)")
    p.add_argument("--aux-weight", type=number(0.0, 1e6), default=0.0,
                   help="weight of a motion head on the features: the joints at the next gripper change and "
                        "--aux-ahead steps later, from the recording (0: reconstruction only, the paper)")
    p.add_argument("--aux-ahead", type=count(1, 100000), default=20, help="steps ahead of the motion head's second target")
    p.add_argument("--aux-target", choices=AUX_TARGETS, default="next",
                   help="the motion head's first target: the joints at the next gripper change (next), or at the "
                        "next change skipping grasps the recording shows did not hold, reopened soon after (held); "
                        "plan: the episode's plan, the joints at the grasp that held and at its release, from "
                        "every frame (the target of train lstm --plan-head; --aux-ahead unused)")
    p.add_argument("--aux-frames", type=count(0, 100000), default=0,
                   help="teach the motion head on each episode's first K frames only (0: every frame); with "
                        "--aux-target plan and K 1: the frame a --feature-hold 1 plan read-out sees")
    p.add_argument("--taught-frames-only", action="store_true",
                   help="with --aux-weight: train on the frames the motion head is taught only (with --aux-frames "
                        "K, each episode's first K; the reconstruction then sees only those)")
    p.add_argument("--aux-joint-weight", default="", metavar="NAME=W[,NAME=W]",
                   help="with --aux-weight: the motion head's loss weighs these joints' degrees W times the "
                        "others' (both halves of its target; e.g. r_hand_roll=4)")
    p.add_argument("--dense-only", action="store_true",
                   help="with --init-from and --aux-weight: train FC1/FC2 for the motion head alone, the "
                        "convolutions frozen (their outputs cached: a binary encoder's bits by the CPU encoder, a "
                        "float one's values as float16; no reconstruction)")
    p.add_argument("--resume", action="store_true", help="continue the run in the output folder")
    p.add_argument("--force", action="store_true", help="restart, replacing an existing run")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train_dcae)

    p = ev.add_parser("dcae", help="PSNR table and reconstruction figure of trained DCAEs")
    p.add_argument("runs", nargs="+", help="run folders or checkpoints")
    p.add_argument("--data", required=True)
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--max-frames", type=count(0, 10 ** 9), default=0, help="evenly spaced validation frames (0: all)")
    p.add_argument("--figure-frames", type=count(1, 64), default=4)
    p.add_argument("--force", action="store_true", help="replace an earlier evaluation in the output folder")
    p.set_defaults(func=cmd_eval_dcae)

    p = ev.add_parser("readback", help="how precisely the grasped towel corner can be read from an encoder's "
                                       "features (ridge regression, synthetic episodes)")
    p.add_argument("runs", nargs="+", help="DCAE run folders or checkpoints")
    p.add_argument("--data", required=True, help="a synthetic demonstration file (its episodes' seeds give the corners)")
    p.add_argument("--frame", type=count(0, 10 ** 6), default=0, help="which frame of each episode (0: before the arm moves)")
    p.add_argument("--probe", default="ridge", choices=("ridge", "mlp", "both"),
                   help="ridge: linear; mlp: two hidden layers of 128 (needs >= 10 training episodes)")
    p.add_argument("-o", "--output", help="also write readback.json here")
    p.add_argument("--force", action="store_true", help="replace an earlier readback.json")
    p.set_defaults(func=cmd_eval_readback)
