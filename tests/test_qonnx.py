"""export --format qonnx: the QONNX graph is in the form FINN's build steps take as is (what they
check is pinned here: node types, attributes, datatypes, layouts, no value FINN's transforms refuse),
and qonnx's own executor runs it equal to golden bit for bit at every layer boundary (and, through
the host tail in the metadata, in the features), on several configs and the paper preset.
FINN itself is not installable here: benchmarks/finn_check.py runs its steps (docs/qonnx.md)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from onnx import helper
from qonnx.core.datatype import DataType
from qonnx.core.modelwrapper import ModelWrapper
from qonnx.core.onnx_exec import execute_onnx
from qonnx.transformation.infer_data_layouts import InferDataLayouts
from qonnx.transformation.infer_datatypes import InferDataTypes
from qonnx.util.basic import get_by_name
from qonnx.util.cleanup import cleanup_model

from golden.bundle import CONV, POOL
from golden.encoder import features, run_encoder
from pbdcae_gen.cli import main
from pbdcae_gen.hls.plan import popcount_threshold
from pbdcae_gen.hls.planner import plan_encoder
from pbdcae_gen.hls.vectors import test_frames as make_frames
from pbdcae_gen.vision.checkpoint import load_checkpoint
from pbdcae_gen.vision.config import ModelConfig
from pbdcae_gen.vision.export import model_to_bundle
from pbdcae_gen.vision.qonnx_export import (HOST_AFFINE_KEY, boundary_to_golden, bundle_to_qonnx, frame_to_input,
                                            host_features)
from conftest import config_of, get_model

# a 2-block config with a 1-channel first layer output and odd sizes, besides the presets
ODD = ModelConfig(15, 13, (1, 9), (17,), 3)
# what FINN's step_convert_to_hw turns into HW layers (and the flatten it removes between them)
FINN_OPS = {"Im2Col", "MatMul", "XnorPopcountMatMul", "MultiThreshold", "MaxPoolNHWC", "Reshape", "Mul", "Add"}


def mismatches(model: ModelWrapper, bundle, frames, boundaries: bool = True) -> list[str]:
    """Boundaries (frame index, layer name) where qonnx's executor differs from golden; with
    boundaries False only the graph's output and the features (tensor names FINN renames)."""
    bad, out = [], model.graph.output[0].name
    for i, frame in enumerate(frames):
        ctx = execute_onnx(model, {model.graph.input[0].name: frame_to_input(frame)}, return_full_exec_context=True)
        gold = run_encoder(bundle, frame)
        last = bundle.layers[-1]
        for layer in bundle.layers if boundaries else [last]:
            got = boundary_to_golden(ctx[out if layer is last else layer.name], layer)
            if got.shape != gold[layer.name].shape or not np.array_equal(got, gold[layer.name]):
                bad.append(f"frame {i} {layer.name}")
        if not np.array_equal(host_features(model, ctx[out])[0], features(bundle, gold[last.name])):
            bad.append(f"frame {i} features")
    return bad


@pytest.mark.parametrize("cfg,seed,n_frames", [("tiny", 0, 5), ("tiny", 3, 5), ("small", 1, 5), (ODD, 2, 4)])
def test_every_boundary_equals_golden(cfg, seed, n_frames):
    bundle = model_to_bundle(get_model(cfg, seed))
    c = config_of(cfg)
    frames = make_frames(n_frames, c.height, c.width, seed)   # all-0, all-255, checkerboard, random
    assert mismatches(ModelWrapper(bundle_to_qonnx(bundle)), bundle, frames) == []


def test_paper_preset_through_the_cli(tmp_path):
    """The paper preset, written by the command and read back from disk, on a random frame
    (~12 s under qonnx's executor; the edge frames run on the smaller configs)."""
    ckpt, out = tmp_path / "m.pt", tmp_path / "enc.onnx"
    assert main(["init", "--preset", "paper", "--seed", "4", "-o", str(ckpt)]) == 0
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(out)]) == 0
    bundle = model_to_bundle(load_checkpoint(str(ckpt))[0])
    frames = make_frames(4, 142, 142, 4)[[3]]
    assert mismatches(ModelWrapper(str(out)), bundle, frames) == []


def _attr(node, name):
    """A node attribute's value as Python (None when absent)."""
    a = get_by_name(node.attribute, name)
    if a is None:
        return None
    v = helper.get_attribute_value(a)
    return v.decode() if isinstance(v, bytes) else v if isinstance(v, (int, float)) else list(v)


@pytest.mark.parametrize("cfg,seed", [("tiny", 0), ("small", 1)])
def test_the_form_finn_takes(cfg, seed):
    """What FINN's steps check, node by node: no QONNX quantizer to fold (step_qonnx_to_finn
    returns such a model as it is), no Conv/Pad/Transpose; Im2Col pad value 0 (InferConvInpGen
    asserts it, FMPadding has no other); XNOR inputs and weights BINARY, conv1's weights BIPOLAR
    on a UINT8 input; thresholds integers (MH, 1) with out_scale 1 / out_bias 0 and BINARY out
    (InferQuantizedMatrixVectorActivation's asserts), data_layout NHWC on 4-D maps and none on
    vectors (FINN main's qonnx allows only NCHW/NHWC); NHWC input."""
    bundle = model_to_bundle(get_model(cfg, seed))
    m = ModelWrapper(bundle_to_qonnx(bundle))
    ops = [n.op_type for n in m.graph.node]
    assert set(ops) <= FINN_OPS, set(ops) - FINN_OPS
    binary_layers = [l for l in bundle.layers if l.weights is not None and l.input != "uint8"]
    assert ops.count("XnorPopcountMatMul") == len(binary_layers) and ops.count("MatMul") == 1
    h, w, _ = bundle.input_shape
    assert m.get_tensor_shape("frame") == [1, h, w, 3] and m.get_tensor_datatype("frame") == DataType["UINT8"]
    assert m.get_tensor_layout("frame") == ["N", "H", "W", "C"]
    for node in m.graph.node:
        if node.op_type == "Im2Col":
            assert _attr(node, "pad_value") == 0 and _attr(node, "pad_amount") == [1, 1, 1, 1]
        elif node.op_type == "XnorPopcountMatMul":
            assert m.get_tensor_datatype(node.input[0]) == DataType["BINARY"]
            assert m.get_tensor_datatype(node.input[1]) == DataType["BINARY"]
            assert set(np.unique(m.get_initializer(node.input[1]))) <= {0.0, 1.0}
        elif node.op_type == "MatMul":
            assert m.get_tensor_datatype(node.input[0]) == DataType["UINT8"]
            assert m.get_tensor_datatype(node.input[1]) == DataType["BIPOLAR"]
            assert set(np.unique(m.get_initializer(node.input[1]))) <= {-1.0, 1.0}
        elif node.op_type == "MultiThreshold":
            t = m.get_initializer(node.input[1])
            assert t.ndim == 2 and t.shape[1] == 1 and np.array_equal(t, np.round(t))
            assert _attr(node, "out_dtype") == "BINARY" and _attr(node, "out_scale") in (None, 1.0)
            assert _attr(node, "out_bias") in (None, 0.0)
            rank = len(m.get_tensor_shape(node.input[0]))
            assert _attr(node, "data_layout") == ("NHWC" if rank == 4 else None)
    assert m.graph.output[0].name == bundle.layers[-1].name


def test_thresholds_are_the_hls_kernels():
    """The binary layers' thresholds are the popcount thresholds of the pbdcae HLS kernels, conv1's
    golden's own; the host tail in the metadata is the bundle's affine."""
    bundle = model_to_bundle(get_model("small", 1))
    m = ModelWrapper(bundle_to_qonnx(bundle))
    for layer in bundle.layers:
        if layer.thresholds is None or layer.output == "integer":
            continue
        want = layer.thresholds if layer.input == "uint8" else popcount_threshold(layer.thresholds, layer.fan_in)
        assert np.array_equal(m.get_initializer(f"{layer.name}_thresholds")[:, 0], want), layer.name
    tail = json.loads(m.get_metadata_prop(HOST_AFFINE_KEY))
    assert np.array_equal(np.float32(tail["scale"]), np.float32(bundle.affine_scale))
    assert np.array_equal(np.float32(tail["shift"]), np.float32(bundle.affine_shift))


def test_datatypes_for_finn():
    """What FINN reads from the graph: the input's UINT8, BINARY maps, the accumulators' narrowest
    types as written; qonnx's InferDataTypes keeps every BINARY annotation, widens XNOR-popcounts
    to UINT32 and conv1's MatMul to INT32 (its own rules)."""
    bundle = model_to_bundle(get_model("tiny", 0))
    written = ModelWrapper(bundle_to_qonnx(bundle))
    assert written.get_tensor_datatype("fc2") == DataType["INT7"]            # [-37, 37]: 37 +-1 inputs
    assert written.get_tensor_datatype("conv1_acc") == DataType["INT14"]     # 255 * 27 = 6885
    m = written.transform(InferDataTypes())
    assert m.get_tensor_datatype("frame") == DataType["UINT8"]
    for name in ("conv1", "pool1", "conv2", "pool2", "fc1", "conv2_cols", "fc1_in", "fc1_weights"):
        assert m.get_tensor_datatype(name) == DataType["BINARY"], name
    assert m.get_tensor_datatype("conv1_weights") == DataType["BIPOLAR"]
    assert m.get_tensor_datatype("fc2").is_integer()


def test_qonnx_cleanup_keeps_it_exact():
    """qonnx's cleanup (what FINN's tidy-up does: shapes, constant folding, readable names,
    datatypes) and layout inference leave a graph equal to golden at its output."""
    bundle = model_to_bundle(get_model("small", 1))
    m = cleanup_model(ModelWrapper(bundle_to_qonnx(bundle))).transform(InferDataLayouts())
    assert mismatches(m, bundle, make_frames(4, 19, 17, 1), boundaries=False) == []


def test_refusals(tmp_path, capsys):
    ckpt, out = tmp_path / "m.pt", tmp_path / "enc.onnx"
    assert main(["init", "--preset", "tiny", "-o", str(ckpt)]) == 0
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(out)]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already exists" in err and "--force" in err
    assert out.read_bytes() == before
    (tmp_path / "d").mkdir()
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(tmp_path / "d")]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(out), "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "enc.folding_config.json", "enc.onnx", "m.pt"]     # no temporary left
    assert main(["export", str(tmp_path / "none.pt"), "--format", "qonnx", "-o", str(tmp_path / "x.onnx")]) == 2
    assert not (tmp_path / "x.onnx").exists()


def test_folding_config_beside_the_export(tmp_path):
    """export writes the default plan's PE/SIMD as FINN's folding_config.json beside the graph:
    one MVAU entry per matrix layer and one window entry per convolution, numbered as FINN
    numbers its windows (convolutions' and pools' together, in layer order)."""
    ckpt, out = tmp_path / "m.pt", tmp_path / "enc.onnx"
    assert main(["init", "--preset", "tiny", "-o", str(ckpt)]) == 0
    assert main(["export", str(ckpt), "--format", "qonnx", "-o", str(out)]) == 0
    config = json.loads((tmp_path / "enc.folding_config.json").read_text())
    plan = plan_encoder(model_to_bundle(load_checkpoint(str(ckpt))[0])).plan
    for i, m in enumerate(plan.matrices):
        assert config[f"MVAU_hls_{i}"] == {"PE": m.fold.pe, "SIMD": m.fold.simd}
    windowed = [l for l in model_to_bundle(load_checkpoint(str(ckpt))[0]).layers if l.kind in (CONV, POOL)]
    assert sorted(k for k in config if k.startswith("ConvolutionInputGenerator_rtl_")) == \
        sorted(f"ConvolutionInputGenerator_rtl_{j}" for j, l in enumerate(windowed) if l.kind == CONV)
