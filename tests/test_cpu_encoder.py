"""The bit-packed CPU encoder == the golden model, every bit and integer at every layer
boundary, on each code path this machine has, with 1 and 2 threads."""
import numpy as np
import pytest

from golden import FrameError, run_encoder
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.runtime import cpu_encoder
from pbdcae_gen.runtime.cpu_encoder import CpuEncoder
from pbdcae_gen.vision.checkpoint import save_checkpoint
from pbdcae_gen.vision.config import ModelConfig
from pbdcae_gen.vision.export import model_to_bundle

from conftest import frames_for, get_model
from test_cli import assert_clean_error, run

ODD = ModelConfig(13, 9, (4, 9), (), 5)              # no hidden FC, odd sizes
WIDE = ModelConfig(11, 16, (70, 130), (65,), 3)      # > 64 channels, not multiples of 64
CONFIGS = [("tiny", {}), ("small", {}), (ODD, {}), (WIDE, {}),
           ("tiny", {"negative_gamma": 0.4, "zero_gamma": 0.2, "saturated": 0.2})]


def paths():
    have = cpu_encoder._engine().has_avx512()
    return ["portable"] + (["avx512"] if have else [])


def assert_matches_golden(bundle, enc, frames):
    final = bundle.layers[-1].name
    for i, frame in enumerate(frames):
        want = run_encoder(bundle, frame)
        got = enc.run_layers(frame)
        for name, w in want.items():
            assert got[name].shape == w.shape and got[name].dtype == w.dtype, name
            bad = np.count_nonzero(got[name] != w)
            assert bad == 0, f"frame {i}: {name}: {bad} of {w.size} values differ ({enc.isa})"
        assert np.array_equal(enc.integers(frame), want[final])


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("cfg,init", CONFIGS, ids=["tiny", "small", "odd", "wide", "extreme-bn"])
def test_bit_exact_on_every_path(cfg, init, threads):
    bundle = model_to_bundle(get_model(cfg, 1, **init))
    for isa in paths():
        enc = CpuEncoder(bundle, threads=threads, isa=isa)
        assert enc.isa == isa
        assert_matches_golden(bundle, enc, frames_for(cfg, 3))


@pytest.mark.slow
def test_paper_preset_bit_exact():
    bundle = model_to_bundle(get_model("paper"))
    for isa in paths():
        assert_matches_golden(bundle, CpuEncoder(bundle, isa=isa), frames_for("paper", 1))


def test_bad_frames_threads_and_paths(monkeypatch):
    bundle = model_to_bundle(get_model("tiny"))
    enc = CpuEncoder(bundle)
    with pytest.raises(FrameError, match="shape"):
        enc.integers(np.zeros((21, 23, 3), np.uint8))
    with pytest.raises(FrameError, match="dtype"):
        enc.integers(np.zeros((23, 21, 3), np.float32))
    for bad in (0, -1, 1.5):
        with pytest.raises(PbdcaeError, match="--threads"):
            CpuEncoder(bundle, threads=bad)
    with pytest.raises(PbdcaeError, match="--isa 'sse9'"):
        CpuEncoder(bundle, isa="sse9")
    real = cpu_encoder._engine()

    class NoAvx:
        Encoder = real.Encoder

        @staticmethod
        def has_avx512():
            return False
    monkeypatch.setattr(cpu_encoder, "_engine", lambda: NoAvx)
    with pytest.raises(PbdcaeError, match="lacks AVX-512"):
        CpuEncoder(bundle, isa="avx512")
    assert CpuEncoder(bundle, isa="portable").isa == "portable"


def test_bench_cpu_cli(tmp_path):
    save_checkpoint(get_model("tiny"), str(tmp_path / "m.pt"))
    rc, out, err = run("bench", "cpu", "m.pt", "--frames", "3", cwd=tmp_path)
    assert rc == 0, err
    assert "ms per layer" in out and "cpu (bit-packed)" in out and "golden (numpy)" in out and "torch FP" in out
    (tmp_path / "notes.txt").write_text("no bundle")
    for args, needle in ((("bench", "cpu", "notes.txt"), "notes.txt"),
                         (("bench", "cpu", "m.pt", "--threads", "0"), "--threads"),
                         (("bench", "cpu", "m.pt", "--frames", "0"), "--frames")):
        rc, out, err = run(*args, cwd=tmp_path)
        assert_clean_error(rc, err, needle)


def test_an_encoder_call_leaves_torchs_thread_count_alone():
    """The extension shares torch's OpenMP runtime: a 2-thread encoder call must not leave torch
    (set to 1 thread) running its own work on 2 (it made a 1-thread LSTM training 6x slower)."""
    import torch
    bundle = model_to_bundle(get_model("tiny"))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        CpuEncoder(bundle, threads=2).integers(frames_for("tiny", 1)[0])
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
