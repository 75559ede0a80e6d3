"""The board runtime (pbdcae_board/fpga.py) against a fake PYNQ overlay whose fabric is the
project's C-sim: beat packing (1, 2 and 4 pixels a beat, issue 26), buffer sizes and dtypes,
the ap_ctrl_chain start protocol and the integers that come back, bit for bit against the
golden model."""
from __future__ import annotations

import ast
import inspect
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from golden import read_bundle, run_encoder
from pbdcae_gen.common.native import load_extension
from pbdcae_gen.hls import csim
from pbdcae_gen.hls.plan import make_plan
from pbdcae_gen.hls.project import write_project
from pbdcae_gen.vision.config import ModelConfig
from pbdcae_gen.vision.export import model_to_bundle
from pbdcae_board.fpga import FpgaEncoder, FpgaError, pack_frame, unpack_frame

import fake_pynq
from conftest import frames_for, get_model
from test_cli import run

pytestmark = pytest.mark.csim


@pytest.fixture(scope="module")
def board(project_factory):
    project, bundle = project_factory("small", vectors=1)
    sim = csim.CSim(project)
    h, w, _ = bundle.input_shape
    return bundle, sim, h, w


def _encoder(board, **kw):
    bundle, sim, h, w = board
    ol = fake_pynq.FakeOverlay(sim.run_top, h, w, **kw)
    return FpgaEncoder("x.bit", h, w, bundle.feature_size, overlay=ol, allocate=fake_pynq.allocate,
                       timeout_s=0.2), ol


def test_beats_pack_rgb_into_bits_7_0_15_8_23_16():
    f = np.zeros((1, 2, 3), np.uint8)
    f[0, 0] = (0x12, 0x34, 0x56)
    f[0, 1] = (255, 0, 1)
    beats = pack_frame(f)
    assert beats.dtype == np.uint32 and beats.shape == (2, 1) and list(beats[:, 0]) == [0x563412, 0x0100FF]
    assert np.array_equal(unpack_frame(beats, 1, 2), f)


def test_wide_beats_pack_pixel_k_into_bits_32k_and_refuse_partial_beats():
    """A beat of B pixels is one row of B 32-bit words: pixel k in bits 32k..32k+23 of the beat, so
    the buffer's bytes (what the DMA reads, little-endian) are literal here at every width."""
    f = np.zeros((2, 2, 3), np.uint8)
    f.reshape(-1, 3)[:] = [(0x12, 0x34, 0x56), (255, 0, 1), (7, 8, 9), (0xA0, 0xB0, 0xC0)]
    want = bytes([0x12, 0x34, 0x56, 0, 0xFF, 0x00, 0x01, 0, 7, 8, 9, 0, 0xA0, 0xB0, 0xC0, 0])
    for beat in (1, 2, 4):
        b = pack_frame(f, beat_pixels=beat)
        assert b.shape == (4 // beat, beat) and b.tobytes() == want
        assert np.array_equal(unpack_frame(b, 2, 2), f)
    # the DMA's view: the 64-bit beats of a 2-pixel design, the 128-bit beat of a 4-pixel one
    assert [int.from_bytes(want[i:i + 8], "little") for i in (0, 8)] == [0x000100FF_00563412, 0x00C0B0A0_00090807]
    assert np.array_equal(fake_pynq.axis_pixels(want, 4, 2, 2), f)
    with pytest.raises(FpgaError, match=r"frame: beat_pixels 4: the 1x6 frame's 6 pixels are not whole beats"):
        pack_frame(np.zeros((1, 6, 3), np.uint8), beat_pixels=4)
    with pytest.raises(FpgaError, match=r"frame: beat_pixels 3: expected one of 1, 2, 4"):
        pack_frame(f, beat_pixels=3)


def test_integers_match_golden_bit_for_bit(board):
    bundle, _, h, w = board
    enc, ol = _encoder(board)
    last = bundle.layers[-1].name
    frames = frames_for("small", 3)
    for frame in frames:
        want = run_encoder(bundle, frame)[last].reshape(-1)
        got = enc.integers(frame)
        assert got.dtype == np.int32 and np.array_equal(got, want)
    # buffers: one frame of uint32 beats in, the feature int32s out, all contiguous
    assert all(b.dtype == np.uint32 and b.shape == (h * w, 1) for b in enc.inputs)
    assert all(b.dtype == np.int32 and b.shape == (bundle.feature_size,) for b in enc.outputs)
    # started once with ap_start | auto_restart (Vitis HLS control register 0x00: bit 0 and bit 7,
    # 0x81; 0x41 would set a reserved bit and the block would stop after one frame); the block
    # then runs frame after frame by itself
    assert ol.encoder.writes == [0x81] and ol.encoder.log == [(0x00, 0x81)] and ol.dma.frames_run == len(frames)
    enc.close()
    assert ol.encoder.writes[-1] == 0 and not ol.encoder.ctrl & 0x80


def test_double_buffered_frames_come_back_in_order(board):
    bundle, _, _, _ = board
    enc, ol = _encoder(board)
    frames = frames_for("small", 4)
    last = bundle.layers[-1].name
    want = [run_encoder(bundle, f)[last].reshape(-1) for f in frames]
    got = []
    enc.submit(frames[0])
    for f in frames[1:]:
        enc.submit(f)                         # frame n+1's transfer while frame n is in flight
        got.append(enc.collect())
    got.append(enc.collect())
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    assert ol.dma.frames_run == len(frames)
    with pytest.raises(FpgaError, match="no frame in flight"):
        enc.collect()


def test_dma_time_out_is_one_clear_error(board):
    enc, _ = _encoder(board, stuck=True)
    with pytest.raises(FpgaError, match=r"DMA S2MM: no completion within 0.2 s"):
        enc.integers(frames_for("small", 1)[0])


def test_wrong_frame_shape_and_hwh_without_the_ip(board):
    bundle, sim, h, w = board
    enc, _ = _encoder(board)
    with pytest.raises(FpgaError, match=r"frame: shape \(5, 5, 3\)"):
        enc.integers(np.zeros((5, 5, 3), np.uint8))
    ol = fake_pynq.FakeOverlay(sim.run_top, h, w, ip_dict={"axi_dma_0": {"type": "xilinx.com:ip:axi_dma:7.1"}})
    with pytest.raises(FpgaError, match=r"x.hwh: no IP named 'encoder' \(found: axi_dma_0\)"):
        FpgaEncoder("x.bit", h, w, bundle.feature_size, overlay=ol, allocate=fake_pynq.allocate)


def test_missing_bitstream_and_hwh(tmp_path):
    with pytest.raises(FpgaError, match=r"nope.bit: bitstream missing"):
        FpgaEncoder(str(tmp_path / "nope.bit"), 4, 4, 2)
    (tmp_path / "a.bit").write_bytes(b"x")
    with pytest.raises(FpgaError, match=r"a.hwh: hardware handoff missing"):
        FpgaEncoder(str(tmp_path / "a.bit"), 4, 4, 2)


def _pynq_sources() -> dict[str, str]:
    """pynq 4.0.0's own source (the sdist `make install` downloads into .venv/pynq-sdist)."""
    import glob
    import tarfile
    found = sorted(glob.glob(os.path.join(os.path.dirname(sys.executable), "..", "pynq-sdist", "pynq-4.0.0.tar.gz")))
    assert found, "pynq 4.0.0 sdist missing from .venv/pynq-sdist (make install downloads it)"
    out = {}
    with tarfile.open(found[0]) as tar:
        for rel in ("pynq/buffer.py", "pynq/lib/dma.py", "pynq/overlay.py"):
            out[rel] = tar.extractfile(f"pynq-4.0.0/{rel}").read().decode()
    return out


def _signatures(source: str, cls: str | None) -> dict[str, list[str]]:
    """{function: parameter names} of a module's functions (cls None) or one class's methods,
    and {name: ['<property>']} for its properties."""
    tree = ast.parse(source)
    body = tree.body if cls is None else next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls).body
    out = {}
    for n in body:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if any(isinstance(d, ast.Name) and d.id == "property" for d in n.decorator_list):
                out[n.name] = ["<property>"]
            else:
                out[n.name] = [a.arg for a in n.args.args]
    return out


def test_driver_calls_match_pynq_4_api():
    """Every pynq call the driver makes exists in pynq 4.0.0 with the parameters it passes, and
    the fake overlay has the same shape (read from the package's source; pynq itself pins
    numpy < 2 and is not installed in this environment)."""
    src = _pynq_sources()
    buf = _signatures(src["pynq/buffer.py"], None)
    assert buf["allocate"][:3] == ["shape", "dtype", "target"]
    chan = _signatures(src["pynq/lib/dma.py"], "_SDMAChannel")
    assert chan["transfer"] == ["self", "array", "start", "nbytes"] and chan["wait"] == ["self"]
    for prop in ("idle", "running", "error"):
        assert chan[prop] == ["<property>"], prop
    ip = _signatures(src["pynq/overlay.py"], "DefaultIP")
    assert ip["read"] == ["self", "offset"] and ip["write"] == ["self", "offset", "value"]
    ov = _signatures(src["pynq/overlay.py"], "Overlay")
    assert ov["__init__"][:2] == ["self", "bitfile_name"]
    pbuf = _signatures(src["pynq/buffer.py"], "PynqBuffer")
    assert "flush" in pbuf and "invalidate" in pbuf and pbuf["physical_address"] == ["<property>"]
    # the fake mirrors them
    assert list(inspect.signature(fake_pynq.allocate).parameters)[:3] == ["shape", "dtype", "target"]
    assert list(inspect.signature(fake_pynq.FakeChannel.transfer).parameters) == chan["transfer"]
    assert list(inspect.signature(fake_pynq.FakeChannel.wait).parameters) == chan["wait"]
    assert list(inspect.signature(fake_pynq.FakeEncoderIp.write).parameters) == ip["write"]
    # and the driver calls nothing else of pynq
    import pbdcae_board.fpga as fpga
    used = set(re.findall(r"\.(transfer|wait|idle|error|write|read|flush|invalidate|freebuffer|Overlay|allocate)\b",
                          inspect.getsource(fpga)))
    assert used <= {"transfer", "wait", "idle", "error", "write", "Overlay", "allocate", "freebuffer"}, used


# ------------------------------------------------------------------ wide beats through deploy
EVEN = ModelConfig(24, 20, (5, 7), (37,), 9)        # 480 pixels: whole beats of 2 and 4


@pytest.fixture(scope="module", params=[2, 4])
def wide(request, tmp_path_factory):
    """A board-flow project whose plan has `beat` pixels a beat, deployed with --no-bitstream; the
    fabric is the deploy folder's own C-sim module.  Its host files are placeholders (deploy copies
    them; nothing here runs the LSTM)."""
    beat = request.param
    root = tmp_path_factory.mktemp(f"beat{beat}")
    bundle = model_to_bundle(get_model(EVEN))
    project = root / "hls"
    write_project(make_plan(bundle, beat_pixels=beat), str(project), "test", board_flow=True)
    (project / "host").mkdir()
    for f in ("lstm.npz", "policy.json"):
        (project / "host" / f).write_bytes(b"placeholder: the LSTM is not run here")
    rc, _, err = run("deploy", str(project), "-o", str(root / "dep"), "--no-bitstream", cwd=root)
    assert rc == 0, err
    dep = root / "dep"
    info = json.loads((dep / "deploy.json").read_text())
    module = dep / info["files"]["csim"]
    own = root / f"beat{beat}_{module.name}"          # a file name of its own: both beats load in one process
    shutil.copyfile(module, own)
    return beat, dep, info, load_extension(own, "pbdcae_csim")


def _first_pixels(h, w):
    """A frame whose first four pixels are literal, the rest a fixed random pattern."""
    f = np.random.default_rng(11).integers(0, 256, (h, w, 3), dtype=np.uint8)
    f.reshape(-1, 3)[:4] = [(0x12, 0x34, 0x56), (255, 0, 1), (7, 8, 9), (0xA0, 0xB0, 0xC0)]
    return f


def test_a_wide_beat_design_runs_through_deploy_and_the_driver(wide):
    beat, dep, info, module = wide
    assert info["beat_pixels"] == beat
    bundle = read_bundle(str(dep / "bundle.pbb"))
    h, w, _ = bundle.input_shape
    ol = fake_pynq.FakeOverlay(lambda f: np.asarray(module.run_top(np.ascontiguousarray(f))), h, w,
                               beat_pixels=beat)
    enc = FpgaEncoder(str(dep / "overlay" / "pbdcae.bit"), h, w, bundle.feature_size, overlay=ol,
                      allocate=fake_pynq.allocate, timeout_s=0.5, arch_id=info["arch_id"], beat_pixels=info["beat_pixels"])
    assert all(b.dtype == np.uint32 and b.shape == (h * w // beat, beat) for b in enc.inputs)
    final = bundle.layers[-1].name
    frames = [_first_pixels(h, w)] + list(frames_for(EVEN, 2))
    for f in frames:
        assert np.array_equal(enc.integers(f), run_encoder(bundle, f)[final].reshape(-1))
    # the DMA's buffer byte for byte: four pixel words, R G B 0 each, whatever the beat
    sent = ol.dma.sent[0]
    assert len(sent) == h * w * 4 == 1920
    assert sent[:16] == bytes([0x12, 0x34, 0x56, 0, 0xFF, 0x00, 0x01, 0, 7, 8, 9, 0, 0xA0, 0xB0, 0xC0, 0])
    first = int.from_bytes(sent[:4 * beat], "little")      # beat 0 as the 32 x beat-bit AXI word
    assert first == {2: 0x000100FF_00563412, 4: 0x00C0B0A0_00090807_000100FF_00563412}[beat]
    assert ol.dma.frames_run == len(frames) and ol.encoder.writes == [0x81]
    enc.close()


def test_a_beat_the_design_does_not_have_is_one_line(wide):
    beat, dep, info, module = wide
    bundle = read_bundle(str(dep / "bundle.pbb"))
    h, w, _ = bundle.input_shape
    other = 4 if beat == 2 else 2
    ol = fake_pynq.FakeOverlay(module.run_top, h, w, beat_pixels=other)      # the .hwh's DMA: another width
    with pytest.raises(FpgaError, match=rf"pbdcae.hwh: the DMA's MM2S stream is {32 * other} bits, but deploy.json's "
                                        rf"beat_pixels {beat} needs {32 * beat}"):
        FpgaEncoder(str(dep / "overlay" / "pbdcae.bit"), h, w, bundle.feature_size, overlay=ol,
                    allocate=fake_pynq.allocate, beat_pixels=beat)
    with pytest.raises(FpgaError, match=r"deploy.json: beat_pixels 8: expected one of 1, 2, 4"):
        FpgaEncoder("x.bit", h, w, bundle.feature_size, overlay=ol, allocate=fake_pynq.allocate, beat_pixels=8)
    with pytest.raises(FpgaError, match=r"deploy.json: beat_pixels 2: the 23x21 frame's 483 pixels are not whole beats"):
        FpgaEncoder("x.bit", 23, 21, bundle.feature_size, overlay=ol, allocate=fake_pynq.allocate, beat_pixels=2)
    # run_policy.py on a deploy.json with a beat no design has: one line, exit 2, before any backend starts
    bad = dep.parent / "dep-bad"
    if not bad.exists():
        shutil.copytree(dep, bad)
    for value, needle in ((3, "beat_pixels 3: expected one of 1, 2, 4"),
                          (8, "beat_pixels 8: expected one of 1, 2, 4")):
        (bad / "deploy.json").write_text(json.dumps({**info, "beat_pixels": value}))
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        p = subprocess.run([sys.executable, "run_policy.py", "--backend", "golden", "--camera", "0"], cwd=bad,
                           capture_output=True, text=True, env=env)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("run_policy: error:"), p.stderr
        assert "deploy.json" in lines[0] and needle in lines[0], lines[0]
