"""Trained PB-DCAE (torch) -> encoder bundle (golden.bundle.Bundle)."""
from __future__ import annotations

import numpy as np

from golden.bundle import CONV, DENSE, POOL, Bundle, Layer

from .config import pooled
from ..common.errors import PbdcaeError
from .threshold import fold_bn_sign
from .model import PBDCAE


def _bn_params(bn):
    return (bn.running_mean.detach().numpy(), bn.running_var.detach().numpy(),
            bn.weight.detach().numpy(), bn.bias.detach().numpy(), float(bn.eps))


def _binary_layer(name, kind, in_shape, out_shape, input_kind, weights_pm1, bn) -> Layer:
    """weights_pm1: (out, fan_in) of +-1.  Folds BN+sign; negates rows whose gamma < 0."""
    fan_in = weights_pm1.shape[1]
    acc_max = (255 if input_kind == "uint8" else 1) * fan_in
    thresholds, flip = fold_bn_sign(*_bn_params(bn), acc_max=acc_max)
    w = np.where(flip[:, None], -weights_pm1, weights_pm1).astype(np.int8)
    return Layer(name, kind, in_shape, out_shape, input_kind, "binary", w, thresholds)


def _signs(t) -> np.ndarray:
    return np.where(t.detach().numpy() >= 0, 1, -1).astype(np.int8)


def model_to_bundle(model: PBDCAE, source: dict | None = None) -> Bundle:
    cfg = model.cfg
    if not model.binary_encoder:
        raise PbdcaeError(f"a {cfg.variant} model: its encoder is float; only pb and fb models (binary encoders) "
                          f"export to hardware, QONNX or a bundle")
    layers: list[Layer] = []
    for i, ((h, w, cin, cout), conv) in enumerate(zip(cfg.conv_shapes(), model.convs), 1):
        wk = _signs(conv.weight).transpose(0, 2, 3, 1).reshape(cout, 9 * cin)   # (ky, kx, cin) fan-in order
        layers.append(_binary_layer(f"conv{i}", CONV, (h, w, cin), (h, w, cout),
                                    "uint8" if i == 1 else "binary", wk, conv.bn))
        layers.append(Layer(f"pool{i}", POOL, (h, w, cout), (pooled(h), pooled(w), cout)))
    n_conv = len(cfg.conv_shapes())
    for j, ((nin, nout), fc) in enumerate(zip(cfg.fc_shapes(), model.fcs), 1):
        name = f"fc{j}"
        if fc.feature_layer:
            layers.append(Layer(name, DENSE, (nin,), (nout,), "binary", "integer", _signs(fc.weight), None))
        else:
            layers.append(_binary_layer(name, DENSE, (nin,), (nout,), "binary", _signs(fc.weight), fc.bn))
    scale, shift = model.fcs[-1].host_affine()
    src = {"preset_config": cfg.to_dict(), "conv_blocks": n_conv, **(source or {})}
    return Bundle((cfg.height, cfg.width, 3), layers, scale.numpy(), shift.numpy(), src)
