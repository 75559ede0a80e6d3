"""The resource model: memory mapping, monotone datapath, calibration against published designs."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from pbdcae_gen.hls import calibration, resources as R
from pbdcae_gen.hls.plan import Fold, make_plan
from pbdcae_gen.hls.kinds import Mvau, plan_cost
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model


def test_block_ram_counts_follow_the_aspect_ratios():
    assert R.bram18_blocks(36, 512) == 1          # one 18 Kb block, widest shape
    assert R.bram18_blocks(64, 512) == 2          # two side by side
    assert R.bram18_blocks(1, 16384) == 1
    assert R.bram18_blocks(8, 4096) == 2          # 9 x 2048 twice
    assert R.bram18_blocks(64, 28672) == 112      # fc1 at SIMD 448: 7 such limbs make 392 BRAM36
    assert R.bram18_blocks(0, 100) == 0


def test_small_memories_go_to_lutram_and_deep_ones_to_block_ram():
    assert R.memory_impl(64, 128) == "lutram"     # 128 LUTs against a BRAM36 (300 LUT)
    assert R.memory_impl(64, 1024) == "bram"
    assert R.memory_impl(8, 4096) == "bram"
    assert R.lutram_luts(64, 64) == 64
    assert R.lutram_luts(1, 1024) > R.lutram_luts(1, 256) * 4   # a mux level beyond 256 words


def _shape(pe, simd, mw=1152, mh=256, lane_bits=1):
    acc = (mw + 1).bit_length() if lane_bits == 1 else (255 * mw + 1).bit_length() + 1
    return R.MvauShape(mw, mh, pe, simd, lane_bits, acc, True)


def _datapath(m):
    parts = R.mvau_cost(m, depth=Mvau.latency)
    return parts["lanes"] + parts["accumulators"] + parts["thresholds"]


BINARY_SIMD = (1, 2, 4, 8, 16, 32, 64, 128, 384, 1152)     # divisors of a 1152-lane window
PIXEL_SIMD = (1, 3, 9, 27)                                 # of conv1's 27-lane window


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([1, 2, 4, 8, 16, 32, 64, 128]), st.integers(0, 8), st.booleans())
def test_datapath_estimate_grows_with_pe_and_simd(pe, i, binary):
    simds, mw, lb = (BINARY_SIMD, 1152, 1) if binary else (PIXEL_SIMD, 27, 8)
    i = min(i, len(simds) - 2)
    base = _datapath(_shape(pe, simds[i], mw=mw, lane_bits=lb))
    more_pe = _datapath(_shape(pe * 2, simds[i], mw=mw, lane_bits=lb))
    more_simd = _datapath(_shape(pe, simds[i + 1], mw=mw, lane_bits=lb))
    assert more_pe.lut > base.lut and more_pe.ff > base.ff
    assert more_simd.lut > base.lut and more_simd.ff >= base.ff    # 1 and 2 lanes share one chunk's registers


def test_a_plan_estimate_grows_with_its_folding():
    bundle = model_to_bundle(get_model("small"))
    slow = make_plan(bundle, {m.name: Fold(1, 1) for m in make_plan(bundle).matrices})
    fast = make_plan(bundle)
    wide = make_plan(bundle, {"conv1": Fold(6, 27), "conv2": Fold(70, 54), "conv3": Fold(33, 630)})
    s, f, w = plan_cost(slow).total, plan_cost(fast).total, plan_cost(wide).total
    assert s.lut < w.lut and f.lut < w.lut
    rows = {r["layer"]: r for r in wide.estimate_rows()}
    assert rows["conv1"]["lut"] > {r["layer"]: r for r in slow.estimate_rows()}["conv1"]["lut"]


def test_calibration_factors_are_the_fit_to_the_published_designs():
    fit = calibration.fitted_scale()
    for k in ("lut", "ff"):
        assert math.isclose(R.CALIBRATION[k], fit[k], rel_tol=0.01), (k, R.CALIBRATION[k], fit[k])
    assert R.CALIBRATION["ff"] == 1.0


def test_the_ff_shell_is_one_constant_fitted_on_both_designs_and_fits_each():
    """FF: published = structural + SHELL_FF (factor 1.0), one parameter on two designs.  The
    shell is the mean of the two shortfalls, (41,312 - 28,049 + 33,470 - 20,071) / 2 = 13,331, and
    each design's residual (+68 / 41,312, -68 / 33,470: 0.2 %) tests the form; the factor form
    (1.567) leaves +6.4 % / -6.0 %."""
    f = calibration.fits()
    assert calibration.SHELL_FF == round(f["ff"]["shell"]) == 13_331
    assert all(abs(r) < 0.005 for r in f["ff"]["shell_residuals"])
    assert all(0.05 < abs(r) < 0.07 for r in f["ff"]["factor_residuals"])
    # LUT: the two forms fit alike (about +-6 % each), so the data do not ask for a shell: the factor stays
    assert all(0.05 < abs(r) < 0.07 for r in f["lut"]["factor_residuals"] + f["lut"]["shell_residuals"])
    for d in calibration.DESIGNS:           # the shell is the published designs' term, not CALIBRATION's
        assert math.isclose(d.model().ff, d.model(calibrated=False).ff + calibration.SHELL_FF)


@pytest.mark.parametrize("row", calibration.calibration_rows(), ids=lambda r: r["design"])
def test_every_published_design_is_within_the_stated_tolerance(row):
    for k, tol in calibration.TOLERANCE.items():
        assert abs(row["error"][k]) <= tol, (row["design"], k, row["published"][k], row["estimate"][k])


def test_the_paper_weight_rom_is_392_bram36_at_the_issue_folding():
    bundle = model_to_bundle(get_model("paper"))
    plan = make_plan(bundle, {"fc1": Fold(1, 448)})
    fc1 = plan.matrix("fc1")
    assert fc1.rom_impl == "bram" and fc1.rom_bram36() == 392
