"""`train lstm`, `train dagger`, `eval lstm`: the motion generator."""
from __future__ import annotations

import argparse
import os
import time

from ..common.atomic import output_folder
from ..common.options import NONNEGATIVE, POSITIVE, SEED, THREADS, count, number
from ..common.outputs import check_output
from ..robot import GRIPPER_HAND_ROLL
from ..runtime.gripper import RULES
from ..vision.motion_head import PLAN_SPACES
from .hardware import _refuse_existing
from .settings import settings_from


def cmd_train_lstm(args) -> None:
    from ..motion.train import LstmSettings, train_lstm   # lazy: it loads torch
    check_output(args.output, [args.data] + ([] if args.encoder == "oracle" else [args.encoder])
                 + ([args.init_from] if args.init_from else []) + ([args.plan_data] if args.plan_data else []))
    s = settings_from(LstmSettings, args, progress=not args.quiet,
                      init_from=os.path.abspath(args.init_from) if args.init_from else "",
                      plan_data=os.path.abspath(args.plan_data) if args.plan_data else "")
    r = train_lstm(s)
    print(f"{args.output}: {r.get('epoch', 0)} epoch(s), loss {r.get('loss', float('nan')):.5f}, "
          f"multi-step joint RMSE on val {r.get('val_joint_rmse_deg')} deg")


def cmd_train_ensemble(args) -> None:
    from ..lstm.ensemble import merge_runs   # lazy: it loads torch
    from ..motion.select import select_and_merge   # lazy: it loads torch
    check_output(args.output, list(args.members))
    with output_folder(args.output, "ensemble"):
        if args.select:
            r = select_and_merge(args.members, args.output, args.select, episodes=args.select_episodes,
                                 seed=args.select_seed, steps=args.steps, backend=args.backend, force=args.force,
                                 echo=None if args.quiet else print)
        else:
            r = merge_runs(args.members, args.output, force=args.force)
    if args.select:
        print(f"kept {len(r['chosen'])} of {len(args.members)} by closed loop on {args.select_episodes} validation "
              f"scenes (rollout seed {args.select_seed}): " + ", ".join(r["chosen"]))
    print(f"{args.output}: an ensemble of {r['members']} LSTMs as one of {r['layers']} layers x {r['hidden']} "
          f"units (block-diagonal; its prediction is the members' mean)")


def cmd_train_readout(args) -> None:
    from ..motion.readout import refit_readout   # lazy: it loads torch
    check_output(args.output, [args.policy, args.data] + ([args.encoder] if args.encoder else []))
    r = refit_readout(args.policy, args.data, args.output, encoder=args.encoder, ridge=args.plan_ridge,
                      hold=args.feature_hold, force=args.force, progress=not args.quiet)
    fit = ", ".join(f"{s} {f['episodes']} episodes: grasp {f['grasp_rms']} {f['unit']} RMS"
                    + (f" (hand roll {f['joint_rms']['grasp'][GRIPPER_HAND_ROLL]})" if "joint_rms" in f else "")
                    + (f", fingertip {f['grasp_tip_cm_mean']} cm" if "grasp_tip_cm_mean" in f else "")
                    for s, f in r["fit"].items() if f)
    print(f"{args.output}: the plan read-out of {args.policy} refit on {r['train_episodes']} training episodes "
          f"of {args.data} ({fit}); its LSTM unchanged (readout.json)")


def cmd_train_dagger(args) -> None:
    from ..motion.dagger import DaggerSettings, run_dagger   # lazy: it loads torch
    check_output(args.output, [args.policy, args.data])
    s = settings_from(DaggerSettings, args, progress=not args.quiet)
    r = run_dagger(s)
    rates = ", ".join(f"round {x['round']}: {x['successes']}/{x['episodes']}" for x in r["rounds"])
    print(f"{args.output}: {len(r['rounds'])} DAgger round(s); rollout successes while collecting ({rates}); "
          f"the policy is {r['result']}")


def cmd_eval_lstm(args) -> None:
    from ..motion.evaluate import evaluate_lstm   # lazy: it loads torch
    check_output(args.output, [*args.runs, args.data])
    _refuse_existing([os.path.join(args.output, f) for f in ("lstm.json", "joints.png")], args.force)
    with output_folder(args.output, "evaluation"):
        evaluate_lstm(args.runs, args.data, args.output, episode=args.episode, progress=not args.quiet)


def _run_flags(p: argparse.ArgumentParser) -> None:
    """The flags of a resumable training run (train lstm, train dagger)."""
    p.add_argument("--threads", type=THREADS, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--resume", action="store_true", help="continue the run in the output folder")
    p.add_argument("--force", action="store_true", help="restart, replacing an existing run")
    p.add_argument("--quiet", action="store_true")


def register(groups: dict) -> None:
    """Adds this group's commands to the parsers in `groups` (top, data, train, eval, recipe, bench)."""
    tr = groups["train"]
    ev = groups["eval"]
    p = tr.add_parser("lstm", help="train the LSTM motion generator on an encoder's features")
    p.add_argument("--encoder", required=True,
                   help="DCAE run folder or checkpoint; 'oracle': the demonstrator's towel state instead of image "
                        "features (a diagnostic, synth/oracle.py; synthetic data only)")
    p.add_argument("--data", required=True)
    p.add_argument("-o", "--output", required=True, help="run folder (lstm.pt, log.csv, tb/, run.json)")
    p.add_argument("--epochs", type=count(1, 1_000_000), default=300, help="total epochs (also with --resume)")
    p.add_argument("--batch-size", type=count(1, 65536), default=16, help="episodes per batch")
    p.add_argument("--lr", type=POSITIVE, default=1e-3)
    p.add_argument("--alpha", type=NONNEGATIVE, default=0.1, help="weight of the multi-step loss Lm")
    p.add_argument("--beta", type=NONNEGATIVE, default=1.0, help="weight of the single-step loss Ls")
    p.add_argument("--gamma", type=NONNEGATIVE, default=0.1, help="weight of the internal-state loss Lh")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--clip", type=POSITIVE, default=1.0, help="gradient norm clip")
    p.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="cosine: from --lr down to --lr-min over all epochs")
    p.add_argument("--lr-min", type=NONNEGATIVE, default=0.0)
    p.add_argument("--init", choices=("chrono", "torch"), default="chrono",
                   help="LSTM gate biases: chrono (memory time scales up to the episode length) or torch's default")
    p.add_argument("--joint-norm", choices=("pooled", "per-joint"), default="pooled",
                   help="one std for all 12 joints (loss in degrees) or one per joint")
    p.add_argument("--head", choices=("absolute", "residual"), default="absolute",
                   help="absolute: the next vector (the paper); residual: the joints as per-step changes")
    p.add_argument("--feature-norm", choices=("all", "first"), default="all",
                   help="feature mean/std over all steps (the paper) or over the episodes' first frames")
    p.add_argument("--event-weight", type=NONNEGATIVE, default=0.0,
                   help="extra loss weight of the steps near a gripper change (0: the paper's uniform weight)")
    p.add_argument("--event-window", type=count(0, 100000), default=10, help="... within this many steps")
    p.add_argument("--feature-weight", type=NONNEGATIVE, default=1.0,
                   help="loss weight of each feature component against a joint's 1 (1: the paper's plain mean)")
    p.add_argument("--gripper-weight", type=NONNEGATIVE, default=1.0,
                   help="loss weight of the gripper component against a joint's 1")
    p.add_argument("--gripper-lead", type=count(0, 100000), default=0,
                   help="train as if every closing of the recorded gripper came this many steps earlier")
    p.add_argument("--binary-gripper", action="store_true",
                   help="the multi-step loss feeds back the gripper as open or closed (>= 0.5), as a real gripper "
                        "reports it; roll such an LSTM out with --gripper-rule threshold")
    p.add_argument("--chunk", type=count(0, 1000), default=0,
                   help="an auxiliary head on the top LSTM state predicts the joints and gripper of the next K "
                        "steps (action chunk, training only; 0: none)")
    p.add_argument("--chunk-weight", type=NONNEGATIVE, default=1.0, help="... its loss weight")
    p.add_argument("--feature-head", action="store_true",
                   help="the LSTM's features are the encoder's motion head's outputs (train dcae --aux-weight), a "
                        "fixed linear map of its features that the host applies (docs/training.md)")
    p.add_argument("--plan-head", action="store_true",
                   help="the LSTM's features are a ridge read-out of the episode's plan (the joints at the grasp "
                        "that held and at its release, from the recording), fit on the training episodes' "
                        "features (with --encoder oracle: of the towel state's 7 numbers); a fixed linear map "
                        "the host applies (docs/training.md)")
    p.add_argument("--plan-data", default="", metavar="FILE",
                   help="with --plan-head: fit the read-out on FILE's training episodes instead of --data's "
                        "(e.g. many short recordings: the read-out sees more scenes than the LSTM's demonstrations)")
    p.add_argument("--plan-ridge", type=NONNEGATIVE, default=0.1,
                   help="the plan read-out's ridge penalty against the mean squared error")
    p.add_argument("--plan-teacher", action="store_true",
                   help="with --plan-head: train on each training episode's recorded plan, the read-out only "
                        "for validation and at run time")
    p.add_argument("--plan-space", choices=PLAN_SPACES, default="joints",
                   help="with --plan-head: the plan's coordinates, the 24 joints or 'task': where they put the "
                        "right fingertip at the grasp and at the release (6, the robot's forward kinematics)")
    p.add_argument("--teacher-misses", action="store_true",
                   help="with --plan-teacher: until a missed grasp is reopened, the teacher's grasp is the miss, where "
                        "the operator's hand was going, not the grasp that held (from the recording's gripper); "
                        "with --encoder oracle: the oracle's corner is, in the training episodes, the miss's point "
                        "(measured worse for the oracle, docs/reproduction.md Issue 21 section 12)")
    p.add_argument("--relative-joints", action="store_true",
                   help="with --plan-head --feature-hold 1: the LSTM's joints, in and out, are measured from the plan "
                        "read-out's grasp pose, so that every scene's grasp is at 0 (golden/lstm.py relative_rows)")
    p.add_argument("--feature-hold", type=count(0, 100000), default=0,
                   help="the LSTM sees the mean of the episode's first K (projected) feature vectors, held from "
                        "step K on (0: every step's own)")
    p.add_argument("--init-from", help="start from this LSTM run's weights and normalization (same encoder)")
    p.add_argument("--val-every", type=count(1, 1_000_000), default=10, help="multi-step validation every N epochs")
    p.add_argument("--device", default="auto")
    _run_flags(p)
    p.set_defaults(func=cmd_train_lstm)

    p = tr.add_parser("dagger", help="DAgger: roll the policy out, label its states with the scripted operator, "
                                     "retrain on demonstrations + visits (synthetic demonstrator)")
    p.add_argument("--policy", required=True, help="the round-0 `train lstm` run")
    p.add_argument("--data", required=True, help="its demonstration file (trained on in every round)")
    p.add_argument("-o", "--output", required=True, help="DAgger folder (dagger.json, round_RR/)")
    p.add_argument("--rounds", type=count(1, 1000), default=3, help="total rounds (also with --resume)")
    p.add_argument("--episodes", type=count(1, 100000), default=40, help="rollouts per round")
    p.add_argument("--steps", type=count(2, 100000), default=480, help="steps per rollout")
    p.add_argument("--epochs", type=count(1, 1_000_000), default=20, help="training epochs per round")
    p.add_argument("--batch-size", type=count(1, 65536), default=16, help="episodes per batch (each kind)")
    p.add_argument("--lr", type=POSITIVE, default=5e-4, help="start of each round's cosine schedule")
    p.add_argument("--lr-min", type=NONNEGATIVE, default=1e-5)
    p.add_argument("--dagger-weight", type=POSITIVE, default=1.0, help="weight of the visits' motor loss")
    p.add_argument("--gripper-weight", type=number(0.0, 1e6), default=12.0,
                   help="the gripper's weight in that loss, against 1 for the mean of the 12 joints")
    p.add_argument("--expert-mix", type=number(0.0, 1.0), default=0.0,
                   help="probability per step of executing the expert's command instead of the policy's (beta)")
    p.add_argument("--backend", default="cpu", choices=["torch", "golden", "cpu", "oracle"],
                   help="encoder backend of the rollouts (cpu: bit-exact and fastest; fp encoders need torch)")
    p.add_argument("--gripper-rule", default="raw", choices=RULES)
    p.add_argument("--seed", type=SEED, default=0)
    _run_flags(p)
    p.set_defaults(func=cmd_train_dagger)

    p = tr.add_parser("readout", help="fit a plan-conditioned policy's read-out again, for another encoder or on "
                                      "other recordings; its LSTM unchanged (a policy pack; docs/training.md)")
    p.add_argument("--policy", required=True,
                   help="a `train lstm --plan-head` run, an ensemble of them, or a policy pack/folder")
    p.add_argument("--data", required=True, help="recordings whose training episodes the read-out is fit on")
    p.add_argument("--encoder", default="",
                   help="the encoder to read out (a bundle, checkpoint, DCAE run or policy pack; a float (fp) one "
                        "gives a float pack; default: the policy's own; needed for an --encoder oracle run)")
    p.add_argument("--plan-ridge", type=NONNEGATIVE, default=0.1,
                   help="the read-out's ridge penalty against the mean squared error (train lstm's default)")
    p.add_argument("--feature-hold", type=count(0, 100000), default=None,
                   help="hold the read-out over the first K frames (default: the policy's own hold)")
    p.add_argument("-o", "--output", required=True,
                   help="the policy pack to write (bundle.pbb, host/, readout.json; for a float encoder a float "
                        "pack: encoder.pt, host/, readout.json, rollout on backend torch)")
    p.add_argument("--force", action="store_true", help="replace an existing pack")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train_readout)

    p = tr.add_parser("ensemble", help="merge LSTM runs of one encoder (seeds of one recipe) into one LSTM whose "
                                       "prediction is their mean; every runtime runs it unchanged")
    p.add_argument("members", nargs="+", metavar="RUN", help="train lstm runs (or lstm.pt files), 2 to 16")
    p.add_argument("-o", "--output", required=True, help="the ensemble's folder (lstm.pt)")
    p.add_argument("--select", type=count(2, 16), default=0,
                   help="merge only the K runs that fold most often on validation scenes (selection.json)")
    p.add_argument("--select-episodes", type=count(1, 100000), default=50, help="validation scenes per run")
    p.add_argument("--select-seed", type=SEED, default=100,
                   help="rollout seed of the validation scenes (report the ensemble on another seed)")
    p.add_argument("--steps", type=count(2, 100000), default=480, help="steps per validation rollout")
    p.add_argument("--backend", default="cpu", choices=["torch", "golden", "cpu", "oracle"],
                   help="encoder backend of the validation rollouts (oracle for --encoder oracle runs)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--force", action="store_true", help="replace an existing ensemble")
    p.set_defaults(func=cmd_train_ensemble)

    p = ev.add_parser("lstm", help="multi-step joint prediction error of trained LSTMs")
    p.add_argument("runs", nargs="+")
    p.add_argument("--data", required=True)
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--episode", type=count(0, 10 ** 6), default=0, help="validation episode shown in joints.png")
    p.add_argument("--force", action="store_true", help="replace an earlier evaluation in the output folder")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_eval_lstm)
