"""Shared fixtures: random models, bundles and generated/compiled projects, cached per session."""
from __future__ import annotations

import os

# One math thread per test process, set before numpy and torch start their pools: `make test` runs
# as many pytest workers as cores, and a torch pool per worker on top of that oversubscribes them;
# the small per-step LSTM ops then wait on each other's threads (a 3-epoch LSTM test: 121 s with
# torch's default 2 threads beside another busy process, 14 s with 1).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from pbdcae_gen.vision.config import ModelConfig, preset  # noqa: E402
from pbdcae_gen.vision.export import model_to_bundle  # noqa: E402
from pbdcae_gen.hls.project import write_project  # noqa: E402
from pbdcae_gen.hls.plan import make_plan  # noqa: E402
from pbdcae_gen.vision.random_model import random_model  # noqa: E402
from pbdcae_gen.hls.vectors import test_frames as make_test_frames  # noqa: E402

torch.set_num_threads(1)       # torch may have been imported (by a plugin) before the variable was set

_models: dict = {}
_projects: dict = {}


def config_of(name: str | ModelConfig) -> ModelConfig:
    return name if isinstance(name, ModelConfig) else preset(name)


def get_model(cfg, seed=0, **init):
    key = (config_of(cfg), seed, tuple(sorted(init.items())))
    if key not in _models:
        _models[key] = random_model(config_of(cfg), seed, **init)
    return _models[key]


@pytest.fixture(scope="session")
def project_factory(tmp_path_factory):
    """project_factory(cfg, seed=0, folding=None, **init) -> (project path, bundle)."""
    def make(cfg, seed=0, folding=None, vectors=4, **init):
        key = (config_of(cfg), seed, tuple(sorted((folding or {}).items())), vectors, tuple(sorted(init.items())))
        if key not in _projects:
            bundle = model_to_bundle(get_model(cfg, seed, **init))
            plan = make_plan(bundle, folding)
            c = config_of(cfg)
            out = tmp_path_factory.mktemp("hls") / "proj"
            frames = make_test_frames(vectors, c.height, c.width, seed)
            write_project(plan, str(out), "test", frames=frames)
            _projects[key] = (out, bundle)
        return _projects[key]
    return make


def frames_for(cfg, n_random: int, seed: int = 5) -> np.ndarray:
    c = config_of(cfg)
    return make_test_frames(3 + n_random, c.height, c.width, seed)
