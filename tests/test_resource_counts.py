"""Exact values of the resource model, kernel kind by kernel kind, each derived by hand from the
structure the kernels generate (hw/hls_templates) and written out here term by term: a changed
constant or formula in hls/resources.py or hls/kinds.py fails one of these, not just a trend.
Also the budget edge of the planner, the cycle model's assumed pipeline depths, FINN's published
formulas, and the paper preset's two plans within a stated band (all figures: estimates).
Issue 26, second pass: the counts include the pipeline registers of each II=1 loop at its
assumed depth, the registered read port of every LUTRAM, the loops' counters, valid bits, FSM
and handshakes, and the top's s_axilite and AXI4-Stream register slices."""
from __future__ import annotations

import math

import pytest

from pbdcae_gen.hls import dataflow, kinds, planner, resources as R
from pbdcae_gen.hls.boards import board
from pbdcae_gen.hls.plan import MAX_ROM_ENTRIES, Fold, make_plan
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model


# ------------------------------------------------------------------ popcount (lane_mac.h)
def test_popcount_of_one_limb_is_its_chunks_and_its_fixed_tree():
    # 64 lanes: 10 chunks of 6 and one of 4, each a 3-bit count (3 LUT6) -> 33 LUT.
    # In-limb tree: c0+c1, c2+c3, c4+c5, c6+c7, c8+c9 (operands <= 6: 3-bit adders) = 5 x 3;
    # (c0+c1)+(c2+c3), (c4+c5)+(c6+c7) (<= 12: 4 bits) = 2 x 4; (c8+c9)+c10 (12, 4: 4 bits) = 4;
    # q0+q1 (24: 5 bits) = 5; +q2 (48, 16: 6 bits) = 6  ->  15 + 8 + 4 + 5 + 6 = 38 LUT, 10 adders.
    t = R.popcount_tree(64)
    assert (t["chunk_luts"], t["adder_luts"], t["adders"], t["levels"]) == (33, 38, 10, 4)
    # Registered at depth 6: two tree stages (6 - 4), so one cut after level 2 (tree_cuts).  The
    # values crossing it: q0 = (c0+c1)+(c2+c3) <= 24 (5 bits) and q1 (5 bits) into q0+q1 at level 3,
    # (c8+c9)+c10 <= 16 (5 bits) into the root at level 4 -> 15 bits.  The chunk counts: 11 x 3 bits.
    assert R.tree_cuts(4, 2) == (2,) and R.tree_cuts(9, 2) == (4,) and R.tree_cuts(1, 2) == () and R.tree_cuts(4, 1) == ()
    t = R.popcount_tree(64, (2,))
    assert (t["chunk_bits"], t["cut_bits"]) == (33, 15)


def test_popcount_across_limbs_adds_a_limb_level():
    # 128 lanes: two limbs as above (66 + 76) and one limb adder of 7 bits (64 + 64).
    t = R.popcount_tree(128)
    assert (t["chunk_luts"], t["adder_luts"], t["adders"], t["levels"]) == (66, 83, 21, 5)
    # cut after level 3: per limb q0+q1 <= 48 (6 bits) and (c8+c9)+c10 <= 16 (5 bits) -> 2 x 11
    assert R.popcount_tree(128, (3,))["cut_bits"] == 22
    # 7 lanes: a 6-lane chunk (3 LUT) and a lone lane (a wire, 1 bit), one 3-bit adder
    assert R.popcount_tree(7) == {"chunk_luts": 3, "adder_luts": 3, "adders": 1, "levels": 1, "chunk_bits": 4,
                                  "cut_bits": 0}
    # 12 lanes: two chunks and one adder; 2 lanes: one chunk of a 2-bit count, no adder
    assert R.popcount_tree(12) == {"chunk_luts": 6, "adder_luts": 3, "adders": 1, "levels": 1, "chunk_bits": 6,
                                   "cut_bits": 0}
    assert R.popcount_tree(2) == {"chunk_luts": 2, "adder_luts": 0, "adders": 0, "levels": 0, "chunk_bits": 2,
                                  "cut_bits": 0}
    # conv4 of the max plan, 1152 lanes: 9 levels cut after 4, where the 18 limb counts (7 bits) cross
    assert R.popcount_tree(1152, (4,))["cut_bits"] == 18 * 7


def test_pixel_lanes_are_a_tree_of_growing_adders():
    # 3 lanes of 9-bit terms: (a+b) 9 bits, then + c: max(10, 9) = 10 -> 19
    assert R.pixel_tree_luts(3) == 19
    # 9 lanes: 4 adders of 9, 2 of 10, 1 of 11, then 12 + the leftover 9-bit lane: 12 -> 36 + 20 + 11 + 12
    assert R.pixel_tree_luts(9) == 79


# ------------------------------------------------------------------ one kernel of each kind
def _small_mvau() -> R.MvauShape:
    # MatrixW 12, MatrixH 4, PE 2, SIMD 6: SF 2, NF 2, AccBits 4 (popcount 0..12, threshold 13),
    # ROM element ap_uint<6> x NF*SF = 4 words per PE, LUTRAM
    return R.MvauShape(12, 4, 2, 6, 1, 4, True, limb_bits=6)


def test_mvau_parts_are_the_counts_of_its_structure():
    parts = R.mvau_cost(_small_mvau(), depth=kinds.Mvau.latency)
    c = {k: (v.lut, v.ff, v.bram18) for k, v in parts.items()}
    # lanes, per PE: XNOR 3 LUT (two lanes a LUT6) + one 6-lane chunk 3 LUT; registers: the
    # chunk count (3 bits), which is the popcount (no adder, so no cut and no sum register)
    assert c["lanes"] == (2 * (3 + 3), 2 * 3, 0)
    assert c["accumulators"] == (2 * 4, 2 * 4, 0)
    # compare 4 bits per PE, 1 FF for the bit; a 4-bit x 2-word LUTRAM ROM: 4 LUT per PE and
    # its registered read, 4 FF per PE
    assert c["thresholds"] == (2 * 4 + 2 * 4, 2 + 2 * 4, 0)
    # SF 2: a 2:1 mux of 6 bits (6 LUT) and the nf == 0 select (6); 2 registered words
    assert c["input buffer"] == (12, 12, 0)
    assert c["output word"] == (4, 4, 0)
    # one ap_uint<6> ROM per PE, 4 deep: one ROM64X1 a bit, 6 LUT each, and its 6-bit registered read
    assert c["weight ROM"] == (12, 12, 0)
    # pipeline (depth 6): x (6 bits) waits a stage for its weight word; nf (1 bit) and the three
    # flags ride through the 5 stage boundaries: 6 + 4 x 5
    assert c["pipeline"] == (0, 26, 0)
    # control: i over 1 x 2 x 2 = 4 iterations (3 bits: 3 LUT incrementer + 1 LUT exit test, 3 FF);
    # sf, nf and tile are `unsigned` (SF, NF, SF x NF > 1): 32 LUT + a 32-bit wrap test (6 LUT6 and
    # one to join them) and 32 FF each; valid bits of 6 stages: 5 FF, 5 LUT; FSM 7 LUT 4 FF;
    # two stream ports, 2 LUT each
    assert c["control"] == ((3 + 1) + 3 * (32 + 7) + 5 + 7 + 2 * 2, 3 + 3 * 32 + 5 + 4, 0) == (137, 108, 0)
    total = sum((v for v in parts.values()), R.Cost())
    # 12 + 8 + 16 + 12 + 4 + 12 + 0 + 137 LUT; 6 + 8 + 10 + 12 + 4 + 12 + 26 + 108 FF
    assert (total.lut, total.ff) == (201, 186)


def test_loop_control_top_and_stream_slices_are_their_counts():
    # a 6-bit test against a constant is one LUT6, 7..36 bits a LUT6 per 6 bits and one to join
    assert [R.eq_luts(b) for b in (1, 6, 7, 12, 32)] == [1, 1, 3, 3, 7]
    # 100 iterations (7 bits), no index, depth 3, two ports: (7 + 3) + 2 + 7 + 4 LUT; 7 + 2 + 4 FF
    assert R.loop_control(100, (), 3) == R.Cost(lut=23, ff=13)
    # AXI4-Stream register slice of a 64-bit beat: payload 64 + TKEEP 8 + TSTRB 8 + TLAST = 81,
    # two entries + 2 state FF, one LUT a bit + 4
    assert R.axis_regslice(64) == R.Cost(lut=85, ff=164)
    assert R.axis_regslice(32) == R.Cost(lut=45, ff=84)
    # s_axilite with ap_ctrl's 11 bits: FSMs 5 + address 6 + read data 32 FF; one word, no mux,
    # one write decode LUT
    assert R.axilite_cost([R.CTRL_REGISTER_BITS]) == R.Cost(lut=1, ff=54)
    # the top of a 2-pixel-beat plan of 17 processes: those, plus 2 LUT and 2 FF of sync a process
    assert R.top_cost([64, 32], [11], 17) == R.Cost(lut=1 + 85 + 45 + 34, ff=54 + 164 + 84 + 34)
    # read_params for fc1 streamed at SIMD 784 (16,384 words packed into 200,704 beats) and its
    # thresholds (1,024 words, one a beat): the m_axi adapter (assumed figures), then fc1's gearbox
    # Gearbox<64, 784>, an 848-bit register whose beat lands at one of 784 / gcd(64, 784) = 49
    # slots (3 LUT levels of 4:1, one LUT a bit each, plus the keep-or-load choice) and its loop
    # over 200,704 beats (18 bits: 18 + 4 LUT), the fill level (53 slots: 6 bits, 6 + 1), 1 valid
    # bit, FSM 7 / 4, two ports; the thresholds' loop over 1,024 (11 bits: 11 + 3) taking 14 bits
    # of each beat, no mux
    r = R.params_reader_cost([(784, 16384)], [(14, 1024)])
    assert r["m_axi adapter"] == R.Cost(lut=R.MAXI_LUT, ff=R.MAXI_FF, bram18=R.MAXI_BRAM18)
    assert r["weights 0"] == R.Cost(lut=848 * 4 + 22 + 7 + 1 + 7 + 4, ff=848 + 18 + 6 + 1 + 4)
    assert r["thresholds 0"] == R.Cost(lut=14 + 1 + 7 + 4, ff=14 + 11 + 1 + 4)
    # words of at most 64 bits: the beats go out as read (a 64-bit register), the layer unpacks:
    # fc1 of the ultra96v2's 100-fps plan, 16 bits (slot 0 only: a beat lands in an empty buffer)
    assert R.params_reader_cost([(16, 802816)])["weights 0"] == R.Cost(ff=64) + R.loop_control(200704, (), 2, 2)
    assert R.unpacker_cost(16) == R.Cost(lut=80, ff=80) + R.counter_cost(3)
    # 49 bits: 49 landing slots (3 levels), the fill level 0..112 in 7 bits (7 + 3 LUT)
    assert R.unpacker_cost(49).lut == 113 * (1 + 3) + 7 + 3 and R.unpacker_cost(65) == R.Cost()
    # a LUTRAM registers its read port; a block RAM does not
    assert R.memory_cost(24, 100, "lutram") == R.Cost(lut=24 * 2, ff=24)
    assert R.memory_cost(24, 100, "bram").ff == 0


def test_weight_roms_are_sized_by_their_element_type():
    # fc1 of the paper at PE 16 x SIMD 49: ap_uint<49> elements, 64 x 256 = 16,384 deep.  The
    # cheapest BRAM18 shape: 18 x 1K -> ceil(49/18) x 16 = 48 (9 x 2K: 6 x 8 = 48 too; 1 x 16K: 49)
    # -> 24 BRAM36 a PE, 384 in all.  (As 64-bit limbs, uint64_t, it was 64 x 16K: 64 BRAM18 a PE, 512.)
    m = R.MvauShape(12544, 1024, 16, 49, 1, 14, True, limb_bits=49)
    assert R.bram18_blocks(49, 16384) == 48 and R.weight_rom_cost(m).bram36 == 16 * 24 == 384
    # SIMD 64 fills one limb: 12,544 deep, 2 x 25 BRAM18 (36 x 512 shapes) per PE -> 400 BRAM36
    m = R.MvauShape(12544, 1024, 16, 64, 1, 14, True, limb_bits=64)
    assert R.weight_rom_cost(m).bram36 == 400
    # SIMD 98 at PE 16: two limbs of ap_uint<49>, 8,192 deep: 2 x (3 x 8 = 24 BRAM18, 18 x 1K) per PE
    # -> 16 x 2 x 24 / 2 = 384 BRAM36
    m = R.MvauShape(12544, 1024, 16, 98, 1, 14, True, limb_bits=49)
    assert m.limbs == 2 and R.weight_rom_cost(m).bram36 == 384


def test_the_plans_rom_elements_share_simd_over_64_bit_limbs():
    bundle = model_to_bundle(get_model("tiny"))
    # (SIMD, LimbBits, Limbs, the C-sim's native bits): ceil(SIMD/64) limbs of ceil(SIMD/limbs) bits
    for simd, want in ((7, (7, 1, 8)), (14, (14, 1, 16)), (28, (28, 1, 32)), (35, (35, 1, 64)),
                       (70, (35, 2, 64)), (140, (47, 3, 64))):
        m = make_plan(bundle, {"fc1": Fold(37, simd)}).matrix("fc1")
        assert (m.limb_bits, m.limbs, m.sim_limb_bits) == want, simd


def test_window_parts():
    # 6 x 10 map of 4-channel binary pixels, SIMD 2 (a tap split in 2 words): a 9:1 tap mux of
    # 4 bits (3 LUT levels of 4:1 each bit: 12) and a 2:1 word mux of 2 bits (2), padding masks
    # 3 x 4; registers 9 taps x 4 + the 2-bit word; each line row 4 bits x 10 words dual-port
    # LUTRAM: 2 LUT a bit -> 8, and its 4-bit registered read, two rows
    w = R.window_cost(6, 10, 4, 1, 2, depth=kinds.Window.latency)
    assert (w["window"].lut, w["window"].ff) == (12 + 2 + 12, 38)
    assert (w["line buffer"].lut, w["line buffer"].ff, w["line buffer"].bram18) == (16, 8, 0)
    # control: 6 x 10 x 18 words + 6 + 10 + 1 = 1097 iterations (11 bits: 11 + 3 LUT); r 3 bits,
    # c 4, k over 18 words 5, ky 2, kx 2, part over 2 words 1 (each its width + 1 LUT); 3 stages:
    # 2 valid bits; FSM 7 LUT 4 FF; two ports 4 LUT
    assert (w["control"].lut, w["control"].ff) == (14 + 4 + 5 + 6 + 3 + 3 + 2 + 2 + 7 + 4, 11 + 3 + 4 + 5 + 2 + 2 + 1 + 2 + 4)
    # whole taps: SIMD 12 = 3 taps a word, 3 words a pixel: a 3:1 mux per 12-bit word (12 LUT)
    assert R.window_cost(6, 10, 4, 1, 12, depth=kinds.Window.latency)["window"].lut == 12 + 12


def test_pool_parts():
    # a 10 x 10 map, 4 output columns of 8 channels: row run 8 bits x 4 words dual-port (16 LUT,
    # 8 FF registered read); 3 LUT and 3 FF a channel; control: 100 iterations (7 bits: 7 + 3 LUT),
    # r and c 4 bits each (4 + 1 LUT), 2 valid bits, FSM, two ports
    p = R.pool_cost(10, 10, 8, depth=kinds.Pool.latency)
    assert (p["row runs"].lut, p["row runs"].ff, p["or"].lut, p["or"].ff) == (16, 8, 24, 24)
    assert (p["control"].lut, p["control"].ff) == (10 + 5 + 5 + 2 + 7 + 4, 7 + 4 + 4 + 2 + 4)


def test_resize_parts_follow_the_landing_slots():
    # 256 -> 49 bits: gcd 1, 49 landing slots -> 3 LUT levels of 4:1 (64 >= 49), one load/shift
    # choice: (256 + 49) x 4 LUT, 305 FF
    a = R.adapter_cost(256, 49, 305, depth=kinds.Resize.latency)
    assert (a["buffer"].lut, a["buffer"].ff) == (305 * 4, 305)
    # control: 305 iterations (9 bits: 9 + 3 LUT), the fill level over 305 slots (9 bits), 1 valid
    # bit, FSM, two ports
    assert (a["control"].lut, a["control"].ff) == (12 + 12 + 1 + 7 + 4, 9 + 9 + 1 + 4)
    # 64 -> 32: OutBits divides InBits, no shifter: one LUT a bit
    assert R.adapter_cost(64, 32, 3, depth=kinds.Resize.latency)["buffer"].lut == 96
    # 256 -> 448: gcd 64, 7 slots -> 2 levels
    assert R.adapter_cost(256, 448, 9, depth=kinds.Resize.latency)["buffer"].lut == 704 * 3


def test_fifo_cost_is_srl32_per_bit_and_block_ram_past_32():
    # depth 2 and 32: one SRL32 per bit + 10 for the pointers; 64 deep (if SRLs allowed): two
    assert R.fifo_cost(2, 64, 32) == R.Cost(lut=74, ff=74)
    assert R.fifo_cost(32, 10, 32).lut == 20
    assert R.fifo_cost(64, 10, 64).lut == 30
    # past srl_max_depth: BRAM18 of the cheapest shape (64 bits x 33: two 36-bit-wide blocks)
    assert R.fifo_cost(33, 64, 32) == R.Cost(lut=30, ff=40, bram18=2)


def test_every_kind_costs_the_stage_of_a_real_plan_from_its_parts():
    bundle = model_to_bundle(get_model("tiny"))
    plan = make_plan(bundle)
    cost = kinds.plan_cost(plan)
    assert [s.kind for s in cost.stages] == [s.kind for s in plan.stages]
    assert set(kinds.KINDS) == {s.kind for s in plan.stages}          # the tiny plan has every kind
    for sc in cost.stages:
        parts = kinds.KINDS[sc.kind].cost(plan.layer_of(next(s for s in plan.stages if s.name == sc.stage)))
        want = sum((c for c in parts.values()), R.Cost())
        assert math.isclose(sc.structural.lut, want.lut) and sc.structural.bram18 == want.bram18
        assert math.isclose(sc.total.lut, want.lut * R.CALIBRATION["lut"])
        assert math.isclose(sc.total.ff, want.ff)                     # FF factor 1.0: no shell of ours


# ------------------------------------------------------------------ trip counts and pipeline depths
def test_each_kind_owns_its_trip_count_and_it_is_its_schedule_length():
    bundle = model_to_bundle(get_model("tiny"))
    plan = make_plan(bundle, {"conv1": Fold(5, 27), "conv2": Fold(7, 15)})
    for s in plan.stages:
        k = kinds.KINDS[s.kind]
        assert k.trips(plan.layer_of(s)) == kinds.stage_schedule(plan, s).trips, s.name
    conv1 = plan.matrix("conv1")
    rows, cols, _ = conv1.layer.in_shape
    # window: one word a window (SIMD 27 = the whole 3x3x3) at each of Rows x Cols, + padding row/col
    assert kinds.KINDS["window"].trips(conv1) == rows * cols + rows + cols + 1
    assert conv1.stage_cycles == max(rows * cols + rows + cols + 1, rows * cols * conv1.nf)


def test_the_cycle_models_pipeline_depths_are_the_stated_assumptions():
    # issue to write commit, cycles: an assumption until csynth reports the loops' depths
    # (docs/architecture.md, "The cycle model"); a doubled mvau depth must not pass unnoticed
    assert {k: v.latency for k, v in kinds.KINDS.items()} == {
        "read_pixels": 2, "window": 3, "mvau": 6, "pool": 3, "resize": 2, "write_features": 2}


def test_a_deep_weight_roms_read_latency_is_in_the_mvau_depth(monkeypatch):
    # mvau's 6 cycles assume a 1-cycle weight read (plan.ROM_READ_LATENCY); BIND_STORAGE latency=N
    # adds N - 1.  fc1 of the paper (one PE's ROM: 49 x 262,144 at PE 1 SIMD 49, 384 BRAM36 >= 32):
    # latency 3 -> depth 8; at PE 16 (24 BRAM36 a PE, 384 in all >= 32): latency 2 -> depth 7;
    # fc2 (2 BRAM36): HLS's own latency -> depth 6
    bundle = model_to_bundle(get_model("paper"))
    one = make_plan(bundle, {"fc1": Fold(1, 49), "fc2": Fold(1, 8)})
    split = make_plan(bundle, {"fc1": Fold(16, 49), "fc2": Fold(1, 8)})
    mv = kinds.KINDS["mvau"]
    assert (one.matrix("fc1").rom_bram36_per_pe(), one.matrix("fc1").rom_latency, mv.depth(one.matrix("fc1"))) == \
        (384, 3, 8)
    assert (split.matrix("fc1").rom_bram36_per_pe(), split.matrix("fc1").rom_latency,
            mv.depth(split.matrix("fc1"))) == (24, 2, 7)
    assert (split.matrix("fc2").rom_latency, mv.depth(split.matrix("fc2"))) == (0, 6)
    # latency 3 registers each PE's word once more in the fabric: 49 FF
    assert kinds.KINDS["mvau"].cost(one.matrix("fc1"))["weight read register"] == R.Cost(ff=49)
    assert "weight read register" not in kinds.KINDS["mvau"].cost(split.matrix("fc1"))
    # the cycle model runs each stage at that depth
    specs = dataflow._specs(split)
    assert [sp["latency"] for sp, s in zip(specs, split.stages) if s.kind == "mvau"] == [6, 6, 6, 6, 7, 6]
    # and the first frame's last feature leaves exactly that one cycle later (unbounded FIFOs; the
    # frame period, set by II=1 trip counts, does not move)
    free = {n: 0 for n in dataflow.stream_names(split)}
    deep = dataflow.run_model(split, free)
    monkeypatch.setattr(type(split.matrix("fc1")), "rom_extra_cycles", property(lambda self: 0))
    flat = dataflow.run_model(split, free)
    assert (deep.latency - flat.latency, deep.period) == (1, flat.period)


# ------------------------------------------------------------------ FINN's formulas
def test_finn_formulas_for_a_small_binary_mvau():
    # W = A = 1: mult = 6 x (2 x 1 - 1) x 2 = 12, tree = 2 x 11 = 22, acc 4, thr 4 x ceil(2/64) = 4,
    # comp 4 -> 300 + 1.1 x 2 x 46 = 401.2; weights in LUTRAM: + 2 x 6 x ceil(4/64) = 12
    f = kinds.finn_mvau(_small_mvau())
    assert f == {"lut": 413, "bram18": 0}
    # fc1 at 16 x 49 in BRAM: omega 16,384 words of 784 bits -> ceil(16384/1024) x ceil(784/18)
    f = kinds.finn_mvau(R.MvauShape(12544, 1024, 16, 49, 1, 14, True, limb_bits=49, rom_impl="bram"))
    assert f["bram18"] == 16 * 44


# ------------------------------------------------------------------ the budget edge
def test_a_plan_exactly_at_the_budget_is_taken_and_one_just_over_refused():
    bundle = model_to_bundle(get_model("tiny"))
    b = board("pynq-z2")
    plan = make_plan(bundle, board="pynq-z2")
    cost = kinds.plan_cost(plan)
    cap = b.capacity()
    frac = max(v / cap[r] for r, v in planner._amounts(cost.total).items() if cap[r])
    assert planner._over_budget(cost, b, frac) is None                      # exactly at: taken
    assert planner._over_budget(cost, b, frac * (1 - 1e-6)) is not None     # 1e-6 over: refused
    assert planner._over_budget(cost, b, frac * (1 - 1e-3)) is not None


def test_the_planner_takes_a_target_plan_at_its_budget_and_refuses_it_just_below():
    bundle = model_to_bundle(get_model("tiny"))
    b = board("pynq-z2")
    p = planner.plan_for_target(bundle, b, 2000, 200.0, budget=1.0)
    top = max(p.fractions().values())
    again = planner.plan_for_target(bundle, b, 2000, 200.0, budget=top)
    assert again.plan.folding == p.plan.folding
    # Just below, the planner may rebuild the plan with the tight resource weighed more
    # (planner._reweighted_fit); whatever it returns must meet the target inside the budget.
    # Lowering the budget further must end in a refusal that names the resource.
    budget = top * (1 - 1e-6)
    for _ in range(60):
        try:
            q = planner.plan_for_target(bundle, b, 2000, 200.0, budget=budget)
        except planner.PbdcaeError as e:
            assert "over the" in str(e)
            break
        assert max(q.fractions().values()) <= budget
        assert q.throughput.run.fps(200.0) >= 2000
        budget = max(q.fractions().values()) * (1 - 1e-6)
    else:
        pytest.fail("the planner never refused a shrinking budget")
    assert budget < top


# ------------------------------------------------------------------ the paper preset's plans
@pytest.fixture(scope="module")
def paper_plans():
    """The paper preset's default (100 fps) and max (budget 0.7) zcu102 plans at 200 MHz."""
    bundle = model_to_bundle(get_model("paper"))
    zcu = board("zcu102")
    return bundle, {"default": planner.plan_for_target(bundle, zcu, 100, 200.0),
                    "max": planner.plan_max(bundle, zcu, 200.0, budget=0.7)}


@pytest.mark.slow
def test_paper_plans_stay_in_their_stated_bands(paper_plans):
    """Golden estimates (docs/architecture.md): the default and max zcu102 plans of the paper
    preset, each within 3 % of the figures written there (estimates; the band absorbs FIFO sizing
    moving a stream by a few words, not a changed cost formula)."""
    bundle, plans = paper_plans
    default, best = plans["default"], plans["max"]
    for name, p in plans.items():
        used = p.used()
        for r in ("lut", "ff", "bram36"):
            assert abs(used[r] / GOLDEN[name][r] - 1) <= 0.03, (name, r, used[r], GOLDEN[name][r])
    assert best.throughput.run.fps(200.0) >= 9000
    assert best.fractions()["lut"] <= 0.7
    assert best.plan.beat_pixels == 2 and best.plan.dma_slack(best.throughput.run.period) >= 0.10
    assert default.plan.beat_pixels == 1
    # the review's max folding, now that fc1's ROM elements are 49 bits: 16 x 24 BRAM36 (defect 3)
    assert {k: (f.pe, f.simd) for k, f in best.plan.folding.items()} == {
        "conv1": (32, 27), "conv2": (16, 288), "conv3": (8, 576), "conv4": (4, 1152), "fc1": (16, 49), "fc2": (1, 4)}
    assert best.plan.matrix("fc1").rom_bram36() == 384
    # no ROM initializer over MAX_ROM_ENTRIES limbs (compile and csynth time, defect 4)
    assert all(m.rom_entries <= MAX_ROM_ENTRIES for p in (default, best) for m in p.plan.matrices)
    # no ROM that a PE split would halve at equal block RAM (defect 5)
    for m in default.plan.matrices:
        if m.rom_impl == "bram" and m.rom_bram36_per_pe() >= 32:
            twice = make_plan(bundle, {m.name: Fold(2 * m.fold.pe, m.fold.simd)}) \
                if m.matrix_h % (2 * m.fold.pe) == 0 else None
            assert twice is None or twice.matrix(m.name).rom_bram36() > m.rom_bram36(), m.name


# the random paper-preset model of conftest, zcu102 at 200 MHz (issue 26's closing figures: the
# exact-width ROMs, ap_uint<LimbBits> per PE, and the resource model's second pass: pipeline
# registers, LUTRAM read registers, loop control, top; CALIBRATION 1.19 LUT, 1.0 FF).  How each follows:
# default: conv1 1x9, conv2 2x32, conv3 1x64, conv4 2x32, fc1 16x16 (16x8 would need 1.6 M ROM
#   initializer limbs, over MAX_ROM_ENTRIES), fc2 1x1: structural LUT 55 read_pixels + 3,075 windows
#   + 10,401 mvaus + 2,646 pools + 1,368 resizes + 822 write_features + 3,163 FIFOs + 127 top =
#   21,657, x 1.19 = 25,772; FF the structural count, 76 + 3,098 + 20,499 + 2,044 + 1,344 + 812 +
#   3,163 + 258 = 31,294; BRAM36 407 (fc1 16 x 24.5).
# max: conv1 32x27, conv2 16x288, conv3 8x576, conv4 4x1152, fc1 16x49 (ap_uint<49>: 24 BRAM36 a PE,
#   384; 512 as 64-bit limbs), fc2 1x4: structural LUT 81 + 2,262 + 60,340 + 2,646 + 2,320 + 822 +
#   5,231 + 167 = 73,869, x 1.19 = 87,904; FF 109 + 5,100 + 52,125 + 2,044 + 1,379 + 812 + 5,231 +
#   338 = 67,138; BRAM36 386.
GOLDEN = {"default": {"lut": 25_772, "ff": 31_294, "bram36": 407},
          "max": {"lut": 87_904, "ff": 67_138, "bram36": 386}}


def _kind_ratios(plans) -> dict[tuple[str, str], dict[str, float]]:
    """estimate / structural count of every stage kind (and the FIFOs and the top) of each plan."""
    out = {}
    for name, p in plans.items():
        cost = kinds.plan_cost(p.plan)
        groups: dict[str, list[R.Cost]] = {}
        for sc in cost.stages:
            g = groups.setdefault(sc.kind, [R.Cost(), R.Cost()])
            g[0], g[1] = g[0] + sc.structural, g[1] + sc.total
        fifo = sum(cost.fifos.values(), R.Cost())
        groups["fifo"] = [fifo, fifo.calibrated()]
        groups["top"] = [cost.top, cost.top.calibrated()]
        for kind, (structural, estimate) in groups.items():
            out[(name, kind)] = {r: getattr(estimate, r) / getattr(structural, r) for r in ("lut", "ff")
                                 if getattr(structural, r)}
    return out


@pytest.mark.slow
def test_every_kinds_lut_estimate_is_within_25_percent_of_its_structural_count(paper_plans):
    """Issue 26's goal, LUT: on the paper preset's default and max plans every kind's estimate is
    within +-25 % of the count of its structure (the calibration left after the second pass)."""
    ratios = _kind_ratios(paper_plans[1])
    assert {k for _, k in ratios} == set(kinds.KINDS) | {"fifo", "top"}
    for key, r in ratios.items():
        assert abs(r["lut"] - 1) <= 0.25, (key, r["lut"])


@pytest.mark.slow
def test_every_kinds_ff_estimate_is_within_25_percent_of_its_structural_count(paper_plans):
    """Issue 26's goal, FF: the FF factor is 1.0 (the published designs' excess is their shell,
    calibration.SHELL_FF, a constant of theirs), so every kind's estimate is its structural count."""
    ratios = _kind_ratios(paper_plans[1])
    for key, r in ratios.items():
        assert abs(r["ff"] - 1) <= 0.25, (key, r["ff"])


def test_the_estimate_table_prints_finns_formulas_beside_the_model():
    from pbdcae_gen.hls.report import estimate_table
    plan = make_plan(model_to_bundle(get_model("tiny")))
    text = estimate_table(plan)
    assert "by FINN formulas (estimate, second opinion)" in text
    for r in plan.estimate_rows():
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{r['layer']:8} "))
        assert line.endswith(f"{r['finn_lut']:,} / {r['finn_bram36']:g}")
        assert r["finn_lut"] == kinds.finn_mvau(kinds.mvau_shape(plan.matrix(r["layer"])))["lut"]
