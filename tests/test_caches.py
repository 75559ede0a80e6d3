"""Every cache is keyed by the content of all it depends on: the C-sim's generated project by the
bundle and the generator's own sources and templates, the LSTM's feature cache by the encoder,
the data file's bytes (not its name or time) and the code that computes features."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from conftest import get_model
from pbdcae_gen.common import native
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.motion import features as feature_mod
from pbdcae_gen.runtime import encoders
from pbdcae_gen.vision.export import model_to_bundle


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PBDCAE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_source_digest_sees_every_source_file(tmp_path):
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "a.h.j2").write_text("x")
    (tmp_path / "t" / "notes.txt").write_text("y")
    first = native.source_digest.__wrapped__(tmp_path / "t")
    (tmp_path / "t" / "notes.txt").write_text("changed")        # not a source: the same key
    assert native.source_digest.__wrapped__(tmp_path / "t") == first
    (tmp_path / "t" / "a.h.j2").write_text("z")
    assert native.source_digest.__wrapped__(tmp_path / "t") != first
    (tmp_path / "t" / "a.h.j2").write_text("x")
    (tmp_path / "t" / "b.tcl").write_text("")                   # a new template: another key
    assert native.source_digest.__wrapped__(tmp_path / "t") != first


def test_a_changed_generator_makes_a_new_cached_project(cache, monkeypatch):
    bundle = model_to_bundle(get_model("tiny"))
    first = encoders.cached_project(bundle)
    assert os.path.isfile(os.path.join(first, "project.json"))
    assert encoders.cached_project(bundle) == first              # unchanged: the same entry
    monkeypatch.setattr(encoders, "generator_digest", lambda: "another generator or template")
    second = encoders.cached_project(bundle)
    assert second != first and os.path.isfile(os.path.join(second, "project.json"))
    # the real digest covers the generator package and the templates and testbench it renders
    monkeypatch.undo()
    assert encoders.generator_digest() == native.source_digest(
        encoders.Path(encoders.hls_project.__file__).parent, native.hw_dir() / "hls_templates",
        native.hw_dir() / "tb")


def test_the_feature_cache_follows_the_data_s_content(cache, tmp_path, monkeypatch):
    data = tmp_path / "demos.h5"
    synthesize(str(data), 2, seed=1, height=23, width=21, length=20, progress=False)
    key = feature_mod.feature_cache_key("enc", str(data))
    st = os.stat(data)
    other = tmp_path / "other.h5"
    synthesize(str(other), 2, seed=2, height=23, width=21, length=20, progress=False)
    shutil.copyfile(other, data)                                  # other bytes, the same name, size and time
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert feature_mod.feature_cache_key("enc", str(data)) != key
    copy = tmp_path / "copy.h5"
    shutil.copyfile(data, copy)                                   # the same bytes elsewhere: the same entry
    assert feature_mod.feature_cache_key("enc", str(copy)) == feature_mod.feature_cache_key("enc", str(data))
    assert feature_mod.feature_cache_key("enc2", str(data)) != feature_mod.feature_cache_key("enc", str(data))
    before = feature_mod.feature_cache_key("enc", str(data))
    monkeypatch.setattr(feature_mod, "source_digest", lambda *roots: "other feature code")
    assert feature_mod.feature_cache_key("enc", str(data)) != before


def test_cached_features_are_recomputed_for_new_data(cache, tmp_path):
    """End to end: features of a file, then of other frames written under the same name and time."""
    bundle = model_to_bundle(get_model("tiny"))
    h, w = bundle.input_shape[:2]
    data = tmp_path / "demos.h5"
    synthesize(str(data), 1, seed=1, height=h, width=w, length=20, progress=False)
    st = os.stat(data)
    first = feature_mod.extract_bundle(bundle, str(data), progress=False)
    other = tmp_path / "o.h5"
    synthesize(str(other), 1, seed=7, height=h, width=w, length=20, progress=False)
    shutil.copyfile(other, data)
    os.utime(data, ns=(st.st_atime_ns, st.st_mtime_ns))
    second = feature_mod.extract_bundle(bundle, str(data), progress=False)
    assert len(os.listdir(cache / "features")) == 2
    assert not all(np.array_equal(first[k], second[k]) for k in first)
