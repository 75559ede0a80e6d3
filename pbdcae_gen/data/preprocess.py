"""Camera frame -> model input on the PC: the board's preprocessing (pbdcae_board/preprocess.py:
centre crop to the model's aspect ratio, Pillow's BILINEAR resize in integers), with the PC's
inputs around it (PIL images, grey and RGBA frames) and its errors.  Used by the importers, and
through the board's resize by training's loader and the policy runtime, so recordings, training
batches and live frames are the same bytes."""
from __future__ import annotations

import numpy as np
from PIL import Image

from pbdcae_board.preprocess import center_crop_box, resize_frames   # the one definition

from ..common.errors import PbdcaeError

__all__ = ["center_crop_box", "to_model_input"]


def to_model_input(image, out_h: int, out_w: int, where: str = "frame") -> np.ndarray:
    """uint8 (H, W, 3) RGB or a PIL image -> uint8 (out_h, out_w, 3)."""
    if isinstance(image, Image.Image):
        arr = np.asarray(image.convert("RGB"))
    else:
        arr = np.asarray(image)
        if arr.dtype != np.uint8:
            raise PbdcaeError(f"{where}: dtype {arr.dtype}, expected uint8")
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=2)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise PbdcaeError(f"{where}: shape {arr.shape}, expected (H, W, 3) RGB")
    return resize_frames(arr, out_h, out_w)
