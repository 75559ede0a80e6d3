"""The binary encoder as a QONNX graph that FINN builds as is (`pbdcae-gen export RUN --format qonnx`).

The graph is in the form FINN's own flow reaches after streamlining a Brevitas export, so FINN's
build steps (step_qonnx_to_finn ... step_create_dataflow_partition) take it with no edit, and
every op in it computes exactly what golden/encoder.py computes:

* input ``frame``: float32 (1, H, W, 3), pixel values 0..255, NHWC (the order pixels stream in),
  annotated UINT8 and layout NHWC;
* per convolution: ``Im2Col`` (3x3, stride 1, one pixel of padding with value 0; its columns
  are in golden's fan-in order (ky, kx, c)), then
  - conv1 (pixels): ``MatMul`` with the +-1 weights as a BIPOLAR-annotated initializer, then a
    ``MultiThreshold`` on the accumulator (golden's threshold T as it is);
  - binary convolutions: the maps are 0/1 bits (BINARY), the weights 0/1 bits, and
    ``XnorPopcountMatMul`` gives the popcount p of XNOR; golden's +-1 accumulator is a = 2p - N,
    so a >= T is p >= ceil((T + N) / 2), the threshold written (the pbdcae HLS kernels' own,
    hls/plan.py).  The padding value 0 is bit 0, which stands for -1: the binary border golden
    pads with, and FINN's own FMPadding of the bit stream (it accepts only pad value 0);
* every ``MultiThreshold`` outputs 0/1 (out_dtype BINARY, the form FINN's MVAU absorbs);
* pools: ``MaxPoolNHWC`` 3x3 stride 2, no padding (on bits the OR, golden's pool);
* before the first dense layer a ``Reshape`` to (1, N): NHWC flattens in golden's (row, column,
  channel) order, so FC1's weights are golden's unpermuted;
* dense layers like the binary convolutions; the last one's popcount goes through ``Mul`` 2 and
  ``Add`` -N to golden's integers a, the graph output named after that layer (what the FPGA
  sends to the host).

The host affine (features = scale * a + shift, run on the ARM) is no node of the graph: it is
in the model's metadata (`HOST_AFFINE_KEY`, read back by `host_features`).  Every layer
boundary is a tensor named after the bundle's layer (``conv1``, ``pool1``, ..., ``fc2``), bits
0/1 where golden has bits, so qonnx's executor can be compared with golden at each one.  Every
accumulator is an integer below 2**24, so float32 holds it exactly (checked here).
"""
from __future__ import annotations

import json
import os

import numpy as np
import onnx
import qonnx.core.data_layout as DataLayout
from onnx import TensorProto, helper, numpy_helper
from qonnx.core.datatype import DataType
from qonnx.core.modelwrapper import ModelWrapper
from qonnx.transformation.infer_shapes import InferShapes
from qonnx.util.basic import qonnx_make_model

from golden.bundle import CONV, DENSE, POOL, Bundle
from ..common.atomic import atomic_path
from ..common.errors import PbdcaeError
from ..hls.plan import popcount_threshold

QONNX_DOMAIN = "qonnx.custom_op.general"
OPSET = 13                      # MatMul, Reshape with a shape input, as FINN's tools read them
FLOAT32_EXACT = 2 ** 24         # integers below this are exact in float32
INPUT_NAME = "frame"
HOST_AFFINE_KEY = "pbdcae_host_affine"   # metadata: the host tail, JSON {"scale": [...], "shift": [...]}


def _int_type(bound: int) -> DataType:
    """The narrowest signed qonnx integer type holding [-bound, bound]."""
    bits = int(bound).bit_length() + 1
    return DataType[f"INT{bits}"]


def _uint_type(bound: int) -> DataType:
    """The narrowest unsigned qonnx integer type holding [0, bound]."""
    return DataType[f"UINT{max(1, int(bound).bit_length())}"]


class _Graph:
    def __init__(self):
        self.nodes, self.inits, self.dtypes, self.shapes = [], [], {}, {}

    def init(self, name: str, value: np.ndarray, dtype: str | None = None) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(value), name))
        if dtype is not None:
            self.dtypes[name] = DataType[dtype]
        return name

    def node(self, op: str, inputs, output: str, domain: str = "", shape=None, **attrs) -> str:
        """One node; `shape` is its output's (qonnx's shape inference of custom ops needs their
        inputs' shapes), the input's when not given (elementwise ops)."""
        self.shapes[output] = tuple(shape) if shape is not None else self.shapes[inputs[0]]
        self.nodes.append(helper.make_node(op, list(inputs), [output], name=f"{op}_{output}", domain=domain, **attrs))
        return output

    def threshold(self, acc: str, thresholds: np.ndarray, out: str, rank: int) -> str:
        """bit = acc >= T, one threshold per channel; 2-D tensors keep qonnx's default layout."""
        t = self.init(f"{out}_thresholds", np.asarray(thresholds, np.float32).reshape(-1, 1))
        layout = {"data_layout": "NHWC"} if rank == 4 else {}
        self.node("MultiThreshold", [acc, t], out, domain=QONNX_DOMAIN, out_dtype="BINARY", **layout)
        self.dtypes[out] = DataType["BINARY"]
        return out

    def im2col(self, x: str, name: str, in_shape: tuple) -> str:
        h, w, c = in_shape
        cols = self.node("Im2Col", [x], f"{name}_cols", domain=QONNX_DOMAIN, shape=(1, h, w, 9 * c),
                         stride=[1, 1], kernel_size=[3, 3],
                         input_shape=str((1, h, w, c)), pad_amount=[1, 1, 1, 1], pad_value=0, dilations=[1, 1])
        self.dtypes[cols] = self.dtypes[x]
        return cols

    def weighted_sum(self, layer, x: str, rank: int) -> str:
        """The layer's MatMul (pixels) or XNOR-popcount (bits) and its thresholds or integer output."""
        n, fan_in = layer.name, layer.fan_in
        out_shape = (*self.shapes[x][:-1], layer.weights.shape[0])
        if layer.input == "uint8":
            wq = self.init(f"{n}_weights", layer.weights.T.astype(np.float32), "BIPOLAR")
            acc = self.node("MatMul", [x, wq], f"{n}_acc", shape=out_shape)
            self.dtypes[acc] = _int_type(255 * fan_in)
            thresholds = layer.thresholds
        else:
            wq = self.init(f"{n}_weights", ((layer.weights.T + 1) // 2).astype(np.float32), "BINARY")
            acc = self.node("XnorPopcountMatMul", [x, wq], f"{n}_popcount", domain=QONNX_DOMAIN, shape=out_shape)
            self.dtypes[acc] = _uint_type(fan_in)
            thresholds = None if layer.thresholds is None else popcount_threshold(layer.thresholds, fan_in)
        if layer.output == "integer":
            if layer.input == "uint8":
                raise PbdcaeError(f"layer {n}: an integer output after pixel input has no QONNX form")
            # integer-annotated constants, so that datatype inference keeps the result an integer
            two = self.init(f"{n}_two", np.array(2.0, np.float32), "UINT2")
            minus_n = self.init(f"{n}_minus_fan_in", np.array(-float(fan_in), np.float32), _int_type(fan_in).name)
            doubled = self.node("Mul", [acc, two], f"{n}_doubled")
            self.dtypes[doubled] = _uint_type(2 * fan_in)
            out = self.node("Add", [doubled, minus_n], n)     # a = 2p - N, golden's integers
            self.dtypes[out] = _int_type(fan_in)
            return out
        return self.threshold(acc, thresholds, n, rank)


def _check_exact(layer) -> None:
    acc_max = (255 if layer.input == "uint8" else 1) * layer.fan_in
    if acc_max >= FLOAT32_EXACT:
        raise PbdcaeError(f"layer {layer.name}: accumulators up to {acc_max} are not exact in float32 "
                          f"(the QONNX graph computes in float32; at most {FLOAT32_EXACT - 1})")


def _layers_to_graph(bundle: Bundle, g: _Graph) -> tuple[str, tuple]:
    """Adds every layer's nodes; returns the last tensor and its shape."""
    x = INPUT_NAME
    for layer in bundle.layers:
        n = layer.name
        if layer.kind == POOL:
            x = g.node("MaxPoolNHWC", [x], n, domain=QONNX_DOMAIN, shape=(1, *layer.out_shape),
                       kernel_shape=[3, 3], strides=[2, 2], pads=[0, 0, 0, 0])
            g.dtypes[x] = DataType["BINARY"]
        elif layer.kind == CONV:
            _check_exact(layer)
            x = g.weighted_sum(layer, g.im2col(x, n, layer.in_shape), 4)
        elif layer.kind == DENSE:
            _check_exact(layer)
            if len(g.shapes[x]) == 4:       # NHWC flattens in golden's (row, column, channel) order
                dims = g.init(f"{n}_in_shape", np.array([1, layer.fan_in], np.int64))
                flat = g.node("Reshape", [x, dims], f"{n}_in", shape=(1, layer.fan_in))
                g.dtypes[flat] = g.dtypes[x]
                x = flat
            x = g.weighted_sum(layer, x, 2)
        else:
            raise PbdcaeError(f"layer {n}: kind {layer.kind!r} has no QONNX form")
    if bundle.layers[-1].output != "integer":
        raise PbdcaeError(f"layer {bundle.layers[-1].name}: the last layer must give integers (the host affine's input)")
    return x, g.shapes[x]


def bundle_to_qonnx(bundle: Bundle) -> onnx.ModelProto:
    """The encoder of `bundle` as a QONNX model in FINN's streamlined form (see the module docstring)."""
    g = _Graph()
    g.dtypes[INPUT_NAME] = DataType["UINT8"]
    g.shapes[INPUT_NAME] = (1, *bundle.input_shape)
    out, out_shape = _layers_to_graph(bundle, g)
    graph = helper.make_graph(
        g.nodes, "pbdcae_encoder",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [1, *bundle.input_shape])],
        [helper.make_tensor_value_info(out, TensorProto.FLOAT, list(out_shape))],
        initializer=g.inits,
        value_info=[helper.make_tensor_value_info(t, TensorProto.FLOAT, list(sh)) for t, sh in g.shapes.items()
                    if t not in (INPUT_NAME, out)])
    model = qonnx_make_model(graph, producer_name="pbdcae-gen",
                             opset_imports=[helper.make_opsetid("", OPSET), helper.make_opsetid(QONNX_DOMAIN, 1)])
    wrapper = ModelWrapper(model).transform(InferShapes())
    for name, dt in g.dtypes.items():
        wrapper.set_tensor_datatype(name, dt)
    wrapper.set_tensor_layout(INPUT_NAME, DataLayout.NHWC)
    wrapper.set_metadata_prop(HOST_AFFINE_KEY, json.dumps({
        "formula": f"features = scale * {out} + shift (float32, on the host)",
        "scale": [float(v) for v in np.asarray(bundle.affine_scale, np.float32)],
        "shift": [float(v) for v in np.asarray(bundle.affine_shift, np.float32)]}))
    wrapper.model.doc_string = ("pbdcae encoder in FINN's streamlined form: golden-exact at every layer boundary "
                                "(tensors named after the bundle's layers); the host affine is in the metadata "
                                f"({HOST_AFFINE_KEY}; docs/qonnx.md)")
    return wrapper.model


def host_features(model: ModelWrapper, integers: np.ndarray) -> np.ndarray:
    """The host tail from the model's metadata: float32 features from the graph's output integers."""
    raw = model.get_metadata_prop(HOST_AFFINE_KEY)
    if raw is None:
        raise PbdcaeError(f"the model has no {HOST_AFFINE_KEY} metadata (not a pbdcae-gen export)")
    tail = json.loads(raw)
    scale, shift = np.asarray(tail["scale"], np.float32), np.asarray(tail["shift"], np.float32)
    return (scale * np.asarray(integers).astype(np.float32) + shift).astype(np.float32)


def finn_folding(bundle: Bundle, plan) -> dict:
    """The planner's PE x SIMD per layer as a FINN folding_config.json (step_apply_folding_config).

    Keys are the node names FINN gives this graph after step_specialize_layers: matrix layers
    in order as MVAU_hls_<i> (FINN's RTL MVAU takes neither XNOR nor bipolar weights), each
    convolution's window as ConvolutionInputGenerator_rtl_<j>, where j counts the windows of
    convolutions and pools together in layer order (FINN's InferPool gives every pool a window
    of its own, left at FINN's defaults here).  A window streams SIMD channels of one tap a
    cycle, or with parallel_window the whole 3x3 window: an MVAU taking more than one tap's
    channels a cycle gets the latter (FINN's SWG has no form in between)."""
    config: dict = {"Defaults": {}}
    windows = {l.name: j for j, l in enumerate(l for l in bundle.layers if l.kind in (CONV, POOL))}
    for i, m in enumerate(plan.matrices):
        config[f"MVAU_hls_{i}"] = {"PE": m.fold.pe, "SIMD": m.fold.simd}
        if m.layer.kind == CONV:
            cin = m.layer.in_shape[2]
            window = {"SIMD": min(m.fold.simd, cin)}
            if m.fold.simd > cin:
                window["parallel_window"] = 1
            config[f"ConvolutionInputGenerator_rtl_{windows[m.layer.name]}"] = window
    return config


def frame_to_input(frame: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3) RGB -> the graph's float32 (1, H, W, 3)."""
    return np.ascontiguousarray(frame[None].astype(np.float32))


def boundary_to_golden(value: np.ndarray, layer) -> np.ndarray:
    """A layer-boundary tensor of the graph in golden's form: (H, W, C) or (N,) bits 0/1, int64
    for the integer layer (the graph is NHWC with 0/1 bits already: only the batch axis goes)."""
    v = np.asarray(value)[0]
    return v.astype(np.int64 if layer.output == "integer" else np.uint8)


def folding_path(path: str) -> str:
    """Where the FINN folding config of the export at `path` goes: beside it, same stem."""
    return os.path.splitext(path)[0] + ".folding_config.json"


def write_qonnx(bundle: Bundle, path: str, force: bool, folding: dict | None = None) -> str:
    """Writes the graph to `path` (beside it first, then renamed; --force to replace), and with
    `folding` (finn_folding of a plan) FINN's folding_config.json beside it (folding_path)."""
    if os.path.isdir(path):
        raise PbdcaeError(f"{path}: is a folder (expected an .onnx file name)")
    outputs = [path] + ([folding_path(path)] if folding is not None else [])
    for out in outputs:
        if os.path.lexists(out) and not force:
            raise PbdcaeError(f"{out}: already exists (use `force` to replace it)")
    model = bundle_to_qonnx(bundle)
    onnx.checker.check_model(model)
    with atomic_path(path, prefix=".qonnx-", suffix=".onnx.part", replace=force) as tmp:
        onnx.save(model, tmp)
    if folding is not None:
        with atomic_path(outputs[1], prefix=".folding-", suffix=".json.part", replace=force) as tmp:
            with open(tmp, "w") as f:
                json.dump(folding, f, indent=2)
    return path
