"""A 360° range sensor over the true map, and the bookkeeping of what is known.

Rays are cast from each sensing robot over the **true** occupancy grid. A ray stops at
the first occupied cell it samples (that cell becomes known as occupied) or at the
sensor's range; every cell sampled before becomes known as free. The robots' map is
:class:`KnownMap`: the true state of every revealed cell, ``unknown`` elsewhere. See
``docs/theory/sensing.md`` for what the safety argument assumes.

Sampling: ``ceil(2π R / h)`` rays (adjacent rays at most one cell apart at the full
range, so a cell within range subtends at least the angle between two rays) sampled
every ``h/3`` along the ray. A cell grazed by a ray for less than ``h/3`` may be
missed; it then stays unknown, which is conservative (unknown counts as occupied for
safety). A revealed cell always shows its true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formopt.grid import OccupancyGrid

__all__ = ["RangeSensor", "KnownMap", "sensor_footprint", "true_obstacles"]


def true_obstacles(grid: OccupancyGrid) -> np.ndarray:
    """Cells that are obstacles in the true world: occupied, or unknown in the map file.

    A map file's own unknown cells are never free ground truth; they count as occupied.
    """
    return grid.occupied | grid.unknown


@dataclass(frozen=True, eq=False)
class RangeSensor:
    """A 360° range sensor: precomputed ray directions and sample distances.

    Parameters
    ----------
    range_m : float
        Maximum range, m.
    resolution_m : float
        Cell size of the map it scans, m (sets the angular and radial sampling).
    """

    range_m: float
    resolution_m: float

    def __post_init__(self) -> None:
        h = float(self.resolution_m)
        n_rays = max(8, math.ceil(2 * math.pi * self.range_m / h))
        ang = np.linspace(0.0, 2 * math.pi, n_rays, endpoint=False)
        dist = np.arange(0.0, self.range_m + 1e-12, h / 3)
        if dist[-1] < self.range_m:
            dist = np.append(dist, self.range_m)
        # Sample offsets in cell units, computed once: a scan only adds the origin.
        object.__setattr__(self, "_dx", dist[None, :] * np.cos(ang)[:, None] / h)
        object.__setattr__(self, "_dy", dist[None, :] * np.sin(ang)[:, None] / h)

    @property
    def n_rays(self) -> int:
        """Number of rays per scan."""
        return self._dx.shape[0]  # type: ignore[attr-defined]

    def scan(self, truth: np.ndarray, grid: OccupancyGrid, origin_xy: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Cells seen from ``origin_xy`` (2,): boolean masks (rows, cols) of free and of
        occupied cells seen. ``truth`` is the true obstacle mask; rays stop outside the map.
        """
        rows, cols = grid.shape
        # The origin in cell units, plus the samples' precomputed offsets (cells).
        v, u = grid.cell_coords(np.asarray(origin_xy, dtype=float))
        col = np.floor(u + self._dx).astype(np.int64)  # type: ignore[attr-defined]
        row = np.floor(v + self._dy).astype(np.int64)  # type: ignore[attr-defined]
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        flat = row * cols + col
        sentinel = rows * cols  # one extra "obstacle" cell stands for the outside
        flat[~inside] = sentinel
        blocked = np.append(truth.ravel(), True)
        hit = blocked[flat]
        n_samples = hit.shape[1]
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), n_samples)
        before = np.arange(n_samples)[None, :] < first[:, None]
        seen = np.zeros(sentinel + 1, dtype=bool)
        seen[flat[before]] = True
        stop = first < n_samples
        occ = np.zeros(sentinel + 1, dtype=bool)
        occ[flat[stop, first[stop]]] = True
        return seen[:-1].reshape(rows, cols), occ[:-1].reshape(rows, cols)


def sensor_footprint(grid: OccupancyGrid, center_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """Mask of cells whose centre lies within ``radius_m`` of ``center_xy`` (for tests)."""
    rows, cols = np.indices(grid.shape)
    c = grid.cell_center(rows, cols)
    return np.hypot(c[..., 0] - center_xy[0], c[..., 1] - center_xy[1]) <= radius_m


class KnownMap:
    """What the robots know: a growing set of revealed cells of the true map.

    Mutable on purpose (it is the simulator's memory); every view it hands out
    (:meth:`grid`) is a frozen :class:`OccupancyGrid`.
    """

    def __init__(self, truth_grid: OccupancyGrid, known: np.ndarray | None = None) -> None:
        self._grid = truth_grid
        self._truth = true_obstacles(truth_grid)
        self._known = (np.zeros(truth_grid.shape, dtype=bool) if known is None
                       else np.array(known, dtype=bool))
        self._view: OccupancyGrid | None = None

    @property
    def known(self) -> np.ndarray:
        """Read-only copy of the revealed-cell mask."""
        out = self._known.copy()
        out.setflags(write=False)
        return out

    @property
    def known_fraction(self) -> float:
        """Fraction of the map's cells revealed so far."""
        return float(self._known.mean())

    def reveal(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mark the cells of a boolean mask as known; return (rows, cols) of the newly known."""
        new = np.asarray(mask, dtype=bool) & ~self._known
        if new.any():
            self._known |= new
            self._view = None
        return np.nonzero(new)

    def sense(self, sensor: RangeSensor, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scan from each position (m, 2); return (rows, cols) of the newly known cells."""
        seen = np.zeros(self._known.shape, dtype=bool)
        for p in np.atleast_2d(positions):
            free, occ = sensor.scan(self._truth, self._grid, np.asarray(p, dtype=float))
            seen |= free | occ
        return self.reveal(seen)

    def grid(self) -> OccupancyGrid:
        """The known map: revealed cells with their true state, the rest unknown."""
        if self._view is None:
            self._view = self._grid.with_cells(
                occupied=self._truth & self._known, unknown=~self._known
            )
        return self._view
