"""Head camera and rasterization (Pillow draws the polygons and lines; numpy the rest).

The camera is a pinhole on the robot's head looking down at the table.  A frame
is: a background rendered once per scene (table, floor, lighting falloff,
vignette), the towel parts shaded by their normals (front and back side have
their own colours), both arms as links whose width follows perspective, the
right gripper's fingers opened by the gripper command, then sensor noise.
"""
from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

TABLE_X = (0.02, 0.75)      # table top extent, m (world frame of kinematics.py)
TABLE_Y = (-0.55, 0.55)


class Camera:
    def __init__(self, height: int, width: int, position, look_at, fov_deg: float):
        self.height, self.width = height, width
        self.position = np.asarray(position, dtype=np.float64)
        fwd = np.asarray(look_at, dtype=np.float64) - self.position
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        self.rot = np.stack([right, down, fwd])            # world -> camera (x right, y down, z forward)
        self.focal = 0.5 * max(height, width) / np.tan(np.radians(fov_deg) / 2)
        self.cx, self.cy = (width - 1) / 2, (height - 1) / 2

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixel coordinates (N, 2) and depth (N,)."""
        cam = (np.asarray(pts, dtype=np.float64) - self.position) @ self.rot.T
        z = np.maximum(cam[:, 2], 1e-3)
        return np.column_stack([self.cx + self.focal * cam[:, 0] / z, self.cy + self.focal * cam[:, 1] / z]), z

    def rays_to_table(self) -> tuple[np.ndarray, np.ndarray]:
        """For every pixel, where its ray meets the plane z = 0: (H, W, 2) points and a hit mask."""
        v, u = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        d_cam = np.stack([(u - self.cx) / self.focal, (v - self.cy) / self.focal, np.ones_like(u)], axis=-1)
        d = d_cam @ self.rot                                 # camera -> world directions
        t = -self.position[2] / np.minimum(d[..., 2], -1e-9)
        hit = d[..., 2] < -1e-9
        return self.position[:2] + d[..., :2] * t[..., None], hit


def render_background(cam: Camera, table_rgb, floor_rgb, light_xy, gain, vignette: float) -> np.ndarray:
    """Static part of the view as float32 (H, W, 3) in 0..255."""
    xy, hit = cam.rays_to_table()
    on_table = hit & (xy[..., 0] >= TABLE_X[0]) & (xy[..., 0] <= TABLE_X[1]) \
        & (xy[..., 1] >= TABLE_Y[0]) & (xy[..., 1] <= TABLE_Y[1])
    img = np.where(on_table[..., None], np.asarray(table_rgb, np.float64), np.asarray(floor_rgb, np.float64))
    falloff = 1.0 / (1.0 + 1.5 * np.sum((xy - np.asarray(light_xy)) ** 2, axis=-1))
    img = img * (0.55 + 0.45 * falloff)[..., None]
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    r2 = ((u - cam.cx) / cam.width) ** 2 + ((v - cam.cy) / cam.height) ** 2
    img = img * (1.0 - vignette * r2)[..., None] * np.asarray(gain)
    return np.clip(img, 0, 255).astype(np.float32)


def shade(rgb, normal, light_dir, ambient=0.45) -> tuple:
    lam = max(float(np.dot(normal, light_dir)), 0.0)
    c = np.asarray(rgb, np.float64) * (ambient + (1 - ambient) * lam)
    return tuple(int(v) for v in np.clip(c, 0, 255))


class Painter:
    """Draws one frame onto a copy of the background."""

    def __init__(self, cam: Camera, background: np.ndarray, noise_sigma: float, rng: np.random.Generator):
        self.cam = cam
        self.background = Image.fromarray(np.clip(background, 0, 255).astype(np.uint8))
        n = cam.height * cam.width * 3
        # a pool of sensor noise; each frame reads it at a random offset (cheap, deterministic per seed)
        self.noise = np.round(rng.normal(0.0, noise_sigma, size=n + 8191)).astype(np.int16)
        self.rng = rng
        self.scale = max(cam.height, cam.width) / 142.0

    def frame(self, towel_parts, towel_colors, arms: dict, gripper: float, light_dir, arm_rgb) -> np.ndarray:
        img = self.background.copy()
        draw = ImageDraw.Draw(img)
        front, back = towel_colors
        for verts, normal, back_up in towel_parts:
            px, _ = self.cam.project(verts)
            color = shade(back if back_up else front, normal, light_dir)
            draw.polygon([tuple(p) for p in px], fill=color)
        # farther arm first, so the nearer one covers it
        for side in sorted(arms, key=lambda s: -self.cam.project(arms[s]["wrist"][None])[1][0]):
            self._arm(draw, arms[side], gripper if side == "r" else 0.0, light_dir, arm_rgb)
        out = np.asarray(img, dtype=np.int16).reshape(-1)
        start = int(self.rng.integers(0, 8192))
        out = out + self.noise[start:start + out.size]
        return np.clip(out, 0, 255).astype(np.uint8).reshape(self.cam.height, self.cam.width, 3)

    def _width(self, point, metres):
        _, z = self.cam.project(point[None])
        return max(1, int(round(self.cam.focal * metres / z[0])))

    def _arm(self, draw, arm, gripper, light_dir, arm_rgb):
        pts = np.stack([arm["shoulder"], arm["elbow"], arm["wrist"], arm["tip"]])
        px, _ = self.cam.project(pts)
        links = [(0, 1, 0.055, 1.0), (1, 2, 0.045, 0.9), (2, 3, 0.03, 0.6)]
        for a, b, thick, tone in links:
            color = tuple(int(c * tone) for c in arm_rgb)
            draw.line([tuple(px[a]), tuple(px[b])], fill=color, width=self._width(pts[b], thick))
        # two fingers, 0.035 m apart when open, nearly touching when closed
        gap = 0.035 * (1.0 - np.clip(gripper, 0.0, 1.0)) + 0.006
        spread = arm["spread"]
        up = (arm["wrist"] - arm["tip"]) / np.linalg.norm(arm["wrist"] - arm["tip"])
        fingers = []
        for sgn in (-1.0, 1.0):
            fingers += [arm["tip"] + up * 0.045 + sgn * spread * 0.02, arm["tip"] + sgn * spread * gap / 2]
        fpx, _ = self.cam.project(np.stack(fingers))
        w = self._width(arm["tip"], 0.012)
        for i in (0, 2):
            draw.line([tuple(fpx[i]), tuple(fpx[i + 1])], fill=(40, 40, 45), width=w)
