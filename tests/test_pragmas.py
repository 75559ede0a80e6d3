"""Every `#pragma HLS` the generator writes is one UG1399 allows (hls/pragmas.py): the table itself,
its refusals, and every board x storage form x plan of the paper preset rendered and read back."""
from __future__ import annotations

import itertools

import pytest

from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.hls import pragmas as P
from pbdcae_gen.hls.boards import BOARDS
from pbdcae_gen.hls.plan import Fold, make_plan
from pbdcae_gen.hls.render import render_sources
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model

# the folds of the planner's zcu102 plans (docs/architecture.md): max (budget 0.7) and the default 100 fps
MAX = {"conv1": Fold(32, 27), "conv2": Fold(16, 288), "conv3": Fold(8, 576), "conv4": Fold(4, 1152),
       "fc1": Fold(16, 49), "fc2": Fold(1, 4)}
DEFAULT = {"conv1": Fold(1, 9), "conv2": Fold(2, 32), "conv3": Fold(1, 64), "conv4": Fold(2, 32),
           "fc1": Fold(16, 16), "fc2": Fold(1, 1)}
LAYERS = tuple(MAX)


def _forms(board):
    """The storage forms a board supports: constants, fc1 loaded into block RAM, into UltraRAM (where
    the board has it), streamed from DDR, and every layer run-time loaded (`--weights runtime`)."""
    forms = {"rom": {}, "fc1 ram": {"fc1": "ram"}, "fc1 ddr": {"fc1": "ddr"},
             "runtime": {n: "ram" for n in LAYERS}}
    if BOARDS[board].uram:
        forms["fc1 uram"] = {"fc1": "uram"}
        forms["runtime"] = {**forms["runtime"], "fc1": "uram"}
    return forms


def _loadable(fold, storage):
    """A loaded or streamed weight word is PE x SIMD <= 4096 bits (plan.MAX_WORD_BITS): fewer PEs where the
    max plan's ROM layers are wider (the planner's own run-time max plan folds them so too)."""
    return {n: Fold(f.pe // 2 if n in storage and f.pe * f.simd > 4096 else f.pe, f.simd) for n, f in fold.items()}


def _sources(folder):
    return {p.relative_to(folder).as_posix(): p.read_text() for p in folder.rglob("*") if p.suffix in (".h", ".cpp")}


def test_the_table_refuses_what_vitis_would():
    streams = {"s"}
    ok = ["BIND_STORAGE variable=s type=fifo impl=srl", "BIND_STORAGE variable=rom type=rom_1p impl=bram latency=3",
          "BIND_STORAGE variable=w.words type=ram_1p impl=uram latency=2", "ARRAY_PARTITION variable=a complete dim=1",
          "ARRAY_PARTITION variable=a type=cyclic factor=4 dim=1", "STREAM variable=s depth=31", "PIPELINE II=1",
          "DEPENDENCE variable=line inter false", "INTERFACE axis port=s", "INTERFACE mode=s_axilite port=x bundle=c",
          "INTERFACE m_axi port=p offset=slave bundle=gmem depth=9 max_read_burst_length=256",
          "INTERFACE ap_ctrl_chain port=return bundle=control"]
    for text in ok:
        assert P.check(P.parse(text), streams) == [], text
    bad = {"BIND_STORAGE variable=s type=fifo impl=rom": "impl=rom: expected one of auto, bram",
           "BIND_STORAGE variable=s type=fifo impl=ddr": "impl=ddr",
           "BIND_STORAGE variable=s type=fifo impl=uram latency=2": "latency= applies to memories only",
           "BIND_STORAGE variable=rom type=rom_1p impl=uram": "impl=uram: expected one of auto, bram, lutram",
           "BIND_STORAGE variable=r type=ram_t2p impl=lutram": "impl=lutram",
           "BIND_STORAGE variable=r type=ram_1p impl=bram latency=4": "latency=4: expected 1..3",
           "BIND_STORAGE variable=r type=fifo impl=srl": "a FIFO type on an array",
           "BIND_STORAGE variable=s type=ram_1p impl=bram": "a memory type on an hls::stream",
           "BIND_STORAGE variable=r type=ram impl=bram": "type=ram: expected one of fifo",
           "ARRAY_PARTITION variable=a cyclic dim=1": "factor= missing",
           "ARRAY_PARTITION variable=a complete factor=2": "applies to cyclic and block only",
           "ARRAY_PARTITION variable=s complete": "applies to an array",
           "STREAM variable=a depth=4": "applies to an hls::stream", "STREAM variable=s depth=0": "depth=0",
           "PIPELINE II=0": "ii=0: expected an integer >= 1", "PIPELINE II=1 rewnd": "'rewnd' is not one of its flags",
           "INTERFACE axi port=s": "mode 'axi'", "INTERFACE axis port=a": "not an hls::stream",
           "INTERFACE m_axi port=p max_read_burst_length=512": "max_read_burst_length=512: expected an integer in 1..256",
           "INTERFACE m_axi port=p offset=master": "offset=master",
           "INTERFACE ap_ctrl_chain port=x": "port=x", "LOOP_MERGE": "not a pragma the generator emits"}
    for text, needle in bad.items():
        problems = P.check(P.parse(text), streams)
        assert problems and needle in problems[0], (text, problems)


def test_a_source_with_one_bad_pragma_is_one_error_line_naming_file_and_line():
    src = ("void f(hls::stream<ap_uint<8> >& in) {\n"
           "    hls::stream<ap_uint<16> > mid(\"mid\");\n"
           "#pragma HLS STREAM variable=mid depth=2\n"
           "#pragma HLS BIND_STORAGE variable=mid type=fifo impl=rom\n}\n")
    with pytest.raises(PbdcaeError, match=r"^src/layers.cpp:4: #pragma HLS BIND_STORAGE type=fifo: impl=rom: "
                                          r"expected one of auto, bram, lutram, uram, memory, srl, autosrl"):
        P.check_source(src, "src/layers.cpp")
    assert P.check_source(src.replace("impl=rom", "impl=srl"), "x") == 2


@pytest.fixture(scope="module")
def paper():
    return model_to_bundle(get_model("paper"))


def test_every_board_storage_form_and_plan_emits_only_allowed_pragmas(paper, tmp_path):
    """5 boards x their storage forms x the max and default plans, beats of 1, 2 and 4 pixels, FIFOs
    shallow (SRL) and deep (block RAM): every pragma of every generated .h/.cpp read back and checked,
    and every (type, impl) the generator can choose seen at least once."""
    seen, counted, beats = set(), 0, itertools.cycle((1, 2, 4))
    for board, (plan_name, fold) in itertools.product(BOARDS, (("max", MAX), ("default", DEFAULT))):
        for form, storage in _forms(board).items():
            plan = make_plan(paper, _loadable(fold, storage), board=board, beat_pixels=next(beats), storage=storage)
            plan.fifo_depths = {"pool1_out": 64, "conv2_window_out": 31}    # one block-RAM FIFO, one SRL
            out = tmp_path / f"{board}-{plan_name}-{form.replace(' ', '-')}"
            render_sources(plan, out, "test", [])               # refuses a bad pragma itself
            for name, text in _sources(out).items():
                streams = P.streams_of(text)
                for p in P.pragmas_of(text):
                    assert P.check(p, streams) == [], (board, plan_name, form, name, p)
                    counted += 1
                    if p.name == "BIND_STORAGE":
                        seen.add((p.options["type"], p.options["impl"]))
                        if p.options["type"] == "fifo":
                            assert p.options["impl"] in ("srl", "bram"), (board, form, name, p)
    assert counted > 1000
    assert seen >= {("fifo", "srl"), ("fifo", "bram"), ("rom_1p", "lutram"), ("rom_1p", "bram"),
                    ("ram_1p", "bram"), ("ram_1p", "lutram"), ("ram_1p", "uram"), ("ram_s2p", "lutram")}, seen
