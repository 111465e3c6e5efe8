"""Matplotlib figures of maps, FLOs, navigation functions and closed-loop runs.

Data in, figures out: every function takes arrays and the
:class:`~formopt.grid.OccupancyGrid` type only, so it can draw results from any
module (or from saved ``.npz`` files) without importing them. Figures are built on
the Agg canvas directly (no ``pyplot`` state), axes are in metres with equal aspect,
and grid arrays follow the convention row 0 = bottom (``imshow(origin="lower")`` with
the grid's extent). Each ``plot_*`` function draws into ``ax`` when given one and
returns the :class:`~matplotlib.figure.Figure`; :func:`save` writes it as a PNG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from formopt.exceptions import FormationError, FormoptError, MapError
from formopt.grid import OccupancyGrid

__all__ = [
    "plot_map",
    "plot_flo",
    "plot_navfn",
    "plot_regions",
    "plot_run",
    "plot_flo_nf_path",
    "plot_deviation",
    "plot_values",
    "plot_compare",
    "animate_run",
    "deviations_from_positions",
    "save",
    "map_image",
    "new_figure",
]

FREE_RGB = (1.0, 1.0, 1.0)
UNKNOWN_RGB = (0.78, 0.78, 0.78)
FLO_RGB = (0.98, 0.74, 0.66)
OCCUPIED_RGB = (0.12, 0.12, 0.12)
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


def _map_figsize(grid: OccupancyGrid) -> tuple[float, float]:
    x0, x1, y0, y1 = grid.extent
    ratio = (y1 - y0) / (x1 - x0)
    width = 9.0
    return (width, float(np.clip(width * ratio + 0.8, 3.0, 10.0)))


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


def _style_map_axes(ax: Axes, grid: OccupancyGrid, title: str | None) -> None:
    x0, x1, y0, y1 = grid.extent
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)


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


def _legend(ax: Axes, map_handles: Sequence) -> None:
    handles = list(map_handles)
    lines, _ = ax.get_legend_handles_labels()
    handles.extend(lines)
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.85)


def _mark_goal(ax: Axes, goal: Sequence[float] | None) -> None:
    if goal is not None:
        ax.plot([goal[0]], [goal[1]], marker="*", ms=14, color="gold", mec="k",
                ls="none", label="goal", zorder=6)


def _draw_contours(ax: Axes, grid: OccupancyGrid, nf_values: np.ndarray,
                   levels: int | Sequence[float], colorbar: bool):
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


# --- maps ----------------------------------------------------------------------------
def plot_map(grid: OccupancyGrid, ax: Axes | None = None, *, title: str | None = "obstacle set O",
             start: Sequence[float] | None = None, goal: Sequence[float] | None = None) -> Figure:
    """The occupancy grid (paper Fig. 4): obstacles black, unknown grey."""
    return _plot_grid(grid, None, ax, title, start, goal)


def plot_flo(grid: OccupancyGrid, flo_blocked: np.ndarray, ax: Axes | None = None, *,
             title: str | None = "formation-leader obstacles (FLO)",
             start: Sequence[float] | None = None, goal: Sequence[float] | None = None) -> Figure:
    """The map with the FLO overlaid (paper Fig. 6): where the leader must not be."""
    return _plot_grid(grid, _grid_mask(flo_blocked, grid, "flo_blocked"), ax, title, start, goal)


def _plot_grid(grid: OccupancyGrid, flo: np.ndarray | None, ax: Axes | None,
               title: str | None, start: Sequence[float] | None,
               goal: Sequence[float] | None) -> Figure:
    fig, ax = _new_axes(ax, _map_figsize(grid))
    handles = _draw_map(ax, grid, flo)
    if start is not None:
        ax.plot([start[0]], [start[1]], "o", color="tab:red", ms=7, label="leader start")
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, title)
    _legend(ax, handles)
    return fig


def plot_navfn(grid: OccupancyGrid, nf_values: np.ndarray, ax: Axes | None = None, *,
               flo_blocked: np.ndarray | None = None, levels: int | Sequence[float] = 25,
               goal: Sequence[float] | None = None, colorbar: bool = True,
               title: str | None = "navigation function level curves") -> Figure:
    """Level curves of a navigation function in metres; ``inf`` (unreachable) is masked."""
    fig, ax = _new_axes(ax, _map_figsize(grid))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    _draw_contours(ax, grid, nf_values, levels, colorbar)
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, title)
    _legend(ax, handles)
    return fig


def plot_flo_nf_path(grid: OccupancyGrid, flo_blocked: np.ndarray, nf_values: np.ndarray,
                     leader_path: np.ndarray, ax: Axes | None = None, *,
                     levels: int | Sequence[float] = 25, goal: Sequence[float] | None = None,
                     title: str | None = "FLO, navigation function and leader path") -> Figure:
    """Paper Fig. 8: the FLO, the NF level curves and the leader's trajectory."""
    fig, ax = _new_axes(ax, _map_figsize(grid))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    _draw_contours(ax, grid, nf_values, levels, colorbar=True)
    path = _trajectories(leader_path)[:, 0, :]
    ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=2.0, label="leader", zorder=5)
    ax.plot(path[:1, 0], path[:1, 1], "o", color="tab:red", ms=6, zorder=5)
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, title)
    _legend(ax, handles)
    return fig


# --- formation -----------------------------------------------------------------------
def plot_regions(offsets: np.ndarray, radii: Sequence[float] | np.ndarray,
                 body_radius: float | Sequence[float] | np.ndarray, ax: Axes | None = None, *,
                 names: Sequence[str] | None = None, parents: Sequence[int | None] | None = None,
                 cell_m: float | None = None,
                 title: str | None = "uncertainty regions around the perfect formation"
                 ) -> Figure:
    """The perfect formation with its uncertainty regions (paper Fig. 2, and Fig. 5).

    Parameters
    ----------
    offsets : array (n, 2)
        Perfect-formation positions relative to the leader (``D_i``), m.
    radii : array (n,)
        Certified UR radius of each robot (body not included), m.
    body_radius : float or array (n,)
        Body radius of each robot, m; the shaded disc is ``radius + body``.
    parents : sequence of int or None, optional
        Parent index of each robot; draws the tree edges ``d_ij``.
    cell_m : float, optional
        Also draw the region discretised on cells of this size (paper Fig. 5).
    """
    d = np.asarray(offsets, dtype=float)
    if d.ndim != 2 or d.shape[1] != 2:
        raise FormationError(f"offsets: expected an array (n, 2), got shape {d.shape}")
    n = d.shape[0]
    r = _per_robot(radii, n, "radii")
    body = _per_robot(body_radius, n, "body_radius")
    if np.any(r < 0) or np.any(body < 0) or not np.all(np.isfinite(r + body)):
        raise FormationError("radii and body_radius: expected finite values >= 0")
    label = _names(names, n)
    fig, ax = _new_axes(ax, (6.5, 5.0))
    reach = r + body
    if cell_m is not None:
        if not cell_m > 0:
            raise FormoptError(f"cell_m: expected a positive cell size, got {cell_m!r}")
        lo = np.floor((d - reach[:, None]).min(axis=0) / cell_m) * cell_m - cell_m
        hi = np.ceil((d + reach[:, None]).max(axis=0) / cell_m) * cell_m + cell_m
        xs = np.arange(lo[0], hi[0] - cell_m / 2, cell_m)
        ys = np.arange(lo[1], hi[1] - cell_m / 2, cell_m)
        # A cell belongs to the discretised region when its square meets some disc.
        cx = np.clip(d[:, 0, None, None], xs[None, None, :], xs[None, None, :] + cell_m)
        cy = np.clip(d[:, 1, None, None], ys[None, :, None], ys[None, :, None] + cell_m)
        dist = np.hypot(cx - d[:, 0, None, None], cy - d[:, 1, None, None])
        cells = (dist <= reach[:, None, None]).any(axis=0)
        ax.imshow(np.where(cells, 1.0, np.nan), origin="lower", cmap="Greys", vmin=0, vmax=2.5,
                  extent=(xs[0], xs[-1] + cell_m, ys[0], ys[-1] + cell_m),
                  interpolation="nearest", zorder=0)
    if parents is not None:
        if len(parents) != n:
            raise FormationError(f"parents: expected {n} entries, got {len(parents)}")
        for i, p in enumerate(parents):
            if p is not None:
                ax.annotate("", xy=d[i], xytext=d[p],
                            arrowprops={"arrowstyle": "->", "color": "0.35", "lw": 1.0})
    for i in range(n):
        c = _colour(i)
        ax.add_patch(Circle(d[i], reach[i], facecolor=c, alpha=0.22, edgecolor=c, lw=1.2,
                            zorder=1))
        if r[i] > 0:
            ax.add_patch(Circle(d[i], r[i], fill=False, edgecolor=c, ls="--", lw=0.9, zorder=2))
        ax.add_patch(Circle(d[i], max(body[i], 1e-3), facecolor="k", zorder=3))
        ax.annotate(f"{label[i]}\nUR {r[i]:.3g} m", d[i], xytext=(6, 6),
                    textcoords="offset points", fontsize="small")
    pad = float(reach.max()) + 0.3
    ax.set_xlim(d[:, 0].min() - pad, d[:, 0].max() + pad)
    ax.set_ylim(d[:, 1].min() - pad, d[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x relative to the leader [m]")
    ax.set_ylabel("y relative to the leader [m]")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title)
    return fig


def deviations_from_positions(positions: np.ndarray, offsets: np.ndarray,
                              leader_index: int = 0) -> np.ndarray:
    """Distance of each robot from its perfect-formation position, (steps, n), m.

    ``‖r_i - r_leader - D_i‖`` (the quantity an uncertainty region bounds, Def. 2.9).
    """
    pos = _trajectories(positions)
    d = np.asarray(offsets, dtype=float)
    if d.shape != pos.shape[1:]:
        raise FormationError(f"offsets: expected shape {pos.shape[1:]}, got {d.shape}")
    ref = pos[:, leader_index: leader_index + 1, :] + d[None, :, :]
    return np.linalg.norm(pos - ref, axis=-1)


# --- runs ----------------------------------------------------------------------------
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
                 upto: int | None = None) -> list:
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
    return artists


def plot_run(grid: OccupancyGrid, flo_blocked: np.ndarray | None, positions: np.ndarray,
             names: Sequence[str] | None, radii: Sequence[float] | np.ndarray,
             body_radius: float | Sequence[float] | np.ndarray, ax: Axes | None = None, *,
             t: np.ndarray | None = None, every_s: float | None = None, circles: int = 12,
             offsets: np.ndarray | None = None, leader_index: int = 0,
             goal: Sequence[float] | None = None,
             title: str | None = "trajectories with the certified regions") -> Figure:
    """Paper Fig. 7: trajectories of all robots, circles showing the UR sizes at intervals.

    The circles have radius ``radius + body``; they are centred at each robot's
    perfect-formation position ``r_leader + D_i`` when ``offsets`` is given (where the
    certificate puts them), otherwise at the robot itself. ``every_s`` (with ``t``)
    spaces them in time, else ``circles`` are spread evenly along the leader's path.
    """
    pos = _trajectories(positions)
    steps, n, _ = pos.shape
    label = _names(names, n)
    reach = _per_robot(radii, n, "radii") + _per_robot(body_radius, n, "body_radius")
    d = None if offsets is None else np.asarray(offsets, dtype=float).reshape(n, 2)
    tt = None if t is None else np.asarray(t, dtype=float)
    fig, ax = _new_axes(ax, _map_figsize(grid))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    marks = _circle_steps(pos[:, leader_index], tt, every_s, circles)
    _draw_robots(ax, pos, label, reach, d, leader_index, marks)
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, title)
    _legend(ax, handles)
    return fig


def plot_compare(grid: OccupancyGrid, flo_blocked: np.ndarray | None,
                 nf_values: np.ndarray | None,
                 paths_by_planner: Mapping[str, np.ndarray], ax: Axes | None = None, *,
                 levels: int | Sequence[float] = 25, goal: Sequence[float] | None = None,
                 title: str | None = "planners compared") -> Figure:
    """Leader trajectories of several planners over the FLO and the NF level curves.

    ``paths_by_planner`` maps a planner name to its leader path (steps, 2) or to all
    trajectories (steps, n, 2), whose robot 0 is drawn.
    """
    if not paths_by_planner:
        raise FormoptError("paths_by_planner: expected at least one planner, got none")
    fig, ax = _new_axes(ax, _map_figsize(grid))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    if nf_values is not None:
        _draw_contours(ax, grid, nf_values, levels, colorbar=False)
    styles = ("-", "--", "-.", ":")
    for k, (name, path) in enumerate(paths_by_planner.items()):
        p = _trajectories(path)[:, 0, :]
        ax.plot(p[:, 0], p[:, 1], ls=styles[k % len(styles)], color=_colour(k + 1), lw=2.0,
                label=str(name), zorder=5)
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, title)
    _legend(ax, handles)
    return fig


def plot_deviation(t: np.ndarray, deviations: np.ndarray, radii: Sequence[float] | np.ndarray,
                   names: Sequence[str] | None, ax: Axes | None = None, *,
                   title: str | None = "deviation from the perfect formation") -> Figure:
    """Each follower's deviation against its certified radius (dashed) over time.

    Robots with radius 0 and no deviation (the leader) are left out.
    """
    tt = np.asarray(t, dtype=float)
    dev = np.asarray(deviations, dtype=float)
    if dev.ndim == 1:
        dev = dev[:, None]
    if dev.ndim != 2 or dev.shape[0] != tt.shape[0]:
        raise FormoptError(f"deviations: expected shape ({tt.shape[0]}, n), got {dev.shape}")
    n = dev.shape[1]
    r = _per_robot(radii, n, "radii")
    label = _names(names, n)
    fig, ax = _new_axes(ax, (8.0, 4.0))
    shown = 0
    for i in range(n):
        if r[i] == 0 and not np.nanmax(np.abs(dev[:, i]), initial=0.0) > 0:
            continue
        c = _colour(i)
        ax.plot(tt, dev[:, i], color=c, lw=1.4, label=f"{label[i]} deviation")
        ax.axhline(r[i], color=c, ls="--", lw=1.0, label=f"{label[i]} certified {r[i]:.3g} m")
        over = dev[:, i] > r[i]
        if over.any():
            ax.plot(tt[over], dev[over, i], "x", color="k", ms=4,
                    label=f"{label[i]} outside its region")
        shown += 1
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖r_i − r_leader − D_i‖ [m]")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    if shown:
        ax.legend(fontsize="small", ncols=2)
    if title:
        ax.set_title(title)
    return fig


def plot_values(t: np.ndarray | Mapping[str, np.ndarray],
                values_by_planner: Mapping[str, np.ndarray], ax: Axes | None = None, *,
                ylabel: str = "V = ½‖ṙ‖² + (kp/2)·NF", xlabel: str = "t [s]",
                title: str | None = "control Lyapunov function along the run") -> Figure:
    """V over time (or steps) for one or several planners; ``t`` may be per planner."""
    if not values_by_planner:
        raise FormoptError("values_by_planner: expected at least one planner, got none")
    fig, ax = _new_axes(ax, (8.0, 4.0))
    for k, (name, values) in enumerate(values_by_planner.items()):
        v = np.asarray(values, dtype=float).ravel()
        tt = np.asarray(t[name] if isinstance(t, Mapping) else t, dtype=float).ravel()
        if tt.shape != v.shape:
            raise FormoptError(f"values of {name!r}: expected {tt.size} values (one per time), "
                               f"got {v.size}")
        ax.plot(tt, v, color=_colour(k + 1), lw=1.4, label=str(name))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return fig


# --- animation and files -------------------------------------------------------------
def animate_run(grid: OccupancyGrid, flo_blocked: np.ndarray | None, positions: np.ndarray,
                names: Sequence[str] | None, radii: Sequence[float] | np.ndarray,
                body_radius: float | Sequence[float] | np.ndarray, path: str | Path, *,
                t: np.ndarray | None = None, offsets: np.ndarray | None = None,
                leader_index: int = 0, goal: Sequence[float] | None = None,
                fps: int = 10, max_frames: int = 120, dpi: int = 70) -> Path:
    """Write an animated GIF of a run (Pillow writer): trails and the regions now."""
    from matplotlib.animation import PillowWriter

    pos = _trajectories(positions)
    steps, n, _ = pos.shape
    label = _names(names, n)
    reach = _per_robot(radii, n, "radii") + _per_robot(body_radius, n, "body_radius")
    d = None if offsets is None else np.asarray(offsets, dtype=float).reshape(n, 2)
    if max_frames < 1 or fps < 1:
        raise FormoptError(f"animate_run: expected fps and max_frames >= 1, got {fps}, "
                           f"{max_frames}")
    frames = np.unique(np.linspace(0, steps - 1, min(steps, max_frames)).round().astype(int))
    out = Path(path)
    fig, ax = _new_axes(None, _map_figsize(grid))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    _mark_goal(ax, goal)
    _style_map_axes(ax, grid, None)
    # Static proxies: the robots' own lines are redrawn (and removed) every frame.
    _legend(ax, [*handles, *(Line2D([], [], color=_colour(i), lw=1.6, label=label[i])
                             for i in range(n))])
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(out), dpi):
        artists: list = []
        for k in frames:
            for a in artists:
                a.remove()
            artists = _draw_robots(ax, pos, label, reach, d, leader_index,
                                   np.array([k]), upto=int(k))
            ax.set_title(f"t = {t[k]:.1f} s" if t is not None else f"step {k}")
            writer.grab_frame()
    return out


def save(fig: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write a figure (PNG by default, any suffix matplotlib knows) and return its path."""
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    return out
