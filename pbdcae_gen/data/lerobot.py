"""LeRobot datasets in and out (issue 24; docs/format.md, "LeRobot datasets").

LeRobot itself pins a torch the project cannot take, so the format is read and written here with
pyarrow (parquet tables) and PyAV (mp4 video), following LeRobot's published layout:

v3.0 (lerobot >= 0.4): ``meta/info.json`` (fps, features, data_path and video_path templates),
  ``meta/episodes/chunk-CCC/file-FFF.parquet`` (one row per episode: length, its data file, per
  camera its video file and from_timestamp/to_timestamp inside it), ``meta/tasks.parquet``,
  ``data/chunk-CCC/file-FFF.parquet`` (one row per frame: the vector features, timestamp,
  frame_index, episode_index, index, task_index; several episodes per file) and
  ``videos/<camera key>/chunk-CCC/file-FFF.mp4`` (several episodes back to back).
v2.1 (lerobot 0.1 - 0.3): ``meta/episodes.jsonl`` and ``meta/tasks.jsonl``, one parquet file per
  episode at ``data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet`` and one mp4 per
  episode and camera, starting at time 0.

Import maps one LeRobot episode to one pbdcae episode; the vector feature `--state-key` supplies
the 12 joints and the gripper (by name, or the 13 values of a 13-vector in pbdcae's order), joints
in degrees unless `--joint-units rad`, the gripper linearly from `--gripper-range LO:HI` to 0..1.
Export writes v3.0 with one data and one video file per episode (AV1, as LeRobot records).
"""
from __future__ import annotations

import io
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from PIL import Image, UnidentifiedImageError

from ..common.atomic import staged_dir
from ..common.errors import PbdcaeError
from ..robot import GRIPPER_NAME, JOINT_NAMES, NUM_JOINTS
from .demofile import DemoWriter, open_demos
from . import lerobot_stats as lrstats
from .importers import _split
from .preprocess import center_crop_box, to_model_input

VERSIONS = ("v2.1", "v3.0")
TIME_TOLERANCE_S = 1e-4          # LeRobot's own tolerance_s between a timestamp and frame_index / fps
DEFAULT_CAMERA = "observation.images.head"
STATE_KEY, ACTION_KEY = "observation.state", "action"
EXPORT_CODEC, EXPORT_PIX_FMT = "libsvtav1", "yuv420p"     # LeRobot's default recording codec
EXPORT_GOP = 2                   # LeRobot's default: a key frame every 2 frames, for random access
DEFAULT_CRF = 30                 # LeRobot's default quality
MAX_CRF = 63                     # SVT-AV1's range


# ------------------------------------------------------------------ reading the layout
def _load_json(path: Path) -> dict:
    try:
        with open(path) as f:
            data = json.load(f)
    except FileNotFoundError:
        raise PbdcaeError(f"{path}: missing (expected a LeRobot dataset folder holding meta/info.json)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PbdcaeError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise PbdcaeError(f"{path}: expected a JSON object")
    return data


def _read_table(path: Path, columns=None) -> pa.Table:
    if not path.is_file():
        raise PbdcaeError(f"{path}: missing")
    try:
        return pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as exc:
        raise PbdcaeError(f"{path}: not a readable parquet table ({str(exc).splitlines()[0]})") from None


def _names(feature: dict) -> list[str] | None:
    """A feature's value names: a list, or LeRobot's older {"motors": [...]} form."""
    names = feature.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return names
    return None


@dataclass
class Episode:
    index: int
    length: int
    task: str
    data_file: Path
    video_file: Path
    video_from_s: float
    whole_video: bool = False      # v2.1: the video holds this episode alone, so extra frames are a mismatch
    from_index: int | None = None  # v3.0: the episode's rows are index from_index .. from_index + length - 1


def lerobot_home() -> Path:
    """Where LeRobot keeps datasets by repo id: $HF_LEROBOT_HOME, else $HF_HOME/lerobot, else
    ~/.cache/huggingface/lerobot (LeRobot's own rule)."""
    if os.environ.get("HF_LEROBOT_HOME"):
        return Path(os.environ["HF_LEROBOT_HOME"]).expanduser()
    return Path(os.environ.get("HF_HOME") or "~/.cache/huggingface").expanduser() / "lerobot"


def dataset_root(source: str | Path) -> Path:
    """A dataset folder, or a repo id ORG/NAME already on disk under lerobot_home() (nothing is
    downloaded: this machine reaches no hub)."""
    p = Path(source)
    if p.is_dir():
        return p
    if re.fullmatch(r"[\w.-]+/[\w.-]+", str(source)) and (lerobot_home() / str(source)).is_dir():
        return lerobot_home() / str(source)
    raise PbdcaeError(f"{source}: not a folder, nor a dataset ORG/NAME under {lerobot_home()} "
                      f"(expected a LeRobot dataset on disk; nothing is downloaded)")


class Dataset:
    """The parts of a LeRobot dataset that an import reads, checked as they are read."""

    def __init__(self, root: str | Path):
        self.root = dataset_root(root)
        self.info_path = self.root / "meta" / "info.json"
        info = _load_json(self.info_path)
        self.info = info
        self.version = info.get("codebase_version")
        if self.version not in VERSIONS:
            raise PbdcaeError(f"{self.info_path}: codebase_version {self.version!r}, expected one of "
                              f"{', '.join(VERSIONS)}")
        fps = info.get("fps")
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
            raise PbdcaeError(f"{self.info_path}: fps {fps!r}, expected a positive number")
        self.fps = float(fps)
        feats = info.get("features")
        if not isinstance(feats, dict) or not feats:
            raise PbdcaeError(f"{self.info_path}: features missing (expected an object of feature specs)")
        self.features = feats
        kinds = {k: v.get("dtype") for k, v in feats.items() if isinstance(v, dict)}
        self.videos = [k for k, d in kinds.items() if d == "video"]
        self.cameras = [k for k, d in kinds.items() if d in ("video", "image")]     # image: frames in the rows
        for field in ("data_path",) + (("video_path",) if self.videos else ()):
            if not isinstance(info.get(field), str):
                raise PbdcaeError(f"{self.info_path}: {field} {info.get(field)!r}, expected a path template")

    def camera(self, key: str | None) -> str:
        if key is None:
            if len(self.cameras) == 1:
                key = self.cameras[0]
            elif DEFAULT_CAMERA in self.cameras:
                key = DEFAULT_CAMERA
            else:
                raise PbdcaeError(f"{self.info_path}: {len(self.cameras)} camera features "
                                  f"({', '.join(self.cameras) or 'none'}); choose one with `camera`")
        if key not in self.cameras:
            raise PbdcaeError(f"camera {key}: not a camera (video or image) feature of {self.info_path} "
                              f"(it has {', '.join(self.cameras) or 'none'})")
        vfps = (self.features[key].get("info") or {}).get("video.fps")
        if vfps is not None and abs(float(vfps) - self.fps) > 1e-6:
            raise PbdcaeError(f"{self.info_path}: features.{key}.info.video.fps is {vfps}, but fps is "
                              f"{self.fps:g} (expected one frame rate)")
        return key

    def vector(self, key: str) -> tuple[int, list[str] | None]:
        spec = self.features.get(key)
        if not isinstance(spec, dict):
            vectors = [k for k, v in self.features.items() if isinstance(v, dict)
                       and str(v.get("dtype", "")).startswith("float")]
            raise PbdcaeError(f"state_key {key}: no such feature in {self.info_path} "
                              f"(float features: {', '.join(vectors) or 'none'})")
        shape = spec.get("shape")
        if not (isinstance(spec.get("dtype"), str) and spec["dtype"].startswith("float")
                and isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)):
            raise PbdcaeError(f"{self.info_path}: features.{key}: dtype {spec.get('dtype')!r}, shape {shape!r}; "
                              f"expected a float vector")
        return shape[0], _names(spec)

    def episodes(self, camera: str) -> list[Episode]:
        return self._episodes_v30(camera) if self.version == "v3.0" else self._episodes_v21(camera)

    def _path(self, template_field: str, **keys) -> Path:
        try:
            rel = self.info[template_field].format(**keys)
        except (KeyError, IndexError, ValueError) as exc:
            raise PbdcaeError(f"{self.info_path}: {template_field} {self.info[template_field]!r} does not fit "
                              f"{self.version} ({exc})") from None
        if Path(rel).is_absolute() or ".." in Path(rel).parts:     # a dataset's files lie inside it
            raise PbdcaeError(f"{self.info_path}: {template_field} {self.info[template_field]!r} leads outside "
                              f"the dataset folder")
        return self.root / rel

    def _episodes_v30(self, camera: str) -> list[Episode]:
        folder = self.root / "meta" / "episodes"
        files = sorted(folder.glob("chunk-*/file-*.parquet"))
        if not files:
            raise PbdcaeError(f"{folder}: no chunk-*/file-*.parquet (a v3.0 dataset lists its episodes there)")
        video = camera in self.videos
        cols = ["episode_index", "length", "tasks", "data/chunk_index", "data/file_index"] + (
            [f"videos/{camera}/chunk_index", f"videos/{camera}/file_index", f"videos/{camera}/from_timestamp"]
            if video else [])
        rows = []
        for f in files:
            t = _read_table(f)
            missing = [c for c in cols if c not in t.column_names]
            if missing:
                raise PbdcaeError(f"{f}: column(s) {', '.join(missing)} missing (expected LeRobot v3.0 episode metadata)")
            extra = [c for c in ("dataset_from_index",) if c in t.column_names]
            rows += t.select(cols + extra).to_pylist()
        return [self._episode_v30(r, camera, video) for r in sorted(rows, key=lambda r: r["episode_index"])]

    def _episode_v30(self, r: dict, camera: str, video: bool) -> Episode:
        task = r["tasks"][0] if r["tasks"] else ""       # an episode's tasks, by text, in v3.0
        video_file = self._path("video_path", video_key=camera, chunk_index=r[f"videos/{camera}/chunk_index"],
                                file_index=r[f"videos/{camera}/file_index"]) if video else None
        start = r.get("dataset_from_index")
        return Episode(int(r["episode_index"]), int(r["length"]), str(task),
                       self._path("data_path", chunk_index=r["data/chunk_index"], file_index=r["data/file_index"]),
                       video_file, float(r[f"videos/{camera}/from_timestamp"]) if video else 0.0,
                       from_index=None if start is None else int(start))

    def _episodes_v21(self, camera: str) -> list[Episode]:
        path = self.root / "meta" / "episodes.jsonl"
        try:
            lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
        except FileNotFoundError:
            raise PbdcaeError(f"{path}: missing (a v2.1 dataset lists its episodes there)") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise PbdcaeError(f"{path}: unreadable ({exc})") from None
        chunk = self.info.get("chunks_size", 1000)
        if not isinstance(chunk, int) or chunk < 1:
            raise PbdcaeError(f"{self.info_path}: chunks_size {chunk!r}, expected a positive integer")
        out = []
        for i, ln in enumerate(lines):
            try:
                r = json.loads(ln)
                e, n = int(r["episode_index"]), int(r["length"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                raise PbdcaeError(f"{path}: line {i + 1} is not an episode record "
                                  f"(expected episode_index and length)") from None
            keys = dict(episode_chunk=e // chunk, episode_index=e)
            video_file = self._path("video_path", video_key=camera, **keys) if camera in self.videos else None
            out.append(Episode(e, n, str((r.get("tasks") or [""])[0]), self._path("data_path", **keys),
                               video_file, 0.0, whole_video=True))
        return sorted(out, key=lambda ep: ep.index)


# ------------------------------------------------------------------ per episode
def _episode_rows(table: pa.Table, path: Path, ep: Episode, fps: float, state_key: str,
                  size: int) -> tuple[np.ndarray, pa.Table]:
    """The state vectors of one episode, (length, size) float64, checked against its metadata, and
    its rows in frame order."""
    for c in (state_key, "episode_index", "frame_index", "timestamp"):
        if c not in table.column_names:
            raise PbdcaeError(f"{path}: column {c} missing")
    try:
        return _checked_rows(table, path, ep, fps, state_key, size)
    except pa.ArrowException as exc:        # nulls, or columns of another type than LeRobot writes
        raise PbdcaeError(f"{path}: episode {ep.index}: unreadable columns ({str(exc).splitlines()[0]})") from None


def _checked_rows(table: pa.Table, path: Path, ep: Episode, fps: float, state_key: str,
                  size: int) -> tuple[np.ndarray, pa.Table]:
    rows = table.filter(pc.equal(table["episode_index"], ep.index))
    if rows.num_rows != ep.length:
        raise PbdcaeError(f"{path}: episode {ep.index} has {rows.num_rows} row(s), its metadata says length "
                          f"{ep.length} (frame-count mismatch)")
    order = np.argsort(rows["frame_index"].to_numpy())
    fi = rows["frame_index"].to_numpy()[order]
    if not np.array_equal(fi, np.arange(ep.length)):
        raise PbdcaeError(f"{path}: episode {ep.index}: frame_index is not 0..{ep.length - 1}")
    ts = rows["timestamp"].to_numpy().astype(np.float64)[order]
    bad = np.flatnonzero(np.abs(ts - fi / fps) > TIME_TOLERANCE_S)
    if bad.size:
        k = int(bad[0])
        raise PbdcaeError(f"{path}: episode {ep.index}, frame {k}: timestamp {ts[k]:.6f} s, expected "
                          f"{k / fps:.6f} (frame_index / fps at fps {fps:g}: recorded at another rate?)")
    _check_index(rows, path, ep, order)
    col = rows[state_key].combine_chunks()
    try:
        values = np.asarray(col.to_pylist(), dtype=np.float64)[order]
    except (TypeError, ValueError):
        raise PbdcaeError(f"{path}: column {state_key} does not hold {size} numbers per row") from None
    if values.shape != (ep.length, size):
        got = values.shape[1] if values.ndim == 2 else "no"
        raise PbdcaeError(f"{path}: column {state_key} has {got} values per row, meta/info.json says {size}")
    return values, rows.take(pa.array(order))


def _check_index(rows: pa.Table, path: Path, ep: Episode, order: np.ndarray) -> None:
    """v3.0's dataset_from_index is where LeRobot's loader finds an episode's rows by `index`."""
    if ep.from_index is None or "index" not in rows.column_names:
        return
    got = rows["index"].to_numpy()[order]
    want = np.arange(ep.from_index, ep.from_index + ep.length)
    if not np.array_equal(got, want):
        k = int(np.flatnonzero(got != want)[0])
        raise PbdcaeError(f"{path}: episode {ep.index}, frame {k}: index {int(got[k])}, but meta/episodes says "
                          f"dataset_from_index {ep.from_index} (expected index {int(want[k])})")


def decode_episode(ep: Episode, fps: float, height: int, width: int) -> np.ndarray:
    """The episode's `length` frames from its video, at model size: frame k is the one at
    from_timestamp + k / fps (LeRobot's own rule, within half a frame period)."""
    path = ep.video_file
    if not path.is_file():
        raise PbdcaeError(f"{path}: missing (the video of episode {ep.index})")
    frames = np.empty((ep.length, height, width, 3), np.uint8)
    seen = np.zeros(ep.length, bool)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise PbdcaeError(f"{path}: no video stream")
            stream = container.streams.video[0]
            rate = stream.average_rate or stream.guessed_rate
            if rate is not None and abs(float(rate) - fps) > 0.01 * fps:
                raise PbdcaeError(f"{path}: video at {float(rate):g} fps, meta/info.json says fps {fps:g}")
            if ep.video_from_s > 0 and stream.time_base is not None:
                container.seek(int(ep.video_from_s / stream.time_base), stream=stream, backward=True)
            for frame in container.decode(stream):
                if frame.time is None:
                    continue
                rel = (frame.time - ep.video_from_s) * fps
                k = int(round(rel))
                if k >= ep.length:
                    if ep.whole_video:
                        raise PbdcaeError(f"{path}: more frames than episode {ep.index}'s length {ep.length} "
                                          f"(frame-count mismatch)")
                    break
                if k < 0 or abs(rel - k) > 0.5 or seen[k]:
                    continue
                frames[k] = to_model_input(frame.to_ndarray(format="rgb24"), height, width, f"{path} frame {k}")
                seen[k] = True
    except av.FFmpegError as exc:
        raise PbdcaeError(f"{path}: not a readable video ({exc})") from None
    if not seen.all():
        raise PbdcaeError(f"{path}: {int(seen.sum())} frame(s) for episode {ep.index} from "
                          f"{ep.video_from_s:.3f} s, its metadata says length {ep.length} (frame-count mismatch)")
    return frames


@dataclass
class Mapping:
    """Where the 12 joints and the gripper sit in the state vector, and their units."""
    joints: list[int]
    gripper: int
    joint_scale: float
    gripper_lo: float
    gripper_hi: float


def motor_mapping(ds: Dataset, state_key: str, joint_names: list[str] | None, gripper_name: str | None,
                  joint_units: str, gripper_range: tuple[float, float]) -> Mapping:
    size, names = ds.vector(state_key)
    where = f"{ds.info_path}: features.{state_key}"

    def index(name: str, field: str) -> int:
        if names is None:
            raise PbdcaeError(f"{where} has no names; `{field}` cannot pick {name!r}")
        if name not in names:
            raise PbdcaeError(f"{field} {name!r}: not one of {where}'s names ({', '.join(names)})")
        return names.index(name)

    if joint_names is not None:
        if len(joint_names) != NUM_JOINTS:
            raise PbdcaeError(f"joint_names {','.join(joint_names)!r}: {len(joint_names)} name(s), "
                              f"expected {NUM_JOINTS} in model order")
        joints = [index(n, "joint_names") for n in joint_names]
    elif names is not None and all(n in names for n in JOINT_NAMES):
        joints = [names.index(n) for n in JOINT_NAMES]
    elif size == NUM_JOINTS + 1 and names is None:      # unnamed values: pbdcae's order is all there is
        joints = list(range(NUM_JOINTS))
    else:
        raise PbdcaeError(f"{where}: {size} values{' (' + ', '.join(names) + ')' if names else ''}; "
                          f"give `joint_names` (12, in model order) and `gripper_name`")
    if gripper_name is not None:
        gripper = index(gripper_name, "gripper_name")
    elif names is not None and GRIPPER_NAME in names:
        gripper = names.index(GRIPPER_NAME)
    elif size == NUM_JOINTS + 1 and joint_names is None and names is None:
        gripper = NUM_JOINTS
    else:
        raise PbdcaeError(f"{where}: no {GRIPPER_NAME!r}; give `gripper_name`")
    lo, hi = gripper_range
    if not (math.isfinite(lo) and math.isfinite(hi) and hi != lo):
        raise PbdcaeError(f"gripper_range {lo}:{hi}: expected two different finite numbers OPEN:CLOSED")
    return Mapping(joints, gripper, 180.0 / math.pi if joint_units == "rad" else 1.0, lo, hi)


def map_motors(values: np.ndarray, m: Mapping, where: str) -> tuple[np.ndarray, np.ndarray]:
    joints = values[:, m.joints] * m.joint_scale
    gripper = (values[:, m.gripper] - m.gripper_lo) / (m.gripper_hi - m.gripper_lo)
    for field, arr in (("joints", joints), ("gripper", gripper)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise PbdcaeError(f"{where}: {field} has {int(bad.sum())} NaN/inf value(s), first at frame {k}")
    out = np.flatnonzero((gripper < -1e-6) | (gripper > 1 + 1e-6))
    if out.size:
        k = int(out[0])
        raise PbdcaeError(f"{where}: gripper {values[k, m.gripper]:g} at frame {k} lies outside `gripper_range` "
                          f"{m.gripper_lo:g}:{m.gripper_hi:g} (open:closed)")
    return joints.astype(np.float32), np.clip(gripper, 0, 1).astype(np.float32)[:, None]


def image_frames(rows: pa.Table, ds: Dataset, ep: Episode, camera: str, height: int, width: int) -> np.ndarray:
    """An image-stored camera's frames (LeRobot's use_videos=False): PNG/JPEG bytes in the rows."""
    if camera not in rows.column_names:
        raise PbdcaeError(f"{ep.data_file}: column {camera} missing (an image feature's frames lie in the rows)")
    frames = np.empty((rows.num_rows, height, width, 3), np.uint8)
    for k, cell in enumerate(rows[camera].to_pylist()):
        where = f"{ep.data_file}: episode {ep.index}, frame {k}, {camera}"
        data = cell.get("bytes") if isinstance(cell, dict) else None
        if data is None and isinstance(cell, dict) and isinstance(cell.get("path"), str):
            rel = Path(cell["path"])
            if rel.is_absolute() or ".." in rel.parts:
                raise PbdcaeError(f"{where}: path {cell['path']!r} leads outside the dataset folder")
            try:
                data = (ds.root / rel).read_bytes()
            except OSError as exc:
                raise PbdcaeError(f"{where}: {ds.root / rel}: {exc.strerror or exc}") from None
        if not isinstance(data, bytes):
            raise PbdcaeError(f"{where}: no image bytes (expected LeRobot's {{bytes, path}} image cell)")
        try:
            with Image.open(io.BytesIO(data)) as img:
                frames[k] = to_model_input(img, height, width, where)
        except (UnidentifiedImageError, OSError) as exc:
            raise PbdcaeError(f"{where}: not a readable image ({exc})") from None
    return frames


def rate_step(fps: float, rate_hz: float) -> int:
    """Every how many frames to keep for `rate_hz` (0: the dataset's own rate): a whole divisor of
    fps, else refused (frames are not invented between recorded ones)."""
    if rate_hz == 0:
        return 1
    step = fps / rate_hz if rate_hz > 0 else 0
    if rate_hz > fps or abs(step - round(step)) > 1e-6:
        raise PbdcaeError(f"rate_hz {rate_hz:g}: the dataset's {fps:g} fps is not a whole multiple of it "
                          f"(expected 0 for {fps:g} Hz, or {fps:g}/N: {', '.join(f'{fps / n:g}' for n in (2, 3, 5))}, ...)")
    return int(round(step))


def check_totals(ds: Dataset, episodes: list[Episode]) -> None:
    """info.json's counts against the episodes its metadata lists (a count is never trusted alone)."""
    frames = sum(ep.length for ep in episodes)
    for field, have in (("total_episodes", len(episodes)), ("total_frames", frames)):
        got = ds.info.get(field)
        if got is None:
            continue
        if isinstance(got, bool) or not isinstance(got, int) or got != have:
            raise PbdcaeError(f"{ds.info_path}: {field} {got!r}, but the episode metadata lists "
                              f"{have} (expected the count of what is there)")


def _size_note(ds: Dataset, camera: str, height: int, width: int) -> str | None:
    shape = ds.features[camera].get("shape")
    if not (isinstance(shape, list) and len(shape) == 3 and all(isinstance(v, int) for v in shape)):
        return None
    h, w = (shape[1], shape[2]) if shape[0] == 3 and shape[2] != 3 else (shape[0], shape[1])
    if (h, w) == (height, width):
        return None
    left, top, right, bottom = center_crop_box(h, w, height, width)
    crop = "" if (bottom - top, right - left) == (h, w) else f"centre-cropped to {bottom - top}x{right - left}, "
    return f"note: {camera} frames of {h}x{w} {crop}resized to {height}x{width}"


def import_lerobot(sources, output: str, height: int, width: int, *, camera: str | None = None,
                   state_key: str = STATE_KEY, joint_names: list[str] | None = None,
                   gripper_name: str | None = None, joint_units: str = "deg",
                   gripper_range: tuple[float, float] = (0.0, 1.0), val_every: int = 3,
                   rate_hz: float = 0.0, force: bool = True, echo=print) -> dict:
    if len(sources) != 1:
        raise PbdcaeError("data import lerobot: give one LeRobot dataset folder")
    ds = Dataset(sources[0])
    cam = ds.camera(camera)
    mapping = motor_mapping(ds, state_key, joint_names, gripper_name, joint_units, gripper_range)
    step = rate_step(ds.fps, rate_hz)
    episodes = ds.episodes(cam)
    if not episodes:
        raise PbdcaeError(f"{ds.root}: no episodes")
    check_totals(ds, episodes)
    note = _size_note(ds, cam, height, width)
    if note:
        echo(note)
    total, table, table_path = 0, None, None
    with DemoWriter(output, height, width, force=force) as w:
        for i, ep in enumerate(episodes):
            if ep.data_file != table_path:     # v3.0 files hold many episodes: read each once in turn
                table, table_path = _read_table(ep.data_file), ep.data_file
            values, rows = _episode_rows(table, ep.data_file, ep, ds.fps, state_key, ds.vector(state_key)[0])
            joints, gripper = map_motors(values, mapping, f"{ep.data_file}: episode {ep.index}, {state_key}")
            frames = (decode_episode(ep, ds.fps, height, width) if ep.video_file is not None
                      else image_frames(rows, ds, ep, cam, height, width))
            w.add_episode(f"episode_{ep.index:06d}", frames[::step], joints[::step], gripper[::step],
                          rate_hz=ds.fps / step, source=f"lerobot:{ds.root}",
                          robot=str(ds.info.get("robot_type") or "unknown"),
                          split=_split(i, val_every), lerobot_episode_index=ep.index, task=ep.task,
                          lerobot_camera=cam)
            total += len(frames[::step])
    return {"episodes": len(episodes), "frames": total, "camera": cam, "version": ds.version,
            "rate_hz": ds.fps / step}


# ------------------------------------------------------------------ export
def _encode_video(path: Path, frames: np.ndarray, fps: int, crf: int) -> None:
    try:
        _encode(path, frames, fps, crf)
    except av.FFmpegError as exc:       # a full disk or an encoder refusing the size: one line, not a trace
        raise PbdcaeError(f"{path}: the {EXPORT_CODEC} encoder failed ({exc})") from None


def _encode(path: Path, frames: np.ndarray, fps: int, crf: int) -> None:
    with av.open(str(path), mode="w") as out:
        stream = out.add_stream(EXPORT_CODEC, rate=fps, options={"crf": str(crf), "g": str(EXPORT_GOP)})
        stream.width, stream.height = frames.shape[2], frames.shape[1]
        stream.pix_fmt = EXPORT_PIX_FMT
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def _check_crf(crf) -> None:
    if isinstance(crf, bool) or not isinstance(crf, int) or not 0 <= crf <= MAX_CRF:
        raise PbdcaeError(f"crf {crf!r}: expected a whole number 0..{MAX_CRF} (AV1 quality; LeRobot's default "
                          f"{DEFAULT_CRF})")


def _episode_order(demos) -> list[str]:
    """Training episodes first, then validation ones, so that info.json's splits are two ranges."""
    eps = demos.names()
    return [n for n in eps if demos.episode(n).split != "val"] + [n for n in eps if demos.episode(n).split == "val"]


def _splits(demos, eps: list[str]) -> dict[str, str]:
    n_train = sum(demos.episode(n).split != "val" for n in eps)
    out = {"train": f"0:{n_train}"}
    if n_train < len(eps):
        out["val"] = f"{n_train}:{len(eps)}"
    return out


def _export_rate(demos, data: str, eps: list[str]) -> int:
    rates = {round(demos.episode(n).rate_hz, 6) for n in eps}
    if len(rates) != 1:
        raise PbdcaeError(f"{data}: episodes at {len(rates)} different rates ({', '.join(map(str, sorted(rates)))} Hz); "
                          f"a LeRobot dataset has one fps")
    rate = rates.pop()
    if abs(rate - round(rate)) > 1e-6 or round(rate) < 1:
        raise PbdcaeError(f"{data}: rate_hz {rate:g}, expected a whole number of frames per second (LeRobot's fps)")
    return int(round(rate))


def _episode_table(state: np.ndarray, e: int, start: int, t_idx: int, fps: int) -> pa.Table:
    """One episode's rows: action = the next step's state (the last step repeats its own)."""
    n, width = state.shape
    action = np.concatenate([state[1:], state[-1:]], axis=0)
    return pa.table({
        STATE_KEY: pa.FixedSizeListArray.from_arrays(pa.array(state.reshape(-1)), width),
        ACTION_KEY: pa.FixedSizeListArray.from_arrays(pa.array(action.reshape(-1)), width),
        "timestamp": pa.array((np.arange(n) / fps).astype(np.float32)),
        "frame_index": pa.array(np.arange(n, dtype=np.int64)),
        "episode_index": pa.array(np.full(n, e, np.int64)),
        "index": pa.array(np.arange(start, start + n, dtype=np.int64)),
        "task_index": pa.array(np.full(n, t_idx, np.int64)),
    })


def table_stats(table: pa.Table) -> dict[str, dict[str, np.ndarray]]:
    """Every numeric column's statistics (LeRobot computes them for all but strings and frames)."""
    out = {}
    for name in table.column_names:
        col = table[name].combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            values = col.flatten().to_numpy().reshape(len(col), col.type.list_size)
        else:
            values = col.to_numpy()
        out[name] = lrstats.vector_stats(values)
    return out


def _flat_stats(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    """meta/episodes' stats/FEATURE/STAT columns, as LeRobot's writer flattens them."""
    return {f"stats/{feat}/{k}": np.asarray(v).tolist() for feat, s in stats.items() for k, v in s.items()}


def _features(camera: str, h: int, w: int, fps: int, names: list[str]) -> dict:
    scalar = {"dtype": "int64", "shape": [1], "names": None}
    return {
        camera: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                 "info": {"video.height": h, "video.width": w, "video.codec": "av1",
                          "video.pix_fmt": EXPORT_PIX_FMT, "video.is_depth_map": False,
                          "video.fps": fps, "video.channels": 3, "has_audio": False}},
        STATE_KEY: {"dtype": "float32", "shape": [len(names)], "names": names},
        ACTION_KEY: {"dtype": "float32", "shape": [len(names)], "names": names},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": scalar, "episode_index": scalar, "index": scalar, "task_index": scalar,
    }


def _write_episode(demos, name: str, e: int, start: int, root: Path, camera: str, fps: int, crf: int,
                   tasks: dict[str, int]) -> tuple[dict, dict]:
    """Writes episode e's data file and video; returns its meta/episodes row and its statistics."""
    task = str(demos.attrs(name).get("task") or "fold the towel")
    t_idx = tasks.setdefault(task, len(tasks))
    state = np.concatenate([demos.joints[name], demos.gripper[name]], axis=1).astype(np.float32)
    n = len(state)
    chunk, file = divmod(e, 1000)
    data_path = root / f"data/chunk-{chunk:03d}/file-{file:03d}.parquet"
    video_path = root / f"videos/{camera}/chunk-{chunk:03d}/file-{file:03d}.mp4"
    data_path.parent.mkdir(parents=True, exist_ok=True)
    video_path.parent.mkdir(parents=True, exist_ok=True)
    table = _episode_table(state, e, start, t_idx, fps)
    pq.write_table(table, data_path)
    frames = demos.frames(name)
    _encode_video(video_path, frames, fps, crf)
    stats = table_stats(table)
    stats[camera] = lrstats.image_stats(frames)
    row = {"episode_index": e, "tasks": [task], "length": n,
           "data/chunk_index": chunk, "data/file_index": file,
           "dataset_from_index": start, "dataset_to_index": start + n,
           f"videos/{camera}/chunk_index": chunk, f"videos/{camera}/file_index": file,
           f"videos/{camera}/from_timestamp": 0.0, f"videos/{camera}/to_timestamp": n / fps,
           "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
           "pbdcae_episode": name, "pbdcae_split": demos.episode(name).split}
    row.update(_flat_stats(stats))
    return row, stats


def export_lerobot(data: str, output: str, *, camera: str = DEFAULT_CAMERA, crf: int = DEFAULT_CRF,
                   force: bool = False) -> dict:
    """demos.h5 -> a LeRobot v3.0 dataset folder (docs/format.md): observation.state = the 12 joints
    (degrees) and the gripper (0..1), action = the next step's state (the last step repeats its own),
    one camera, one data file and one AV1 video per episode, training episodes first; statistics
    per episode (meta/episodes' stats/*) and for the dataset (meta/stats.json) as LeRobot's."""
    if not isinstance(camera, str) or not re.fullmatch(r"[A-Za-z0-9_][\w.-]*", camera):   # it names a folder
        raise PbdcaeError(f"camera {camera!r}: expected a feature name such as {DEFAULT_CAMERA} "
                          f"(letters, digits, '_', '.', '-')")
    _check_crf(crf)
    if os.path.lexists(output) and not force:
        raise PbdcaeError(f"{output}: already exists (use `force` to replace it)")
    if os.path.lexists(output) and not os.path.isdir(output):
        raise PbdcaeError(f"{output}: is a file (expected a folder for the LeRobot dataset)")
    names = list(JOINT_NAMES) + [GRIPPER_NAME]
    with open_demos(data) as demos:
        eps = _episode_order(demos)
        fps = _export_rate(demos, data, eps)
        tasks: dict[str, int] = {}
        ep_rows, ep_stats, start = [], [], 0
        with staged_dir(output, replace=force) as tmp:
            root = Path(tmp)
            for e, name in enumerate(eps):
                row, stats = _write_episode(demos, name, e, start, root, camera, fps, crf, tasks)
                ep_rows.append(row)
                ep_stats.append(stats)
                start += row["length"]
            meta = root / "meta"
            (meta / "episodes/chunk-000").mkdir(parents=True)
            pq.write_table(pa.Table.from_pylist(ep_rows), meta / "episodes/chunk-000/file-000.parquet")
            pq.write_table(_tasks_table(tasks), meta / "tasks.parquet")
            info = {"codebase_version": "v3.0", "robot_type": "pbdcae", "total_episodes": len(eps),
                    "total_frames": int(start), "total_tasks": len(tasks), "chunks_size": 1000,
                    "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": fps,
                    "splits": _splits(demos, eps),
                    "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
                    "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
                    "features": _features(camera, demos.height, demos.width, fps, names)}
            (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n")
            stats = {feat: lrstats.aggregate([s[feat] for s in ep_stats]) for feat in ep_stats[0]}
            (meta / "stats.json").write_text(json.dumps(lrstats.to_json(stats), indent=4) + "\n")
    return {"episodes": len(eps), "frames": int(start), "fps": fps}


def _tasks_table(tasks: dict[str, int]) -> pa.Table:
    """meta/tasks.parquet as LeRobot writes it: a pandas frame indexed by the task text with one
    column task_index.  The pandas metadata makes the text the index again when LeRobot reads it
    with pandas (without it, LeRobot's items carry the row number as their task)."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
                     "numpy_type": "object", "metadata": None}],
        "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.0.0"}
    table = pa.table({"task_index": pa.array(list(tasks.values()), pa.int64()),
                      "__index_level_0__": pa.array(list(tasks), pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
