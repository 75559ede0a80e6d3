"""The golden model against brute-force loops, and the bundle format."""
import zipfile

import numpy as np
import pytest

from golden import BundleError, FrameError, read_bundle, run_encoder, write_bundle
from golden.encoder import conv3x3_same, maxpool3x3s2
from pbdcae_gen.vision.export import model_to_bundle

from conftest import frames_for, get_model


def test_conv_matches_loops_with_padding():
    rng = np.random.default_rng(0)
    h, w, c, o = 5, 4, 3, 2
    x = rng.integers(-1, 2, size=(h, w, c))
    wt = rng.choice([-1, 1], size=(o, 9 * c))
    got = conv3x3_same(x, wt, pad_value=-1)
    for y in range(h):
        for xx in range(w):
            for oc in range(o):
                s = 0
                for ky in range(3):
                    for kx in range(3):
                        for ci in range(c):
                            yy, xc = y + ky - 1, xx + kx - 1
                            v = x[yy, xc, ci] if 0 <= yy < h and 0 <= xc < w else -1
                            s += v * wt[oc, (ky * 3 + kx) * c + ci]
                assert got[y, xx, oc] == s


def test_maxpool_matches_loops():
    rng = np.random.default_rng(1)
    bits = rng.integers(0, 2, size=(8, 7, 3)).astype(np.uint8)
    got = maxpool3x3s2(bits)
    assert got.shape == (3, 3, 3)
    for i in range(3):
        for j in range(3):
            assert np.array_equal(got[i, j], bits[2 * i:2 * i + 3, 2 * j:2 * j + 3].max(axis=(0, 1)))


def test_bundle_roundtrip(tmp_path):
    b = model_to_bundle(get_model("small"))
    p = tmp_path / "b.pbb"
    write_bundle(b, str(p))
    r = read_bundle(str(p))
    for x, y in zip(b.layers, r.layers):
        assert x.name == y.name and x.kind == y.kind
        if x.weights is not None:
            assert np.array_equal(x.weights, y.weights)
        if x.thresholds is not None:
            assert np.array_equal(x.thresholds, y.thresholds)
    f = frames_for("small", 1)[-1]
    assert all(np.array_equal(u, v) for u, v in zip(run_encoder(b, f).values(), run_encoder(r, f).values()))


def test_bad_bundles(tmp_path):
    p = tmp_path / "x.pbb"
    p.write_bytes(b"not a zip")
    with pytest.raises(BundleError, match="not a pbdcae bundle"):
        read_bundle(str(p))
    b = model_to_bundle(get_model("tiny"))
    write_bundle(b, str(p))
    q = tmp_path / "y.pbb"
    with zipfile.ZipFile(p) as zin, zipfile.ZipFile(q, "w") as zout:
        for item in zin.namelist():
            if item != "conv2.thresholds.npy":
                zout.writestr(item, zin.read(item))
    with pytest.raises(BundleError, match="conv2.thresholds.npy"):
        read_bundle(str(q))


def test_frame_checks():
    b = model_to_bundle(get_model("tiny"))
    with pytest.raises(FrameError, match="shape"):
        run_encoder(b, np.zeros((22, 21, 3), np.uint8))
    with pytest.raises(FrameError, match="dtype"):
        run_encoder(b, np.zeros((23, 21, 3), np.float32))


def test_malformed_manifest(tmp_path):
    import json
    b = model_to_bundle(get_model("tiny"))
    p = tmp_path / "b.pbb"
    write_bundle(b, str(p))
    with zipfile.ZipFile(p) as zin:
        man = json.loads(zin.read("manifest.json"))
        members = {n: zin.read(n) for n in zin.namelist()}
    del man["layers"][0]["fan_in"]
    members["manifest.json"] = json.dumps(man).encode()
    q = tmp_path / "c.pbb"
    with zipfile.ZipFile(q, "w") as zout:
        for n, data in members.items():
            zout.writestr(n, data)
    with pytest.raises(BundleError, match="fan_in"):
        read_bundle(str(q))
