"""Model structure checks that the other tests do not reach."""
from __future__ import annotations

import pytest
import torch

from pbdcae_gen.vision.config import preset
from pbdcae_gen.vision.model import PBDCAE


@pytest.mark.parametrize("name", ["paper", "tiny", "small"])
@pytest.mark.parametrize("variant", ["pb", "fp", "fb"])
def test_decoder_output_depends_on_the_features_at_every_pixel(name, variant):
    """No band of the reconstruction may be a constant: every output row and column
    (the last ones included, where a stride-2 transposed conv has no input) must
    change with the features."""
    torch.manual_seed(0)
    model = PBDCAE(preset(name, variant)).eval()
    z = torch.randn(2, model.cfg.feature_size) * 3
    with torch.no_grad():
        y = model.decoder(z)
    assert y.shape == (2, 3, model.cfg.height, model.cfg.width)
    diff = (y[0] - y[1]).abs().amax(dim=0)                  # (H, W)
    assert (diff.amax(dim=1) > 0).all() and (diff.amax(dim=0) > 0).all()
    assert diff[-1].amax() > 0 and diff[:, -1].amax() > 0
