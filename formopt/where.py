"""Where the leader may start and stop: explain a refused start/goal, suggest others.

A leader position is **admissible** as a start or goal when the planner accepts it
(:func:`formopt.planner.check_reachable`): every cell within rounding distance of it is a
free FLO cell (cells are closed, so a point on the boundary of a FLO cell is refused),
and the other endpoint lies in the same 4-connected component of free FLO cells (paths
through a shared corner touch the blocked cells there). Suggestions are cell centres of
that component, so they are off every cell boundary.

:func:`blocking_robot` names the robot whose region makes a FLO cell blocked and the
obstacle cell it reaches, from the same exact cell kernels the FLO was built with
(:mod:`formopt.flo`); :func:`check_endpoints` turns that into the one-line error of
:func:`formopt.pipeline.prepare`; :func:`admissible_near` is ``formopt where``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from formopt.exceptions import InfeasibleError

__all__ = [
    "Blocker",
    "Candidate",
    "point_cells",
    "admissible_cell",
    "blocking_robot",
    "component_of",
    "admissible_near",
    "endpoint_problem",
    "check_endpoints",
    "connected",
]

# As formopt.planner.problem._BOX_EPS_CELLS: the planner's rounding box around a point.
_EPS_CELLS = 1e-9


@dataclass(frozen=True)
class Blocker:
    """Why a leader position's cell is in the FLO: robot ``robot`` reaches an obstacle.

    Attributes
    ----------
    robot : int
        Index of the robot (formation order) whose region reaches the obstacle.
    cell : (int, int)
        ``(row, col)`` of the obstacle cell; outside the grid's index range when it is
        the space beyond the map's edge (which counts as occupied).
    cell_xy : (float, float)
        Centre of that cell, m.
    gap_m : float
        Distance from the region (disc around ``leader + D_i``) to the closed cell with
        the leader exactly at the queried position: ``<= 0`` overlap; ``> 0`` the contact
        happens elsewhere in the leader's closed cell.
    off_map : bool
        The cell lies beyond the map's edge.
    """

    robot: int
    cell: tuple[int, int]
    cell_xy: tuple[float, float]
    gap_m: float
    off_map: bool


@dataclass(frozen=True)
class Candidate:
    """An admissible leader position (a free cell's centre) near a query point.

    Attributes
    ----------
    xy : (float, float)
        The position, m.
    distance_m : float
        From the query point.
    margin_m : float
        Distance from ``xy`` to the nearest FLO cell (closed square): the leader may
        move this far in any direction and stay out of the FLO.
    """

    xy: tuple[float, float]
    distance_m: float
    margin_m: float


def point_cells(grid: Any, xy: Any) -> tuple[slice, slice] | None:
    """Rows and columns of the cells within rounding distance of ``xy``; ``None`` off the map.

    The same box as :func:`formopt.planner.check_reachable`: a point on a cell boundary
    belongs to every cell it touches.
    """
    h = float(grid.resolution_m)
    x0, y0 = grid.origin_xy
    x, y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
    eps = _EPS_CELLS * h
    c0, c1 = (math.floor((x + s - x0) / h) for s in (-eps, eps))
    r0, r1 = (math.floor((y + s - y0) / h) for s in (-eps, eps))
    rows, cols = grid.shape
    if min(r0, c0) < 0 or r1 >= rows or c1 >= cols:
        return None
    return slice(r0, r1 + 1), slice(c0, c1 + 1)


def _sources(grid: Any, flo: Any) -> np.ndarray:
    return (grid.occupied | grid.unknown) if flo.unknown_as_occupied else grid.occupied


def blocking_robot(flo: Any, xy: Any) -> Blocker | None:
    """The robot and obstacle cell that put leader position ``xy`` in the FLO.

    Reads the FLO's own cell kernels at every cell within rounding distance of ``xy``
    and returns the (robot, obstacle cell) pair closest to the robot's region with the
    leader at ``xy``. ``None`` when those cells are all free.
    """
    grid = flo.grid
    h = float(grid.resolution_m)
    x0, y0 = grid.origin_xy
    rows, cols = grid.shape
    p = np.asarray(xy, dtype=float).reshape(2)
    box = point_cells(grid, p)
    if box is None:  # off the map: the nearest in-map cell explains nothing useful
        r, c = (int(v) for v in grid.cell_of(p))
        leader_cells = [(r, c)]
    else:
        leader_cells = [(r, c) for r in range(box[0].start, box[0].stop)
                        for c in range(box[1].start, box[1].stop)
                        if bool(flo.blocked[r, c])]
    src = _sources(grid, flo)
    best: Blocker | None = None
    for a, b in leader_cells:
        for i, (region, k) in enumerate(zip(flo.regions, flo.kernels, strict=True)):
            centre = p + np.asarray(getattr(region, "center", (0.0, 0.0)), dtype=float)
            radius = float(getattr(region, "radius", 0.0))
            for dr, lo, hi in zip(k.dr, k.lo, k.hi, strict=True):
                rr = a + int(dr)
                cc = np.arange(b + int(lo), b + int(hi) + 1)
                off = (rr < 0) | (rr >= rows) | (cc < 0) | (cc >= cols)
                hit = off.copy()
                inside = ~off
                hit[inside] = src[rr, cc[inside]]
                if not hit.any():
                    continue
                cc = cc[hit]
                # Distance from the disc centre to each closed obstacle square.
                gx = np.maximum(0.0, np.abs(centre[0] - (x0 + (cc + 0.5) * h)) - h / 2)
                gy = max(0.0, abs(centre[1] - (y0 + (rr + 0.5) * h)) - h / 2)
                d = np.hypot(gx, gy) - radius
                j = int(np.argmin(d))
                if best is None or d[j] < best.gap_m:
                    col = int(cc[j])
                    best = Blocker(i, (rr, col),
                                   (x0 + (col + 0.5) * h, y0 + (rr + 0.5) * h), float(d[j]),
                                   bool(rr < 0 or rr >= rows or col < 0 or col >= cols))
    return best


def admissible_cell(flo: Any, xy: Any) -> tuple[int, int] | None:
    """A free cell ``(row, col)`` holding ``xy`` if every cell within rounding distance of
    it is free in ``flo`` (:func:`point_cells`), else ``None``."""
    box = point_cells(flo.grid, xy)
    if box is None or not bool(flo.free[box].all()):
        return None
    return box[0].start, box[1].start


def component_of(flo: Any, xy: Any | None) -> np.ndarray:
    """Free FLO cells 4-connected to the admissible position ``xy``.

    ``xy`` ``None`` or not admissible: the largest 4-connected component of free cells
    (empty when the FLO has no free cell).
    """
    labels, n = ndimage.label(flo.free)  # default structure: 4-connectivity
    if n == 0:
        return np.zeros(flo.free.shape, dtype=bool)
    cell = None if xy is None else admissible_cell(flo, xy)
    if cell is not None:
        return labels == labels[cell]
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def admissible_near(flo: Any, near: Any, component: np.ndarray, count: int = 1, *,
                    min_margin_m: float = 0.0) -> list[Candidate]:
    """The ``count`` cell centres of ``component`` nearest to ``near``, nearest first.

    Parameters
    ----------
    flo : formopt.flo.LeaderObstacleMap
    near : (x, y)
        The query point, m (may lie anywhere, also off the map).
    component : bool array (rows, cols)
        Free cells to choose from (:func:`component_of`).
    count : int
        How many positions at most.
    min_margin_m : float
        Only positions at least this far from every FLO cell (``margin_m``). Cells are
        preselected by a lower bound (centre distance to the nearest blocked centre
        minus half a cell diagonal), so a few cells just above the bound may be skipped.
    """
    grid = flo.grid
    h = grid.resolution_m
    if min_margin_m > 0:
        low = ndimage.distance_transform_edt(flo.free) * h - h / math.sqrt(2.0)
        component = component & (low >= min_margin_m)
    rows, cols = np.nonzero(component)
    if rows.size == 0 or count < 1:
        return []
    centres = grid.cell_center(rows, cols)
    d = np.hypot(*(centres - np.asarray(near, dtype=float)).T)
    k = min(int(count), d.size)
    pick = np.argpartition(d, k - 1)[:k]
    pick = pick[np.lexsort((cols[pick], rows[pick], d[pick]))]
    # Exact distance from each pick to the nearest blocked cell's closed square.
    br, bc = np.nonzero(flo.blocked)
    out = []
    for j in pick:
        if br.size:
            gx = np.maximum(0.0, np.abs(bc - cols[j]) - 0.5)
            gy = np.maximum(0.0, np.abs(br - rows[j]) - 0.5)
            margin = float(np.sqrt((gx * gx + gy * gy).min()) * h)
        else:
            margin = math.inf
        xy = (round(float(centres[j, 0]), 9), round(float(centres[j, 1]), 9))
        out.append(Candidate(xy, float(d[j]), margin))
    return out


def _fmt(xy: Any) -> str:
    # As a list of floats ("[6.1, 4.0]"), rounded so cell centres print short.
    return str([round(float(v), 9) for v in np.asarray(xy, dtype=float).reshape(-1)])


def _suggest(flo: Any, name: str, xy: Any, other_name: str, other: Any) -> str:
    comp = component_of(flo, other)
    linked = (f"connected to the {other_name}" if admissible_cell(flo, other) is not None
              else "in the largest free region")
    found = admissible_near(flo, xy, comp, 1)
    if not found:
        return f"no admissible {name} exists (the FLO leaves no free cell)"
    c = found[0]
    return (f"nearest admissible {name}: {_fmt(c.xy)} ({c.distance_m:.3g} m away, {linked}; "
            f"`formopt where` lists more)")


def endpoint_problem(flo: Any, names: tuple[str, ...], name: str, xy: Any,
                     other_name: str, other: Any) -> str | None:
    """Why ``xy`` is not an admissible ``name`` (``"start"``/``"goal"``), or ``None``.

    One line: the obstacle (or unknown) cell it lies in, or the robot whose certified
    region reaches which obstacle cell; then the nearest admissible position in the
    component of ``other`` (:func:`admissible_near`). Connectivity to ``other`` is not
    checked here (:func:`check_endpoints` does).
    """
    grid = flo.grid
    if point_cells(grid, xy) is None:
        x0, x1, y0, y1 = grid.extent
        return (f"{name} {_fmt(xy)} lies outside the map [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}]; "
                f"expected a {name} inside it")
    if admissible_cell(flo, xy) is not None:
        return None
    hint = _suggest(flo, name, xy, other_name, other)
    r, c = (int(v) for v in grid.cell_of(np.asarray(xy, dtype=float)))
    if bool(_sources(grid, flo)[r, c]):
        kind = "an obstacle" if bool(grid.occupied[r, c]) else "an unknown"
        return f"{name} {_fmt(xy)} lies in {kind} cell of the map (row {r}, col {c}); {hint}"
    why = blocking_robot(flo, xy)
    if why is None:  # not expected: a non-admissible point in the map has a blocked cell
        return f"{name} {_fmt(xy)} lies in the FLO; {hint}"
    what = "the space beyond the map's edge" if why.off_map else "obstacle cell"
    cell = f"{what} (row {why.cell[0]}, col {why.cell[1]}) at {_fmt(why.cell_xy)}"
    how = (f"overlaps {cell} by {-why.gap_m:.3g} m" if why.gap_m <= 0 else
           f"reaches {cell} from elsewhere in the leader's cell ({why.gap_m:.3g} m away "
           f"with the leader exactly here; FLO cells are closed)")
    radius = float(getattr(flo.regions[why.robot], "radius", float("nan")))
    return (f"{name} {_fmt(xy)} lies in the formation-leader obstacle map (FLO): the "
            f"certified region of robot {names[why.robot]!r} (radius {radius:.3g} m incl. "
            f"body) {how}; {hint}")


def check_endpoints(flo: Any, names: tuple[str, ...], start: Any, goal: Any) -> None:
    """Raise InfeasibleError if the start or goal is not admissible, saying why and where.

    The message (:func:`endpoint_problem`) names the robot whose region reaches which
    obstacle cell, and the nearest admissible position. Also refuses a start and goal
    in different 4-connected components of the free FLO cells.

    Parameters
    ----------
    flo : formopt.flo.LeaderObstacleMap
        On the true map (unknown cells counted as obstacles).
    names : tuple of str
        Robot names in formation order (the order of ``flo.regions``).
    start, goal : (x, y)
    """
    for args in (("start", start, "goal", goal), ("goal", goal, "start", start)):
        problem = endpoint_problem(flo, names, *args)
        if problem is not None:
            raise InfeasibleError(problem)
    if not connected(flo, start, goal):
        hint = _suggest(flo, "start", start, "goal", goal)
        raise InfeasibleError(
            f"goal {_fmt(goal)} is not connected to start {_fmt(start)} in the free space of "
            f"the FLO (4-connected cells); {hint}")


def connected(flo: Any, start: Any, goal: Any) -> bool:
    """Whether admissible ``start`` and ``goal`` share a 4-connected free component."""
    cell = admissible_cell(flo, start)
    other = admissible_cell(flo, goal)
    if cell is None or other is None:
        return False
    return bool(component_of(flo, goal)[cell])
