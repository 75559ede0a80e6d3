"""Issue 27: weights in UltraRAM, loaded at start, or streamed from DDR.  The resource model's
URAM count, the board table, the parameter image, the C-sim of every storage form through the
same read_params / load code the hardware runs, and the driver's load protocol against a fake
overlay whose registers are the Vitis HLS map written out as literals."""
from __future__ import annotations

import numpy as np
import pytest

from golden import run_encoder
from pbdcae_board import params
from pbdcae_board.fpga import FpgaEncoder
from golden.bundle import write_bundle
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.hls import csim, resources as R
from pbdcae_gen.hls.boards import BOARDS
from pbdcae_gen.hls.kinds import plan_cost
from pbdcae_gen.hls.plan import Fold, make_plan, parse_storage
from pbdcae_gen.hls.project import arch_id, read_manifest, write_project
from pbdcae_gen.hls.vectors import test_frames as make_frames
from pbdcae_gen.vision.config import ModelConfig, preset
from pbdcae_gen.vision.export import model_to_bundle

import fake_pynq
from conftest import get_model


def test_board_table_urams_from_the_data_sheets():
    assert {n: b.uram for n, b in BOARDS.items()} == {"zcu102": 0, "zcu104": 96, "ultra96v2": 0, "kv260": 64,
                                                      "pynq-z2": 0}
    assert BOARDS["kv260"].capacity() == {"lut": 117_120, "ff": 234_240, "bram36": 144, "dsp": 1_248, "uram": 64}


def test_uram_count_is_72_bit_columns_times_4k_rows():
    assert [R.uram_blocks(w, d) for w, d in ((72, 4096), (73, 4096), (72, 4097), (392, 4096), (64, 12544))] == \
        [1, 2, 2, 6, 4]
    assert R.memory_cost(144, 8192, "uram") == R.Cost(uram=4)


def test_ddr_bandwidth_estimate_per_board():
    # min(64-bit reader, HP port x its clock limit, half the DRAM peak) x 80 %
    assert BOARDS["zcu102"].ddr_bits_per_cycle(200) == pytest.approx(51.2)
    assert BOARDS["pynq-z2"].ddr_bits_per_cycle(100) == pytest.approx(51.2)
    assert BOARDS["pynq-z2"].ddr_bits_per_cycle(200) == pytest.approx(0.8 * 42.0)    # DRAM: 0.5 x 2.1 GB/s
    assert BOARDS["ultra96v2"].ddr_bits_per_cycle(300) == pytest.approx(0.8 * 64)


def test_parameter_image_words():
    # 2 channels x 4 lanes, PE=2 SIMD=2: word (nf=0, sf) holds channel 0 lanes then channel 1 lanes
    w = np.array([[1, -1, -1, 1], [1, 1, -1, -1]])
    words = params.weight_words(w, 2, 2)
    # sf=0: ch0 lanes 0,1 = 1,0 -> bits 0,1; ch1 lanes 0,1 = 1,1 -> bits 2,3: 0b1101
    # sf=1: ch0 lanes 2,3 = 0,1; ch1 lanes 2,3 = 0,0: 0b0010, packed above it in the same beat
    assert words.dtype == np.uint64 and list(words) == [0b0010_1101]
    # 70 bits a word: one word fills a beat and 6 bits of the next, lowest first
    w2 = np.ones((1, 70), int)
    assert list(params.weight_words(w2, 1, 70)) == [2**64 - 1, 0b111111]
    # three words of 30 bits: 90 bits, two beats; word 2 crosses from bit 60 of beat 0 into beat 1
    w3 = np.zeros((1, 90), int) - 1
    w3[0, 60:64] = w3[0, 64:66] = 1
    assert list(params.weight_words(w3, 1, 30)) == [0xF << 60, 0b11]
    assert params.layout([("a", 2, 4, 2, 2, "ram"), ("b", 1, 70, 1, 70, "ddr")]) == [
        {"layer": "a", "pe": 2, "simd": 2, "storage": "ram", "offset": 0, "words": 1},
        {"layer": "b", "pe": 1, "simd": 70, "storage": "ddr", "offset": 1, "words": 2}]


def _tiny():
    return model_to_bundle(get_model("tiny"))


def test_storage_forms_cost_what_their_memory_holds():
    bundle = _tiny()
    fold = {"fc1": Fold(37, 4)}                  # 148-bit words: 35 of them packed into 81 beats
    rom = make_plan(bundle, fold, board="zcu104")
    uram = make_plan(bundle, fold, board="zcu104", storage={"fc1": "uram"})
    ddr = make_plan(bundle, fold, board="zcu104", storage={"fc1": "ddr"})
    # fc1: 37 x 140 lanes at PE 37 SIMD 4: 35 words, 37 one-URAM columns of 4 bits
    assert plan_cost(uram).total.uram == 37 and plan_cost(rom).total.uram == 0
    # then its thresholds, loaded: 37 words of an 8-bit threshold (fan-in 140: popcount 0..141)
    assert ddr.matrix("fc1").rom_impl == "none" and ddr.param_layout() == [
        {"layer": "fc1", "pe": 37, "simd": 4, "storage": "ddr", "offset": 0, "words": 81},
        {"layer": "fc1", "kind": "thresholds", "bits": 8, "domain": "popcount", "offset": 81, "words": 37}]
    # DDR at 51.2 bits a cycle: 81 beats (5,180 bits) take 102 cycles, longer than the 35 iterations
    assert ddr.matrix("fc1").cycles == 102 and rom.matrix("fc1").cycles == 35


def test_storage_refusals_are_one_line():
    bundle = _tiny()
    with pytest.raises(PbdcaeError, match=r"storage conv1=ddr: only a dense layer"):
        make_plan(bundle, board="zcu104", storage={"conv1": "ddr"})
    with pytest.raises(PbdcaeError, match=r"storage fc1=uram: board pynq-z2 .* has no UltraRAM"):
        make_plan(bundle, board="pynq-z2", storage={"fc1": "uram"})
    with pytest.raises(PbdcaeError, match=r"^storage 'fc1=flash': expected LAYER=FORM"):
        parse_storage(["fc1=flash"])


@pytest.fixture(scope="module")
def mixed_project(tmp_path_factory):
    """tiny with every storage form: conv1 loaded RAM (3-bit words the layer unpacks), conv2 UltraRAM
    (105-bit words read_params cuts), fc1 DDR (148-bit words across beats), fc2 ROM."""
    bundle = _tiny()
    plan = make_plan(bundle, {"conv2": Fold(7, 15), "fc1": Fold(37, 4)}, board="zcu104",
                     storage={"conv1": "ram", "conv2": "uram", "fc1": "ddr"})
    out = tmp_path_factory.mktemp("storage") / "proj"
    write_project(plan, str(out), "test", frames=make_frames(3, 23, 21, 0))
    return out, bundle, plan


@pytest.mark.csim
def test_every_storage_form_is_bit_exact_in_csim(mixed_project):
    out, bundle, plan = mixed_project
    src = (out / "src" / "layers.cpp").read_text()
    assert "BIND_STORAGE variable=weights.words type=ram_1p impl=uram" in src
    # the weight stream is the mvau's own argument (no struct holds it), fc2's ROM a memory policy
    assert "mvau<fc1_cfg>(in, out, weights_in, activation);" in src and "const fc2_rom weights = {};" in src
    assert "hls::stream<ap_uint<148> >& weights_in" in src and "hls::stream<ap_uint<64> >& weights_in" in src
    # only the ROM layer has ROM files: one per PE
    assert sorted(p.name for p in (out / "src" / "weights").glob("*_pe*.inc")) == ["fc2_pe0.inc"]
    assert "read_weight_words<148, 35>(params + 8, fc1_weights)" in src    # conv1 45 x 3 bits, conv2 3 x 105
    top = (out / "src" / "pbdcae_encoder.cpp").read_text()
    # 89 weight words, then the loaded thresholds, a word a channel: conv1 5, conv2 7, fc1 37
    assert "#pragma HLS INTERFACE m_axi port=params offset=slave bundle=gmem depth=138" in top
    assert "if (mode == LoadMode) read_threshold_words<8, 37>(params + 101, fc1_thresholds)" in src
    assert "static LoadedThresholdActivation<conv1_cfg>" in src and "PassThroughActivation<fc2_cfg>" in src
    rc, text = csim.run_testbench(out)
    assert rc == 0, text
    checks = csim.check_against_golden(out, make_frames(4, 23, 21, 7))
    assert {c.name: c.mismatches for c in checks} == {c.name: 0 for c in checks} and len(checks) == 8


@pytest.mark.csim
def test_csim_reads_the_image_it_is_given(mixed_project):
    out, bundle, plan = mixed_project
    sim = csim.CSim(out)
    frame = make_frames(4, 23, 21, 9)[3]
    want = run_encoder(bundle, frame)["fc2"].reshape(-1)
    assert np.array_equal(sim.run_top(frame), want)
    image = params.image(bundle, plan.param_layout())
    bad = image.copy()
    bad[8:89] ^= np.uint64(0xFFFF)              # fc1's streamed words: read again every frame
    sim.set_params(bad)
    assert not np.array_equal(sim.run_top(frame), want)
    sim.set_params(image)
    assert np.array_equal(sim.run_top(frame), want)
    # a loaded layer keeps what it loaded: conv1's words spoiled after the load run change nothing
    spoiled = image.copy()
    sim.set_params(image)
    sim.run_top(frame)                           # the load run
    spoiled[:3] = 0
    sim.module.set_params(spoiled)               # mode = load again: now conv1 reloads zeros
    assert not np.array_equal(sim.run_top(frame), want)
    sim.set_params(image)


@pytest.mark.csim
def test_driver_load_protocol_through_the_fake_overlay(mixed_project):
    out, bundle, plan = mixed_project
    sim = csim.CSim(out)
    h, w, _ = bundle.input_shape
    image = params.image(bundle, plan.param_layout())
    sim.set_params(np.zeros_like(image))         # the fabric starts with nothing useful loaded
    sim.run_top(np.zeros((h, w, 3), np.uint8))
    ol = fake_pynq.FakeOverlay(sim.run_top, h, w, load=sim.set_params, param_words=image.size)
    enc = FpgaEncoder("x.bit", h, w, bundle.feature_size, overlay=ol, allocate=fake_pynq.allocate,
                      timeout_s=0.2, param_image=image)
    addr = enc.params.physical_address
    # Vitis HLS's map: params at 0x10/0x14, mode at 0x1c; one run with ap_start alone (0x01) on
    # a dropped frame loads; ap_continue (0x10) releases its ap_done; then 0x81
    assert ol.encoder.log == [(0x10, addr & 0xFFFFFFFF), (0x14, addr >> 32), (0x1c, 1), (0x00, 0x01),
                              (0x1c, 0), (0x00, 0x10), (0x00, 0x81)]
    assert enc.params.dtype == np.uint64 and enc.params.shape == (image.size,)
    frames = make_frames(5, h, w, 11)
    for f in frames:
        assert np.array_equal(enc.integers(f), run_encoder(bundle, f)["fc2"].reshape(-1))
    assert ol.loads == 1 and ol.dma.frames_run == len(frames) + 1
    enc.close()


def test_the_fake_counts_a_load_in_every_run_started_in_load_mode():
    """A driver that leaves mode = 1 gets right answers at a reload a frame: the fake's count shows it."""
    seen = []
    ol = fake_pynq.FakeOverlay(lambda f: np.zeros(3, np.int32), 2, 2, load=seen.append, param_words=4)
    enc = FpgaEncoder("x.bit", 2, 2, 3, overlay=ol, allocate=fake_pynq.allocate, timeout_s=0.2,
                      param_image=np.arange(4, dtype=np.uint64))
    assert len(seen) == 1 and list(seen[0]) == [0, 1, 2, 3]
    assert ol.encoder.regs[0x1c] == 0
    enc.integers(np.zeros((2, 2, 3), np.uint8))
    assert ol.loads == 1
    ol.encoder.write(0x1c, 1)                    # as a driver that forgot to write mode = 0
    enc.integers(np.zeros((2, 2, 3), np.uint8))
    assert ol.loads == 2


# ------------------------------------------------------------------ thresholds loaded at run time
def test_threshold_words_of_the_parameter_image():
    # popcount domain, fan-in 4: ceil((T + 4) / 2) of T = -4, 1, 4, 5 -> 0, 3, 4, 5 (the constant
    # form's values), one 64-bit word per channel in channel order
    words = params.threshold_words(np.array([-4, 1, 4, 5]), 4, 3, "popcount")
    assert words.dtype == np.uint64 and list(words) == [0, 3, 4, 5]
    # the signed sum of pixel lanes: T itself, in bits-bit two's complement
    assert list(params.threshold_words(np.array([-1, 2, -16]), 9, 5, "sum")) == [0b11111, 2, 0b10000]
    # a threshold the accumulator cannot hold is refused, not wrapped
    with pytest.raises(ValueError, match=r"threshold of channel 1 is 9 in the popcount domain, outside"):
        params.threshold_words(np.array([0, 14]), 4, 3, "popcount")
    with pytest.raises(ValueError, match=r"threshold of channel 0 is -17 in the sum domain, outside"):
        params.threshold_words(np.array([-17]), 9, 5, "sum")
    assert params.layout([("a", 2, 4, 2, 2, "ram")], [("a", 2, 3, "popcount")]) == [
        {"layer": "a", "pe": 2, "simd": 2, "storage": "ram", "offset": 0, "words": 1},
        {"layer": "a", "kind": "thresholds", "bits": 3, "domain": "popcount", "offset": 1, "words": 2}]


def test_arch_id_hashes_thresholds_only_where_they_are_constants():
    a, b = _tiny(), model_to_bundle(get_model("tiny", seed=4, negative_gamma=0.4, saturated=0.2))
    names = [m.name for m in make_plan(a).matrices]
    loaded = {n: "ram" for n in names}
    assert arch_id(make_plan(a, storage=loaded)) == arch_id(make_plan(b, storage=loaded))
    assert arch_id(make_plan(a)) != arch_id(make_plan(b))                  # ROMs: the bundle's constants
    # fc2 in ROM keeps its weights constant (integer output: no thresholds), fc1 in ROM its thresholds too
    assert arch_id(make_plan(a, storage={**loaded, "fc2": "rom"})) != arch_id(make_plan(b, storage={**loaded, "fc2": "rom"}))
    folded = make_plan(a, {"fc1": Fold(37, 4)}, storage=loaded)
    assert folded.folding["fc1"] != make_plan(a).folding["fc1"]
    assert arch_id(folded) != arch_id(make_plan(a, storage=loaded))        # another folding, another id
    assert [m.thresholds_loaded for m in make_plan(a, storage=loaded).matrices] == [True, True, True, False]
    assert not any(m.thresholds_loaded for m in make_plan(a).matrices)


# an odd little network: 13x11 frames, 5 and 7 channels, fc 9, 5 features, odd PE and SIMD
ODD = ModelConfig(13, 11, (5, 7), (9,), 5)
ODD_FOLD = ["--fold", "conv1=5x3", "--fold", "conv2=7x5", "--fold", "fc1=3x7", "--fold", "fc2=5x9"]


def _runtime_project(root, name, bundle, fold=(), board="zcu104"):
    """A project exported as a user does: `export BUNDLE --weights runtime` (the planner's folding)."""
    write_bundle(bundle, str(root / f"{name}.pbb"))
    assert main(["export", str(root / f"{name}.pbb"), "-o", str(root / name), "--board", board, "--vectors", "2",
                 "--weights", "runtime", *fold]) == 0
    return root / name


@pytest.fixture(scope="module")
def runtime_projects(tmp_path_factory):
    root = tmp_path_factory.mktemp("runtime")
    tiny, odd = _tiny(), model_to_bundle(get_model(ODD, seed=2))
    return {"tiny": (_runtime_project(root, "tiny", tiny), tiny),
            "odd": (_runtime_project(root, "odd", odd, ODD_FOLD), odd), "root": root}


def _assert_layers_equal_golden(sim, bundle, frames):
    final = bundle.layers[-1].name
    for i, frame in enumerate(frames):
        want = run_encoder(bundle, frame)
        got = sim.run_layers(frame)
        for name, w in want.items():
            assert np.array_equal(got[name], w), f"frame {i}: {name}: {np.count_nonzero(got[name] != w)} differ"
        assert np.array_equal(got["axis_out"], want[final]) and np.array_equal(sim.run_top(frame), want[final])


@pytest.mark.csim
@pytest.mark.parametrize("which", ["tiny", "odd"])
def test_runtime_weights_project_is_bit_exact_with_thresholds_loaded(runtime_projects, which):
    out, bundle = runtime_projects[which]
    man = read_manifest(out)
    assert man["weights"] == "runtime" and "rom" not in man["storage"].values()
    kinds = [(e["layer"], e.get("kind", "weights")) for e in man["params"]]
    threshold_layers = [lay.name for lay in bundle.layers if lay.thresholds is not None]
    assert [n for n, k in kinds if k == "thresholds"] == threshold_layers
    assert kinds.index((threshold_layers[0], "thresholds")) == len(man["storage"])    # after every weight entry
    src = (out / "src" / "layers.cpp").read_text()
    assert "static const ThresholdActivation" not in src and not list((out / "src" / "weights").glob("*_thresholds.inc"))
    assert src.count("if (mode == LoadMode) activation.load(thresholds_in);") == len(threshold_layers)
    rc, text = csim.run_testbench(out)               # tb_main hands the image to the top in load mode
    assert rc == 0, text
    h, w, _ = bundle.input_shape
    _assert_layers_equal_golden(csim.CSim(out), bundle, make_frames(5, h, w, 3))


@pytest.mark.csim
@pytest.mark.parametrize("which", ["tiny", "odd"])
def test_a_second_bundle_runs_on_the_first_projects_fabric(runtime_projects, which):
    """Another random init of the same architecture, with gamma < 0, gamma = 0 and saturated
    (clamped, out-of-range) thresholds on many channels, exported with the same folding: same
    arch id and layout; its image, loaded into the first project's C-sim through the load
    protocol, gives the second bundle's golden outputs at every boundary."""
    out, first = runtime_projects[which]
    man = read_manifest(out)
    cfg = preset("tiny") if which == "tiny" else ODD
    second = model_to_bundle(get_model(cfg, seed=9, negative_gamma=0.4, zero_gamma=0.2, saturated=0.2))
    t = np.concatenate([lay.thresholds for lay in second.layers if lay.thresholds is not None])
    assert not np.array_equal(t, np.concatenate([lay.thresholds for lay in first.layers if lay.thresholds is not None]))
    fold = [w for k, f in man["folding"].items() for w in ("--fold", f"{k}={f['pe']}x{f['simd']}")]
    out2 = _runtime_project(runtime_projects["root"], f"{which}-retrained", second, fold)
    man2 = read_manifest(out2)
    assert man2["arch_id"] == man["arch_id"] and man2["params"] == man["params"]
    assert man2["bundle_sha256"] != man["bundle_sha256"]
    sim = csim.CSim(out)                             # the first project's fabric, its own image loaded
    h, w, _ = first.input_shape
    frames = make_frames(5, h, w, 4)
    sim.set_params(params.image(second, man["params"]))
    _assert_layers_equal_golden(sim, second, frames)
    sim.set_params(params.image(first, man["params"]))
    _assert_layers_equal_golden(sim, first, frames[:2])


def test_a_damaged_thresholds_entry_is_one_clear_error():
    bundle = _tiny()
    layout = make_plan(bundle, storage={"conv2": "ram"}).param_layout()
    assert layout[-1]["kind"] == "thresholds" and layout[-1]["layer"] == "conv2"
    for change, needle in (({"bits": 100}, "thresholds bits 100, expected 2..62"),
                           ({"bits": 3}, "params: layer conv2: threshold of channel"),
                           ({"domain": "dot"}, "domain 'dot': expected popcount or sum"),
                           ({"layer": "fc2"}, "layer fc2 of the bundle has no thresholds")):
        with pytest.raises(ValueError, match=needle):
            params.image(bundle, layout[:-1] + [{**layout[-1], **change}])


@pytest.mark.csim
@pytest.mark.slow
def test_paper_preset_with_every_parameter_loaded(tmp_path):
    """The paper network as `export --board kv260 --weights runtime` plans it (fc1 in UltraRAM, the
    rest in RAM, every threshold loaded): bit-exact at every boundary through the load protocol."""
    bundle = model_to_bundle(get_model("paper"))
    write_bundle(bundle, str(tmp_path / "paper.pbb"))
    assert main(["export", str(tmp_path / "paper.pbb"), "-o", str(tmp_path / "p"), "--board", "kv260",
                 "--weights", "runtime", "--vectors", "1"]) == 0
    man = read_manifest(tmp_path / "p")
    assert "rom" not in man["storage"].values() and sum(e.get("kind") == "thresholds" for e in man["params"]) == 5
    rc, text = csim.run_testbench(tmp_path / "p")
    assert rc == 0, text
    checks = csim.check_against_golden(tmp_path / "p", make_frames(1, 142, 142, 2))
    assert {c.name: c.mismatches for c in checks} == {c.name: 0 for c in checks}


# ------------------------------------------------------------------ weight ROMs (issue 26, defects 3-5)
def test_rom_limbs_hold_each_lane_at_its_bit():
    """rom_limbs: limb l of word (pe, nf*SF + sf) holds lanes l*LimbBits.. of channel nf*PE + pe,
    lane j of the limb in its bit j; nothing above SIMD.  fc1 of tiny at SIMD 140: 3 limbs of 47."""
    plan = make_plan(_tiny(), {"fc1": Fold(37, 140)})
    m = plan.matrix("fc1")
    limbs = m.rom_limbs()
    assert limbs.shape == (37, 1, 3) and limbs.dtype == np.uint64 and (m.limb_bits, m.sim_limb_bits) == (47, 64)
    bits = (limbs[..., None] >> np.arange(47, dtype=np.uint64)) & np.uint64(1)          # (pe, word, limb, bit)
    assert not (limbs >> np.uint64(47)).any()
    lanes = bits.reshape(37, 1, 141)
    assert not lanes[:, :, 140:].any()
    assert np.array_equal(lanes[:, 0, :140].astype(bool), m.layer.weights > 0)          # NF 1: channel = pe


@pytest.mark.csim
def test_roms_per_pe_in_both_element_forms_are_bit_exact(tmp_path):
    """Every ROM one array per PE in its own file; 3 limbs with padding (fc1 SIMD 140), one limb of
    odd width (conv2 SIMD 45, fc2 37): the C-sim's native limbs and, with -DPBDCAE_AP_UINT_ROMS,
    the ap_uint<LimbBits> elements synthesis sees give golden's outputs at every boundary."""
    bundle = _tiny()
    plan = make_plan(bundle, {"conv1": Fold(5, 27), "conv2": Fold(7, 45), "fc1": Fold(37, 140), "fc2": Fold(3, 37)})
    out = tmp_path / "proj"
    write_project(plan, str(out), "test", frames=make_frames(2, 23, 21, 0))
    weights = out / "src" / "weights"
    assert sorted(p.name for p in weights.glob("fc1_pe*.inc")) == sorted(f"fc1_pe{k}.inc" for k in range(37))
    rom = (weights / "fc1_rom.h").read_text()
    assert rom.count("static const shape::limb_t rom[shape::Words][fc1_cfg::Limbs]") == 37
    assert "#pragma HLS ARRAY_PARTITION variable=rom complete dim=2" in rom
    assert "ARRAY_PARTITION" not in (weights / "fc2_rom.h").read_text()          # one limb: nothing to split
    cfg = (out / "src" / "config.h").read_text()
    assert "LimbBits = 47" in cfg and "Limbs = 3" in cfg
    frames = make_frames(3, 23, 21, 5)
    for defines in ((), ("PBDCAE_AP_UINT_ROMS",)):
        sim = csim.CSim(out, defines=defines)
        _assert_layers_equal_golden(sim, bundle, frames)
