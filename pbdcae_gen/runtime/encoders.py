"""The one encoder-backend registry: frame -> feature integers (and features), by name.

    enc = integer_encoder("cpu", bundle, isa="auto")    # .integers(frame), .batch(frames), .path
    fn = feature_encoder("csim", bundle=bundle, project="build/hls")   # frame -> float32 features

torch (the float reference: the torch model in eval mode, vision/model.py: feature_integers),
golden (numpy, bit-exact), cpu (the bit-packed C++ encoder through pybind11, runtime/cpu_encoder.py), csim (the generated HLS C++ of a
project, compiled with g++), fpga (the encoder IP through PYNQ) and oracle (no image: the
demonstrator's towel state, synth/oracle.py).  golden and fpga are the board's own entries
(pbdcae_board/encoders.py); the Policy, feature extraction (motion/features.py), DAgger (through
the Policy) and the board loop all build their encoder here.  Binary encoders give integers and
features = the host affine of them; the fp variant has features only, on torch.  torch itself is
loaded only by the torch backend: a bundle or project runs on the others without it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from golden import features
from pbdcae_board import encoders as board
from pbdcae_board.encoders import Encoder, EncoderError

from ..common.errors import PbdcaeError
from ..common.native import cache_dir, digest, hw_dir, source_digest
from ..hls import project as hls_project
from ..hls.csim import CSim
from ..hls.plan import make_plan
from ..hls.project import write_project
from ..synth.oracle import OracleFeatures
from .cpu_encoder import CpuEncoder

BACKENDS = ("torch", "golden", "cpu", "csim", "fpga", "oracle")


class _TorchIntegers(Encoder):
    def __init__(self, model):
        from ..vision.model import feature_integers   # torch: only the torch backend loads it
        super().__init__("torch", lambda frame: feature_integers(model, frame[None])[0])
        self.model, self._integers = model, feature_integers

    def batch(self, frames: np.ndarray) -> np.ndarray:
        return self._integers(self.model, frames)


def generator_digest() -> str:
    """What a generated project depends on besides its bundle: the generator (the hls package)
    and the C++ it renders and compiles (hw/hls_templates, hw/tb)."""
    return source_digest(Path(hls_project.__file__).parent, hw_dir() / "hls_templates", hw_dir() / "tb")


def cached_project(bundle) -> str:
    """An HLS project for this encoder in the C-sim cache, keyed by the bundle's and the
    generator's digests: a changed template or generator makes a new project, never C-simulates
    the old one."""
    key = digest([bundle.digest().encode(), generator_digest().encode()])[:16]
    out = cache_dir() / "policy-projects" / key
    if not (out / "project.json").is_file():
        write_project(make_plan(bundle), str(out), "policy csim backend", force=True)
    return str(out)


def integer_encoder(backend: str, bundle, *, model=None, project: str | None = None,
                    bitstream: str | None = None, isa: str = "auto", threads: int = 1) -> Encoder:
    """frame -> the feature layer's integers on `backend`, for the binary encoder `bundle`
    (torch needs `model`; csim a project, else one is generated in the cache; fpga a bitstream)."""
    if backend == "torch":
        if model is None:
            raise PbdcaeError("backend torch: needs the training run's model (a bundle alone has no torch model)")
        return _TorchIntegers(model)
    if backend == "cpu":
        enc = CpuEncoder(bundle, threads=threads, isa=isa)
        return Encoder("cpu", enc.integers, enc.path)
    if backend == "csim":
        sim = CSim(project or cached_project(bundle))
        return Encoder("csim", sim.run_top)
    if backend == "fpga" and bitstream is None:
        raise PbdcaeError("backend fpga: needs a policy folder with a bitstream (pbdcae-gen run --policy FOLDER), "
                          "or the deploy folder's run_policy.py on the board")
    if backend not in ("golden", "fpga"):
        raise PbdcaeError(f"backend {backend!r}: expected one of {', '.join(b for b in BACKENDS if b != 'oracle')}")
    try:
        return board.make(backend, bundle, bitstream=bitstream)
    except EncoderError as exc:
        raise PbdcaeError(str(exc)) from None


def feature_encoder(backend: str, *, bundle=None, model=None, project: str | None = None,
                    bitstream: str | None = None, isa: str = "auto"):
    """frame -> float32 features on `backend`: the host affine of its integers, the float encoder
    on torch (fp variant), the demonstrator's towel on oracle.  `.path` names the code path taken."""
    if backend == "oracle":
        return OracleFeatures()
    if backend == "torch" and model is not None and not model.binary_encoder:
        from ..vision.model import encode_frames        # torch: a model is given, so it is loaded already
        return lambda frame: encode_frames(model, frame[None])[0]
    if model is not None and not model.binary_encoder:
        raise PbdcaeError(f"backend {backend}: the {model.cfg.variant!r} encoder is float, it has no "
                          f"hardware path; use backend torch")
    if bundle is None:
        from ..vision.export import model_to_bundle     # torch, as above
        bundle = model_to_bundle(model)
    enc = integer_encoder(backend, bundle, model=model, project=project, bitstream=bitstream, isa=isa)
    return _Features(bundle, enc)


class _Features:
    def __init__(self, bundle, enc: Encoder):
        self.bundle, self.enc, self.path = bundle, enc, enc.path

    def __call__(self, frame) -> np.ndarray:
        return features(self.bundle, self.enc.integers(frame))
