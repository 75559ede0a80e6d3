"""The corner read-back of issue 16: the true corner from a scene's seed, the ridge regression,
and `pbdcae-gen eval readback` end to end."""
from __future__ import annotations

import numpy as np
import pytest

from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.motion.readback import corner_dataset, readback
from pbdcae_gen.synth.script import grasp_corner, grasp_corner_index, synthesize_episode
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.vision.checkpoint import save_checkpoint

from conftest import get_model
from test_cli import assert_clean_error, run


@pytest.mark.parametrize("seed", [0, 7, 123])
def test_grasp_corner_is_the_scene_corner_the_operator_folds(seed):
    demo = Demonstrator(23, 21, seed)
    corners = demo.towel.corners()
    assert np.allclose(grasp_corner(seed), corners[grasp_corner_index(corners)])
    ep = synthesize_episode(23, 21, seed, length=60)
    if ep["towel"]["corner"] >= 0:                 # the operator's grasp picked that corner up
        assert ep["towel"]["corner"] == grasp_corner_index(corners)


def test_ridge_reads_a_linear_code_back_and_not_noise():
    rng = np.random.default_rng(0)
    corners = rng.uniform(-0.06, 0.06, (60, 2)) + [0.3, -0.2]
    mix = rng.normal(size=(2, 16))
    code = corners @ mix + rng.normal(0, 1e-4, (60, 16))
    good = readback(code[:40], corners[:40], code[40:], corners[40:])
    assert good["val_error_cm"] < 0.1 and good["mean_baseline_cm"] > 2
    noise = rng.normal(size=(60, 16))
    bad = readback(noise[:40], corners[:40], noise[40:], corners[40:])
    assert bad["val_error_cm"] > 0.8 * bad["mean_baseline_cm"]
    with pytest.raises(PbdcaeError, match="at least 3"):
        readback(code[:2], corners[:2], code[2:4], corners[2:4])


def test_mlp_probe_reads_a_nonlinear_code_that_ridge_cannot():
    from pbdcae_gen.motion.readback import mlp_readback
    rng = np.random.default_rng(1)
    corners = rng.uniform(-0.06, 0.06, (600, 2)) + [0.3, -0.2]
    c = (corners - [0.3, -0.2]) / 0.06
    code = np.column_stack([np.sin(3 * c[:, 0]) * np.cos(2 * c[:, 1]), c[:, 0] ** 2, c[:, 1] ** 2,
                            np.tanh(4 * c[:, 0] * c[:, 1]), np.abs(c[:, 0]), np.abs(c[:, 1])])
    code = code + rng.normal(0, 1e-3, code.shape)
    lin = readback(code[:500], corners[:500], code[500:], corners[500:])
    mlp = mlp_readback(code[:500], corners[:500], code[500:], corners[500:], max_steps=1500)
    assert mlp["val_error_cm"] < 0.5 * lin["val_error_cm"]
    noise = rng.normal(size=(600, 6))
    bad = mlp_readback(noise[:500], corners[:500], noise[500:], corners[500:], max_steps=500)
    assert bad["val_error_cm"] > 0.8 * bad["mean_baseline_cm"]


def test_eval_readback_end_to_end(tmp_path):
    synthesize(str(tmp_path / "demos.h5"), 15, seed=4, height=23, width=21, length=20, progress=False)
    save_checkpoint(get_model("tiny"), str(tmp_path / "m.pt"))
    sets = corner_dataset(lambda f: f.reshape(len(f), -1)[:, :10].astype(float), str(tmp_path / "demos.h5"))
    assert sets["train"][0].shape == (10, 10) and sets["val"][1].shape == (5, 2)
    rc, out, err = run("eval", "readback", "m.pt", "--data", "demos.h5", cwd=tmp_path)
    assert rc == 0, err
    assert "10 train / 5 val episodes" in out and "mean-baseline" in out
    rc, out, err = run("eval", "readback", "m.pt", "--data", "demos.h5", "--probe", "both", "-o", "rb",
                       cwd=tmp_path)
    assert rc == 0, err
    import json
    res = json.loads((tmp_path / "rb" / "readback.json").read_text())["results"]
    assert [r["probe"] for r in res] == ["ridge", "mlp"] and all(r["val_error_cm"] > 0 for r in res)
    rc, _, err = run("eval", "readback", "m.pt", "--data", "demos.h5", "-o", "rb", cwd=tmp_path)
    assert_clean_error(rc, err, "already exists")
    rc, _, err = run("eval", "readback", "m.pt", "--data", "demos.h5", "--frame", "500", cwd=tmp_path)
    assert_clean_error(rc, err, "--frame 500")
