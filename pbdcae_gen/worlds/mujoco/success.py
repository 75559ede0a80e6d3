"""The physical success test of the MuJoCo world, on the cloth's vertices.

The task is the demonstrator's: the corner nearest to the right arm (synth/script.py's
grasp_corner_index, on the towel at rest) is carried over the towel onto the diagonally
opposite corner.  A fold succeeds when, at the end of the episode,
  - the gripper holds nothing,
  - the carried corner lies within CORNER_TOL of the towel's diagonal (at rest) from the
    opposite corner (3-D distance): 12 %, the fold-line world's criterion (synth/towel.py), and
  - the folded half lies on the other: the mean 3-D distance of the flap's vertices to their
    mirror images is at most MIRROR_TOL of the diagonal, 12 % too.  The flap is the towel on the carried corner's side
    of the fold line (the perpendicular bisector of the two corners at rest); a flap vertex's
    mirror image is the material point of the other half where a perfect flat fold puts it
    (its rest position reflected across the fold line), at that point's current position
    (bilinear on the grid).  This is the fold metric of cloth benchmarks such as SoftGym
    (particles of the folded half against their mirrored counterparts), on the grid.
"""
from __future__ import annotations

import numpy as np

from ...synth.script import grasp_corner_index

# A good physical fold leaves a soft crease roll: the scripted operator's folds of 150 scenes measure
# 0.2-3.4 cm corner and 1.4-3.5 cm mirror error on 28-38 cm diagonals; an unfolded towel 29-37 cm and
# 12-15 cm (docs/demonstrator.md).
CORNER_TOL = 0.12
MIRROR_TOL = 0.12
CRITERION = (f"released, carried corner within {CORNER_TOL:.2f} x diagonal of the opposite corner, flap vertices "
             f"within {MIRROR_TOL:.2f} x diagonal of their mirror images on average")


def grid_corners(n: int) -> list[tuple[int, int]]:
    """Grid indices of the four corners, in the order of a walk round the grid."""
    return [(0, 0), (n - 1, 0), (n - 1, n - 1), (0, n - 1)]


def carried_corner(rest: np.ndarray) -> int:
    """Which of grid_corners the task carries: the fold-line world's rule on the rest corners."""
    n = rest.shape[0]
    return grasp_corner_index(np.array([rest[i, j, :2] for i, j in grid_corners(n)]))


def _material(rest: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Grid coordinates (K, 2), fractional, of table points xy (K, 2) on the towel at rest."""
    n = rest.shape[0]
    o = rest[0, 0, :2]
    ei, ej = rest[n - 1, 0, :2] - o, rest[0, n - 1, :2] - o      # the grid's two edge vectors
    basis = np.linalg.inv(np.column_stack([ei, ej]))
    return ((xy - o) @ basis.T) * (n - 1)


def _bilinear(grid: np.ndarray, ij: np.ndarray) -> np.ndarray:
    n = grid.shape[0]
    ij = np.clip(ij, 0.0, n - 1.0)
    i0 = np.minimum(np.floor(ij).astype(int), n - 2)
    f = ij - i0
    g = lambda di, dj: grid[i0[:, 0] + di, i0[:, 1] + dj]      # noqa: E731
    return ((1 - f[:, :1]) * (1 - f[:, 1:]) * g(0, 0) + f[:, :1] * (1 - f[:, 1:]) * g(1, 0)
            + (1 - f[:, :1]) * f[:, 1:] * g(0, 1) + f[:, :1] * f[:, 1:] * g(1, 1))


def mirror_distance(now: np.ndarray, rest: np.ndarray, corner: int) -> float:
    """Mean distance (m) of the flap's vertices to their mirror images (module docstring)."""
    n = rest.shape[0]
    corners = grid_corners(n)
    a, c = rest[corners[corner]][:2], rest[corners[(corner + 2) % 4]][:2]
    u = (c - a) / np.linalg.norm(c - a)
    mid = 0.5 * (a + c)
    flat = rest.reshape(-1, 3)[:, :2]
    side = (flat - mid) @ u
    spacing = np.linalg.norm(rest[1, 0, :2] - rest[0, 0, :2])
    flap = side < -0.25 * spacing
    mirrored = flat[flap] - 2.0 * side[flap, None] * u
    ij = _material(rest, mirrored)
    inside = np.all((ij >= -0.25) & (ij <= n - 0.75), axis=1)   # a non-square towel's flap overhangs
    if not inside.any():
        return float("inf")
    targets = _bilinear(now, ij[inside])
    return float(np.mean(np.linalg.norm(now.reshape(-1, 3)[flap][inside] - targets, axis=1)))


def fold_outcome(now: np.ndarray, rest: np.ndarray, held: bool) -> dict:
    """The success test on the grid of vertices now (n, n, 3) and at rest (n, n, 3)."""
    n = rest.shape[0]
    k = carried_corner(rest)
    corners = grid_corners(n)
    corner_err = float(np.linalg.norm(now[corners[k]] - now[corners[(k + 2) % 4]]))
    mirror = mirror_distance(now, rest, k)
    lift = float(now[corners[k]][2])
    diagonal = float(np.linalg.norm(rest[corners[k]][:2] - rest[corners[(k + 2) % 4]][:2]))
    return {"success": bool(not held and corner_err <= CORNER_TOL * diagonal and mirror <= MIRROR_TOL * diagonal),
            "diagonal_m": diagonal,
            "corner_error_m": corner_err, "mirror_error_m": mirror, "held": bool(held),
            "corner": k, "corner_height_m": lift, "criterion": CRITERION}


def oracle_features(now: np.ndarray, rest: np.ndarray, held: bool) -> np.ndarray:
    """The oracle's 7 numbers (synth/oracle.py FEATURE_NAMES) from the cloth: the carried corner
    now (x, y, z), the opposite corner now (x, y), held, and the fold's progress (1 - the corner
    error over the diagonal, clipped to 0..1)."""
    n = rest.shape[0]
    k = carried_corner(rest)
    corners = grid_corners(n)
    c, t = now[corners[k]], now[corners[(k + 2) % 4]]
    diagonal = np.linalg.norm(rest[corners[k]][:2] - rest[corners[(k + 2) % 4]][:2])
    progress = np.clip(1.0 - np.linalg.norm(c - t) / diagonal, 0.0, 1.0)
    return np.array([c[0], c[1], c[2], t[0], t[1], float(held), progress], np.float32)
