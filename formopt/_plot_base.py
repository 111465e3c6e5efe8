"""Shared drawing helpers of :mod:`formopt.plot` (colours, axes, map layers, crops).

Private: the public names (``new_figure``, ``map_image``, ``view_extent``, the colours)
are re-exported by :mod:`formopt.plot`, which is what users import.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.contour import ContourSet
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from formopt.exceptions import FormationError, FormoptError, MapError
from formopt.grid import OccupancyGrid

FREE_RGB = (1.0, 1.0, 1.0)
UNKNOWN_RGB = (0.78, 0.78, 0.78)
FLO_RGB = (0.98, 0.74, 0.66)
OCCUPIED_RGB = (0.12, 0.12, 0.12)
UNSEEN_RGB = (0.25, 0.35, 0.75)
_ROBOT_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple",
                  "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


# --- small helpers -------------------------------------------------------------------
def _new_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax  # type: ignore[return-value]
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def new_figure(nrows: int = 1, ncols: int = 1, *,
               figsize: tuple[float, float] | None = None) -> tuple[Figure, np.ndarray]:
    """An Agg figure with a grid of axes (array of shape ``(nrows, ncols)``) to draw into."""
    fig = Figure(figsize=figsize or (6.0 * ncols, 4.0 * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(nrows, ncols, squeeze=False))
    return fig, axes


Extent = tuple[float, float, float, float]


def _map_figsize(view: Extent, width: float = 8.0) -> tuple[float, float]:
    """Map axes ``width`` inches wide, plus room for the legend beside them."""
    x0, x1, y0, y1 = view
    ratio = (y1 - y0) / (x1 - x0)
    width = min(width, 7.5 / ratio)  # a tall map: narrower axes, not empty margins
    return (width + 4.4, float(np.clip(width * ratio + 0.9, 3.0, 10.0)))


def view_extent(grid: OccupancyGrid, *points: np.ndarray | Sequence[float] | None,
                margin_m: float | None = None) -> Extent:
    """The part of the map worth drawing: its known cells and the given points.

    Maps from SLAM are mostly unknown outside the mapped area (about 75 % of the
    TurtleBot3 world); drawing all of it shrinks what matters. The view is the bounding
    box of the known (free or occupied) cells and of every point given (trajectories,
    start, goal), padded by ``margin_m`` (default: 3 % of the box, at least two cells)
    and clipped to the map. The full map is kept when the crop would save < 10 % area.

    Returns
    -------
    tuple of float
        ``(x0, x1, y0, y1)`` in metres, like ``grid.extent``.
    """
    full = tuple(float(v) for v in grid.extent)
    rows, cols = np.nonzero(~np.asarray(grid.unknown, dtype=bool))
    if rows.size == 0:
        return full  # type: ignore[return-value]
    h = grid.resolution_m
    ox, oy = grid.origin_xy
    lo = np.array([ox + cols.min() * h, oy + rows.min() * h])
    hi = np.array([ox + (cols.max() + 1) * h, oy + (rows.max() + 1) * h])
    for pts in points:
        if pts is None:
            continue
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        p = p[np.all(np.isfinite(p), axis=1)]
        if p.size:
            lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    pad = margin_m if margin_m is not None else max(2 * h, 0.03 * float((hi - lo).max()))
    x0, x1 = max(full[0], lo[0] - pad), min(full[1], hi[0] + pad)
    y0, y1 = max(full[2], lo[1] - pad), min(full[3], hi[1] + pad)
    if (x1 - x0) * (y1 - y0) > 0.9 * (full[1] - full[0]) * (full[3] - full[2]):
        return full  # type: ignore[return-value]
    return (float(x0), float(x1), float(y0), float(y1))


# "(paper's bound (Example 2.10))" reads badly: nested parentheses become a comma.
_NESTED = re.compile(r"\(([^()]*?)\s*\(([^()]*)\)([^()]*)\)")


def _clean_title(title: str) -> str:
    while True:
        out = _NESTED.sub(r"(\1, \2\3)", title)
        if out == title:
            return out
        title = out


def _set_title(ax: Axes, title: str | None) -> None:
    if title:
        ax.set_title(_clean_title(title))


def _colour(i: int) -> str:
    return _ROBOT_COLOURS[i % len(_ROBOT_COLOURS)]


def _grid_mask(arr: np.ndarray | None, grid: OccupancyGrid, what: str) -> np.ndarray | None:
    if arr is None:
        return None
    mask = np.asarray(arr)
    if mask.shape != grid.shape:
        raise MapError(f"{what}: expected an array of the map's shape {grid.shape}, "
                       f"got {mask.shape}")
    return mask.astype(bool)


def _grid_values(arr: np.ndarray, grid: OccupancyGrid, what: str) -> np.ndarray:
    values = np.asarray(arr, dtype=float)
    if values.shape != grid.shape:
        raise MapError(f"{what}: expected an array of the map's shape {grid.shape}, "
                       f"got {values.shape}")
    return values


def _trajectories(positions: np.ndarray) -> np.ndarray:
    pos = np.asarray(positions, dtype=float)
    if pos.ndim == 2 and pos.shape[1] == 2:
        pos = pos[:, None, :]
    if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 1:
        raise FormoptError(f"positions: expected an array (steps, n, 2), got shape {pos.shape}")
    return pos


def _per_robot(values: float | Sequence[float] | np.ndarray, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise FormationError(f"{what}: expected one value per robot ({n}), got shape {arr.shape}")
    return arr


def _names(names: Sequence[str] | None, n: int) -> tuple[str, ...]:
    if names is None:
        return tuple(f"robot {i}" for i in range(n))
    out = tuple(str(s) for s in names)
    if len(out) != n:
        raise FormationError(f"names: expected {n} names, got {len(out)}")
    return out


def _style_map_axes(ax: Axes, view: Extent, title: str | None) -> None:
    x0, x1, y0, y1 = view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    _set_title(ax, title)


def map_image(grid: OccupancyGrid, flo_blocked: np.ndarray | None = None) -> np.ndarray:
    """RGB image (rows, cols, 3) of the map: free, unknown, FLO, occupied (row 0 = bottom)."""
    img = np.empty((*grid.shape, 3))
    img[...] = FREE_RGB
    flo = _grid_mask(flo_blocked, grid, "flo_blocked")
    if flo is not None:
        img[flo] = FLO_RGB
    img[grid.unknown] = UNKNOWN_RGB
    img[grid.occupied] = OCCUPIED_RGB
    return img


def _draw_map(ax: Axes, grid: OccupancyGrid, flo_blocked: np.ndarray | None) -> list[Patch]:
    """Draw the map image; return the legend handles of what it shows."""
    ax.imshow(map_image(grid, flo_blocked), origin="lower", extent=grid.extent,
              interpolation="nearest", zorder=0)
    handles = [Patch(facecolor=OCCUPIED_RGB, label="obstacle (O)")]
    if flo_blocked is not None:
        handles.append(Patch(facecolor=FLO_RGB, edgecolor="0.6", label="FLO"))
    if grid.unknown.any():
        handles.append(Patch(facecolor=UNKNOWN_RGB, label="unknown"))
    return handles


def _draw_unseen(ax: Axes, grid: OccupancyGrid, known: np.ndarray | None) -> list[Patch]:
    """Hatch the cells the sensors never saw (``known`` False); return the legend handle.

    Hatching, not a tint: it reads the same over free space, FLO and obstacles.
    """
    seen = _grid_mask(known, grid, "known")
    if seen is None or seen.all():
        return []
    x0, y0 = grid.origin_xy
    h = grid.resolution_m
    # Padded by one cell so regions touching the map's edge are closed.
    mask = np.pad((~seen).astype(float), 1)
    xc = x0 + (np.arange(grid.cols + 2) - 0.5) * h
    yc = y0 + (np.arange(grid.rows + 2) - 0.5) * h
    cs = ax.contourf(xc, yc, mask, levels=[0.5, 1.5], colors="none", hatches=["///"],
                     zorder=1)
    cs.set_edgecolor(UNSEEN_RGB)
    cs.set_linewidth(0.0)
    return [Patch(facecolor="none", edgecolor=UNSEEN_RGB, hatch="///",
                  label="never seen by the sensors")]


def _nf_handle() -> Line2D:
    return Line2D([], [], color="tab:cyan", lw=0.8, label="NF level curves")


def _legend(ax: Axes, map_handles: Sequence) -> None:
    handles = list(map_handles)
    lines, _ = ax.get_legend_handles_labels()
    handles.extend(lines)
    if handles:
        # Beside the map, not on it: a legend must never hide what it explains.
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  borderaxespad=0.0, fontsize="small", framealpha=0.85)
        ax.get_legend().set_zorder(10)


def _mark_goal(ax: Axes, goal: Sequence[float] | None) -> None:
    if goal is not None:
        ax.plot([goal[0]], [goal[1]], marker="*", ms=14, color="gold", mec="k",
                ls="none", label="goal", zorder=6)


def _draw_contours(ax: Axes, grid: OccupancyGrid, nf_values: np.ndarray,
                   levels: int | Sequence[float], colorbar: bool) -> ContourSet | None:
    values = _grid_values(nf_values, grid, "nf_values")
    finite = np.isfinite(values)
    if finite.sum() < 4:
        return None
    lo, hi = float(values[finite].min()), float(values[finite].max())
    if isinstance(levels, int | np.integer):
        if not hi > lo:
            return None
        lv = np.linspace(lo, hi, int(levels) + 1)[1:]
    else:
        lv = np.asarray(levels, dtype=float)
        lv = lv[(lv > lo) & (lv <= hi)]
        if lv.size == 0:
            return None
    x0, y0 = grid.origin_xy
    h = grid.resolution_m
    xc = x0 + (np.arange(grid.cols) + 0.5) * h
    yc = y0 + (np.arange(grid.rows) + 0.5) * h
    masked = np.ma.masked_invalid(values)
    cs = ax.contour(xc, yc, masked, levels=np.unique(lv), cmap="viridis",
                    linewidths=0.8, zorder=2)
    if colorbar:
        ax.figure.colorbar(cs, ax=ax, label="navigation function [m]", shrink=0.8)
    return cs



def _circle_steps(leader: np.ndarray, t: np.ndarray | None, every_s: float | None,
                  count: int) -> np.ndarray:
    """Steps at which to draw the regions: every ``every_s`` seconds, else evenly spaced
    along the leader's path (so a slow approach does not pile circles up)."""
    steps = leader.shape[0]
    if every_s is not None and t is not None and every_s > 0:
        marks = np.arange(float(t[0]), float(t[-1]) + 1e-12, every_s)
        return np.unique(np.clip(np.searchsorted(t, marks), 0, steps - 1))
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(leader, axis=0), axis=1))))
    if not arc[-1] > 0:
        return np.unique(np.linspace(0, steps - 1, max(count, 2)).round().astype(int))
    marks = np.linspace(0.0, arc[-1], max(count, 2))
    return np.unique(np.clip(np.searchsorted(arc, marks), 0, steps - 1))


def _draw_robots(ax: Axes, pos: np.ndarray, names: tuple[str, ...], reach: np.ndarray,
                 offsets: np.ndarray | None, leader_index: int, marks: np.ndarray,
                 upto: int | None = None, headings: np.ndarray | None = None,
                 arrow_m: float = 0.3) -> list:
    artists = []
    end = pos.shape[0] if upto is None else upto + 1
    for i in range(pos.shape[1]):
        c = _colour(i)
        (line,) = ax.plot(pos[:end, i, 0], pos[:end, i, 1], color=c, lw=1.6, label=names[i],
                          zorder=4)
        artists.append(line)
        for k in marks[marks < end]:
            centre = pos[k, i] if offsets is None else pos[k, leader_index] + offsets[i]
            patch = Circle(centre, reach[i], fill=False, edgecolor=c, lw=0.9, zorder=3)
            ax.add_patch(patch)
            artists.append(patch)
        if headings is not None:
            k = end - 1
            tip = pos[k, i] + arrow_m * np.array([np.cos(headings[k, i]), np.sin(headings[k, i])])
            artists.append(ax.annotate("", xy=tip, xytext=pos[k, i], zorder=6, arrowprops={
                "arrowstyle": "-|>", "color": c, "lw": 1.6, "mutation_scale": 14}))
    return artists


def _region_handle(offsets: np.ndarray | None) -> Line2D:
    where = "at r_leader + D_i" if offsets is not None else "around each robot"
    return Line2D([], [], marker="o", ms=10, mfc="none", mec="0.3", ls="none",
                  label=f"certified region + body, {where}")
