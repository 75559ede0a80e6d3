"""`run`, `rollout`, `bench cpu`: the policy on recorded episodes and in the demonstrator."""
from __future__ import annotations

import os

from ..artefacts import FLOAT_PACK, HLS_PROJECT, POLICY_FOLDER, POLICY_PACK, identify, open_encoder
from ..common.atomic import output_folder
from ..common.errors import PbdcaeError
from ..common.options import CPU_ISAS, NONNEGATIVE, POSITIVE, SEED, THREADS, count
from ..common.outputs import check_output
from ..runtime.gripper import RULES, make_rule
from ..runtime.rollout import replay, rollout
from ..runtime.views import VIEWS, MeanReplay, ViewedPolicy, check_view
from ..worlds import DEFAULT_WORLD, WORLDS
from .hardware import _refuse_existing


def cmd_bench_cpu(args) -> None:
    from ..runtime.cpu_bench import bench_cpu   # lazy: it loads torch
    if args.frames < 1 or args.threads < 1:
        raise PbdcaeError(f"--frames and --threads must be >= 1 (got {args.frames}, {args.threads})")
    bundle, source = open_encoder(args.model)
    for line in bench_cpu(bundle, source, args.model, frames=args.frames, threads=args.threads, isa=args.isa,
                          torch_reference=not args.no_torch):
        print(line)


def _policy(args):
    from ..runtime.policy import Policy   # lazy: it loads torch
    if args.threads:
        import torch   # lazy: torch
        torch.set_num_threads(args.threads)      # e.g. 1 per process when several run side by side
    if identify(args.policy) in (HLS_PROJECT, POLICY_FOLDER, POLICY_PACK, FLOAT_PACK):
        pol = Policy.from_project(args.policy, backend=args.backend, color=args.color, isa=args.isa)
    else:
        pol = Policy.from_run(args.policy, backend=args.backend, color=args.color, isa=args.isa)
    pol.max_joint_step_deg = args.max_joint_step
    pol.gripper_rule = make_rule(args.gripper_rule)
    return pol


def cmd_run(args) -> None:
    pol = _policy(args)
    r = replay(pol, args.data, args.episode)
    t = r["timing_ms"]
    path = f", path {pol.encoder_path}" if pol.encoder_path else ""
    print(f"replayed episode {r['episode']} ({r['steps']} steps, backend {args.backend}{path}): single-step joint "
          f"RMSE {r['joint_rmse_deg']:.3f} deg, gripper RMSE {r['gripper_rmse']:.3f}")
    print(f"per step: preprocess {t['preprocess']:.3f} ms, encoder {t['encoder']:.3f} ms, lstm {t['lstm']:.3f} ms")


def cmd_rollout(args) -> None:
    check_view(args.view, args.frame_noise, args.brightness)
    if args.output:
        check_output(args.output, [args.policy])
        _refuse_existing([os.path.join(args.output, "rollouts.json")], args.force)
    if args.record:
        check_output(args.record, [args.policy])
        _refuse_existing([args.record], args.force)
    if args.backend == "mean-replay":
        pol = MeanReplay(args.policy)      # the options it does not use are refused (cli/honoured.py)
    else:
        pol = ViewedPolicy(_policy(args), args.view, args.frame_noise, args.brightness, args.seed)
    with output_folder(args.output, "rollouts"):
        s = rollout(pol, args.episodes, args.seed, args.steps, pol.height, pol.width, args.output,
                    progress=not args.quiet, record=args.record, force=args.force, world=args.world)
    print(f"closed loop in {args.world}, {s['episodes']} episode(s) x {s['steps']} steps, backend {args.backend}: "
          f"fold success {s['successes']}/{s['episodes']} ({100 * s['success_rate']:.0f} %)"
          + (f"; wrote {args.output}/rollouts.json" if args.output else "")
          + (f"; recorded the episodes in {args.record}" if args.record else ""))


def register(groups: dict) -> None:
    """Adds this group's commands to the parsers in `groups` (top, data, train, eval, recipe, bench)."""
    sub = groups["top"]
    bench = groups["bench"]
    for name, helptext in (("run", "replay a recorded episode through the policy (open loop)"),
                           ("rollout", "closed loop in a world: the fold-line demonstrator or MuJoCo")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--policy", required=True, help="`train lstm` run folder, or an exported folder with host/")
        p.add_argument("--backend", default="golden",
                       choices=["torch", "golden", "cpu", "csim", "fpga"] + (["oracle", "mean-replay"]
                                                                             if name == "rollout" else []),
                       help="encoder: torch (float reference), golden (numpy), cpu (bit-packed C++), csim, fpga (on the board)"
                            + ("; oracle: the world's hidden state, for LSTMs trained with --encoder oracle; "
                               "mean-replay: the control that replays the mean trajectory of the training episodes "
                               "of the demonstration file --policy names" if name == "rollout" else ""))
        p.add_argument("--color", default="rgb", choices=["rgb", "bgr"], help="channel order of the frames")
        p.add_argument("--isa", default="auto", choices=list(CPU_ISAS),
                       help="--backend cpu: the CPU encoder's code path (auto: the fastest this CPU has)")
        p.add_argument("--threads", type=THREADS, default=0, help="torch threads (0: torch's default)")
        p.add_argument("--max-joint-step", type=NONNEGATIVE, default=0.0,
                       help="limit each command to this many degrees from the joint reading (0: off)")
        p.add_argument("--gripper-rule", default="raw", choices=RULES,
                       help="raw: the LSTM's command as it is; hysteresis: close at >= 0.65 and open at <= 0.35, "
                            "each held 2 steps; threshold: closed iff >= 0.5, for --binary-gripper LSTMs "
                            "(runtime/gripper.py)")
        if name == "run":
            p.add_argument("--data", required=True)
            p.add_argument("--episode", default="0")
            p.set_defaults(func=cmd_run)
        else:
            p.add_argument("--episodes", type=count(1, 100000), default=20)
            p.add_argument("--steps", type=count(2, 1000000), default=480)
            p.add_argument("--seed", type=SEED, default=0)
            p.add_argument("--world", default=DEFAULT_WORLD, choices=WORLDS,
                           help="fold-line: the rendered fold-line towel (fast); mujoco: MuJoCo physics, a flex "
                                "cloth (worlds/mujoco)")
            p.add_argument("--view", default="camera", choices=VIEWS,
                           help="what the policy is shown (runtime/views.py): camera; grey, a constant frame; "
                                "first, frame 0 throughout (the controls constant_frame and first_frame_only)")
            p.add_argument("--frame-noise", type=NONNEGATIVE, default=0.0,
                           help="Gaussian noise of this many grey levels added to every frame the policy sees")
            p.add_argument("--brightness", type=POSITIVE, default=1.0,
                           help="gain on every frame the policy sees (e.g. 0.8), before the noise")
            p.add_argument("-o", "--output")
            p.add_argument("--record", help="also write the rollouts as a demonstration file (.h5: frames, joints, "
                                            "gripper), e.g. for `data export lerobot`")
            p.add_argument("--force", action="store_true", help="replace an earlier rollouts.json in the output folder "
                                                                "(and the --record file)")
            p.add_argument("--quiet", action="store_true")
            p.set_defaults(func=cmd_rollout)

    p = bench.add_parser("cpu", help="the bit-packed CPU encoder: ms per frame and per layer, beside torch and golden")
    p.add_argument("model", help="DCAE run, checkpoint, bundle or exported project")
    p.add_argument("--frames", type=count(1, 10 ** 6), default=50, help="timed frames per encoder")
    p.add_argument("--threads", type=count(1, 1024), default=1, help="CPU encoder (and torch) threads")
    p.add_argument("--isa", default="auto", choices=list(CPU_ISAS),
                   help="the code path (auto: the fastest this CPU has; one it lacks is an error)")
    p.add_argument("--no-torch", action="store_true", help="skip the torch reference (no checkpoint needed)")
    p.set_defaults(func=cmd_bench_cpu)
