#!/usr/bin/env python3
"""Run the deployed policy: camera (or a recorded .h5 episode) -> encoder -> LSTM -> joints.

    python3 run_policy.py --camera 0 --steps 500                   # on the board: FPGA encoder
    python3 run_policy.py --backend csim --data demos.h5 --episode 0 --steps 20   # a PC dry run
    python3 run_policy.py --backend cpu --camera 0       # no overlay: the CPU encoder (NEON on the A53)
    python3 run_policy.py --camera 0 --fallback cpu      # the FPGA, or the CPU encoder when no overlay loads

numpy only (pynq on the board for --backend fpga, h5py for --data, OpenCV for --camera); prints
the joint command of each step and the paper's Table II per stage at the end.  Where no robot
is connected, the joints fed back are the recorded ones (--data) or the last command (--camera).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import numpy as np                                   # noqa: E402

from golden import LstmRuntime, read_bundle          # noqa: E402
from pbdcae_board.encoders import EncoderError, make  # noqa: E402
from pbdcae_board.episode import episode_problem, whole_attribute  # noqa: E402
from pbdcae_board.fpga import beat_problem           # noqa: E402
from pbdcae_board.loop import BoardPolicy            # noqa: E402


def fail(msg: str) -> None:
    print(f"run_policy: error: {' '.join(str(msg).split())}", file=sys.stderr)     # one line, always
    sys.exit(2)


class OneLineParser(argparse.ArgumentParser):
    def error(self, message):            # argparse's usage block and message would be 2-3 lines
        fail(f"{message} (--help for usage)")


def load(name: str, reader, expected: str):
    """A file of the deploy folder through `reader`, or one line naming it."""
    path = os.path.join(HERE, name)
    try:
        return reader(path)
    except (OSError, ValueError, KeyError, EOFError) as exc:     # BundleError/LstmFileError/JSON errors too
        fail(f"{path}: {getattr(exc, 'strerror', None) or exc} (expected {expected}; deploy again)")


def read_manifest(path: str) -> dict:
    with open(path) as fh:
        man = json.load(fh)
    if not (isinstance(man, dict) and all(isinstance(man.get(k), str) for k in ("project", "board"))):
        raise ValueError("not a deploy manifest with 'project' and 'board'")
    shape = man.get("input_shape")
    if not (isinstance(shape, list) and len(shape) == 3 and all(isinstance(v, int) for v in shape)):
        raise ValueError(f"input_shape {shape!r}: expected [H, W, 3]")
    problem = beat_problem(man.get("beat_pixels", 1), shape[0], shape[1])   # before issue 26: 1
    if problem:
        raise ValueError(problem)
    return man


def encoder(backend: str, bundle, manifest: dict, args):
    """The backend's integers function from the one registry (pbdcae_board/encoders.py); --fallback
    cpu takes the CPU encoder when the overlay does not load."""
    layout = manifest.get("params") or []
    options = {"fpga": {"bitstream": os.path.join(HERE, "overlay", "pbdcae.bit"), "params_layout": layout,
                        "arch_id": manifest.get("arch_id"), "beat_pixels": manifest.get("beat_pixels", 1)},
               "cpu": {"folder": os.path.join(HERE, "cpu"), "isa": args.isa, "threads": args.threads},
               "csim": {"folder": os.path.join(HERE, "csim"), "module": manifest.get("csim_module") or "",
                        "params_layout": layout}}
    try:
        enc = make(backend, bundle, **options.get(backend, {}))
    except EncoderError as exc:
        if backend != "fpga" or args.fallback != "cpu":
            fail(f"{exc} (--fallback cpu runs the CPU encoder instead)" if backend == "fpga" else exc)
        print(f"no overlay ({exc}); falling back to the CPU encoder")
        backend = "cpu"
        try:
            enc = make(backend, bundle, **options[backend])
        except EncoderError as exc2:
            fail(exc2)
    if backend == "cpu":
        print(f"CPU encoder, path {enc.path}, {args.threads} thread(s) asked"
              + ("" if args.threads == 1 else " (it keeps as many as make a frame faster)"))
    return enc.integers


def frames_from_h5(path: str, episode: int, joints_per_step: int):
    """One episode of a demonstration file, with the checks `pbdcae-gen run` makes of it
    (pbdcae_board/episode.py), or one line naming the file, episode and field."""
    try:
        import h5py                          # optional on the board: only --data reads a file
    except ImportError:
        fail("--data needs h5py")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        fail(f"{path}: not a readable demonstration file ({exc})")
    try:
        height, width = (whole_attribute(f.attrs.get(k), k, 1) for k in ("height", "width"))
        names = sorted(f["episodes"]) if "episodes" in f else []
        if not 0 <= episode < len(names):
            fail(f"{path}: episode {episode} out of range (0..{len(names) - 1})")
        g = f["episodes"][names[episode]]
        frames, joints, gripper = g["frames"], g["joints"][()], g["gripper"][()]
        problem = episode_problem(frames, joints, gripper, height, width, joints_per_step)
        if problem:
            fail(f"{path}: episode {names[episode]}: {problem}")
        frames = frames[()]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        fail(f"{path}: episode {episode}: unreadable ({exc})")
    return frames, joints.astype(np.float32), gripper.astype(np.float32)[:, 0]


def main() -> None:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--camera", type=int, help="OpenCV camera index")
    src.add_argument("--data", help="a demonstration .h5 file")
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--backend", choices=("fpga", "cpu", "csim", "golden"), default="fpga")
    ap.add_argument("--fallback", choices=("none", "cpu"), default="none",
                    help="--backend fpga: run the CPU encoder when no overlay loads")
    ap.add_argument("--isa", choices=("auto", "avx512", "avx2", "neon", "portable"), default="auto",
                    help="the CPU encoder's code path (auto: NEON on the board's ARM)")
    ap.add_argument("--threads", type=int, default=1, help="CPU encoder threads")
    args = ap.parse_args()
    if args.steps < 1:
        fail("--steps must be >= 1")
    if args.threads < 1:
        fail("--threads must be >= 1")
    manifest = load("deploy.json", read_manifest, "the deploy manifest, JSON")
    bundle = load("bundle.pbb", read_bundle, "the encoder bundle")
    lstm = load(os.path.join("host", "lstm.npz"), LstmRuntime.load, "the LSTM's host file")
    policy = BoardPolicy.for_bundle(bundle, lstm, encoder(args.backend, bundle, manifest, args))
    policy.reset()
    print(f"policy of {manifest['project']} ({manifest['board']}), backend {args.backend}")
    if args.data:
        frames, joints, gripper = frames_from_h5(args.data, args.episode, int(lstm.info["joints"]))
        steps = min(args.steps, len(frames))
        for t in range(steps):
            cmd, grip = policy.step(frames[t], joints[t], float(gripper[t]))
            print(f"step {t:4d}: joints " + " ".join(f"{v:7.2f}" for v in cmd) + f"  gripper {grip:.3f}")
    else:
        try:
            import cv2                       # optional: only --camera needs OpenCV
        except ImportError:
            fail("--camera needs OpenCV (cv2)")
        cam = cv2.VideoCapture(args.camera)
        if not cam.isOpened():
            fail(f"camera {args.camera} does not open")
        cmd, grip = np.zeros(int(lstm.info["joints"]), np.float32), 0.0
        for t in range(args.steps):
            ok, bgr = cam.read()
            if not ok:
                fail(f"camera {args.camera}: no frame at step {t}")
            cmd, grip = policy.step(bgr[..., ::-1], cmd, grip)
            print(f"step {t:4d}: joints " + " ".join(f"{v:7.2f}" for v in cmd) + f"  gripper {grip:.3f}")
    for line in policy.table():
        print(line)


if __name__ == "__main__":
    main()
