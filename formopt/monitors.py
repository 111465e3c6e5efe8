"""Run-time monitors: exact clearance of disc bodies to grid obstacles, UR deviations,
gaps between the robots' bodies.

Clearance is the exact Euclidean distance from a body centre to the union of the
obstacle squares (closed cells of the true map) and of the space outside the map. A
body of radius ``ρ`` collides when its clearance is ``< ρ`` (touching is not a collision,
as for the closed sets of the FLO construction).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from formopt.grid import OccupancyGrid

__all__ = ["UR_TOLERANCE_M", "ACCEL_TOLERANCE", "ObstacleDistance", "deviations", "robot_gaps",
           "robot_contacts"]

# Deviations are integrated exactly (matrix exponential, rounding < 1e-12 m) or, for
# unicycles, by RK4 (6e-7 m measured over 30 s of fast turning at dt = 0.01 s). One
# micrometre is above both and far below any physically meaningful excess.
UR_TOLERANCE_M = 1e-6
# Relative tolerance on acceleration limits: floating rounding of the planner's disc clip.
ACCEL_TOLERANCE = 1e-9

# Nearest-centre candidates fetched per point before falling back to a ball query.
_K_NEAREST = 24


class ObstacleDistance:
    """Exact distance from points to the obstacle squares of a mask and to the map's outside.

    Parameters
    ----------
    grid : OccupancyGrid
        Geometry (resolution, origin, shape).
    obstacles : bool array (rows, cols)
        Cells that are obstacles (usually :func:`formopt.sensing.true_obstacles`).
    """

    def __init__(self, grid: OccupancyGrid, obstacles: np.ndarray) -> None:
        self._grid = grid
        self._h = grid.resolution_m
        rows, cols = np.nonzero(obstacles)
        self._centers = grid.cell_center(rows, cols).reshape(-1, 2)
        self._tree = cKDTree(self._centers) if len(self._centers) else None

    def _to_squares(self, pts: np.ndarray) -> np.ndarray:
        if self._tree is None:
            return np.full(len(pts), np.inf)
        half = self._h / 2
        reach = self._h / math.sqrt(2)  # a square lies within h/sqrt(2) of its centre
        k = min(_K_NEAREST, len(self._centers))
        dc, idx = self._tree.query(pts, k=k)
        dc = dc.reshape(len(pts), k)
        idx = idx.reshape(len(pts), k)
        c = self._centers[idx]
        gap = np.maximum(np.abs(pts[:, None, :] - c) - half, 0.0)
        exact = np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)
        # A square whose centre is farther than d_nearest + reach cannot be closer than
        # the nearest centre's square; the k candidates suffice unless the k-th centre
        # is still within that bound.
        unsure = (k < len(self._centers)) & (dc[:, -1] <= dc[:, 0] + reach)
        for i in np.nonzero(unsure)[0]:
            near = self._tree.query_ball_point(pts[i], dc[i, 0] + reach + 1e-12)
            g = np.maximum(np.abs(pts[i] - self._centers[near]) - half, 0.0)
            exact[i] = min(exact[i], float(np.hypot(g[:, 0], g[:, 1]).min()))
        return exact

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance (...,) from points (..., 2) to the nearest obstacle; 0 outside the map."""
        pts = np.asarray(points, dtype=float)
        shape = pts.shape[:-1]
        flat = pts.reshape(-1, 2)
        x0, x1, y0, y1 = self._grid.extent
        border = np.minimum.reduce([flat[:, 0] - x0, x1 - flat[:, 0],
                                    flat[:, 1] - y0, y1 - flat[:, 1]])
        out = np.minimum(np.maximum(border, 0.0), self._to_squares(flat))
        return out.reshape(shape)


def deviations(positions: np.ndarray, leader_index: int, offsets: np.ndarray) -> np.ndarray:
    """``‖r_i − r_leader − D_i‖`` for trajectories (steps, n, 2) -> (steps, n)."""
    y = positions - positions[:, leader_index : leader_index + 1, :] - offsets[None]
    return np.hypot(y[..., 0], y[..., 1])


def robot_gaps(positions: np.ndarray, body_radius: np.ndarray) -> np.ndarray:
    """Gap between every two bodies, ``‖r_a − r_b‖ − ρ_a − ρ_b``: (steps, n, 2) -> (steps, P).

    Pairs ``a < b`` in ``numpy.triu_indices(n, 1)`` order (that of
    :attr:`formopt.certify.Certificate.pairs`); a negative gap is an overlap.
    """
    pos = np.asarray(positions, dtype=float)
    rho = np.asarray(body_radius, dtype=float)
    ia, ib = np.triu_indices(pos.shape[1], 1)
    d = pos[:, ia, :] - pos[:, ib, :]
    return np.hypot(d[..., 0], d[..., 1]) - (rho[ia] + rho[ib])[None, :]


def robot_contacts(positions: np.ndarray, body_radius: np.ndarray,
                   chunk_steps: int = 4096) -> tuple[int, float | None]:
    """``(robot_collisions, min_robot_gap_m)`` of a trajectory (steps, n, 2).

    ``robot_collisions`` counts (step, pair) with overlapping bodies (gap < 0; touching
    is not a collision, as for obstacles); ``min_robot_gap_m`` is the smallest gap over
    all steps and pairs, ``None`` for a single robot. Steps are processed in chunks so
    that memory stays ``O(chunk_steps · n²)``.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[-1] != 2:
        raise ValueError(f"robot_contacts: positions must be (steps, n, 2), got {pos.shape}")
    if pos.shape[1] < 2 or pos.shape[0] == 0:
        return 0, None
    collisions, smallest = 0, math.inf
    for k in range(0, pos.shape[0], chunk_steps):
        gaps = robot_gaps(pos[k:k + chunk_steps], body_radius)
        collisions += int(np.count_nonzero(gaps < 0))
        smallest = min(smallest, float(gaps.min()))
    return collisions, smallest
