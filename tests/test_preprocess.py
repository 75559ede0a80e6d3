"""The one preprocessing (pbdcae_board/preprocess.py): Pillow's BILINEAR resize of the centre crop,
bit for bit, the same bytes one frame at a time or batched, through the importers' entry
(data/preprocess.py) and through training's loader.  The PC policy and the deploy folder's loop
are compared with the loader in tests/test_deploy.py (it has the trained policy and its deploy)."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from pbdcae_board.preprocess import Resizer, center_crop_box, resize_frames
from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.data.loader import FrameDataset
from pbdcae_gen.data.preprocess import to_model_input
from pbdcae_gen.data.synthesize import synthesize

SIZES = ((480, 640), (640, 480), (300, 200), (97, 131), (24, 23), (23, 21), (10, 7), (1, 5), (213, 284), (37, 29))
OUTS = ((23, 21), (142, 142), (19, 17), (48, 64))


def _pillow(img: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    left, top, right, bottom = center_crop_box(img.shape[0], img.shape[1], out_h, out_w)
    return np.asarray(Image.fromarray(img[top:bottom, left:right]).resize((out_w, out_h), Image.BILINEAR))


@pytest.mark.parametrize("out", OUTS)
def test_resize_is_pillows_bilinear_of_the_centre_crop_bit_for_bit(out):
    rng = np.random.default_rng(sum(out))
    for shape in SIZES:
        noise = rng.integers(0, 256, shape + (3,), dtype=np.uint8)
        ramp = (np.cumsum(rng.integers(0, 40, shape + (3,)), axis=1) % 256).astype(np.uint8)
        for img in (noise, ramp, np.full_like(noise, 255), np.zeros_like(noise)):
            assert np.array_equal(resize_frames(img, *out), _pillow(img, *out)), (shape, out)


def test_a_batch_gives_each_frames_bytes_and_a_model_size_frame_passes_through():
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (7, 97, 131, 4), dtype=np.uint8)           # RGBA: alpha dropped
    r = Resizer(23, 21)
    batch = r.batch(frames)
    assert batch.shape == (7, 23, 21, 3) and batch.dtype == np.uint8 and batch.flags.c_contiguous
    assert all(np.array_equal(batch[i], r.to_input(f)) for i, f in enumerate(frames))
    assert np.array_equal(resize_frames(frames.reshape(7, 1, 97, 131, 4), 23, 21)[:, 0], batch)
    same = rng.integers(0, 256, (23, 21, 3), dtype=np.uint8)
    out = r.to_input(same)
    assert np.array_equal(out, same) and out is not same
    for bad in (same.astype(np.float32), same[..., :2], same[0]):
        with pytest.raises(ValueError, match="expected uint8"):
            r.to_input(bad)


def test_the_importers_entry_is_the_boards_function_for_every_input_form():
    rng = np.random.default_rng(2)
    raw = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    want = Resizer(23, 21).to_input(raw)
    assert np.array_equal(to_model_input(raw, 23, 21), want)
    assert np.array_equal(to_model_input(Image.fromarray(raw), 23, 21), want)
    assert np.array_equal(to_model_input(np.dstack([raw, raw[..., :1]]), 23, 21), want)
    frozen = raw.copy()
    frozen.flags.writeable = False
    assert np.array_equal(to_model_input(frozen, 23, 21), want)
    assert np.array_equal(to_model_input(raw[:, :, ::-1], 23, 21), Resizer(23, 21).to_input(raw[:, :, ::-1].copy()))
    grey = raw[..., 0]
    assert np.array_equal(to_model_input(grey, 23, 21), Resizer(23, 21).to_input(np.dstack([grey] * 3)))
    with pytest.raises(PbdcaeError, match="cam: dtype float32"):
        to_model_input(raw.astype(np.float32), 23, 21, "cam")


def test_training_loader_brings_odd_frames_to_the_model_size_as_the_board_does(tmp_path):
    path = tmp_path / "odd.h5"
    synthesize(str(path), 3, seed=4, height=37, width=29, length=30, progress=False)
    ram = FrameDataset(str(path), "train", 23, 21)
    disk = FrameDataset(str(path), "train", 23, 21, ram_cache_bytes=0)
    assert ram._ram is not None and disk._ram is None and len(ram) == len(disk)
    with DemoFile(str(path)) as d:
        raw = np.concatenate([d.frames(n) for n in d.names("train")])
    want = Resizer(23, 21).batch(raw)
    idx = [len(ram) - 1, 3, 0, 3, len(ram) // 2]
    for got in (ram.__getitems__(idx), disk.__getitems__(idx), [disk[i] for i in idx]):
        assert np.array_equal(np.stack([g.numpy() for g in got]), want[idx])
