"""The policy runtime: camera frame -> joint angles + gripper command (robot.py), one step at a time.

    policy = Policy.from_run("runs/pb-lstm", backend="golden")
    policy.reset()                                    # between episodes
    joints, gripper = policy.step(frame, joints_now, gripper_now)

frame: uint8 (H, W, 3) of any size, RGB (color="bgr" for BGR cameras, e.g. OpenCV);
it is centre-cropped and resized to the encoder's input by the board's preprocessing
(pbdcae_board/preprocess.py: the bytes training's loader and the board compute).
Encoder backends (runtime/encoders.py, the one registry): torch, golden, cpu, csim, fpga (a policy
folder whose project holds bitstream/pbdcae.bit and .hwh) and oracle (rollouts of `--encoder oracle`
LSTMs).  The step is the board's loop (pbdcae_board/loop.py) with the PC's extras around it: input
checks, BGR cameras, the optional joint step limit and gripper rule.  The LSTM step is the numpy
runtime (golden/lstm.py) that the board's ARM runs, on the arrays `export` writes.
"""
from __future__ import annotations

import json
import os

import numpy as np

from golden import write_bundle
from golden.lstm import LstmRuntime
from pbdcae_board.loop import BoardPolicy
from pbdcae_board.preprocess import Resizer

from ..artefacts import (FLOAT_PACK, FLOAT_PACK_ENCODER, POLICY_PACK, identify, open_encoder, open_lstm_run,
                         open_project)
from ..common.atomic import staged_dir
from ..common.errors import PbdcaeError
from ..robot import GRIPPER_NAME, JOINT_NAMES
from .encoders import BACKENDS, feature_encoder


PACK_README = """# pbdcae policy pack

bundle.pbb (the binary encoder: packed weights, thresholds, host affine; docs/format.md) and
host/lstm.npz + host/policy.json (the LSTM the board's ARM runs; golden/lstm.py).

    pbdcae-gen rollout --policy THIS --backend cpu --episodes 20     # closed loop, synthetic scenes
    pbdcae-gen run --policy THIS --backend cpu --data demos.h5 --episode 3
    pbdcae-gen export THIS -o build/hls --board zcu102              # its HLS project (+ host/), then
    pbdcae-gen deploy build/hls -o build/deploy [--no-bitstream]     # the board folder
"""


def pack_host_files(pack: str) -> dict:
    """{relative path: bytes} of a policy pack's host/ files, checked to load and to fit its bundle."""
    host = os.path.join(pack, "host", "lstm.npz")
    lstm = LstmRuntime.load(host)
    bundle, _ = open_encoder(pack)
    _check_lstm_fits(pack, bundle, lstm)
    with open(host, "rb") as f:
        npz = f.read()
    info = json.dumps(lstm.info, indent=2) + "\n"
    return {"host/lstm.npz": npz, "host/policy.json": info.encode()}


def write_policy_pack(out_dir: str, bundle, host: dict, force: bool = False) -> str:
    """bundle.pbb + host/ (+ README.md) into out_dir, written beside it and renamed (never half-written)."""
    return _write_pack(out_dir, host, PACK_README, force,
                       lambda tmp: write_bundle(bundle, os.path.join(tmp, "bundle.pbb")))


def _write_pack(out_dir: str, files: dict, readme: str, force: bool, fill=None) -> str:
    """{relative path: bytes} + README.md into out_dir (fill(tmp) adds what is not bytes), staged and
    renamed: the one writer of policy packs and float packs."""
    out = os.path.abspath(out_dir)
    if os.path.lexists(out) and not force:
        raise PbdcaeError(f"{out_dir}: already exists (use `force` to replace it)")
    if os.path.exists(out) and not os.path.isdir(out):
        raise PbdcaeError(f"{out_dir}: exists and is not a folder")
    with staged_dir(out, replace=force) as tmp:
        if fill is not None:
            fill(tmp)
        for rel, data in {**files, "README.md": readme.encode()}.items():
            os.makedirs(os.path.dirname(os.path.join(tmp, rel)) or tmp, exist_ok=True)
            with open(os.path.join(tmp, rel), "wb") as f:
                f.write(data)
    return out_dir


FLOAT_PACK_README = """# pbdcae float policy pack

encoder.pt (a float (fp) encoder's checkpoint: no binary weights, no hardware path) and host/lstm.npz +
host/policy.json (the LSTM, golden/lstm.py), written by `train readout` for an fp encoder: the
float twin of a policy pack, to measure what binarization costs with the same motion model.

    pbdcae-gen rollout --policy THIS --backend torch --episodes 20
"""


def write_float_pack(out_dir: str, checkpoint: str, host: dict, force: bool = False) -> str:
    """encoder.pt (the bytes of the float checkpoint `checkpoint`) + host/ (+ README.md) into out_dir,
    staged and renamed like write_policy_pack."""
    with open(checkpoint, "rb") as f:
        encoder = f.read()
    return _write_pack(out_dir, {FLOAT_PACK_ENCODER: encoder, **host}, FLOAT_PACK_README, force)


def _check_lstm_fits(where: str, bundle, lstm: LstmRuntime) -> None:
    if not np.array_equal(bundle.affine_scale.astype(np.float32), lstm.feature_scale) or \
            not np.array_equal(bundle.affine_shift.astype(np.float32), lstm.feature_shift):
        raise PbdcaeError(f"{where}: host/lstm.npz feature_scale/feature_shift differ from the encoder "
                          f"bundle's host affine (encoder and LSTM from different trainings)")
    if bundle.feature_size != lstm.encoder_features:
        raise PbdcaeError(f"{where}: encoder gives {bundle.feature_size} features, the LSTM expects "
                          f"{lstm.info['features']}")


class Policy:
    def __init__(self, lstm: LstmRuntime, encoder_fn, in_hw: tuple[int, int], color: str = "rgb",
                 backend: str = "golden"):
        if color not in ("rgb", "bgr"):
            raise PbdcaeError(f"color {color!r}: expected rgb or bgr")
        self.lstm, self.encode, (self.height, self.width) = lstm, encoder_fn, in_hw
        self.color, self.backend = color, backend
        self.loop = BoardPolicy(lstm, encoder_fn, Resizer(*in_hw).to_input)     # step checks the frame first
        self.encoder_path = getattr(encoder_fn, "path", None)   # the CPU encoder's code path (cpu backend)
        self.nf = int(lstm.info["features"])
        # opt-in safety limit: a command moves each joint at most this far from its reading (degrees per
        # step; 0 = off).  The LSTM's first command from the zero state can be far from the start
        # posture (docs/reproduction.md); a real arm should not follow such a jump in one step.
        self.max_joint_step_deg = 0.0
        self.gripper_rule = None          # a runtime/gripper.py GripperLatch, or None: the raw command

    @property
    def timing(self) -> dict:
        """Seconds per stage summed over the steps run, and "steps"."""
        return self.loop.totals()

    @property
    def last_input(self) -> np.ndarray:
        """The LSTM's input of the last step: the visited state, for DAgger (motion/dagger.py)."""
        return self.loop.last_input

    # ---------------------------------------------------------------- build
    @classmethod
    def from_run(cls, run: str, backend: str = "golden", color: str = "rgb", project: str | None = None,
                 isa: str = "auto") -> "Policy":
        """From a `train lstm` run folder (lstm.pt; the encoder it was trained on is
        loaded from the run recorded in it).  isa: the CPU encoder's path (backend cpu)."""
        if backend not in BACKENDS:
            raise PbdcaeError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
        r = open_lstm_run(run)
        lstm = LstmRuntime(r.host_arrays(), f"{run}: lstm")
        if r.encoder is None and backend != "oracle":
            raise PbdcaeError(f"{run}: trained with `encoder` oracle (the demonstrator's towel state, no image); "
                              f"it runs only in the demonstrator: rollout with `backend` oracle")
        if r.encoder is not None and backend == "oracle":
            raise PbdcaeError(f"backend oracle: runs only LSTMs trained with `encoder` oracle; {run} "
                              f"was trained on image features")
        if r.encoder is None:
            rec = r.payload["encoder"]
            return cls(lstm, feature_encoder("oracle"), (int(rec["height"]), int(rec["width"])), color, backend)
        fn = feature_encoder(backend, model=r.encoder, project=project, isa=isa)
        return cls(lstm, fn, (r.encoder.cfg.height, r.encoder.cfg.width), color, backend)

    @classmethod
    def from_project(cls, project: str, backend: str = "csim", color: str = "rgb", isa: str = "auto") -> "Policy":
        """From an exported folder: host/lstm.npz and the HLS project (golden via its bundle, csim via g++),
        or a policy pack (bundle and host/ only; csim then builds the bundle's project in the cache),
        or a float pack (encoder.pt and host/; torch only)."""
        kind = identify(project)
        if kind == FLOAT_PACK:
            return cls._from_float_pack(project, backend, color)
        pack = kind == POLICY_PACK
        if not pack:
            open_project(project)
        host = os.path.join(project, "host", "lstm.npz")
        if not os.path.isfile(host):
            raise PbdcaeError(f"{project}: host/lstm.npz missing (export an LSTM run to get a policy folder)")
        lstm = LstmRuntime.load(host)
        bundle, _ = open_encoder(project)
        _check_lstm_fits(project, bundle, lstm)
        if backend == "fpga" and pack:
            raise PbdcaeError(f"backend fpga: {project} is a policy pack without a bitstream; export it "
                              f"(pbdcae-gen export {project} -o DIR --board B), build and deploy it")
        if backend not in ("golden", "cpu", "csim", "fpga"):
            raise PbdcaeError(f"backend {backend!r}: a policy folder runs golden, cpu, csim or fpga "
                              f"(torch needs the training run)")
        fn = feature_encoder(backend, bundle=bundle, project=None if pack else project, isa=isa,
                             bitstream=os.path.join(project, "bitstream", "pbdcae.bit"))
        h, w, _ = bundle.input_shape
        return cls(lstm, fn, (h, w), color, backend)

    @classmethod
    def _from_float_pack(cls, pack: str, backend: str, color: str) -> "Policy":
        if backend != "torch":
            raise PbdcaeError(f"backend {backend!r}: {pack} is a float policy pack (an fp encoder, no hardware "
                              f"path); it runs on backend torch only")
        from ..vision.checkpoint import load_checkpoint, model_hash   # torch: the float encoder
        lstm = LstmRuntime.load(os.path.join(pack, "host", "lstm.npz"))
        model, _ = load_checkpoint(os.path.join(pack, FLOAT_PACK_ENCODER))
        if lstm.info.get("encoder_hash") != model_hash(model):
            raise PbdcaeError(f"{pack}: host/policy.json encoder_hash {lstm.info.get('encoder_hash')!r} is not "
                              f"{FLOAT_PACK_ENCODER}'s ({model_hash(model)}): encoder and LSTM from different packs")
        if model.cfg.feature_size != lstm.encoder_features:
            raise PbdcaeError(f"{pack}: {FLOAT_PACK_ENCODER} gives {model.cfg.feature_size} features, the LSTM "
                              f"expects {lstm.encoder_features}")
        fn = feature_encoder("torch", model=model)
        return cls(lstm, fn, (model.cfg.height, model.cfg.width), color, backend)

    # ---------------------------------------------------------------- run
    def bind_scene(self, demo) -> None:
        """Called by the rollout with each new demonstrator scene (the oracle encoder reads its towel)."""
        if hasattr(self.encode, "bind"):
            self.encode.bind(demo)

    def reset(self) -> None:
        self.loop.reset()
        if self.gripper_rule is not None:
            self.gripper_rule.reset()

    def step(self, frame, joints, gripper) -> tuple[np.ndarray, float]:
        arr = np.asarray(frame)
        if arr.dtype != np.uint8:
            raise PbdcaeError(f"policy: frame dtype {arr.dtype}, expected uint8")
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise PbdcaeError(f"policy: frame shape {arr.shape}, expected (H, W, 3) {self.color.upper()}")
        if self.color == "bgr":
            arr = arr[..., ::-1]
        j = np.asarray(joints, dtype=np.float32).reshape(-1)
        if j.shape != (len(JOINT_NAMES),):
            raise PbdcaeError(f"policy: {j.size} joint readings, expected {len(JOINT_NAMES)}")
        if not np.all(np.isfinite(j)) or not np.isfinite(gripper):
            bad = [JOINT_NAMES[k] for k in np.nonzero(~np.isfinite(j))[0]] or [GRIPPER_NAME]
            raise PbdcaeError(f"policy: NaN/inf reading for {', '.join(bad)}")
        cmd, grip = self.loop.step(arr, j, gripper)
        if self.max_joint_step_deg > 0:
            cmd = j + np.clip(cmd - j, -self.max_joint_step_deg, self.max_joint_step_deg)
        if self.gripper_rule is not None:
            grip = self.gripper_rule(grip)
        return cmd, grip
