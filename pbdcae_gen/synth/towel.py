"""The towel: a rectangle on the table that folds along a moving crease.

Fold-line model.  When a corner is grasped, its rest position A and its current
position C = (P, h) (P on the table plane, h its height) fix the crease: it is
perpendicular to P - A at distance s = (D^2 + h^2) / (2 D) from A (D = |P - A|),
which is where a sheet folds when one corner is carried to C while the rest
lies still.  With h = 0 this is the perpendicular bisector of A and P, the flat
fold.  The part of the towel on A's side of the crease (the flap) turns about
the crease by the angle phi with cos(phi) = 1 - D/s, sin(phi) = h/s, and bends
over a short zone next to the crease instead of kinking (cloth, not card).
Released, the flap falls to whichever side it leans to: flat on top of the
towel (folded, phi = pi) or back (unfolded, phi = 0).

Success criterion (measurable on the state): the towel lies folded and
released, and the folded corner rests within SUCCESS_FRACTION of the towel's
diagonal from its target (the diagonally opposite corner).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GRASP_RADIUS = 0.035        # m: the tip must come this close to a corner to grasp it
GRASP_HEIGHT = 0.035        # m: ... and be this low
SETTLE_DEG_PER_STEP = 30.0  # a released flap falls this fast
BEND_ZONE = 0.025           # m: width of the rounded crease of a lifted flap
THICKNESS = 0.004           # m: a folded flap lies this high
SUCCESS_FRACTION = 0.12


def clip_halfplane(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Convex polygon (K, 2) clipped to {x : x . normal <= offset} (Sutherland-Hodgman, one edge)."""
    out = []
    k = len(poly)
    if k == 0:
        return poly
    dist = poly @ normal - offset
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        da, db = dist[i], dist[(i + 1) % k]
        if da <= 0:
            out.append(a)
        if (da < 0 < db) or (db < 0 < da):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out).reshape(-1, 2)


@dataclass
class Towel:
    center: np.ndarray          # (2,) rest position of the towel centre on the table
    yaw: float                  # rad
    size: tuple                 # (length along its x, width along its y), m
    grasped: bool = False
    corner: int | None = None   # index of the corner being / having been folded
    corner_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))   # current position of that corner
    phi: float = 0.0            # flap angle, 0 flat unfolded .. pi folded flat
    crease: tuple | None = None # (u, s): unit direction A->P and crease distance from A

    def corners(self) -> np.ndarray:
        """(4, 2) rest positions of the corners, counter-clockwise."""
        a, b = self.size[0] / 2, self.size[1] / 2
        local = np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + self.center

    def diagonal(self) -> float:
        return float(np.hypot(*self.size))

    # ----------------------------------------------------------- manipulation
    def graspable_corner(self, tip: np.ndarray) -> int | None:
        """Index of the corner that a closing gripper at `tip` catches, or None."""
        if tip[2] > GRASP_HEIGHT:
            return None
        if self.corner is not None and self.phi > 0:          # folded/lifted: only the flap's corner is free
            cands = [self.corner]
        else:
            cands = range(4)
        best, best_d = None, GRASP_RADIUS
        for k in cands:
            pos = self.corner_pos[:2] if (k == self.corner and self.phi > 0) else self.corners()[k]
            d = float(np.hypot(*(pos - tip[:2])))
            if d <= best_d:
                best, best_d = k, d
        return best

    def update(self, tip: np.ndarray, closed: bool, was_closed: bool) -> None:
        """One control step: grasp on closing near a corner, follow the tip while
        held, let the flap fall when released."""
        if closed and not was_closed and not self.grasped:
            k = self.graspable_corner(tip)
            if k is not None:
                self.grasped, self.corner = True, k
        if self.grasped and not closed:
            self.grasped = False
        if self.grasped:
            self.corner_pos = np.array([tip[0], tip[1], max(float(tip[2]), 0.0)])
            self._fold_to_corner()
        elif self.corner is not None:
            self._settle()

    def _fold_to_corner(self) -> None:
        a = self.corners()[self.corner]
        p, h = self.corner_pos[:2], self.corner_pos[2]
        d = float(np.hypot(*(p - a)))
        if d < 1e-4:                                  # lifted straight up: crease towards the centre
            u = self.center - a
            u = u / np.linalg.norm(u)
        else:
            u = (p - a) / d
        s_max = 0.75 * self.diagonal()
        s = (d * d + h * h) / (2 * d) if d > 1e-4 else s_max
        s = min(s, s_max)
        self.crease = (u, s)
        self.phi = float(np.arctan2(h, s - d))          # angle of the carried corner about the crease

    def _settle(self) -> None:
        target = np.pi if self.phi > np.pi / 2 else 0.0
        step = np.radians(SETTLE_DEG_PER_STEP)
        self.phi = min(self.phi + step, np.pi) if target else max(self.phi - step, 0.0)
        if self.phi == 0.0:                             # fell back: the towel is flat again
            self.corner, self.crease = None, None
            return
        u, s = self.crease
        a = self.corners()[self.corner]
        along, height = self._bend(np.array([s]), self.phi)
        self.corner_pos = np.array([*(a + u * (s + along[0])), height[0]])

    # ------------------------------------------------------------- geometry
    @staticmethod
    def _bend(dist: np.ndarray, phi: float) -> tuple[np.ndarray, np.ndarray]:
        """Flap material at distance `dist` from the crease: (coordinate along u
        from the crease, height).  The direction of the sheet turns linearly from
        0 to phi over the bend zone, then stays at phi."""
        zone = max(BEND_ZONE * np.sin(phi), THICKNESS)
        if phi < 1e-6:
            return -dist, np.zeros_like(dist)
        k = phi / zone
        inside = np.minimum(dist, zone)
        along = -np.sin(k * inside) / k
        height = (1 - np.cos(k * inside)) / k
        rest = np.maximum(dist - zone, 0.0)
        along = along - rest * np.cos(phi)
        height = height + rest * np.sin(phi)
        if phi >= np.pi - 1e-6:
            height = np.maximum(height, THICKNESS)
        return along, height

    def parts(self, strips: int = 6) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """Surfaces to draw: (vertices (K, 3), unit normal (3,), back side up?) in
        painter's order, the flat part first, then the flap in strips."""
        rect = self.corners()
        if self.corner is None or self.crease is None or self.phi <= 0:
            return [(np.column_stack([rect, np.zeros(4)]), np.array([0.0, 0.0, 1.0]), False)]
        u, s = self.crease
        a = rect[self.corner]
        off = float(a @ u) + s                              # crease: x . u == off
        out = []
        base = clip_halfplane(rect, -u, -off)               # x . u >= off
        if len(base) >= 3:
            out.append((np.column_stack([base, np.zeros(len(base))]), np.array([0.0, 0.0, 1.0]), False))
        flap = clip_halfplane(rect, u, off)                 # x . u <= off
        if len(flap) < 3:
            return out
        depth = float(np.max(off - flap @ u))
        edges = np.linspace(0.0, depth, strips + 1)
        pieces = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            piece = clip_halfplane(clip_halfplane(flap, -u, -(off - hi)), u, off - lo)
            if len(piece) < 3:
                continue
            dist = off - piece @ u
            along, height = self._bend(dist, self.phi)
            xy = piece + np.outer(along + dist, u)          # move each point from -dist to `along`
            mid = 0.5 * (lo + hi)
            ang = self.phi * min(mid / max(BEND_ZONE * np.sin(self.phi), THICKNESS), 1.0)
            normal = np.array([*(u * np.sin(ang)), np.cos(ang)])
            back_up = ang > np.pi / 2
            # the side that faces up is the one seen and lit
            pieces.append((float(height.mean()), np.column_stack([xy, height]), -normal if back_up else normal, back_up))
        pieces.sort(key=lambda p: p[0])
        out.extend((v, n, back) for _, v, n, back in pieces)
        return out

    # --------------------------------------------------------------- status
    def target_corner(self) -> int:
        return (self.corner + 2) % 4 if self.corner is not None else -1

    def fold_error(self) -> float:
        """Distance (m) of the folded corner from its target, inf when nothing is folded."""
        if self.corner is None:
            return float("inf")
        target = self.corners()[self.target_corner()]
        return float(np.hypot(*(self.corner_pos[:2] - target)))

    def success(self) -> bool:
        return (not self.grasped and self.phi >= np.pi - 1e-6
                and self.fold_error() <= SUCCESS_FRACTION * self.diagonal())

    def state(self) -> dict:
        return {"grasped": self.grasped, "corner": -1 if self.corner is None else int(self.corner),
                "corner_pos": [float(v) for v in self.corner_pos], "phi_deg": float(np.degrees(self.phi)),
                "fold_error_m": self.fold_error(), "success": self.success()}
