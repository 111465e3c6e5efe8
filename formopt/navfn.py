"""Navigation functions: path length to a goal over the free cells of a grid.

Two metrics (``docs/theory/navfn.md``):

* ``octile`` — exact 8-connected grid distance, straight step 1 cell, diagonal √2,
  no corner cutting. Computed by a vectorised bucket Dijkstra (Dial's algorithm with
  buckets one straight step wide) on integer fixed-point lengths, so the result does not
  depend on the order of the work and an incremental update equals a recompute bit for
  bit.
* ``euclidean`` — second-order fast marching (scikit-fmm) from the goal point: a
  continuous approximation of the true shortest obstacle-free path length.

Values are in metres; unreachable cells are ``inf``. ``value(xy)`` and ``gradient(xy)``
are a bilinear interpolant in each cell through corner values averaged over the
reachable cells sharing each grid vertex (never across a wall); ``interpolant_data()``
gives finite cell-centre data for a CasADi B-spline, unreachable cells filled
(``NavigationFunction.filled``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from formopt._octile import _changed_cells, _octile_state, _octile_update, _to_metres
from formopt.exceptions import InfeasibleError, MapError
from formopt.grid import OccupancyGrid, cell_index

__all__ = ["CellInterpolant", "NavigationFunction", "navigation_function", "octile_distance",
           "warm_up", "METRICS"]

METRICS = ("octile", "euclidean")


def warm_up() -> None:
    """Import and compile the optional kernel now (so later timings exclude it)."""
    octile_distance(np.ones((2, 2), dtype=bool), (0, 0))


def octile_distance(free: np.ndarray, goal_rc: tuple[int, int]) -> np.ndarray:
    """Octile distance in cells from cell ``goal_rc`` over ``free`` (``inf`` if unreachable)."""
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise MapError(f"navfn: expected a 2-D free mask, got shape {free.shape}")
    r, c = (int(v) for v in goal_rc)
    if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]) or not free[r, c]:
        raise InfeasibleError(
            f"navfn: expected the goal cell inside the grid {free.shape} and free, got {(r, c)}"
        )
    dist, _ = _octile_state(free, (r, c))
    return _to_metres(dist, free.shape, 1.0)


def _euclidean(
    free: np.ndarray, goal_rc: tuple[int, int], goal_xy: np.ndarray, grid: OccupancyGrid
) -> np.ndarray:
    """Second-order fast marching from the goal point over the goal's component."""
    import skfmm
    from scipy import ndimage

    h = grid.resolution_m
    labels, _ = ndimage.label(free)  # 4-connected, as fast marching propagates
    comp = labels == labels[goal_rc]
    rows, cols = free.shape
    centres = grid.cell_center(*np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"))
    r0 = h  # the zero level set: a circle of one cell around the goal point
    phi = np.linalg.norm(centres - goal_xy, axis=-1) - r0
    if comp.sum() == 1:
        out = np.full(free.shape, np.inf)
        out[goal_rc] = 0.0
        return out
    phi = np.ma.MaskedArray(phi, mask=~comp)
    try:
        d = skfmm.distance(phi, dx=h, order=2)
    except ValueError:  # the circle misses every free centre: fall back to first order
        d = skfmm.distance(phi, dx=h, order=1)
    vals = np.asarray(np.ma.filled(d, np.inf), dtype=float) + r0
    vals = np.where(comp, np.maximum(vals, 0.0), np.inf)
    return _monotone(vals, comp, goal_rc)


def _monotone(vals: np.ndarray, comp: np.ndarray, goal_rc: tuple[int, int]) -> np.ndarray:
    """Make the goal cell the unique minimum and remove any non-descending cell.

    Fast marching accepts each cell from smaller neighbours, so it has no local minima
    up to ties (cells equidistant from the goal point, e.g. around it); a tie is broken
    by a tiny margin so that every reachable cell but the goal's has a 4-neighbour
    strictly below it.
    """
    out = vals.copy()
    out[goal_rc] = min(out[goal_rc], float(out[comp].min()))
    eps = 1e-9 * max(1.0, float(np.max(out[comp])))
    for _ in range(64):
        padded = np.pad(out, 1, constant_values=np.inf)
        low = np.minimum.reduce(
            [padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]]
        )
        bad = comp & (low >= out)
        bad[goal_rc] = False
        if not bad.any():
            return out
        out[bad] = low[bad] + eps
    raise RuntimeError("navfn: fast-marching values could not be made monotone")


@dataclass(frozen=True, eq=False)
class NavigationFunction:
    """Path length to the goal, m, on the cells of a grid (``inf`` where unreachable).

    Attributes
    ----------
    values : float array (rows, cols)
    goal_xy : goal position, m
    metric : ``"octile"`` or ``"euclidean"``
    resolution_m, origin_xy : geometry of the grid
    free : bool array (rows, cols), the cells the NF was computed over
    """

    values: np.ndarray
    goal_xy: tuple[float, float]
    metric: str
    resolution_m: float
    origin_xy: tuple[float, float]
    free: np.ndarray
    _state: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        vals = np.array(self.values, dtype=float)
        free = np.array(self.free, dtype=bool)
        if vals.ndim != 2 or vals.shape != free.shape:
            raise MapError(f"navfn: expected values and free of one 2-D shape, got "
                           f"{vals.shape} and {free.shape}")
        if self.metric not in METRICS:
            raise MapError(f"navfn: expected metric one of {METRICS}, got {self.metric!r}")
        vals.setflags(write=False)
        free.setflags(write=False)
        object.__setattr__(self, "values", vals)
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "goal_xy", (float(self.goal_xy[0]), float(self.goal_xy[1])))

    # --- grid geometry ------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.values.shape  # type: ignore[return-value]

    def _grid(self) -> OccupancyGrid:
        return OccupancyGrid(~self.free, self.resolution_m, self.origin_xy)

    @property
    def goal_rc(self) -> tuple[int, int]:
        """Cell ``(row, col)`` of the goal (:func:`formopt.grid.cell_index`)."""
        r, c = cell_index(np.asarray(self.goal_xy), self.origin_xy, self.resolution_m)
        return int(r), int(c)

    def reachable(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie in a cell connected to the goal."""
        row, col = cell_index(xy, self.origin_xy, self.resolution_m)
        inside = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        row = np.where(inside, row, 0)
        col = np.where(inside, col, 0)
        out = np.zeros(inside.shape, dtype=bool)
        out[inside] = np.isfinite(self.values[row[inside], col[inside]])
        return out

    # --- continuous interpolant ---------------------------------------------------
    @cached_property
    def filled(self) -> np.ndarray:
        """Finite values for the interpolant (``docs/theory/navfn.md``).

        A non-reachable cell next to reachable ones takes the midpoint of
        ``[max (v_n - d_n), min (v_n + d_n)]`` over its reachable 8-neighbours ``n`` at
        distance ``d_n`` (the value keeping the slopes to them smallest; within 1 when
        the interval is not empty); every other one the value of the nearest such cell
        plus the distance to it.
        """
        from scipy import ndimage

        vals = self.values
        rows, cols = vals.shape
        h = self.resolution_m
        pad = np.pad(vals, 1, constant_values=np.inf)
        lo = np.full(vals.shape, -np.inf)
        hi = np.full(vals.shape, np.inf)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr or dc:
                    nb = pad[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
                    ok = np.isfinite(nb)
                    d = h * math.hypot(dr, dc)
                    lo = np.where(ok, np.maximum(lo, nb - d), lo)
                    hi = np.where(ok, np.minimum(hi, nb + d), hi)
        ring = ~np.isfinite(vals) & np.isfinite(hi)
        base = vals.copy()
        base[ring] = 0.5 * (lo[ring] + hi[ring])
        known = np.isfinite(base)
        dist, (ri, ci) = ndimage.distance_transform_edt(~known, return_indices=True)
        out = base[ri, ci] + dist * h
        out.setflags(write=False)
        return out

    @cached_property
    def corners(self) -> np.ndarray:
        """Values at the SW, SE, NW, NE corners of every cell, (4, rows, cols), m.

        The interpolant is bilinear in each cell through these. On the reachable cells
        they are :class:`CellInterpolant`'s corners (vertex means over the reachable
        cells linked around the vertex, pinches kept apart); other cells use the vertex
        means of :attr:`filled`.
        """
        ok = np.isfinite(self.values)
        reach, _ = _vertex_corners(self.values, ok)
        fp = np.pad(self.filled, 1, mode="edge")
        fmean = 0.25 * (fp[:-1, :-1] + fp[:-1, 1:] + fp[1:, :-1] + fp[1:, 1:])
        other = np.stack([fmean[:-1, :-1], fmean[:-1, 1:], fmean[1:, :-1], fmean[1:, 1:]])
        out = np.where(ok, reach, other)
        out.setflags(write=False)
        return out

    def restricted(self, free: np.ndarray | None = None) -> CellInterpolant:
        """The interpolant on the reachable cells that are also ``free`` (e.g. the FLO's).

        This is the function the leader's planner scores and bounds (``V``'s NF part):
        ``inf`` outside those cells, with exact per-cell gradient bounds.
        """
        valid = np.isfinite(self.values) & self.free
        if free is not None:
            free = np.asarray(free, dtype=bool)
            if free.shape != self.shape:
                raise InfeasibleError(
                    f"planner: expected the NF on the FLO's grid {free.shape}, got {self.shape}"
                )
            valid &= free
        return CellInterpolant.build(self.values, valid, self.resolution_m, self.origin_xy)

    def _locate(self, xy: np.ndarray):
        xy = np.asarray(xy, dtype=float)
        if xy.shape[-1:] != (2,):
            raise MapError(f"navfn: expected points of shape (..., 2), got {xy.shape}")
        h = self.resolution_m
        rows, cols = self.shape
        u = (xy[..., 0] - self.origin_xy[0]) / h
        v = (xy[..., 1] - self.origin_xy[1]) / h
        uc = np.clip(np.nan_to_num(u), 0.0, float(cols))
        vc = np.clip(np.nan_to_num(v), 0.0, float(rows))
        col = np.minimum(np.floor(uc).astype(np.int64), cols - 1)
        row = np.minimum(np.floor(vc).astype(np.int64), rows - 1)
        s, t = uc - col, vc - row
        inside_u = (u >= 0) & (u <= cols)
        inside_v = (v >= 0) & (v <= rows)
        f = self.corners[:, row, col]
        return f, s, t, inside_u, inside_v

    def value(self, xy: np.ndarray) -> np.ndarray:
        """The interpolant at points ``xy`` (..., 2), m; clamped to the map outside it.

        Bilinear in each cell through :attr:`corners`: continuous over the reachable
        cells, equal to ``values`` up to the corner averaging (at most half a cell of
        path length).
        """
        (f00, f10, f01, f11), s, t, _, _ = self._locate(xy)
        return f00 * (1 - s) * (1 - t) + f10 * s * (1 - t) + f01 * (1 - s) * t + f11 * s * t

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`value` at points ``xy`` (..., 2), (..., 2), m/m.

        Outside the map the interpolant is constant across the border, so the normal
        component is 0 there.
        """
        (f00, f10, f01, f11), s, t, in_u, in_v = self._locate(xy)
        h = self.resolution_m
        gx = ((f10 - f00) * (1 - t) + (f11 - f01) * t) / h
        gy = ((f01 - f00) * (1 - s) + (f11 - f10) * s) / h
        return np.stack((np.where(in_u, gx, 0.0), np.where(in_v, gy, 0.0)), axis=-1)

    def interpolant_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_knots, y_knots, values)`` for a CasADi B-spline interpolant.

        Knots are the cell centres; ``values`` is :attr:`filled` transposed, shape
        ``(len(x_knots), len(y_knots))``, finite; pass ``values.ravel(order="F")`` to
        ``casadi.interpolant(name, "bspline", [x, y], ...)``.
        """
        rows, cols = self.shape
        h = self.resolution_m
        x = self.origin_xy[0] + (np.arange(cols) + 0.5) * h
        y = self.origin_xy[1] + (np.arange(rows) + 0.5) * h
        return x, y, np.ascontiguousarray(self.filled.T)

    def max_gradient_norm(self) -> float:
        """Exact ``max ‖gradient‖`` of the interpolant over the reachable cells.

        In a cell the bilinear gradient's components are affine, so its norm is convex
        and peaks at one of the four corners: the maximum over corners is the maximum.
        """
        return self._max_gradient_norm

    @cached_property
    def _max_gradient_norm(self) -> float:
        return self.restricted().max_gradient_norm()

    # --- incremental update -------------------------------------------------------
    def update(
        self,
        free_new: np.ndarray,
        changed_rows: np.ndarray,
        changed_cols: np.ndarray,
        *,
        verify: bool = False,
    ) -> NavigationFunction:
        """The NF over ``free_new``, which differs from :attr:`free` only at the listed cells.

        The contract of :meth:`formopt.flo.LeaderObstacleMap.update`: the list is
        validated (inside the grid, as many rows as columns) and then used, listed cells
        whose state did not change cost nothing, and the result equals a recompute
        provided every changed cell is listed. ``verify=True`` checks that over the whole
        grid and raises :class:`MapError` if not. Octile: only the cells whose shortest
        path used a now-blocked cell, and those a freed cell can shorten, are recomputed.
        Euclidean: recomputed (fast marching is global).
        """
        free_new = np.asarray(free_new, dtype=bool)
        if free_new.shape != self.shape:
            raise MapError(f"navfn update: expected free of shape {self.shape}, got "
                           f"{free_new.shape}")
        try:
            cr = np.atleast_1d(np.asarray(changed_rows, dtype=np.int64)).ravel()
            cc = np.atleast_1d(np.asarray(changed_cols, dtype=np.int64)).ravel()
        except (TypeError, ValueError):
            raise MapError(f"navfn update: expected integer cell indices, got "
                           f"{changed_rows!r}, {changed_cols!r}") from None
        if cr.shape != cc.shape:
            raise MapError(f"navfn update: expected as many rows as cols, got {cr.size} and "
                           f"{cc.size}")
        ok = (cr >= 0) & (cr < self.shape[0]) & (cc >= 0) & (cc < self.shape[1])
        if not ok.all():
            raise MapError("navfn update: expected changed cells inside the grid, got "
                           f"{int((~ok).sum())} outside")
        if verify:
            listed = np.zeros(self.shape, dtype=bool)
            listed[cr, cc] = True
            dr, dc = _changed_cells(self.free, free_new)
            missed = int(np.count_nonzero(~listed[dr, dc]))
            if missed:
                raise MapError(f"navfn update: expected every changed cell to be listed, "
                               f"got {missed} changed cells not in the list")
        moved = self.free[cr, cc] != free_new[cr, cc]
        # Unique cells: a sensor may list a cell twice; the repair wants each once.
        flat = np.unique(cr[moved] * self.shape[1] + cc[moved])
        cr, cc = np.divmod(flat, self.shape[1])
        if cr.size == 0:
            return self
        if not free_new[self.goal_rc]:
            raise InfeasibleError(f"navfn update: the goal {self.goal_xy} is now in a blocked cell")
        if self.metric != "octile" or self._state is None:
            grid = OccupancyGrid(~free_new, self.resolution_m, self.origin_xy)
            return navigation_function(grid, self.goal_xy, free=free_new, metric=self.metric)
        dist, allow = _octile_update(self._state, self.free, free_new, cr, cc)
        free_new = free_new.copy()
        values = _to_metres(dist, self.shape, self.resolution_m)
        for arr in (values, free_new):
            arr.setflags(write=False)
        # fresh arrays of the right type: skip __post_init__'s defensive copies
        out = object.__new__(NavigationFunction)
        for name, val in (("values", values), ("goal_xy", self.goal_xy), ("metric", self.metric),
                          ("resolution_m", self.resolution_m), ("origin_xy", self.origin_xy),
                          ("free", free_new), ("_state", (dist, allow))):
            object.__setattr__(out, name, val)
        return out


def navigation_function(
    grid: OccupancyGrid,
    goal_xy,
    *,
    free: np.ndarray | None = None,
    metric: str = "octile",
) -> NavigationFunction:
    """Navigation function to ``goal_xy`` over the free cells of ``grid``.

    Parameters
    ----------
    grid : the map (its geometry; its occupancy when ``free`` is not given)
    goal_xy : goal position, m
    free : bool array (rows, cols), default ``~grid.occupied`` (unknown counts as free);
        pass ``flo.free`` to plan for a formation's leader.
    metric : ``"octile"`` (exact grid distance) or ``"euclidean"`` (fast marching)

    Raises
    ------
    InfeasibleError
        The goal is outside the map or in a cell that is not free.
    """
    if metric not in METRICS:
        raise MapError(f"navfn: expected metric one of {', '.join(METRICS)}, got {metric!r}")
    free = ~grid.occupied if free is None else np.asarray(free, dtype=bool)
    if free.shape != grid.shape:
        raise MapError(f"navfn: expected free of shape {grid.shape}, got {free.shape}")
    try:
        goal = np.asarray(goal_xy, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise InfeasibleError(f"navfn: expected the goal as (x, y), got {goal_xy!r}") from None
    if not np.isfinite(goal).all():
        raise InfeasibleError(f"navfn: expected a finite goal, got {tuple(goal)}")
    x0, x1, y0, y1 = grid.extent
    if not grid.contains(goal):
        raise InfeasibleError(
            f"navfn: expected the goal inside the map [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}], "
            f"got ({goal[0]:g}, {goal[1]:g})"
        )
    r, c = (int(v) for v in grid.cell_of(goal))
    if not free[r, c]:
        what = "an obstacle" if grid.occupied[r, c] else "a cell that is not free (e.g. the FLO)"
        raise InfeasibleError(
            f"navfn: expected the goal in a free cell, got ({goal[0]:g}, {goal[1]:g}) in {what}"
        )
    state = None
    if metric == "octile":
        state = _octile_state(free, (r, c))
        values = _to_metres(state[0], free.shape, grid.resolution_m)
    else:
        values = _euclidean(free, (r, c), goal, grid)
    return NavigationFunction(
        values, (float(goal[0]), float(goal[1])), metric, grid.resolution_m, grid.origin_xy,
        free, state,
    )


def _vertex_corners(values: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner values of the valid cells (NaN elsewhere) and the vertex means.

    At a grid vertex a valid cell takes the mean of the valid cells sharing that vertex,
    except when only it and its diagonal opposite are valid there (a pinch the path may
    not cut): then its own value. Edge-adjacent valid cells thus agree along their
    shared edge (continuity), and values never mix across a wall. Returns
    ``(corners (4, rows, cols), mean (rows + 1, cols + 1))``.
    """
    vals = np.where(valid, np.asarray(values, dtype=float), np.nan)
    p = np.pad(vals, 1, constant_values=np.nan)
    # vertex (i, j) touches cells SW = (i-1, j-1), SE = (i-1, j), NW = (i, j-1), NE = (i, j)
    sw, se, nw, ne = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    quad = np.stack([sw, se, nw, ne])
    fin = np.isfinite(quad)
    count = fin.sum(axis=0)
    mean = np.where(count > 0, np.nansum(quad, axis=0) / np.maximum(count, 1), np.nan)
    pinch_a = fin[0] & fin[3] & ~fin[1] & ~fin[2]  # SW and NE only
    pinch_b = fin[1] & fin[2] & ~fin[0] & ~fin[3]  # SE and NW only
    at_sw = np.where(pinch_a, ne, mean)[:-1, :-1]  # a cell is the NE cell of its SW vertex
    at_se = np.where(pinch_b, nw, mean)[:-1, 1:]
    at_nw = np.where(pinch_b, se, mean)[1:, :-1]
    at_ne = np.where(pinch_a, sw, mean)[1:, 1:]
    corners = np.where(valid, np.stack([at_sw, at_se, at_nw, at_ne]), np.nan)
    return corners, mean


@dataclass(frozen=True, eq=False)
class CellInterpolant:
    """The NF as a bilinear function on every valid cell (``inf`` elsewhere).

    The one bilinear interpolant of the navigation function: :meth:`NavigationFunction.value`
    is it on the reachable cells, and the planner scores and bounds ``V`` with it on the
    cells also free in the FLO (:meth:`NavigationFunction.restricted`).

    Attributes
    ----------
    corners : float (4, rows, cols)
        Values at the SW, SE, NW, NE corners of each cell (NaN on invalid cells).
    grad_lo, grad_hi : float (2, rows, cols)
        ``∇NF`` over a cell lies in ``[grad_lo, grad_hi]`` (component-wise; on a cell
        ``∂/∂x`` is affine in y only and ``∂/∂y`` in x only, so these are exact).
    valid : bool (rows, cols)
        Cells where the function is defined.
    resolution_m, origin_xy : geometry of the grid
    vertex_values : float (rows + 1, cols + 1)
        Mean corner value at each grid vertex, filled where no valid cell meets it
        (nearest known vertex plus the distance to it): smooth data for an NLP.
    """

    corners: np.ndarray
    grad_lo: np.ndarray
    grad_hi: np.ndarray
    valid: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float]
    vertex_values: np.ndarray

    @classmethod
    def build(cls, values: np.ndarray, valid: np.ndarray, resolution_m: float,
              origin_xy: tuple[float, float]) -> CellInterpolant:
        """Build from cell values (m) and the mask of cells where they hold."""
        from scipy import ndimage

        valid = np.asarray(valid, dtype=bool) & np.isfinite(np.asarray(values, dtype=float))
        h = float(resolution_m)
        corners, mean = _vertex_corners(values, valid)
        f00, f10, f01, f11 = corners
        dx_bot, dx_top = (f10 - f00) / h, (f11 - f01) / h
        dy_left, dy_right = (f01 - f00) / h, (f11 - f10) / h
        lo = np.stack([np.minimum(dx_bot, dx_top), np.minimum(dy_left, dy_right)])
        hi = np.stack([np.maximum(dx_bot, dx_top), np.maximum(dy_left, dy_right)])
        known = np.isfinite(mean)
        if known.any():
            dist, (ri, ci) = ndimage.distance_transform_edt(~known, return_indices=True)
            vertex = mean[ri, ci] + dist * h
        else:
            vertex = np.zeros_like(mean)
        for arr in (corners, lo, hi, valid, vertex):
            arr.setflags(write=False)
        return cls(corners, lo, hi, valid, h, (float(origin_xy[0]), float(origin_xy[1])),
                   vertex)

    def vertex_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y of the grid vertices, m (knots of :attr:`vertex_values`)."""
        rows, cols = self.valid.shape
        h = self.resolution_m
        return (self.origin_xy[0] + h * np.arange(cols + 1),
                self.origin_xy[1] + h * np.arange(rows + 1))

    def max_gradient_norm(self) -> float:
        """Exact ``max‖∇NF‖`` over the valid cells (a convex norm peaks at a corner)."""
        if not self.valid.any():
            return 0.0
        gx = np.maximum(np.abs(self.grad_lo[0]), np.abs(self.grad_hi[0]))
        gy = np.maximum(np.abs(self.grad_lo[1]), np.abs(self.grad_hi[1]))
        return float(np.nanmax(np.hypot(gx, gy)))

    def value(self, xy: np.ndarray) -> np.ndarray:
        """NF at points ``xy`` (..., 2); ``inf`` outside valid cells."""
        xy = np.asarray(xy, dtype=float)
        h = self.resolution_m
        fx = (xy[..., 0] - self.origin_xy[0]) / h
        fy = (xy[..., 1] - self.origin_xy[1]) / h
        rows, cols = self.valid.shape
        ok = np.isfinite(fx) & np.isfinite(fy)
        col = np.floor(np.where(ok, fx, -1)).astype(np.int64)
        row = np.floor(np.where(ok, fy, -1)).astype(np.int64)
        inside = ok & (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        rr, cc = np.where(inside, row, 0), np.where(inside, col, 0)
        inside &= self.valid[rr, cc]
        s, t = fx - col, fy - row
        f00, f10, f01, f11 = (self.corners[k, rr, cc] for k in range(4))
        out = f00 * (1 - s) * (1 - t) + f10 * s * (1 - t) + f01 * (1 - s) * t + f11 * s * t
        return np.where(inside, out, np.inf)

    def filled_value_and_gradient(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear interpolation of :attr:`vertex_values` and its gradient at ``xy``.

        Finite everywhere (clamped to the map) and equal to :meth:`value` on valid cells
        away from diagonal pinches: a local model of the NF for an optimiser.
        """
        xy = np.asarray(xy, dtype=float)
        h = self.resolution_m
        rows, cols = self.valid.shape
        fx = np.clip((xy[..., 0] - self.origin_xy[0]) / h, 0.0, float(cols))
        fy = np.clip((xy[..., 1] - self.origin_xy[1]) / h, 0.0, float(rows))
        col = np.minimum(np.floor(fx).astype(np.int64), cols - 1)
        row = np.minimum(np.floor(fy).astype(np.int64), rows - 1)
        s, t = fx - col, fy - row
        vv = self.vertex_values
        f00, f10 = vv[row, col], vv[row, col + 1]
        f01, f11 = vv[row + 1, col], vv[row + 1, col + 1]
        value = f00 * (1 - s) * (1 - t) + f10 * s * (1 - t) + f01 * (1 - s) * t + f11 * s * t
        gx = ((f10 - f00) * (1 - t) + (f11 - f01) * t) / h
        gy = ((f01 - f00) * (1 - s) + (f11 - f10) * s) / h
        return value, np.stack([gx, gy], axis=-1)

