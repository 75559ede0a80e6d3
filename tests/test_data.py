"""Synthetic demonstrator, demonstration files, importers, bad input."""
from __future__ import annotations

import csv
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image

from pbdcae_gen.cli import main
from pbdcae_gen.data.demofile import DemoFile, DemoWriter
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.preprocess import to_model_input
from pbdcae_gen.synth import JOINT_NAMES, Demonstrator, synthesize_episode
from pbdcae_gen.synth.kinematics import forward, inverse
from pbdcae_gen.synth.scene import home_joints
from pbdcae_gen.data.synthesize import synthesize

from bagwriter import write_bag


def _no_leftovers(folder: Path):
    assert not [p for p in os.listdir(folder) if p.startswith(".")], os.listdir(folder)


# ------------------------------------------------------------- demonstrator
def test_inverse_kinematics_reaches_the_target():
    rng = np.random.default_rng(0)
    for side, y in (("r", -0.1), ("l", 0.1)):
        for _ in range(20):
            tip = np.array([rng.uniform(0.2, 0.5), y + rng.uniform(-0.15, 0.15), rng.uniform(0.0, 0.15)])
            arm = forward(side, inverse(side, tip, rng.uniform(-90, 90)))
            assert np.allclose(arm["tip"], tip, atol=1e-9)
            assert np.allclose((arm["wrist"] - arm["tip"]) / np.linalg.norm(arm["wrist"] - arm["tip"]), [0, 0, 1])


def test_synthesis_is_deterministic_per_seed_and_seeds_differ():
    a = synthesize_episode(31, 29, seed=7, length=80)
    b = synthesize_episode(31, 29, seed=7, length=80)
    c = synthesize_episode(31, 29, seed=8, length=80)
    assert np.array_equal(a["frames"], b["frames"]) and np.array_equal(a["joints"], b["joints"])
    assert a["frames"].shape[1:] == (31, 29, 3) and a["joints"].shape == (len(a["frames"]), 12)
    assert not np.array_equal(a["frames"][:10], c["frames"][:10])


def test_hand_start_home_starts_where_a_rollout_does_and_changes_nothing_else(tmp_path):
    """--hand-start home: frame 0 shows the home posture's hand roll (a rollout's Demonstrator.reset),
    the hand turns during the first approach; the rest of the episode, the gripper and the fold are
    the default's, which stays every earlier file's operator (the roll of the grasp from frame 0)."""
    roll = JOINT_NAMES.index("r_hand_roll")
    for seed in (3, 11):
        a = synthesize_episode(31, 29, seed, length=120, recovery_rate=0.5)
        b = synthesize_episode(31, 29, seed, length=120, recovery_rate=0.5, hand_start="home")
        home = home_joints()           # what Demonstrator.reset puts the arms at
        assert abs(b["joints"][0][roll] - home[roll]) < 2.0 < abs(a["joints"][0][roll] - home[roll])
        k = int(np.argmax(a["joints"][:, roll] == b["joints"][:, roll]))     # the approach's end
        assert 0 < k < len(a["joints"]) and np.array_equal(a["joints"][k:], b["joints"][k:])
        assert np.array_equal(a["gripper"], b["gripper"]) and a["towel"]["success"] == b["towel"]["success"]
        assert np.array_equal(np.delete(a["joints"], roll, 1), np.delete(b["joints"], roll, 1))
        turn = np.diff(b["joints"][:k + 1, roll].astype(np.float64))      # turned smoothly, not jumped:
        total = b["joints"][k, roll] - b["joints"][0, roll]                # min-jerk peaks at 1.875x the mean
        assert np.max(np.abs(turn)) < 1.9 * abs(total) / k + 0.5 and np.all(turn * np.sign(total) > -0.5)
    with pytest.raises(ValueError, match="hand_start"):
        synthesize_episode(31, 29, 3, hand_start="elsewhere")
    out = tmp_path / "home.h5"
    assert main(["data", "synth", "-o", str(out), "--episodes", "2", "--size", "31x29", "--length", "40",
                 "--hand-start", "home", "--quiet"]) == 0
    with DemoFile(str(out)) as d:
        assert {d.attrs(n)["hand_start"] for n in d.names()} == {"home"}


def test_scripted_demonstrations_fold_the_towel():
    ok = [synthesize_episode(48, 48, seed=s)["towel"]["success"] for s in range(5)]
    assert all(ok)


def test_step_api_grasps_lifts_and_folds_a_corner():
    demo = Demonstrator(64, 64, seed=3)
    towel = demo.towel
    k = 1
    corner, target = towel.corners()[k], towel.corners()[(k + 3) % 4]
    yaw = 0.0
    def go(p, g):
        q_r = inverse("r", p, yaw)
        return demo.step(np.concatenate([q_r, home_joints()[6:]]), g)
    f0 = go(np.array([*corner, 0.1]), 0.0)
    go(np.array([*corner, 0.01]), 0.0)
    assert demo.towel.state()["corner"] == -1             # not closed yet: nothing held
    go(np.array([*corner, 0.01]), 1.0)
    assert demo.towel.grasped and demo.towel.corner == k
    lifted = go(np.array([*(0.5 * (corner + target)), 0.12]), 1.0)
    assert 10 < demo.towel.state()["phi_deg"] < 170
    parts = demo.towel.parts()
    assert len(parts) > 2 and max(v[:, 2].max() for v, _, _ in parts) > 0.05   # a lifted, bent flap
    go(np.array([*target, 0.01]), 1.0)
    for _ in range(8):
        go(np.array([*target, 0.08]), 0.0)
    s = demo.towel.state()
    assert not s["grasped"] and s["phi_deg"] == 180.0
    assert not np.array_equal(f0, lifted)
    # folding onto an adjacent corner is not the diagonal target: no success
    assert not s["success"]


def test_step_rejects_bad_commands():
    demo = Demonstrator(32, 32, seed=0)
    with pytest.raises(PbdcaeError, match="12 finite angles"):
        demo.step(np.zeros(11), 0.0)
    with pytest.raises(PbdcaeError, match="finite"):
        demo.step(np.full(12, np.nan), 0.0)
    with pytest.raises(PbdcaeError, match="gripper"):
        demo.step(home_joints(), float("nan"))


# ----------------------------------------------------------- file format
def test_synth_file_layout_and_split(tmp_path):
    path = tmp_path / "d.h5"
    r = synthesize(str(path), 6, seed=1, height=23, width=21, length=60, progress=False)
    assert r["fold_success"] == 6
    with DemoFile(str(path)) as d:
        assert (d.height, d.width) == (23, 21)
        assert d.names("val") == ["ep0002", "ep0005"] and len(d.names("train")) == 4
        g = d.file["episodes/ep0000"]
        assert g["frames"].dtype == np.uint8 and g["frames"].chunks == (1, 23, 21, 3)
        assert g["joints"].dtype == np.float32 and g["gripper"].shape[1] == 1
        assert g.attrs["source"] == "synthetic" and g.attrs["rate_hz"] == 10.0
        ep = synthesize_episode(23, 21, int(g.attrs["seed"]), 60)
        assert np.array_equal(d.frames("ep0000"), ep["frames"])      # any episode regenerates alone
    _no_leftovers(tmp_path)


def test_bad_demonstration_files(tmp_path):
    good = tmp_path / "good.h5"
    synthesize(str(good), 2, seed=0, height=16, width=16, length=40, progress=False)
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    truncated = tmp_path / "trunc.h5"
    truncated.write_bytes(good.read_bytes()[:3000])
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    for path, msg in ((empty, "empty file"), (truncated, "not a readable HDF5|truncated"),
                      (foreign, "attribute 'format'"), (tmp_path / "none.h5", "no such file")):
        with pytest.raises(PbdcaeError, match=msg):
            DemoFile(str(path))
    # a file whose joints are one row short, and one with a NaN joint
    for name, edit, msg in (("short", lambda g: g.__setitem__("joints", g["joints"][:-1]), "joints have shape"),
                            ("nan", None, "joints has 1 NaN")):
        bad = tmp_path / f"{name}.h5"
        bad.write_bytes(good.read_bytes())
        with h5py.File(bad, "r+") as f:
            g = f["episodes/ep0001"]
            if edit:
                j = g["joints"][:-1]
                del g["joints"]
                g["joints"] = j
            else:
                g["joints"][5, 3] = np.nan
        with pytest.raises(PbdcaeError, match=rf"{name}.h5: episode ep0001: {msg}"):
            DemoFile(str(bad))


def test_writer_refuses_bad_episodes_and_leaves_nothing(tmp_path):
    out = tmp_path / "out.h5"
    frames = np.zeros((5, 16, 16, 3), np.uint8)
    cases = [(frames, np.zeros((4, 12)), np.zeros((5, 1)), "one row per frame"),
             (frames, np.full((5, 12), np.nan), np.zeros((5, 1)), "NaN"),
             (np.zeros((5, 15, 16, 3), np.uint8), np.zeros((5, 12)), np.zeros((5, 1)), "expected \\(T, 16, 16, 3\\)"),
             (frames.astype(np.float32), np.zeros((5, 12)), np.zeros((5, 1)), "expected uint8")]
    for f, j, g, msg in cases:
        with pytest.raises(PbdcaeError, match=msg):
            with DemoWriter(str(out), 16, 16) as w:
                w.add_episode("a", frames, np.zeros((5, 12)), np.zeros((5, 1)), rate_hz=10, source="t",
                              robot="t", split="train")
                w.add_episode("b", f, j, g, rate_hz=10, source="t", robot="t", split="train")
        assert not out.exists()
        _no_leftovers(tmp_path)


# -------------------------------------------------------------- importers
def _episode_folder(root: Path, name: str, n: int, rng, size=(60, 80), with_frame_column=False, drop=None):
    ep = root / name
    ep.mkdir(parents=True)
    joints = rng.uniform(-90, 90, size=(n, 12)).astype(np.float32)
    grip = (rng.random(n) > 0.5).astype(np.float32)
    images = rng.integers(0, 256, size=(n, *size, 3), dtype=np.uint8)
    for i in range(n):
        Image.fromarray(images[i]).save(ep / f"img_{i:03d}.png")
    cols = ["time", *JOINT_NAMES, "gripper"] + (["frame"] if with_frame_column else [])
    cols = [c for c in cols if c != drop]
    with open(ep / "joints.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(n):
            row = {"time": 0.05 * i, "gripper": grip[i], "frame": f"img_{i:03d}.png",
                   **dict(zip(JOINT_NAMES, joints[i]))}
            w.writerow([row[c] for c in cols])
    return images, joints, grip


def test_import_frames_folder(tmp_path):
    rng = np.random.default_rng(0)
    eps = [_episode_folder(tmp_path / "rec", f"ep{i}", 4 + i, rng, with_frame_column=i == 1) for i in range(3)]
    out = tmp_path / "mine.h5"
    assert main(["data", "import", "frames", str(tmp_path / "rec"), "-o", str(out), "--size", "23x21"]) == 0
    with DemoFile(str(out)) as d:
        assert d.names() == ["ep0", "ep1", "ep2"] and d.names("val") == ["ep2"]
        for (images, joints, grip), name in zip(eps, d.names()):
            expect = np.stack([to_model_input(im, 23, 21) for im in images])
            assert np.array_equal(d.frames(name), expect)
            assert np.allclose(d.joints[name], joints) and np.allclose(d.gripper[name][:, 0], grip)
            assert abs(d.episode(name).rate_hz - 20.0) < 1e-6


def test_import_frames_bad_input(tmp_path, capsys):
    rng = np.random.default_rng(1)
    _episode_folder(tmp_path / "a", "ep0", 3, rng, drop="l_wrist_pitch")
    out = tmp_path / "x.h5"
    assert main(["data", "import", "frames", str(tmp_path / "a"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pbdcae-gen: error: ") and "ep0/joints.csv: missing column(s) l_wrist_pitch" in err
    assert len(err.splitlines()) == 1 and not out.exists()
    _episode_folder(tmp_path / "b", "ep0", 3, rng)
    os.unlink(tmp_path / "b" / "ep0" / "img_002.png")
    assert main(["data", "import", "frames", str(tmp_path / "b"), "-o", str(out)]) == 2
    assert "2 image(s) but 3 row(s)" in capsys.readouterr().err and not out.exists()
    _no_leftovers(tmp_path)


def _bag_streams(rng, duration=2.0):
    names = ["head_pan", *[f"j{k}" for k in range(12)], "torso"]
    slope = rng.uniform(-0.5, 0.5, size=14)
    images = [(10.0 + t, rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)) for t in np.arange(0, duration, 1 / 30)]
    joints = [(10.0 + t, 0.1 + slope * t) for t in np.arange(-0.1, duration + 0.1, 0.01)]
    gripper = [(10.0 + t, float(t > 1.0)) for t in np.arange(-0.05, duration, 0.2)]
    return names, slope, images, joints, gripper


@pytest.mark.parametrize("ros", [1, 2])
def test_import_rosbag_aligns_resamples_and_converts(tmp_path, ros):
    rng = np.random.default_rng(ros)
    names, slope, images, joints, gripper = _bag_streams(rng)
    bag = tmp_path / ("ep.bag" if ros == 1 else "ep_bag")
    write_bag(bag, ros, images, joints, gripper, names)
    out = tmp_path / "bag.h5"
    pick = ",".join(f"j{k}" for k in range(12))
    assert main(["data", "import", "rosbag", str(bag), "-o", str(out), "--size", "23x21", "--image-topic",
                 "/head_camera/image_raw", "--joint-topic", "/joint_states", "--gripper-topic", "/gripper_cmd",
                 "--joint-names", pick, "--rate", "10"]) == 0
    with DemoFile(str(out)) as d:
        (name,) = d.names()
        frames, q, g = d.frames(name), d.joints[name], d.gripper[name][:, 0]
    assert len(frames) == 20                                 # 2 s at 10 Hz out of 30 Hz images
    times = np.array([t for t, _ in images])[::3][:20] - 10.0
    # joints are linear in time, so interpolation at the image stamps is exact; radians -> degrees
    assert np.allclose(q, np.degrees(0.1 + np.outer(times, slope[1:13])), atol=1e-3)
    g_times = np.array([t for t, _ in gripper])
    held = [gripper[np.searchsorted(g_times, 10.0 + t, side="right") - 1][1] for t in times]
    assert np.array_equal(g, np.array(held, np.float32))      # held from the last message
    expect = np.stack([to_model_input(images[3 * i][1], 23, 21) for i in range(20)])
    assert np.array_equal(frames, expect)                    # bgr8 decoded to RGB, cropped, resized


def test_import_rosbag_bad_input(tmp_path, capsys):
    rng = np.random.default_rng(5)
    names, slope, images, joints, gripper = _bag_streams(rng, 0.5)
    bag = tmp_path / "b.bag"
    write_bag(bag, 1, images, joints, gripper, names)
    out = tmp_path / "o.h5"
    base = ["data", "import", "rosbag", str(bag), "-o", str(out), "--image-topic", "/head_camera/image_raw",
            "--joint-topic", "/joint_states", "--gripper-topic", "/gripper_cmd"]
    assert main(base[:-1] + ["/no_such_topic"]) == 2
    err = capsys.readouterr().err
    assert "--gripper-topic '/no_such_topic': no such topic in " in err and "b.bag; the bag has:" in err
    assert "/joint_states" in err
    assert main(base) == 2                                   # 14 joints and no --joint-names
    assert "14 joint positions" in capsys.readouterr().err
    assert main(base + ["--joint-names", "a,b"]) == 2
    assert "--joint-names 'a,b': 2 name(s), expected 12" in capsys.readouterr().err
    assert not out.exists()
    _no_leftovers(tmp_path)


def test_data_show_writes_a_png(tmp_path):
    path = tmp_path / "d.h5"
    synthesize(str(path), 2, seed=2, height=32, width=32, length=40, progress=False)
    assert main(["data", "show", str(path), "--episode", "1", "-o", str(tmp_path / "ep.png")]) == 0
    with Image.open(tmp_path / "ep.png") as im:
        assert im.size[0] > 400 and im.size[1] > 300


def test_loader_streams_and_caches_the_same_frames(tmp_path):
    from pbdcae_gen.data.loader import FrameDataset
    path = tmp_path / "d.h5"
    synthesize(str(path), 3, seed=3, height=16, width=16, length=40, progress=False)
    ram = FrameDataset(str(path), "train", 16, 16)
    disk = FrameDataset(str(path), "train", 16, 16, ram_cache_bytes=0)      # streams from the file
    assert ram._ram is not None and disk._ram is None and len(ram) == len(disk)
    idx = [len(ram) - 1, 3, 0, 3, len(ram) // 2]                             # unsorted, repeated, two episodes
    for a, b in zip(ram.__getitems__(idx), disk.__getitems__(idx)):
        assert np.array_equal(a.numpy(), b.numpy())
    with DemoFile(str(path)) as d:
        assert np.array_equal(disk[0].numpy(), d.frames(d.names("train")[0], 0))


def test_preprocessing_crops_the_centre_and_filters_like_pillow():
    """to_model_input is the board's preprocessing: Pillow's BILINEAR of the centre crop, bit for bit
    (tests/test_preprocess.py checks more sizes)."""
    rng = np.random.default_rng(7)
    raw = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    raw[:, :80] = 0                                  # columns the centre crop must drop
    raw[:, 560:] = 255
    ours = to_model_input(raw, 142, 142)
    pillow = np.asarray(Image.fromarray(raw[:, 80:560]).resize((142, 142), Image.BILINEAR))
    assert ours.shape == (142, 142, 3) and ours.dtype == np.uint8
    assert np.array_equal(ours, pillow)
    # BGR views (negative strides), read-only arrays and PIL images take the same path
    assert np.array_equal(to_model_input(np.ascontiguousarray(raw[:, :, ::-1]), 142, 142),
                          to_model_input(raw[:, :, ::-1], 142, 142))
    frozen = raw.copy()
    frozen.flags.writeable = False
    assert np.array_equal(to_model_input(frozen, 142, 142), ours)
    assert np.array_equal(to_model_input(Image.fromarray(raw), 142, 142), ours)
    # noise averaged over ~3.4x3.4 pixels: a low-pass filter shrinks its spread, plain sampling would not
    assert ours.astype(float).std() < 0.6 * raw[:, 80:560].astype(float).std()
