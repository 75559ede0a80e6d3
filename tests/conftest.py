"""Shared fixtures: random models, bundles and generated/compiled projects, cached per test run."""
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


# The files that take longest, first: `make test` hands whole files to its two workers in
# collection order (--dist loadfile), so a heavy file collected last ran alone for ~5 minutes at
# the end of a 17-minute run.  Longest first lets the workers finish together.  Order measured on
# the 2-core EPYC (2026-12-17); a new heavy file only costs balance until it is listed.
HEAVY_FIRST = ("test_fuzz.py", "test_csim.py", "test_vision_policy.py", "test_planner.py", "test_dataflow.py",
               "test_planner_cli.py", "test_weight_storage.py", "test_cpu_encoder.py", "test_cli.py",
               "test_deploy.py", "test_lstm.py", "test_training.py", "test_board_runtime.py", "test_dagger.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(HEAVY_FIRST)))     # stable: file order kept within
