"""The encoder weight bundle: reading and writing (numpy only).

A bundle is a zip archive holding ``manifest.json`` and one ``.npy`` file per
array (see docs/format.md).  It holds exactly what the hardware needs: binary
weights (already sign-flipped for channels whose batch-norm scale is negative),
one integer threshold per channel, and the float affine that the host applies
to the final integers.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
import zipfile
from dataclasses import dataclass, field

import numpy as np

FORMAT_NAME = "pbdcae-encoder-bundle"
FORMAT_VERSION = 1

#: layer kinds of an encoder bundle
CONV = "conv3x3"
POOL = "maxpool3x3s2"
DENSE = "dense"


class BundleError(ValueError):
    """A bundle file that cannot be read; the message names the file and field."""


@dataclass
class Layer:
    """One encoder layer.

    conv3x3: 3x3 'same' convolution, stride 1, on an (height, width, in_channels)
        map.  input 'uint8' (camera pixels, padded with pixel value 0) or
        'binary' (+-1 values, padded with -1).  weights: (out_channels, 9*in_channels)
        of +-1 in fan-in order (ky, kx, in_channel).  Output bit = (acc >= threshold).
    maxpool3x3s2: 3x3 max-pool, stride 2, no padding, on bits (a max of +-1 is an OR).
    dense: fully connected on the flattened (row, col, channel) order of its input.
        output 'binary' (bit = acc >= threshold) or 'integer' (acc itself).
    """

    name: str
    kind: str
    in_shape: tuple          # (H, W, C) for conv/pool, (N,) for dense
    out_shape: tuple
    input: str = "binary"    # 'uint8' or 'binary'
    output: str = "binary"   # 'binary' or 'integer'
    weights: np.ndarray | None = None      # int8 +-1, (out, fan_in)
    thresholds: np.ndarray | None = None   # int64, (out,)

    @property
    def fan_in(self) -> int:
        return 0 if self.weights is None else int(self.weights.shape[1])


@dataclass
class Bundle:
    input_shape: tuple                  # (H, W, 3) uint8 RGB
    layers: list[Layer]
    affine_scale: np.ndarray            # float32 (features,)
    affine_shift: np.ndarray            # float32 (features,)
    source: dict = field(default_factory=dict)

    def layer(self, name: str) -> Layer:
        for lay in self.layers:
            if lay.name == name:
                return lay
        raise KeyError(name)

    @property
    def feature_size(self) -> int:
        return int(self.layers[-1].out_shape[0])

    def digest(self) -> str:
        """What the encoder computes, in 20 hex digits: shapes, binary weights, thresholds and the host
        affine (not `source`, which only says where it came from).  Two bundles with one digest give
        the same features for every frame; caches and policies keyed on an encoder use it."""
        h = hashlib.sha256(repr(tuple(self.input_shape)).encode())
        for lay in self.layers:
            h.update(repr((lay.name, lay.kind, tuple(lay.in_shape), tuple(lay.out_shape), lay.input,
                           lay.output)).encode())
            for a in (lay.weights, lay.thresholds):
                h.update(b"-" if a is None else np.ascontiguousarray(a).tobytes())
        for a in (self.affine_scale, self.affine_shift):
            h.update(np.ascontiguousarray(a, np.float32).tobytes())
        return h.hexdigest()[:20]


# --------------------------------------------------------------------------- packing
def pack_rows(signs: np.ndarray) -> np.ndarray:
    """+-1 matrix (rows, n) -> uint8 (rows, ceil(n/8)); bit j of byte k is element 8k+j, 1 = +1."""
    return np.packbits(np.asarray(signs) > 0, axis=1, bitorder="little")


def unpack_rows(packed: np.ndarray, n: int) -> np.ndarray:
    """Inverse of pack_rows: int8 +-1 matrix (rows, n)."""
    bits = np.unpackbits(packed, axis=1, count=n, bitorder="little")
    return bits.astype(np.int8) * 2 - 1


# --------------------------------------------------------------------------- writing
def write_bundle(bundle: Bundle, path: str) -> None:
    """Write atomically: a temp file in the same folder, then rename."""
    arrays: dict[str, np.ndarray] = {}
    layers = []
    for lay in bundle.layers:
        entry = {"name": lay.name, "kind": lay.kind,
                 "in_shape": list(lay.in_shape), "out_shape": list(lay.out_shape)}
        if lay.kind in (CONV, DENSE):
            entry.update(input=lay.input, output=lay.output, fan_in=lay.fan_in,
                         weights=f"{lay.name}.weights.npy")
            arrays[entry["weights"]] = pack_rows(lay.weights)
            if lay.output == "binary":
                entry["thresholds"] = f"{lay.name}.thresholds.npy"
                arrays[entry["thresholds"]] = lay.thresholds.astype("<i4")
        layers.append(entry)
    arrays["host_affine.scale.npy"] = bundle.affine_scale.astype("<f4")
    arrays["host_affine.shift.npy"] = bundle.affine_shift.astype("<f4")
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "input": {"height": bundle.input_shape[0], "width": bundle.input_shape[1],
                  "channels": 3, "dtype": "uint8", "channel_order": "RGB"},
        "layers": layers,
        "host_affine": {"scale": "host_affine.scale.npy", "shift": "host_affine.shift.npy"},
        "source": bundle.source,
    }
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bundle-", dir=folder)

    def member(name: str) -> zipfile.ZipInfo:
        # a fixed timestamp and mode: the same bundle gives the same bytes (bundle_sha256 means something)
        info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16
        return info
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(member("manifest.json"), json.dumps(manifest, indent=1, sort_keys=True))
            for name in sorted(arrays):
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
                zf.writestr(member(name), buf.getvalue())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- reading
def _need(cond: bool, path: str, what: str) -> None:
    if not cond:
        raise BundleError(f"{path}: {what}")


def _read_array(zf: zipfile.ZipFile, path: str, member: str, dtype, shape) -> np.ndarray:
    _need(member in zf.namelist(), path, f"missing array '{member}'")
    try:
        arr = np.lib.format.read_array(io.BytesIO(zf.read(member)), allow_pickle=False)
    except Exception as exc:  # malformed npy member
        raise BundleError(f"{path}: array '{member}' is not a valid .npy ({exc})") from None
    _need(arr.dtype == np.dtype(dtype), path, f"'{member}' has dtype {arr.dtype}, expected {np.dtype(dtype)}")
    _need(tuple(arr.shape) == tuple(shape), path,
          f"'{member}' has shape {tuple(arr.shape)}, expected {tuple(shape)}")
    return arr


def read_bundle(path: str) -> Bundle:
    """Read and check a bundle; every inconsistency is a BundleError naming the field."""
    try:
        return _read_bundle(path)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        if isinstance(exc, BundleError):
            raise
        raise BundleError(f"{path}: manifest.json is malformed (missing or invalid field {exc})") from None


def _read_bundle(path: str) -> Bundle:
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise BundleError(f"{path}: not a pbdcae bundle (expected a zip archive: {exc})") from None
    with zf:
        _need("manifest.json" in zf.namelist(), path, "no manifest.json (not a pbdcae bundle)")
        try:
            man = json.loads(zf.read("manifest.json"))
        except ValueError as exc:
            raise BundleError(f"{path}: manifest.json is not JSON ({exc})") from None
        _need(isinstance(man, dict), path, "manifest.json is not a JSON object")
        _need(man.get("format") == FORMAT_NAME, path, f"format is {man.get('format')!r}, expected {FORMAT_NAME!r}")
        _need(man.get("version") == FORMAT_VERSION, path,
              f"version {man.get('version')!r} is not supported (this reader knows {FORMAT_VERSION})")
        inp = man["input"]
        input_shape = (int(inp["height"]), int(inp["width"]), int(inp["channels"]))
        _need(input_shape[2] == 3 and inp.get("dtype") == "uint8", path, "input must be uint8 with 3 channels")
        _need(all(0 < v <= 4096 for v in input_shape[:2]), path, f"input {input_shape[:2]}: expected 1..4096 pixels a side")
        _need(isinstance(man["layers"], list) and all(isinstance(e, dict) for e in man["layers"]), path,
              "'layers' must be a list of objects")
        layers = []
        shape = input_shape
        for i, e in enumerate(man["layers"]):
            where = f"layers[{i}] ({e.get('name')})"
            name = e.get("name")
            # names become C++ identifiers in a generated project: letters, digits, underscore
            _need(isinstance(name, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,63}", name) is not None, path,
                  f"{where}: name must be an identifier of at most 64 characters")
            _need(name not in {lay.name for lay in layers}, path, f"{where}: name {name!r} is used twice")
            kind = e.get("kind")
            _need(kind in (CONV, POOL, DENSE), path, f"{where}: unsupported kind {kind!r}")
            in_shape, out_shape = tuple(e["in_shape"]), tuple(e["out_shape"])
            # a dense layer reads its input flattened in (row, col, channel) order
            expect = (int(np.prod(shape)),) if kind == DENSE else shape
            _need(in_shape == expect, path, f"{where}: in_shape {in_shape} does not follow the previous output {shape}")
            lay = Layer(e["name"], kind, in_shape, out_shape)
            if kind == POOL:
                h, w, c = in_shape
                _need(out_shape == ((h - 3) // 2 + 1, (w - 3) // 2 + 1, c), path, f"{where}: out_shape {out_shape} is not a 3x3/2 pool of {in_shape}")
            else:
                lay.input, lay.output = e["input"], e["output"]
                _need(lay.input in ("uint8", "binary"), path, f"{where}: input {lay.input!r}")
                _need(lay.output in ("binary", "integer"), path, f"{where}: output {lay.output!r}")
                if kind == CONV:
                    _need(len(in_shape) == 3 and out_shape[:2] == in_shape[:2], path, f"{where}: a 3x3 'same' conv keeps height and width")
                    fan_in, n_out = 9 * in_shape[2], out_shape[2]
                else:
                    fan_in, n_out = int(np.prod(in_shape)), out_shape[0]
                _need(e["fan_in"] == fan_in, path, f"{where}: fan_in {e['fan_in']}, expected {fan_in}")
                packed = _read_array(zf, path, e["weights"], np.uint8, (n_out, (fan_in + 7) // 8))
                lay.weights = unpack_rows(packed, fan_in)
                if lay.output == "binary":
                    lay.thresholds = _read_array(zf, path, e["thresholds"], "<i4", (n_out,)).astype(np.int64)
            shape = out_shape
            layers.append(lay)
        _need(layers and layers[-1].kind == DENSE and layers[-1].output == "integer", path,
              "the last layer must be a dense layer with integer output")
        n_feat = layers[-1].out_shape[0]
        aff = man["host_affine"]
        scale = _read_array(zf, path, aff["scale"], "<f4", (n_feat,))
        shift = _read_array(zf, path, aff["shift"], "<f4", (n_feat,))
        _need(bool(np.all(np.isfinite(scale)) and np.all(np.isfinite(shift))), path, "host_affine has NaN/inf values")
        return Bundle(input_shape, layers, scale, shift, man.get("source", {}))
