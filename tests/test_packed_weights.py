"""Weights streamed from DDR move their payload, not a beat per word: the parameter image packs a
layer's PE x SIMD-bit words densely into 64-bit beats (pbdcae_board/params.py), read_params reads
ceil(words x bits / 64) beats a frame (weight_storage.h ParamReader) and the layer or the reader
unpacks them (WordUnpacker, Gearbox); the plan's DDR cycles (cycle model) follow that count."""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pbdcae_board import params
from pbdcae_gen.common.native import ap_types_include, compiler, hw_dir
from pbdcae_gen.hls.boards import BOARDS
from pbdcae_gen.hls.plan import Fold, make_plan
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model

HERE = Path(__file__).parent
# (bits, words) of reader_check.cpp's case list: words the layer unpacks (<= 64 bits: 1-slot and
# many-slot gearboxes), one a beat, and words the reader cuts across beats (> 64 bits)
CASES = [(3, 45), (8, 4096), (16, 4096), (32, 1001), (49, 333), (64, 10), (105, 7), (148, 35), (784, 20)]
FC1_BITS = 12544 * 1024          # the paper's fc1 weight payload


@pytest.fixture(scope="module")
def paper():
    return model_to_bundle(get_model("paper"))


@pytest.mark.parametrize("board,fold", [("ultra96v2", Fold(1, 8)), ("ultra96v2", Fold(1, 16)), ("pynq-z2", Fold(1, 16)),
                                        ("pynq-z2", Fold(2, 16)), ("pynq-z2", Fold(4, 16)), ("ultra96v2", Fold(16, 49)),
                                        ("ultra96v2", Fold(1, 784))])
def test_a_streamed_layer_moves_its_payload_rounded_up_to_a_beat(paper, board, fold):
    """fc1 of the paper streamed from DDR at the planners' folds (ultra96v2 and pynq-z2: 1x8,
    1x16, 2x16, 4x16) and wider words (16x49, 1x784): the image entry, the reader's beats a frame
    and the DDR cycles of the cycle model are ceil(payload / 64) beats, 1,605,632 bytes; before
    packing, 1x16 read 4x and 1x8 8x that (a beat a word)."""
    plan = make_plan(paper, {"fc1": fold}, board=board, storage={"fc1": "ddr"})
    m = plan.matrix("fc1")
    beats = math.ceil(FC1_BITS / params.BEAT_BITS)
    entry = next(e for e in plan.param_layout() if e["layer"] == "fc1" and e.get("kind", "weights") == "weights")
    assert m.param_words == entry["words"] == beats == 200_704 and beats * 8 == FC1_BITS // 8
    ddr = BOARDS[board].ddr_bits_per_cycle(plan.clock_mhz)
    assert m.ddr_cycles() == math.ceil(beats * params.BEAT_BITS / ddr)
    assert m.weight_stream_bits == max(64, fold.pe * fold.simd)


def test_packed_image_entries_are_the_words_back_to_back():
    rng = np.random.default_rng(3)
    for bits, words in CASES:
        w = rng.integers(0, 2, (words, bits)) * 2 - 1
        image = params.weight_words(w, 1, bits)               # PE 1: word i is row i
        assert image.size == params.packed_words(words, bits) == math.ceil(words * bits / 64)
        flat = np.unpackbits(image.view(np.uint8), bitorder="little")
        assert np.array_equal(flat[:words * bits].reshape(words, bits), w > 0) and not flat[words * bits:].any()


def _build_reader_check(tmp_path):
    ap_inc, is_vitis = ap_types_include()
    tb = hw_dir() / "tb"
    exe = tmp_path / "reader_check"
    cmd = [compiler("C++"), "-std=c++14", "-O1", "-fsanitize=address", "-I", str(hw_dir() / "hls_templates"),
           "-isystem", str(tb / "sim_include"), *([] if is_vitis else ["-isystem", str(tb / "compat")]),
           "-isystem", str(ap_inc), str(HERE / "fixtures" / "packed_weights" / "reader_check.cpp"), "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


@pytest.mark.csim
def test_the_reader_moves_exactly_the_packed_beats_and_the_layer_gets_every_word(tmp_path):
    """The generated reader and unpacker under g++ with AddressSanitizer on images exactly as long
    as the layout says: no read past the entry (ASan), every beat read (each case's last beat
    holds bits of its last word, which comes back right), the words bit for bit, the stream
    left empty.  read_params writes the beats themselves where a word is at most 64 bits (the
    layer unpacks), else one stream word per weight word."""
    rng = np.random.default_rng(5)
    want = {}
    for bits, words in CASES:
        w = rng.integers(0, 2, (words, bits)) * 2 - 1
        w[-1, :] = 1                                          # the last beat's bits are all ones
        params.weight_words(w, 1, bits).astype("<u8").tofile(tmp_path / f"img_{bits}_{words}.bin")
        want[(bits, words)] = w > 0
    run = subprocess.run([str(_build_reader_check(tmp_path)), str(tmp_path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    lines = dict(line.split(" ", 1) for line in run.stdout.split("\n") if line)
    for bits, words in CASES:
        beats = math.ceil(words * bits / 64)
        stream_words = beats if bits <= 64 else words
        assert lines[f"{bits}_{words}"] == f"beats={beats} reader_beats={beats} written={stream_words} left=0"
        limbs = np.fromfile(tmp_path / f"out_{bits}_{words}.bin", "<u8").reshape(words, -1)
        got = np.unpackbits(limbs.view(np.uint8), axis=1, bitorder="little")
        assert np.array_equal(got[:, :bits], want[(bits, words)]) and not got[:, bits:].any(), (bits, words)
