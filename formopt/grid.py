"""Occupancy grids and their loaders.

Conventions (``docs/conventions.md``): ``occupied[row, col]``, row 0 is the **bottom**
row, y grows with the row index. Cell ``(row, col)`` covers
``[x0 + col·h, x0 + (col+1)·h] × [y0 + row·h, y0 + (row+1)·h]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formopt.exceptions import MapError

__all__ = ["OccupancyGrid"]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A frozen occupancy grid.

    Parameters
    ----------
    occupied : bool array, (rows, cols)
        True where a cell is known to be occupied.
    resolution_m : float
        Cell side ``h``, m.
    origin_xy : tuple of float
        World position of the lower-left corner of cell ``(0, 0)``, m.
    unknown : bool array, (rows, cols), optional
        True where a cell's state is unknown; never True where ``occupied`` is.
        Defaults to all known.
    """

    occupied: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    unknown: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool, copy=True)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise MapError(f"grid: expected a 2-D occupancy array, got shape {occ.shape}")
        h = self.resolution_m
        if isinstance(h, bool) or not isinstance(h, int | float | np.floating) or not h > 0:
            raise MapError(f"grid: resolution must be a positive number, got {h!r}")
        if not np.isfinite(h):
            raise MapError(f"grid: resolution must be finite, got {h!r}")
        try:
            ox, oy = (float(v) for v in self.origin_xy)
        except (TypeError, ValueError):
            raise MapError(f"grid: origin must be (x, y), got {self.origin_xy!r}") from None
        if not (np.isfinite(ox) and np.isfinite(oy)):
            raise MapError(f"grid: origin must be finite, got {self.origin_xy!r}")
        if self.unknown is None:
            unk = np.zeros_like(occ)
        else:
            unk = np.array(self.unknown, dtype=bool, copy=True)
            if unk.shape != occ.shape:
                raise MapError(
                    f"grid: unknown mask shape {unk.shape} differs from occupancy {occ.shape}"
                )
            unk &= ~occ
        occ.setflags(write=False)
        unk.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "unknown", unk)
        object.__setattr__(self, "resolution_m", float(h))
        object.__setattr__(self, "origin_xy", (ox, oy))

    # --- shape and geometry ----------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        """Number of rows (y direction)."""
        return self.occupied.shape[0]

    @property
    def cols(self) -> int:
        """Number of columns (x direction)."""
        return self.occupied.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the mapped area, m."""
        x0, y0 = self.origin_xy
        h = self.resolution_m
        return (x0, x0 + self.cols * h, y0, y0 + self.rows * h)

    @property
    def blocked(self) -> np.ndarray:
        """Occupied or unknown: what safety must avoid."""
        return self.occupied | self.unknown

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` integer indices of the cells containing points ``xy`` (..., 2).

        Points outside the map get indices outside ``[0, rows) × [0, cols)``.
        """
        xy = np.asarray(xy, dtype=float)
        x0, y0 = self.origin_xy
        h = self.resolution_m
        col = np.floor((xy[..., 0] - x0) / h).astype(np.int64)
        row = np.floor((xy[..., 1] - y0) / h).astype(np.int64)
        return row, col

    def cell_center(self, row: np.ndarray | int, col: np.ndarray | int) -> np.ndarray:
        """World coordinates of cell centres, (..., 2)."""
        x0, y0 = self.origin_xy
        h = self.resolution_m
        return np.stack(
            np.broadcast_arrays(x0 + (np.asarray(col) + 0.5) * h, y0 + (np.asarray(row) + 0.5) * h),
            axis=-1,
        )

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie inside the mapped rectangle."""
        row, col = self.cell_of(xy)
        return (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)

    def with_cells(
        self,
        occupied: np.ndarray | None = None,
        unknown: np.ndarray | None = None,
    ) -> OccupancyGrid:
        """A copy with new occupancy and/or unknown masks on the same geometry."""
        return OccupancyGrid(
            self.occupied if occupied is None else occupied,
            self.resolution_m,
            self.origin_xy,
            self.unknown if unknown is None else unknown,
        )
