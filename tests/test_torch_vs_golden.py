"""torch (eval mode) vs the golden model on the exported bundle."""
import numpy as np
import pytest

from golden import run_encoder
from pbdcae_gen.vision.export import model_to_bundle
from pbdcae_gen.vision.model import layer_boundaries

from conftest import frames_for, get_model


@pytest.mark.parametrize("cfg,n_random", [("tiny", 12), ("small", 12), ("paper", 2)])
def test_torch_matches_golden(cfg, n_random):
    model = get_model(cfg)
    bundle = model_to_bundle(model)
    frames = frames_for(cfg, n_random)
    ref = layer_boundaries(model, frames)
    gold = [run_encoder(bundle, f) for f in frames]
    final = bundle.layers[-1].name
    bits = diff = 0
    for name in ref:
        g = np.stack([o[name] for o in gold])
        if name == final:
            assert np.array_equal(g, ref[name]), "exported integers differ from torch"
        else:
            bits += g.size
            diff += int(np.count_nonzero(g != ref[name]))
    # float ties (an accumulator exactly at tau up to float32 rounding) are the only allowed difference
    assert diff / bits <= 1e-4, f"{diff} of {bits} bits differ"


def test_torch_matches_golden_with_extreme_bn():
    model = get_model("tiny", seed=3, negative_gamma=0.4, zero_gamma=0.2, saturated=0.2)
    bundle = model_to_bundle(model)
    frames = frames_for("tiny", 6)
    ref = layer_boundaries(model, frames)
    for i, f in enumerate(frames):
        for name, v in run_encoder(bundle, f).items():
            assert np.array_equal(v, ref[name][i]), name
