"""The worlds behind one interface (worlds/): the MuJoCo cloth world's grasp, fold and success
test at CI scale, its determinism, the Gymnasium environments, and `--world` end to end."""
from __future__ import annotations

import json

import gymnasium as gym
import h5py
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pbdcae_gen.worlds.gym  # noqa: F401 -- registers the environments
from pbdcae_gen.cli import main
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.synth.kinematics import inverse
from pbdcae_gen.synth.scene import HOME_TIP, home_joints
from pbdcae_gen.worlds import make_world
from pbdcae_gen.worlds.mujoco import success as S
from pbdcae_gen.worlds.mujoco.operator import mujoco_episode
from pbdcae_gen.worlds.mujoco.world import ClothWorld

SIZE = 48


def _move(world, tip, grip, steps=12, yaw=90.0):
    """Straight-line fingertip moves of the right hand (the left stays home)."""
    start = world.tip()
    left = inverse("l", HOME_TIP["l"], 90.0)
    for s in np.linspace(0.0, 1.0, steps)[1:]:
        q = np.concatenate([inverse("r", start + (np.asarray(tip) - start) * s, yaw), left])
        world.step(q, grip)


def _corner(world):
    n = world.spec.grid
    rest = world.grid_rest
    i, j = S.grid_corners(n)[S.carried_corner(rest)]
    return i * n + j


def test_a_grasp_between_the_pads_lifts_the_corner_and_opening_drops_it():
    w = ClothWorld(SIZE, SIZE, seed=4)
    v = _corner(w)
    c = w.vertices()[v]
    _move(w, [c[0], c[1], 0.08], 0.0, 20)
    _move(w, [c[0], c[1], 0.006], 0.0, 10)
    w.step(w.command, 1.0)                                   # close at the corner
    assert w.held is not None
    _move(w, [c[0], c[1], 0.10], 1.0, 10)
    assert w.vertices()[v][2] > 0.07, "the held corner comes up with the hand"
    assert w.vertices()[:, 2].min() < 0.01, "the rest of the towel stays on the table"
    w.step(w.command, 0.0)                                   # open in the air
    assert w.held is None
    for _ in range(10):
        w.step(w.command, 0.0)
    assert w.vertices()[v][2] < 0.02, "released, the corner falls back (gravity, MuJoCo's)"
    w.close()


def test_closing_over_bare_table_holds_nothing():
    w = ClothWorld(SIZE, SIZE, seed=4)
    _move(w, [0.30, -0.35, 0.006], 0.0, 20)                  # beside the towel
    w.step(w.command, 1.0)
    assert w.held is None
    w.close()


def test_the_operator_folds_and_the_success_test_says_so():
    ep = mujoco_episode(SIZE, SIZE, seed=11, length=220)
    o = ep["outcome"]
    assert o["success"] and not o["held"], o
    assert o["corner_error_m"] <= S.CORNER_TOL * o["diagonal_m"] and o["mirror_error_m"] <= S.MIRROR_TOL * o["diagonal_m"]
    assert ep["frames"].shape[1:] == (SIZE, SIZE, 3) and ep["joints"].shape == (len(ep["frames"]), 12)
    assert ep["gripper"].max() == 1.0 and ep["gripper"][-1, 0] == 0.0


def _grid(n=6, size=0.24):
    u = np.linspace(0.0, size, n)
    g = np.zeros((n, n, 3))
    g[..., 0], g[..., 1] = np.meshgrid(u + 0.3, u - 0.1, indexing="ij")
    return g


def test_success_test_on_made_up_grids():
    rest = _grid()
    n = rest.shape[0]
    k = S.carried_corner(rest)
    assert not S.fold_outcome(rest, rest, held=False)["success"]          # flat: nothing folded
    a, c = rest[S.grid_corners(n)[k]][:2], rest[S.grid_corners(n)[(k + 2) % 4]][:2]
    u, mid = (c - a) / np.linalg.norm(c - a), (a + c) / 2
    folded = rest.copy()
    side = (rest[..., :2] - mid) @ u
    flap = side < 0
    folded[flap, :2] -= 2 * side[flap, None] * u                           # a perfect flat fold
    folded[flap, 2] = 0.004
    o = S.fold_outcome(folded, rest, held=False)
    assert o["success"] and o["corner_error_m"] < 0.005 and o["mirror_error_m"] < 0.005, o
    assert not S.fold_outcome(folded, rest, held=True)["success"]           # still in the hand
    half = rest.copy()                                                      # corner only half way
    half[flap, :2] -= side[flap, None] * u
    assert not S.fold_outcome(half, rest, held=False)["success"]


def test_same_seed_same_world_bit_for_bit():
    runs = []
    for _ in range(2):
        w = ClothWorld(SIZE, SIZE, seed=9)
        q = home_joints() + 3.0
        frames = [w.step(q, g) for g in (0.0, 1.0, 1.0, 0.0)]
        runs.append((np.stack(frames), w.vertices(), w.joints))
        w.close()
    for a, b in zip(*runs):
        assert np.array_equal(a, b)
    other = ClothWorld(SIZE, SIZE, seed=10)
    assert not np.array_equal(other.reset(), runs[0][0][0])


def test_both_worlds_share_the_interface():
    for name in ("fold-line", "mujoco"):
        w = make_world(name, SIZE, SIZE, seed=3)
        f = w.reset()
        assert f.shape == (SIZE, SIZE, 3) and f.dtype == np.uint8
        f = w.step(home_joints(), 0.0)
        assert f.shape == (SIZE, SIZE, 3) and np.asarray(w.joints).shape == (12,)
        assert "success" in w.outcome() and w.name == name and w.criterion
        w.close()
    with pytest.raises(PbdcaeError, match="world 'nope': expected one of fold-line, mujoco"):
        make_world("nope")
    w = make_world("mujoco", SIZE, SIZE, seed=3)
    with pytest.raises(PbdcaeError, match="12 finite angles"):
        w.step(np.full(12, np.nan), 0.0)


@pytest.mark.parametrize("env_id", ["pbdcae/ClothFold-v0", "pbdcae/FoldLine-v0"])
def test_gymnasium_environment(env_id):
    env = gym.make(env_id, render_mode="rgb_array", height=SIZE, width=SIZE)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=5)
    assert set(obs) == {"pixels", "joints", "gripper"} and obs["pixels"].shape == (SIZE, SIZE, 3)
    assert env.observation_space.contains(obs) and info["is_success"] is False
    again, _ = env.reset(seed=5)
    assert np.array_equal(obs["pixels"], again["pixels"])
    action = np.concatenate([obs["joints"], [1.0]])
    obs, reward, terminated, truncated, info = env.step(action)
    assert reward == 0.0 and not terminated and not truncated and obs["gripper"][0] == 1.0
    assert env.render().shape == (SIZE, SIZE, 3)
    with pytest.raises(ValueError, match="action shape"):
        env.step(np.zeros(12))
    env.close()


def test_the_file_does_not_depend_on_the_number_of_workers(tmp_path):
    paths = [tmp_path / f"w{k}.h5" for k in (1, 2)]
    for k, path in zip((1, 2), paths):
        r = synthesize(str(path), 2, 0, 23, 21, 40, progress=False, world="mujoco", hand_start="home", workers=k)
        assert r["episodes"] == 2
    with h5py.File(paths[0], "r") as a, h5py.File(paths[1], "r") as b:
        assert _digest(a) == _digest(b)
        g = a["episodes"][sorted(a["episodes"])[0]]
        assert g.attrs["world"] == "mujoco" and g["oracle"].shape == (len(g["frames"]), 7)


def test_mujoco_recipe_end_to_end(tmp_path, capsys):
    """recipe mujoco at the ci scale (pb): data -> encoder -> LSTM -> closed loops in MuJoCo (the
    policy, the oracle, the controls, noise and brightness) -> open-loop test -> policy pack."""
    d = tmp_path / "study"
    assert main(["recipe", "run", "mujoco", "-o", str(d), "--scale", "ci", "--variants", "pb"]) == 0
    capsys.readouterr()
    got = {}
    for name in ("pb", "oracle", "mean_replay", "constant_frame", "first_frame_only", "noise8", "bright0.8"):
        got[name] = json.loads((d / "rollouts" / name / "rollouts.json").read_text())
        assert got[name]["world"] == "mujoco" and "mirror_error_m" in got[name]["results"][0], name
    assert got["first_frame_only"]["view"] == "first" and got["noise8"]["frame_noise_sigma"] == 8.0
    assert got["mean_replay"]["backend"] == "mean-replay"
    assert (d / "rollouts" / "pb" / "rollout_00.png").exists() and (d / "policy" / "bundle.pbb").exists()
    assert main(["rollout", "--policy", str(d / "policy"), "--world", "mujoco", "--episodes", "1", "--steps", "4",
                 "--backend", "cpu", "--quiet"]) == 0
    assert "closed loop in mujoco, 1 episode(s) x 4 steps" in capsys.readouterr().out


def _digest(f) -> list:
    out = []
    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out.append((name, obj[()].tobytes()))
    f.visititems(visit)
    return sorted(out)


@pytest.mark.parametrize("argv, needle", [
    (["data", "synth", "-o", "{t}/a.h5", "--workers", "2"], "--workers 2: used only with --world mujoco"),
    (["rollout", "--policy", "{t}/a.h5", "--backend", "mean-replay", "--view", "grey"], "--view grey: used only"),
    (["rollout", "--policy", "{t}/a.h5", "--backend", "mean-replay", "--threads", "1"], "--threads 1: used only"),
    (["rollout", "--policy", "{t}/a.h5", "--backend", "oracle", "--frame-noise", "8"], "--frame-noise 8.0: used only"),
    (["rollout", "--policy", "{t}/none", "--view", "grey", "--frame-noise", "3"], "takes no noise"),
    (["data", "synth", "-o", "{t}/a.h5", "--world", "mujoco", "--hand-start", "grasp"], "expected home"),
])
def test_world_options_refused_where_unused(tmp_path, capsys, argv, needle):
    assert main([a.format(t=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_dagger_refuses_mujoco_recordings(tmp_path, capsys):
    """DAgger's expert is the fold-line operator: MuJoCo recordings are refused, not relabelled."""
    from pbdcae_gen.motion.dagger import operator_hand_start
    path = tmp_path / "mj.h5"
    synthesize(str(path), 1, 0, 23, 21, 40, progress=False, world="mujoco", hand_start="home")
    with pytest.raises(PbdcaeError, match="world\\(s\\) mujoco: the expert is the fold-line"):
        operator_hand_start(str(path))
