"""`data synth|import|export|show`: demonstration files."""
from __future__ import annotations

from ..common.errors import PbdcaeError
from ..common.options import FRACTION, NONNEGATIVE, SEED, count
from ..common.outputs import check_output
from ..data.show import show_episode
from ..data.synthesize import synthesize
from ..synth.script import HAND_STARTS
from ..vision.config import PRESETS, preset
from ..worlds import DEFAULT_WORLD, WORLDS
from .hardware import _refuse_existing


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
        if h < 8 or w < 8:
            raise ValueError
        return h, w
    except ValueError:
        raise PbdcaeError(f"--size {text!r}: expected HEIGHTxWIDTH, each at least 8, e.g. 142x142") from None


def _size_of(args) -> tuple[int, int]:
    if args.preset:
        cfg = preset(args.preset)
        return cfg.height, cfg.width
    return _size(args.size)


def cmd_data_synth(args) -> None:
    h, w = _size_of(args)
    hand_start = args.hand_start or ("home" if args.world == "mujoco" else "grasp")
    r = synthesize(args.output, args.episodes, args.seed, h, w, args.length, progress=not args.quiet,
                   force=args.force, val_every=args.val_every, recovery_rate=args.recovery_rate,
                   hand_start=hand_start, world=args.world, workers=args.workers)
    print(f"wrote {args.output}: {r['episodes']} episodes, {r['frames']} frames of {h}x{w} "
          f"({r['frames'] / r['seconds']:.0f} frames/s); scripted fold succeeded in {r['fold_success']}"
          + (f"; {r['recoveries']} with a missed and retried grasp" if args.recovery_rate > 0 else ""))


def cmd_data_import(args) -> None:
    from ..data import importers   # lazy: it loads torch
    check_output(args.output, args.sources)
    h, w = _size_of(args)
    if args.kind == "lerobot":
        r = _lerobot().import_lerobot(
            args.sources, args.output, h, w, camera=args.camera, state_key=args.state_key,
            joint_names=args.joint_names.split(",") if args.joint_names else None,
            gripper_name=args.gripper_name, joint_units=args.joint_units,
            gripper_range=_gripper_range(args.gripper_range), val_every=args.val_every,
            rate_hz=args.rate_hz, force=args.force)
        print(f"wrote {args.output}: {r['episodes']} episode(s), {r['frames']} frames of {h}x{w} "
              f"at {r['rate_hz']:g} Hz from LeRobot {r['version']} camera {r['camera']}")
        return
    if args.kind == "frames":
        r = importers.import_frames(args.sources, args.output, h, w, val_every=args.val_every,
                                    rate_hz=args.rate_hz, force=args.force)
    else:
        r = importers.import_rosbags(args.sources, args.output, h, w, image_topic=args.image_topic,
                                     joint_topic=args.joint_topic, gripper_topic=args.gripper_topic,
                                     joint_names=args.joint_names, rate_hz=args.rate_hz,
                                     val_every=args.val_every, force=args.force)
    print(f"wrote {args.output}: {r['episodes']} episode(s), {r['frames']} frames of {h}x{w}")


def _lerobot():
    try:        # pyarrow and av come with the `interop` extra, which `make install` installs
        from ..data import lerobot   # lazy: an optional extra
    except ImportError as exc:
        raise PbdcaeError(f"LeRobot datasets need pyarrow and av ({exc.name} is missing): "
                          f"pip install 'pbdcae[interop]'") from None
    return lerobot


def _gripper_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise PbdcaeError(f"--gripper-range {text!r}: expected OPEN:CLOSED, e.g. 0:1 or 0:100") from None
    return lo, hi


def cmd_data_export(args) -> None:
    check_output(args.output, [args.data])
    r = _lerobot().export_lerobot(args.data, args.output, camera=args.camera, crf=args.crf, force=args.force)
    print(f"wrote {args.output}: LeRobot v3.0 dataset, {r['episodes']} episode(s), {r['frames']} frames "
          f"at {r['fps']} fps")


def cmd_data_show(args) -> None:
    check_output(args.output, [args.data])
    _refuse_existing([args.output], args.force)
    out = show_episode(args.data, args.episode, args.output, frames=args.frames, force=args.force)
    print(f"wrote {out}")


def register(groups: dict) -> None:
    """Adds this group's commands to the parsers in `groups` (top, data, train, eval, recipe, bench)."""
    data = groups["data"]
    p = data.add_parser("synth", help="paper-shaped synthetic cloth-folding demonstrations")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--episodes", type=count(1, 100000), default=75)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--size", default="142x142", help="frame HEIGHTxWIDTH")
    p.add_argument("--preset", choices=sorted(PRESETS), help="frame size of this model preset (overrides --size)")
    p.add_argument("--length", type=count(20, 100000), default=440, help="nominal steps per episode (10 Hz)")
    p.add_argument("--val-every", type=count(1, 10 ** 6), default=3,
                   help="every N-th episode (N-1, 2N-1, ...) is validation (3: the paper's 50/25 of 75)")
    p.add_argument("--recovery-rate", type=FRACTION, default=0.0,
                   help="fraction of episodes whose first grasp misses and is retried (default 0)")
    p.add_argument("--hand-start", choices=HAND_STARTS, default=None,
                   help="the operator's right hand at frame 0: 'grasp' (the fold-line default, every earlier file) "
                        "already turned to the grasp's roll; 'home' at the home posture, as a rollout starts, "
                        "turning during the first approach (the mujoco world's only start)")
    p.add_argument("--world", choices=WORLDS, default=DEFAULT_WORLD,
                   help="fold-line (default): the rendered fold-line towel; mujoco: MuJoCo physics, a flex cloth")
    p.add_argument("--workers", type=count(1, 256), default=1,
                   help="--world mujoco: episodes simulated in this many processes side by side")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_data_synth)

    p = data.add_parser("import", help="import recordings: a folder of episode folders, or ROS 1/2 bags")
    p.add_argument("kind", choices=["frames", "rosbag", "lerobot"])
    p.add_argument("sources", nargs="+", help="frames: one folder holding episode folders; rosbag: bag file(s)/folder(s); "
                                              "lerobot: one LeRobot dataset folder (v2.1 or v3.0)")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--size", default="142x142", help="model input HEIGHTxWIDTH (centre-crop, then resize)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="frame size of this model preset (overrides --size)")
    p.add_argument("--val-every", type=count(1, 10 ** 6), default=3, help="every N-th episode (N-1, 2N-1, ...) is validation")
    p.add_argument("--rate", dest="rate_hz", type=NONNEGATIVE, default=0.0,   # the library's name
                   help="resample to this rate in Hz (rosbag: default 10; frames: rate of the recording)")
    p.add_argument("--image-topic")
    p.add_argument("--joint-topic")
    p.add_argument("--gripper-topic")
    p.add_argument("--joint-names", help="comma-separated names of the 12 joints, in model order "
                                         "(rosbag: JointState names; lerobot: names of --state-key)")
    p.add_argument("--camera", help="lerobot: the video feature (default: the only one, or observation.images.head)")
    p.add_argument("--state-key", default="observation.state", help="lerobot: the vector feature with joints and gripper")
    p.add_argument("--gripper-name", help="lerobot: the gripper's name in --state-key (default r_gripper, or the "
                                          "13th of 13 values)")
    p.add_argument("--joint-units", choices=("deg", "rad"), default="deg",
                   help="lerobot: unit of the joint values (stored as degrees)")
    p.add_argument("--gripper-range", default="0:1", help="lerobot: OPEN:CLOSED gripper values, mapped to 0..1")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=cmd_data_import)

    p = data.add_parser("export", help="write demonstrations as a LeRobot v3.0 dataset folder")
    p.add_argument("kind", choices=["lerobot"])
    p.add_argument("data", help="demonstration file (.h5)")
    p.add_argument("-o", "--output", required=True, help="the dataset folder")
    p.add_argument("--camera", default="observation.images.head", help="the video feature's name")
    p.add_argument("--crf", type=count(0, 63), default=30, help="AV1 quality (lower is closer; LeRobot's default 30)")
    p.add_argument("--force", action="store_true", help="replace an existing folder")
    p.set_defaults(func=cmd_data_export)

    p = data.add_parser("show", help="contact sheet and joint plot of one episode (PNG)")
    p.add_argument("data")
    p.add_argument("--episode", default="0", help="index or name")
    p.add_argument("--frames", type=count(1, 1000), default=16, help="frames in the contact sheet")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.set_defaults(func=cmd_data_show)
