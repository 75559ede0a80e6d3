"""Camera frame -> model input: centre-crop to the model's aspect ratio, then
resize (Pillow: a box reduction by the integer part of the scale, then bilinear over the
remaining factor < 2; both low-pass filter when shrinking) to H x W, RGB uint8.
Used by the importers and by the policy runtime, so recordings and live frames
go through the same steps."""
from __future__ import annotations

import numpy as np
from PIL import Image

from .errors import PbdcaeError


def center_crop_box(h: int, w: int, out_h: int, out_w: int) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) of the largest centred window with aspect out_w:out_h."""
    if w * out_h > h * out_w:                  # too wide: crop columns
        cw = max(1, round(h * out_w / out_h))
        left = (w - cw) // 2
        return left, 0, left + cw, h
    ch = max(1, round(w * out_h / out_w))
    top = (h - ch) // 2
    return 0, top, w, top + ch


def to_model_input(image, out_h: int, out_w: int, where: str = "frame") -> np.ndarray:
    """uint8 (H, W, 3) RGB or a PIL image -> uint8 (out_h, out_w, 3)."""
    if isinstance(image, Image.Image):
        img = image.convert("RGB")
    else:
        arr = np.asarray(image)
        if arr.dtype != np.uint8:
            raise PbdcaeError(f"{where}: dtype {arr.dtype}, expected uint8")
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=2)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise PbdcaeError(f"{where}: shape {arr.shape}, expected (H, W, 3) RGB")
        img = Image.fromarray(np.ascontiguousarray(arr[..., :3]))
    if img.size == (out_w, out_h):
        return np.asarray(img, dtype=np.uint8).copy()
    box = center_crop_box(img.size[1], img.size[0], out_h, out_w)
    # reducing_gap=1: box-reduce by floor(scale) first, then bilinear over what is left.  A 480x640 camera
    # frame takes ~0.45 ms this way against ~1.2 ms with reducing_gap=2, which filters the whole scale
    # bilinearly; the box step is itself a low-pass filter, so small detail still does not alias.
    return np.array(img.resize((out_w, out_h), Image.BILINEAR, box=box, reducing_gap=1.0), dtype=np.uint8)
