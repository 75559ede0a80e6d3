"""data import lerobot / data export lerobot on datasets written by LeRobot's own writer
(tests/fixtures/lerobot/, made by make_fixtures.py with lerobot 0.4.4 in its own environment):
the import equals LeRobot's own decoding; import -> export -> import keeps joints and gripper
bit for bit and frames within the AV1 codec's loss; bad datasets are one line, exit 2, nothing
written and the input untouched; a tiny LeRobot dataset trains and runs a PB policy."""
from __future__ import annotations

import hashlib
import io
import json
import math
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from qonnx.core.modelwrapper import ModelWrapper
from qonnx.core.onnx_exec import execute_onnx
from PIL import Image

from golden.encoder import features, run_encoder
from pbdcae_gen.artefacts import open_encoder
from pbdcae_gen.cli import main
from pbdcae_gen.data.demofile import open_demos
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.robot import JOINT_NAMES
from pbdcae_gen.vision.qonnx_export import frame_to_input, host_features

FIXTURES = Path(__file__).parent / "fixtures" / "lerobot"
HEAD, BIMANUAL, HEAD_V21 = FIXTURES / "v30_head", FIXTURES / "v30_bimanual", FIXTURES / "v21_head"
BIMANUAL_JOINTS = [f"{s}_{j}" for s in ("right", "left")
                   for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")]
BIMANUAL_NAMES = [f"{s}_{j}" for s in ("left", "right") for j in
                  ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")]
MIN_ROUND_TRIP_PSNR_DB = 35.0      # LeRobot-recorded fixture: measured 37.9-38.5 dB at AV1 crf 30 (docs/format.md)
# synthetic demonstrator frames (sharp coloured edges, 4:2:0 chroma loses most there): 31.3 dB measured at 64x64
MIN_SYNTHETIC_PSNR_DB = 30.0


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * math.log10(255 ** 2 / mse) if mse else math.inf


def load(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    with open_demos(str(path)) as d:
        names = d.names()
        frames = np.concatenate([d.frames(n) for n in names])
        joints = np.concatenate([d.joints[n] for n in names])
        gripper = np.concatenate([d.gripper[n] for n in names])
        attrs = [d.attrs(n) for n in names]
    return frames, joints, gripper, attrs


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("dataset", [HEAD, HEAD_V21], ids=["v3.0", "v2.1"])
def test_import_equals_lerobots_own_decoding(dataset, tmp_path, capsys):
    """v3.0: the three episodes share one data file and one video; v2.1: a file of each per episode."""
    out = tmp_path / "a.h5"
    assert main(["data", "import", "lerobot", str(dataset), "-o", str(out), "--size", "72x96"]) == 0
    assert "3 episode(s), 62 frames" in capsys.readouterr().out
    ref = np.load(dataset / "reference.npz")
    frames, joints, gripper, attrs = load(out)
    # the first and last frame of each episode, where the shared video file's boundaries lie
    assert np.array_equal(frames[ref["index"]], ref["frames:observation.images.head"])
    assert np.array_equal(joints, ref["state"][:, :12]) and np.array_equal(gripper[:, 0], ref["state"][:, 12])
    assert [a["lerobot_episode_index"] for a in attrs] == [0, 1, 2]
    assert [a["split"] for a in attrs] == ["train", "train", "val"]
    assert {a["rate_hz"] for a in attrs} == {10.0}
    assert attrs[1]["task"] == "fold the towel again"


def test_import_maps_another_robots_schema(tmp_path, capsys):
    """14 values in radians, grippers 0..100, two cameras: named joints, rad -> deg, range -> 0..1."""
    out = tmp_path / "b.h5"
    assert main(["data", "import", "lerobot", str(BIMANUAL), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--camera" in err and "observation.images.top" in err and not out.exists()
    assert main(["data", "import", "lerobot", str(BIMANUAL), "-o", str(out), "--camera", "observation.images.top"]) == 2
    assert "--joint-names" in capsys.readouterr().err
    assert main(["data", "import", "lerobot", str(BIMANUAL), "-o", str(out), "--camera", "observation.images.wrist",
                 "--size", "64x64", "--joint-names", ",".join(BIMANUAL_JOINTS), "--gripper-name", "right_gripper",
                 "--joint-units", "rad", "--gripper-range", "0:100"]) == 0
    ref = np.load(BIMANUAL / "reference.npz")
    frames, joints, gripper, attrs = load(out)
    assert np.array_equal(frames[ref["index"]], ref["frames:observation.images.wrist"])
    cols = [BIMANUAL_NAMES.index(n) for n in BIMANUAL_JOINTS]
    want = (ref["state"][:, cols].astype(np.float64) * (180 / math.pi)).astype(np.float32)
    assert np.array_equal(joints, want)
    assert np.array_equal(gripper[:, 0], (ref["state"][:, 13] / 100).astype(np.float32))
    assert set(np.unique(gripper)) == {0.0, 1.0} and {a["rate_hz"] for a in attrs} == {15.0}
    # gripper values outside the stated range are refused, not clipped silently
    assert main(["data", "import", "lerobot", str(BIMANUAL), "-o", str(tmp_path / "c.h5"), "--camera",
                 "observation.images.top", "--joint-names", ",".join(BIMANUAL_JOINTS), "--gripper-name",
                 "right_gripper"]) == 2
    assert "outside --gripper-range 0:1" in capsys.readouterr().err and not (tmp_path / "c.h5").exists()


def test_round_trip_keeps_joints_and_frames_within_the_codec_loss(tmp_path):
    a, b, ds = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "exported"
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(a), "--size", "72x96"]) == 0
    assert main(["data", "export", "lerobot", str(a), "-o", str(ds)]) == 0
    assert main(["data", "import", "lerobot", str(ds), "-o", str(b), "--size", "72x96"]) == 0
    fa, ja, ga, attrs_a = load(a)
    fb, jb, gb, attrs_b = load(b)
    assert np.array_equal(ja, jb) and np.array_equal(ga, gb)
    assert fa.shape == fb.shape and psnr(fa, fb) >= MIN_ROUND_TRIP_PSNR_DB
    assert not np.array_equal(fa, fb)        # AV1 is lossy: the bound above is what is claimed
    assert [x["task"] for x in attrs_a] == [x["task"] for x in attrs_b]
    info = json.loads((ds / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_frames"] == 62
    assert info["features"]["observation.state"]["names"] == list(JOINT_NAMES) + ["r_gripper"]
    # tasks.parquet indexed by the task text, as LeRobot's own file (its reader takes the index)
    ours = json.loads(pq.read_table(ds / "meta" / "tasks.parquet").schema.metadata[b"pandas"])
    theirs = json.loads(pq.read_table(HEAD / "meta" / "tasks.parquet").schema.metadata[b"pandas"])
    assert ours["index_columns"] == theirs["index_columns"] == ["__index_level_0__"]
    assert pq.read_table(ds / "meta" / "tasks.parquet").to_pylist() == pq.read_table(HEAD / "meta" / "tasks.parquet").to_pylist()
    # action = the next step's state; the last step repeats its own
    table = pq.read_table(ds / "data" / "chunk-000" / "file-000.parquet")
    state = np.array(table["observation.state"].to_pylist())
    action = np.array(table["action"].to_pylist())
    assert np.array_equal(action[:-1], state[1:]) and np.array_equal(action[-1], state[-1])


def test_export_of_synthetic_demonstrations(tmp_path, capsys):
    demos, ds, back = tmp_path / "demos.h5", tmp_path / "ds", tmp_path / "back.h5"
    synthesize(str(demos), 2, seed=3, height=64, width=64, length=20, progress=False)
    assert main(["data", "export", "lerobot", str(demos), "-o", str(ds), "--crf", "20"]) == 0
    assert main(["data", "export", "lerobot", str(demos), "-o", str(ds)]) == 2      # exists: needs --force
    assert "--force" in capsys.readouterr().err
    assert main(["data", "export", "lerobot", str(demos), "-o", str(ds), "--force"]) == 0
    assert main(["data", "import", "lerobot", str(ds), "-o", str(back), "--size", "64x64"]) == 0
    f0, j0, g0, _ = load(demos)
    f1, j1, g1, _ = load(back)
    assert np.array_equal(j0, j1) and np.array_equal(g0, g1) and psnr(f0, f1) >= MIN_SYNTHETIC_PSNR_DB
    assert sorted(p.name for p in tmp_path.iterdir()) == ["back.h5", "demos.h5", "ds"]   # nothing left over


# ------------------------------------------------------------------ bad datasets
def _rewrite(path: Path, fn) -> None:
    pq.write_table(fn(pq.read_table(path)), path)


def _nan_joint(t: pa.Table) -> pa.Table:
    state = np.array(t["observation.state"].to_pylist(), np.float32)
    state[5, 3] = np.nan
    col = pa.FixedSizeListArray.from_arrays(pa.array(state.reshape(-1)), state.shape[1])
    return t.set_column(t.column_names.index("observation.state"), "observation.state", col)


def _info(fn):
    def edit(root: Path):
        p = root / "meta" / "info.json"
        info = json.loads(p.read_text())
        fn(info)
        p.write_text(json.dumps(info))
    return edit


def _longer_than_video(root: Path) -> None:
    """Episode 2 claims 19 frames (metadata and data rows agree), its video holds 18."""
    _rewrite(root / EPISODES, lambda t: t.set_column(t.column_names.index("length"), "length",
                                                     pa.array([20, 24, 19], pa.int64())))

    def extra_row(t: pa.Table) -> pa.Table:
        row = t.slice(t.num_rows - 1, 1).to_pylist()[0]
        row.update(frame_index=18, timestamp=1.8, index=row["index"] + 1)
        return pa.concat_tables([t, pa.Table.from_pylist([row], schema=t.schema)])
    _rewrite(root / DATA, extra_row)
    _info(lambda i: i.update(total_frames=63))(root)       # the counts agree: the video is what is short


def _shorter_than_video(root: Path) -> None:
    """v2.1 episode 0 claims 19 frames (metadata and rows agree), its own video holds 20."""
    lines = (root / "meta/episodes.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["length"] = 19
    (root / "meta/episodes.jsonl").write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    _rewrite(root / "data/chunk-000/episode_000000.parquet", lambda t: t.slice(0, 19))
    _info(lambda i: i.update(total_frames=61))(root)


VIDEO = "videos/observation.images.head/chunk-000/file-000.mp4"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"

BAD = {
    "missing video": (lambda r: (r / VIDEO).unlink(), ["file-000.mp4", "missing"]),
    "truncated video": (lambda r: (r / VIDEO).write_bytes((r / VIDEO).read_bytes()[:3000]),
                        ["file-000.mp4"]),
    "fewer rows than the episode's length": (
        lambda r: _rewrite(r / DATA, lambda t: t.filter(pa.array(np.arange(t.num_rows) != 25))),
        ["file-000.parquet", "episode 1", "frame-count mismatch"]),
    "longer episode than its video": (_longer_than_video, ["file-000.mp4", "episode 2", "frame-count mismatch"]),
    "NaN joint": (lambda r: _rewrite(r / DATA, _nan_joint), ["file-000.parquet", "episode 0", "joints", "NaN",
                                                             "frame 5"]),
    "another fps": (_info(lambda i: i.update(fps=20)), ["info.json", "video.fps", "fps is 20"]),
    "another fps everywhere in info.json": (
        _info(lambda i: (i.update(fps=20), i["features"]["observation.images.head"]["info"].update(
            {"video.fps": 20}))), ["file-000.parquet", "timestamp", "fps 20"]),
    "corrupted info.json": (lambda r: (r / "meta/info.json").write_text('{"codebase_version": "v3.0", "fps"'),
                            ["info.json", "not valid JSON"]),
    "missing info.json": (lambda r: (r / "meta/info.json").unlink(), ["info.json", "missing"]),
    "unknown version": (_info(lambda i: i.update(codebase_version="v1.6")), ["info.json", "codebase_version",
                                                                             "v2.1, v3.0"]),
    "state rows of another size": (
        _info(lambda i: i["features"]["observation.state"].update(shape=[14])),
        ["file-000.parquet", "observation.state", "says 14"]),
    "a path template leading outside": (
        _info(lambda i: i.update(video_path="../{video_key}/file-{file_index:03d}.mp4")),
        ["info.json", "video_path", "outside the dataset folder"]),
    "no state feature": (_info(lambda i: i["features"].pop("observation.state")),
                         ["--state-key observation.state", "action"]),
    "missing episode metadata": (lambda r: (r / EPISODES).unlink(), ["meta/episodes", "no chunk-"]),
}


BAD_V21 = {
    "missing episodes.jsonl": (lambda r: (r / "meta/episodes.jsonl").unlink(), ["episodes.jsonl", "missing"]),
    "broken episodes.jsonl": (lambda r: (r / "meta/episodes.jsonl").write_text('{"episode_index": 0}\n'),
                              ["episodes.jsonl", "line 1", "length"]),
    "missing episode video": (
        lambda r: (r / "videos/chunk-000/observation.images.head/episode_000001.mp4").unlink(),
        ["episode_000001.mp4", "missing", "episode 1"]),
    "episode shorter than its video": (_shorter_than_video, ["episode_000000.mp4", "more frames", "length 19"]),
    "missing episode table": (lambda r: (r / "data/chunk-000/episode_000002.parquet").unlink(),
                              ["episode_000002.parquet", "missing"]),
}


@pytest.mark.parametrize("case", sorted(BAD) + [f"v2.1: {c}" for c in sorted(BAD_V21)])
def test_bad_dataset_is_one_line(case, tmp_path, capsys):
    v21 = case.startswith("v2.1: ")
    edit, words = BAD_V21[case[6:]] if v21 else BAD[case]
    root = tmp_path / "ds"
    shutil.copytree(HEAD_V21 if v21 else HEAD, root)
    edit(root)
    before = tree_digest(root)
    out = tmp_path / "out" / "demos.h5"
    capsys.readouterr()
    assert main(["data", "import", "lerobot", str(root), "-o", str(out), "--size", "72x96"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pbdcae-gen: error: ") and "\n" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert tree_digest(root) == before                            # the input is untouched
    assert not out.parent.exists() or list(out.parent.iterdir()) == []    # nothing half-written


def test_repo_id_from_lerobots_home(tmp_path, capsys, monkeypatch):
    """DIR or ORG/NAME: a repo id is looked up where LeRobot keeps datasets, never downloaded."""
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "home"))
    shutil.copytree(HEAD, tmp_path / "home" / "pbdcae" / "head")
    monkeypatch.chdir(tmp_path)
    assert main(["data", "import", "lerobot", "pbdcae/head", "-o", "a.h5", "--size", "72x96"]) == 0
    assert main(["data", "import", "lerobot", "pbdcae/absent", "-o", "b.h5"]) == 2
    err = capsys.readouterr().err
    assert "pbdcae/absent: not a folder, nor a dataset ORG/NAME under" in err and str(tmp_path / "home") in err
    assert not (tmp_path / "b.h5").exists()


def test_existing_output_needs_force(tmp_path, capsys):
    out = tmp_path / "a.h5"
    out.write_bytes(b"keep")
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(out), "--size", "72x96"]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"keep"
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(out), "--size", "72x96", "--force"]) == 0
    assert open_demos(str(out)).names() == ["episode_000000", "episode_000001", "episode_000002"]


def test_export_refuses_mixed_rates(tmp_path, capsys):
    a = tmp_path / "a.h5"
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(a), "--size", "72x96"]) == 0
    with h5py.File(a, "r+") as f:
        f["episodes/episode_000001"].attrs["rate_hz"] = 12.5
    assert main(["data", "export", "lerobot", str(a), "-o", str(tmp_path / "ds")]) == 2
    assert "one fps" in capsys.readouterr().err and not (tmp_path / "ds").exists()
    with h5py.File(a, "r+") as f:
        for g in f["episodes"].values():
            g.attrs["rate_hz"] = 12.5
    assert main(["data", "export", "lerobot", str(a), "-o", str(tmp_path / "ds")]) == 2
    assert "rate_hz 12.5, expected a whole number" in capsys.readouterr().err and not (tmp_path / "ds").exists()
    assert main(["data", "export", "lerobot", str(a), "-o", str(tmp_path / "ds"), "--camera", "../up"]) == 2
    assert "--camera '../up'" in capsys.readouterr().err and not (tmp_path / "up").exists()
    (tmp_path / "file").write_text("x")
    assert main(["data", "export", "lerobot", str(a), "-o", str(tmp_path / "file"), "--force"]) == 2
    assert "is a file" in capsys.readouterr().err and (tmp_path / "file").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5", "file"]


def test_missing_interop_extra_is_one_line(tmp_path, capsys, monkeypatch):
    """Without PyAV (the `interop` extra), the command says what to install; no traceback."""
    import pbdcae_gen.data
    monkeypatch.delitem(sys.modules, "pbdcae_gen.data.lerobot")
    monkeypatch.delattr(pbdcae_gen.data, "lerobot")
    monkeypatch.setitem(sys.modules, "av", None)
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(tmp_path / "a.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "av is missing" in err and "pbdcae[interop]" in err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ end to end
def test_lerobot_dataset_trains_and_runs_a_pb_policy(tmp_path, capsys):
    """import (at the tiny preset's frame size) -> train dcae -> train lstm -> run on its episodes."""
    demos = tmp_path / "demos.h5"
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(demos), "--preset", "tiny"]) == 0
    assert main(["train", "dcae", "--data", str(demos), "-o", str(tmp_path / "run"), "--preset", "tiny",
                 "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]) == 0
    assert main(["train", "lstm", "--encoder", str(tmp_path / "run"), "--data", str(demos),
                 "-o", str(tmp_path / "lstm"), "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["run", "--policy", str(tmp_path / "lstm"), "--backend", "golden", "--data", str(demos),
                 "--episode", "2"]) == 0
    out = capsys.readouterr().out
    # episode 2 of the fixture has 18 frames: 17 replayed steps, with a finite joint error
    assert "replayed episode episode_000002 (17 steps, backend golden" in out, out
    rmse = float(out.split("single-step joint RMSE ")[1].split(" deg")[0])
    assert math.isfinite(rmse) and rmse > 0
    # its rollouts, recorded and exported, open as a LeRobot dataset again
    roll, ds, back = tmp_path / "rollouts.h5", tmp_path / "rollouts-lerobot", tmp_path / "back.h5"
    assert main(["rollout", "--policy", str(tmp_path / "lstm"), "--episodes", "2", "--steps", "6",
                 "--record", str(roll), "--quiet"]) == 0
    assert main(["data", "export", "lerobot", str(roll), "-o", str(ds)]) == 0
    assert main(["data", "import", "lerobot", str(ds), "-o", str(back), "--preset", "tiny"]) == 0
    f0, j0, g0, a0 = load(roll)
    f1, j1, g1, _ = load(back)
    assert len(a0) == 2 and len(f0) == 14 and a0[0]["source"] == "rollout:golden:fold-line"
    assert np.array_equal(j0, j1) and np.array_equal(g0, g1) and f0.shape == f1.shape
    assert main(["rollout", "--policy", str(tmp_path / "lstm"), "--episodes", "1", "--steps", "6",
                 "--record", str(roll), "--quiet"]) == 2                  # an existing file needs --force
    assert len(load(roll)[3]) == 2
    # the policy's encoder as QONNX (export takes the LSTM run): golden's features for a recorded frame
    onnx_path = tmp_path / "encoder.onnx"
    assert main(["export", str(tmp_path / "lstm"), "--format", "qonnx", "-o", str(onnx_path)]) == 0
    bundle, _ = open_encoder(str(tmp_path / "lstm"))
    frame = load(demos)[0][30]
    graph = ModelWrapper(str(onnx_path))
    ctx = execute_onnx(graph, {"frame": frame_to_input(frame)})
    gold = run_encoder(bundle, frame)
    got = host_features(graph, ctx[graph.graph.output[0].name])[0]     # the host tail, from the metadata
    assert np.array_equal(got, features(bundle, gold[bundle.layers[-1].name]))


# ------------------------------------------------------------------ metadata LeRobot's tools trust
def _synthetic_export(tmp_path: Path, episodes: int = 3) -> tuple[Path, Path]:
    demos, ds = tmp_path / "demos.h5", tmp_path / "ds"
    synthesize(str(demos), episodes, seed=5, height=48, width=64, length=20, progress=False, val_every=2)
    assert main(["data", "export", "lerobot", str(demos), "-o", str(ds)]) == 0
    return demos, ds


def _column(table: pa.Table, name: str) -> np.ndarray:
    col = table[name].combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        return col.flatten().to_numpy().reshape(len(col), -1).astype(np.float64)
    return col.to_numpy().astype(np.float64).reshape(-1, 1)


def _decoded(path: Path) -> np.ndarray:
    import av
    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])])


def _check_std(got: np.ndarray, x: np.ndarray, where: str) -> None:
    """LeRobot's std is sqrt(E[x^2] - E[x]^2) in float32: the variance is off by float32's rounding
    of E[x^2] (joints of 100 degrees with a std of 0.5), not more."""
    slack = 8 * np.finfo(np.float32).eps * (x ** 2).mean(0) + 1e-9
    assert np.all(np.abs(got ** 2 - x.var(0)) <= slack), (where, got, x.std(0))


def _check_vector_stats(got: dict, x: np.ndarray, where: str) -> None:
    """min/max/mean/std exactly (float32 rounding), quantiles within two of LeRobot's 5,000 bins."""
    assert got["count"] == [len(x)], where
    for key, want in (("min", x.min(0)), ("max", x.max(0)), ("mean", x.mean(0))):
        np.testing.assert_allclose(np.ravel(got[key]), want, rtol=1e-5, atol=1e-5, err_msg=f"{where} {key}")
    _check_std(np.ravel(got["std"]), x, where)
    # LeRobot's quantile q lies in the histogram bin (of 5,000 over [min, max]) of the ceil(q n)-th
    # smallest row: within one bin of that row's value
    width = (x.max(0) - x.min(0)) / 5000
    ordered = np.sort(x, axis=0)
    for key, q in (("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)):
        m = min(max(math.ceil(q * len(x) - 1e-9), 1), len(x))
        assert np.all(np.abs(np.ravel(got[key]) - ordered[m - 1]) <= 1.01 * width + 1e-6), (where, key)


def test_export_statistics_recomputed_from_its_own_columns(tmp_path):
    """Per episode (meta/episodes' stats/*) and for the dataset (stats.json): every column's numbers
    from that column as written (action its own, not the state's), the camera's from its decoded
    video, counts in frames; splits name the validation episodes."""
    demos, ds = _synthetic_export(tmp_path)
    episodes = pq.read_table(ds / EPISODES).to_pylist()
    stats = json.loads((ds / "meta/stats.json").read_text())
    cam = "observation.images.head"
    columns = ["observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index"]
    assert set(stats) == set(columns) | {cam}
    rows: dict[str, list] = {c: [] for c in columns}
    for ep in episodes:
        table = pq.read_table(ds / f"data/chunk-000/file-{ep['episode_index']:03d}.parquet")
        for c in columns:
            x = _column(table, c)
            rows[c].append(x)
            _check_vector_stats({k[len(f"stats/{c}/"):]: v for k, v in ep.items()
                                 if k.startswith(f"stats/{c}/")}, x, f"episode {ep['episode_index']} {c}")
        video = _decoded(ds / f"videos/{cam}/chunk-000/file-{ep['episode_index']:03d}.mp4") / 255.0
        assert ep[f"stats/{cam}/count"] == [len(video)]
        mean = np.ravel(ep[f"stats/{cam}/mean"])
        np.testing.assert_allclose(mean, video.reshape(-1, 3).mean(0), atol=0.01)   # AV1's loss, not more
        assert np.all(np.ravel(ep[f"stats/{cam}/min"]) <= mean) and np.all(mean <= np.ravel(ep[f"stats/{cam}/max"]))
    for c in columns:
        x = np.concatenate(rows[c])
        assert stats[c]["count"] == [len(x)]
        for key, want in (("min", x.min(0)), ("max", x.max(0)), ("mean", x.mean(0))):
            np.testing.assert_allclose(np.ravel(stats[c][key]), want, rtol=1e-5, atol=1e-5, err_msg=f"{c} {key}")
        _check_std(np.ravel(stats[c]["std"]), x, c)
        weights = np.array([len(r) for r in rows[c]]) / len(x)       # LeRobot's aggregate: count-weighted
        for q in ("q01", "q10", "q50", "q90", "q99"):
            per_episode = np.array([np.ravel(ep[f"stats/{c}/{q}"]) for ep in episodes])
            np.testing.assert_allclose(np.ravel(stats[c][q]), (per_episode * weights[:, None]).sum(0), rtol=1e-6)
    assert stats["action"]["max"] != stats["observation.state"]["max"] or \
        stats["action"]["mean"] != stats["observation.state"]["mean"]
    assert stats[cam]["count"] == [sum(ep["length"] for ep in episodes)]
    info = json.loads((ds / "meta/info.json").read_text())
    val = [ep["episode_index"] for ep in episodes if ep["pbdcae_split"] == "val"]
    assert val and info["splits"]["val"] == f"{min(val)}:{max(val) + 1}"
    assert info["splits"]["train"] == f"0:{min(val)}"


def test_exported_episode_offsets_read_back(tmp_path):
    """dataset_from_index / dataset_to_index are where LeRobot's loader finds each episode's rows."""
    _, ds = _synthetic_export(tmp_path)
    start = 0
    for ep in pq.read_table(ds / EPISODES).to_pylist():
        table = pq.read_table(ds / f"data/chunk-000/file-{ep['episode_index']:03d}.parquet")
        assert (ep["dataset_from_index"], ep["dataset_to_index"]) == (start, start + ep["length"])
        assert table["index"].to_pylist() == list(range(start, start + ep["length"]))
        start += ep["length"]
    assert json.loads((ds / "meta/info.json").read_text())["total_frames"] == start


def _in_export_order(demos: Path, ds: Path, what: str) -> np.ndarray:
    """The demonstrations' frames or gripper in the export's episode order (training ones first)."""
    order = [ep["pbdcae_episode"] for ep in pq.read_table(ds / EPISODES).to_pylist()]
    with open_demos(str(demos)) as d:
        return np.concatenate([d.frames(n) if what == "frames" else d.gripper[n] for n in order])


def _scale_gripper(root: Path, lo: float, hi: float) -> None:
    """Stores the export's 0..1 gripper as lo + g (hi - lo): another robot's units."""
    for path in sorted((root / "data").rglob("*.parquet")):
        def scaled(t: pa.Table) -> pa.Table:
            state = np.array(t["observation.state"].to_pylist(), np.float64)
            state[:, 12] = lo + state[:, 12] * (hi - lo)
            col = pa.FixedSizeListArray.from_arrays(pa.array(state.astype(np.float32).reshape(-1)), 13)
            return t.set_column(t.column_names.index("observation.state"), "observation.state", col)
        _rewrite(path, scaled)


@pytest.mark.parametrize("lo,hi", [(20.0, 80.0), (80.0, 20.0)], ids=["open-low", "open-high"])
def test_gripper_range_with_an_open_end_off_zero(lo, hi, tmp_path, capsys):
    """--gripper-range OPEN:CLOSED maps OPEN to 0 and CLOSED to 1, whichever is larger, and neither 0."""
    demos, ds = _synthetic_export(tmp_path)
    _scale_gripper(ds, lo, hi)
    out = tmp_path / "back.h5"
    assert main(["data", "import", "lerobot", str(ds), "-o", str(out), "--size", "48x64",
                 "--gripper-range", f"{lo:g}:{hi:g}"]) == 0
    g0 = _in_export_order(demos, ds, "gripper")
    _, _, g1, _ = load(out)
    np.testing.assert_allclose(g1, g0, atol=1e-5)
    assert g0.min() == 0.0 and g0.max() == 1.0              # both ends occur, so both ends are checked
    assert main(["data", "import", "lerobot", str(ds), "-o", str(tmp_path / "c.h5"), "--size", "48x64",
                 "--gripper-range", f"{hi:g}:{lo:g}"]) == 0   # the range turned round: open and closed swap
    _, _, g2, _ = load(tmp_path / "c.h5")
    np.testing.assert_allclose(g2, 1 - g0, atol=1e-5)


def test_named_state_it_cannot_map_is_refused(tmp_path, capsys):
    """13 values under other names are not taken by position: names must be given."""
    root = tmp_path / "ds"
    shutil.copytree(HEAD, root)
    _info(lambda i: i["features"]["observation.state"].update(
        names=[f"joint_{k}.pos" for k in range(12)] + ["gripper.pos"]))(root)
    out = tmp_path / "a.h5"
    capsys.readouterr()
    assert main(["data", "import", "lerobot", str(root), "-o", str(out), "--size", "72x96",
                 "--gripper-range", "0:1"]) == 2
    err = capsys.readouterr().err
    assert "--joint-names" in err and "joint_0.pos" in err and not out.exists()
    names = ",".join(f"joint_{k}.pos" for k in range(12))
    assert main(["data", "import", "lerobot", str(root), "-o", str(out), "--size", "72x96",
                 "--joint-names", names, "--gripper-name", "gripper.pos"]) == 0
    ref = np.load(HEAD / "reference.npz")
    assert np.array_equal(load(out)[1], ref["state"][:, :12])


def test_rate_is_kept_resampled_or_refused(tmp_path, capsys):
    out = tmp_path / "a.h5"
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(out), "--size", "72x96", "--rate", "5"]) == 0
    assert "at 5 Hz" in capsys.readouterr().out
    ref = np.load(HEAD / "reference.npz")
    _, joints, _, attrs = load(out)
    assert {a["rate_hz"] for a in attrs} == {5.0}
    starts = np.cumsum([0, 20, 24])                      # the fixture's episode lengths: 20, 24, 18
    want = np.concatenate([ref["state"][s:s + n:2, :12] for s, n in zip(starts, (20, 24, 18))])
    assert np.array_equal(joints, want)
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(tmp_path / "b.h5"), "--size", "72x96",
                 "--rate", "3"]) == 2
    err = capsys.readouterr().err
    assert "--rate 3" in err and "10 fps" in err and not (tmp_path / "b.h5").exists()
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(tmp_path / "b.h5"), "--size", "72x96",
                 "--rate", "20"]) == 2
    assert "--rate 20" in capsys.readouterr().err and not (tmp_path / "b.h5").exists()


def test_frames_of_another_size_are_announced(tmp_path, capsys):
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(tmp_path / "a.h5"), "--size", "64x64"]) == 0
    out = capsys.readouterr().out
    assert "note: observation.images.head frames of 72x96 centre-cropped to 72x72, resized to 64x64" in out
    assert main(["data", "import", "lerobot", str(HEAD), "-o", str(tmp_path / "b.h5"), "--size", "72x96"]) == 0
    assert "note:" not in capsys.readouterr().out


def _as_image_dataset(root: Path, demos: Path) -> None:
    """The export rewritten as LeRobot's use_videos=False writes: PNG bytes in the rows, no videos."""
    cam = "observation.images.head"
    episodes = pq.read_table(root / EPISODES)
    with open_demos(str(demos)) as d:
        frames = {ep["episode_index"]: d.frames(ep["pbdcae_episode"]) for ep in episodes.to_pylist()}
    for e in frames:
        path = root / f"data/chunk-000/file-{e:03d}.parquet"
        cells = []
        for f in frames[e]:
            buf = io.BytesIO()
            Image.fromarray(f).save(buf, format="PNG")
            cells.append({"bytes": buf.getvalue(), "path": f"frame_{len(cells):06d}.png"})
        _rewrite(path, lambda t: t.append_column(cam, pa.array(cells)))
    shutil.rmtree(root / "videos")
    keep = [c for c in episodes.column_names if not c.startswith("videos/")]
    pq.write_table(episodes.select(keep), root / EPISODES)

    def image_feature(info):
        info["features"][cam] = {"dtype": "image", "shape": info["features"][cam]["shape"],
                                 "names": ["height", "width", "channels"]}
        info["video_path"] = None
    _info(image_feature)(root)


def test_image_stored_dataset_is_read(tmp_path):
    demos, ds = _synthetic_export(tmp_path)
    _as_image_dataset(ds, demos)
    out = tmp_path / "back.h5"
    assert main(["data", "import", "lerobot", str(ds), "-o", str(out), "--size", "48x64"]) == 0
    assert np.array_equal(load(out)[0], _in_export_order(demos, ds, "frames"))    # PNG: bit for bit
