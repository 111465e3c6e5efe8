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
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from formopt._plot_base import (
    FLO_RGB,
    FREE_RGB,
    OCCUPIED_RGB,
    UNKNOWN_RGB,
    UNSEEN_RGB,
    _circle_steps,
    _colour,
    _draw_contours,
    _draw_map,
    _draw_robots,
    _draw_unseen,
    _grid_mask,
    _legend,
    _map_figsize,
    _mark_goal,
    _names,
    _new_axes,
    _nf_handle,
    _per_robot,
    _region_handle,
    _set_title,
    _style_map_axes,
    _trajectories,
    map_image,
    new_figure,
    view_extent,
)
from formopt.exceptions import FormationError, FormoptError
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
    "animation_suffix",
    "view_extent",
    "deviations_from_positions",
    "save",
    "map_image",
    "new_figure",
    "FREE_RGB",
    "UNKNOWN_RGB",
    "FLO_RGB",
    "OCCUPIED_RGB",
    "UNSEEN_RGB",
]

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
    view = view_extent(grid, start, goal)
    fig, ax = _new_axes(ax, _map_figsize(view))
    handles = _draw_map(ax, grid, flo)
    if start is not None:
        ax.plot([start[0]], [start[1]], "o", color="tab:red", ms=7, label="leader start")
    _mark_goal(ax, goal)
    _style_map_axes(ax, view, title)
    _legend(ax, handles)
    return fig


def plot_navfn(grid: OccupancyGrid, nf_values: np.ndarray, ax: Axes | None = None, *,
               flo_blocked: np.ndarray | None = None, levels: int | Sequence[float] = 25,
               goal: Sequence[float] | None = None, colorbar: bool = True,
               title: str | None = "navigation function level curves") -> Figure:
    """Level curves of a navigation function in metres; ``inf`` (unreachable) is masked."""
    view = view_extent(grid, goal)
    fig, ax = _new_axes(ax, _map_figsize(view))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    if _draw_contours(ax, grid, nf_values, levels, colorbar) is not None:
        handles.append(_nf_handle())
    _mark_goal(ax, goal)
    _style_map_axes(ax, view, title)
    _legend(ax, handles)
    return fig


def plot_flo_nf_path(grid: OccupancyGrid, flo_blocked: np.ndarray, nf_values: np.ndarray,
                     leader_path: np.ndarray, ax: Axes | None = None, *,
                     levels: int | Sequence[float] = 25, goal: Sequence[float] | None = None,
                     known: np.ndarray | None = None,
                     title: str | None = "FLO, navigation function and leader path") -> Figure:
    """Paper Fig. 8: the FLO, the NF level curves and the leader's trajectory.

    ``known`` (a sensing run's revealed-cell mask) tints the cells never seen.
    """
    path = _trajectories(leader_path)[:, 0, :]
    view = view_extent(grid, path, goal)
    fig, ax = _new_axes(ax, _map_figsize(view))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    handles += _draw_unseen(ax, grid, known)
    if _draw_contours(ax, grid, nf_values, levels, colorbar=True) is not None:
        handles.append(_nf_handle())
    ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=2.0, label="leader", zorder=5)
    ax.plot(path[:1, 0], path[:1, 1], "o", color="tab:red", ms=6, zorder=5,
            label="leader start")
    _mark_goal(ax, goal)
    _style_map_axes(ax, view, title)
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

    Every mark has a legend entry: black disc = body, dashed circle = certified UR
    radius, shaded disc = UR + body (what the FLO keeps off obstacles), grey squares =
    the cells that disc touches, arrows = tree edges. Labels sit outside the discs.

    Parameters
    ----------
    offsets : array (n, 2)
        Perfect-formation positions relative to the leader (``D_i``), m.
    radii : array (n,)
        Certified UR radius of each robot (body not included), m.
    body_radius : float or array (n,)
        Body radius of each robot, m; the shaded disc is ``radius + body``.
    ax : Axes, optional
        Draw here instead of a new figure.
    names : sequence of str, optional
        Robot names for the labels.
    parents : sequence of int or None, optional
        Parent index of each robot; draws the tree edges ``d_ij``.
    cell_m : float, optional
        Also draw the region discretised on cells of this size (paper Fig. 5).
    title : str, optional
        Axes title.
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
    handles: list = [
        Line2D([], [], marker="o", ms=8, color="k", ls="none", label="body"),
        Line2D([], [], color="0.3", ls="--", lw=0.9, label="certified UR radius"),
        Patch(facecolor="0.5", alpha=0.3, edgecolor="0.3",
              label="UR + body (kept off obstacles)"),
    ]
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
        handles.append(Patch(facecolor=(0.7, 0.7, 0.7),
                             label=f"cells it touches ({cell_m:g} m grid, Fig. 5)"))
    if parents is not None:
        if len(parents) != n:
            raise FormationError(f"parents: expected {n} entries, got {len(parents)}")
        for i, p in enumerate(parents):
            if p is not None:
                # From body edge to body edge, so the arrowhead is not under a disc.
                gap = d[i] - d[p]
                u = gap / max(float(np.hypot(*gap)), 1e-12)
                ax.annotate("", xy=d[i] - u * body[i], xytext=d[p] + u * body[p],
                            arrowprops={"arrowstyle": "->", "color": "0.35", "lw": 1.0,
                                        "shrinkA": 0, "shrinkB": 0})
        handles.append(Line2D([], [], color="0.35", lw=1.0, marker=">", ms=5,
                              label="tree edge (parent → robot)"))
    centre = d.mean(axis=0)
    span = float(np.ptp(d, axis=0).max()) if n > 1 else 1.0
    for i in range(n):
        c = _colour(i)
        ax.add_patch(Circle(d[i], reach[i], facecolor=c, alpha=0.22, edgecolor=c, lw=1.2,
                            zorder=1))
        if r[i] > 0:
            # Above the body: a radius smaller than the body would vanish under it.
            ax.add_patch(Circle(d[i], r[i], fill=False, edgecolor=c, ls="--", lw=1.2, zorder=4))
        ax.add_patch(Circle(d[i], max(body[i], 1e-3), facecolor="k", zorder=3))
        # Outside the shaded disc, away from the formation's centre: never under a body.
        away = d[i] - centre
        norm = float(np.hypot(*away))
        u = away / norm if norm > 1e-9 else np.array([0.0, 1.0])
        at = d[i] + u * (reach[i] + 0.04 * span + 0.02)
        text = f"{label[i]}\nUR {r[i]:.3g} m" if r[i] > 0 else f"{label[i]} (reference)"
        ax.annotate(text, at, ha="left" if u[0] >= -0.3 else "right",
                    va="bottom" if u[1] >= -0.3 else "top", fontsize="small", zorder=6,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                          "alpha": 0.8})
    pad = float(reach.max()) + 0.25 * span + 0.3
    ax.set_xlim(d[:, 0].min() - pad, d[:, 0].max() + pad)
    ax.set_ylim(d[:, 1].min() - pad, d[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x relative to the leader [m]")
    ax.set_ylabel("y relative to the leader [m]")
    ax.grid(True, lw=0.3)
    # Below the axes: inside, it would cover discs or labels.
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=2,
              fontsize="x-small", framealpha=0.85)
    _set_title(ax, title)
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
def plot_run(grid: OccupancyGrid, flo_blocked: np.ndarray | None, positions: np.ndarray,
             names: Sequence[str] | None, radii: Sequence[float] | np.ndarray,
             body_radius: float | Sequence[float] | np.ndarray, ax: Axes | None = None, *,
             t: np.ndarray | None = None, every_s: float | None = None, circles: int = 12,
             offsets: np.ndarray | None = None, leader_index: int = 0,
             goal: Sequence[float] | None = None, known: np.ndarray | None = None,
             title: str | None = "trajectories with the certified regions") -> Figure:
    """Paper Fig. 7: trajectories of all robots, circles showing the UR sizes at intervals.

    The circles have radius ``radius + body``; they are centred at each robot's
    perfect-formation position ``r_leader + D_i`` when ``offsets`` is given (where the
    certificate puts them), otherwise at the robot itself. ``every_s`` (with ``t``)
    spaces them in time, else ``circles`` are spread evenly along the leader's path.
    ``known`` (a sensing run's revealed-cell mask, grid-shaped) tints the cells the
    sensors never saw. The view is cropped to the known map and the trajectories.
    """
    pos = _trajectories(positions)
    steps, n, _ = pos.shape
    label = _names(names, n)
    reach = _per_robot(radii, n, "radii") + _per_robot(body_radius, n, "body_radius")
    d = None if offsets is None else np.asarray(offsets, dtype=float).reshape(n, 2)
    tt = None if t is None else np.asarray(t, dtype=float)
    view = view_extent(grid, pos, goal)
    fig, ax = _new_axes(ax, _map_figsize(view))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    handles += _draw_unseen(ax, grid, known)
    marks = _circle_steps(pos[:, leader_index], tt, every_s, circles)
    _draw_robots(ax, pos, label, reach, d, leader_index, marks)
    ax.plot(pos[0, :, 0], pos[0, :, 1], "s", color="0.2", ms=4, ls="none", zorder=5,
            label="start")
    handles.append(_region_handle(d))
    _mark_goal(ax, goal)
    _style_map_axes(ax, view, title)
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
    paths = {name: _trajectories(p)[:, 0, :] for name, p in paths_by_planner.items()}
    view = view_extent(grid, *paths.values(), goal)
    fig, ax = _new_axes(ax, _map_figsize(view))
    handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
    if nf_values is not None and _draw_contours(ax, grid, nf_values, levels,
                                                colorbar=False) is not None:
        handles.append(_nf_handle())
    styles = ("-", "--", "-.", ":")
    for k, (name, p) in enumerate(paths.items()):
        ax.plot(p[:, 0], p[:, 1], ls=styles[k % len(styles)], color=_colour(k + 1), lw=2.0,
                label=str(name), zorder=5 + k)
    _mark_goal(ax, goal)
    _style_map_axes(ax, view, title)
    _legend(ax, handles)
    return fig


_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def plot_deviation(t: np.ndarray, deviations: np.ndarray, radii: Sequence[float] | np.ndarray,
                   names: Sequence[str] | None, ax: Axes | None = None, *,
                   title: str | None = "deviation from the perfect formation") -> Figure:
    """Each follower's deviation against its certified radius (dashed) over time.

    Robots with radius 0 and no deviation (the leader) are left out. Each robot has
    its own colour, line style and marker, drawn in order with slight transparency, so
    curves that coincide (symmetric followers) stay visible: the legend says which.
    Equal radii share one horizontal line.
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
    fig, ax = _new_axes(ax, (8.0, 4.8))
    shown = [i for i in range(n)
             if not (r[i] == 0 and not np.nanmax(np.abs(dev[:, i]), initial=0.0) > 0)]
    scale = max(float(np.nanmax(np.abs(dev), initial=0.0)), 1e-12)
    every = max(1, tt.size // 12)
    for k, i in enumerate(shown):
        c = _colour(i)
        # Within half a percent of the axis the curves look like one: say so.
        same = [label[j] for j in shown[:k] if np.allclose(dev[:, i], dev[:, j], rtol=0,
                                                             atol=5e-3 * scale)]
        extra = f" (on top of {', '.join(same)})" if same else ""
        ax.plot(tt, dev[:, i], color=c, lw=1.6 if not same else 1.3, alpha=0.85,
                ls=_STYLES[k % len(_STYLES)], marker=_MARKERS[k % len(_MARKERS)], ms=5,
                markevery=(k * every // max(len(shown), 1), every), zorder=3 + k,
                label=f"{label[i]} deviation{extra}")
        over = dev[:, i] > r[i]
        if over.any():
            ax.plot(tt[over], dev[over, i], "x", color="k", ms=4, zorder=20,
                    label=f"{label[i]} outside its region")
    dashes = ((0, (6, 3)), (0, (2, 2)), (0, (8, 2, 2, 2)), (0, (1, 3)))
    for m, value in enumerate(sorted({float(r[i]) for i in shown})):
        who = [label[i] for i in shown if float(r[i]) == value]
        c = _colour(shown[[float(r[i]) for i in shown].index(value)]) if len(who) == 1 else "k"
        ax.axhline(value, color=c, ls=dashes[m % len(dashes)], lw=1.0, zorder=2,
                   label=f"certified radius {value:.3g} m ({', '.join(who)})")
        # The value on the line itself, so it reads without the legend.
        ax.annotate(f"{value:.3g} m", (1.0, value), xycoords=("axes fraction", "data"),
                    xytext=(-4, 2), textcoords="offset points", ha="right", va="bottom",
                    fontsize="x-small", color=c)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖r_i − r_leader − D_i‖ [m]")
    top = max([float(np.nanmax(dev[:, i], initial=0.0)) for i in shown] +
              [float(r[i]) for i in shown] + [0.0])
    ax.set_ylim(0.0, 1.08 * top if top > 0 else 1.0)
    ax.grid(True, lw=0.3)
    if shown:
        # Below the axes: inside, it would hide a curve or a radius line.
        ax.legend(fontsize="small", ncols=3, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                  framealpha=0.85)
    _set_title(ax, title)
    return fig


def plot_values(t: np.ndarray | Mapping[str, np.ndarray],
                values_by_planner: Mapping[str, np.ndarray], ax: Axes | None = None, *,
                ylabel: str = "V = ½‖ṙ‖² + (kp/2)·NF", xlabel: str = "t [s]",
                updates: np.ndarray | Sequence[float] | None = None, mark_rises: bool = False,
                title: str | None = "control Lyapunov function along the run") -> Figure:
    """V over time (or steps) for one or several planners; ``t`` may be per planner.

    ``updates`` (times at which the robots' map changed) are drawn as ticks along the
    bottom. ``mark_rises`` marks every step where a series increased: in a sensing run
    the CLF can only rise when a map update changed the navigation function (between
    updates the planner keeps ``V̇ ≤ 0``), which explains the jumps.
    """
    if not values_by_planner:
        raise FormoptError("values_by_planner: expected at least one planner, got none")
    fig, ax = _new_axes(ax, (8.0, 4.0))
    rise_label = "V rose: a map update changed the NF"
    for k, (name, values) in enumerate(values_by_planner.items()):
        v = np.asarray(values, dtype=float).ravel()
        tt = np.asarray(t[name] if isinstance(t, Mapping) else t, dtype=float).ravel()
        if tt.shape != v.shape:
            raise FormoptError(f"values of {name!r}: expected {tt.size} values (one per time), "
                               f"got {v.size}")
        ax.plot(tt, v, color=_colour(k + 1), lw=1.4, label=str(name), zorder=3 + k)
        if mark_rises and v.size > 1:
            # Rounding noise is far below this; a real rise is an NF change.
            up = np.flatnonzero(np.diff(v) > 1e-9 * max(1.0, float(np.nanmax(np.abs(v)))))
            if up.size:
                ax.plot(tt[up + 1], v[up + 1], "^", color=_colour(k + 1), mec="k", ms=6,
                        ls="none", zorder=10, label=rise_label)
                rise_label = "_" + rise_label  # one legend entry for all series
    if updates is not None and np.size(updates):
        ax.plot(np.asarray(updates, dtype=float), np.zeros(np.size(updates)), "|", ms=10,
                color="0.3", transform=ax.get_xaxis_transform(), clip_on=False,
                label="map updates")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize="small")
    _set_title(ax, title)
    return fig


# --- animation and files -------------------------------------------------------------
def animation_suffix() -> str:
    """``".mp4"`` when matplotlib finds ffmpeg, else ``".gif"``: what :func:`animate_run`
    writes with ``fmt="auto"`` (callers check that file name before writing)."""
    from matplotlib.animation import FFMpegWriter

    return ".mp4" if FFMpegWriter.isAvailable() else ".gif"


def animate_run(grid: OccupancyGrid, flo_blocked: np.ndarray | None, positions: np.ndarray,
                names: Sequence[str] | None, radii: Sequence[float] | np.ndarray,
                body_radius: float | Sequence[float] | np.ndarray, path: str | Path, *,
                t: np.ndarray | None = None, offsets: np.ndarray | None = None,
                leader_index: int = 0, goal: Sequence[float] | None = None,
                headings: np.ndarray | None = None, fmt: str = "auto",
                fps: int = 10, max_frames: int = 120, dpi: int = 100) -> Path:
    """Write an animation of a run: trails, the regions now and (unicycles) headings.

    Parameters
    ----------
    path : str or Path
        Output file. With ``fmt="auto"`` its suffix is replaced by
        :func:`animation_suffix` (MP4 when ffmpeg is present, GIF otherwise).
    headings : array (steps, n), optional
        Unicycle headings, rad; drawn as an arrow at each robot.
    fmt : {"auto", "gif", "mp4"}
        ``gif`` uses Pillow (always available), ``mp4`` needs ffmpeg.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter

    pos = _trajectories(positions)
    steps, n, _ = pos.shape
    label = _names(names, n)
    reach = _per_robot(radii, n, "radii") + _per_robot(body_radius, n, "body_radius")
    d = None if offsets is None else np.asarray(offsets, dtype=float).reshape(n, 2)
    if max_frames < 1 or fps < 1:
        raise FormoptError(f"animate_run: expected fps and max_frames >= 1, got {fps}, "
                           f"{max_frames}")
    if fmt not in ("auto", "gif", "mp4"):
        raise FormoptError(f"animate_run: fmt must be 'auto', 'gif' or 'mp4', got {fmt!r}")
    head = None
    if headings is not None:
        head = np.asarray(headings, dtype=float)
        if head.shape != (steps, n):
            raise FormoptError(f"headings: expected shape ({steps}, {n}), got {head.shape}")
    out = Path(path)
    if fmt == "auto":
        out = out.with_suffix(animation_suffix())
    elif out.suffix.lower() != f".{fmt}":
        out = out.with_suffix(f".{fmt}")
    frames = np.unique(np.linspace(0, steps - 1, min(steps, max_frames)).round().astype(int))
    view = view_extent(grid, pos, goal)
    arrow = max(float(reach.max()) * 1.5, 0.03 * max(view[1] - view[0], view[3] - view[2]))
    # Sized for a screen or a slide: 8 in at 100 dpi, fonts a step larger than figures.
    with matplotlib.rc_context({"font.size": 13, "legend.fontsize": 11}):
        fig, ax = _new_axes(None, _map_figsize(view, width=8.0))
        handles = _draw_map(ax, grid, _grid_mask(flo_blocked, grid, "flo_blocked"))
        _mark_goal(ax, goal)
        _style_map_axes(ax, view, None)
        # Static proxies: the robots' own lines are redrawn (and removed) every frame.
        _legend(ax, [*handles, *(Line2D([], [], color=_colour(i), lw=1.6, label=label[i])
                                 for i in range(n)), _region_handle(d)])
        writer = (FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
                  if out.suffix.lower() == ".mp4" else PillowWriter(fps=fps))
        with writer.saving(fig, str(out), dpi):
            artists: list = []
            for k in frames:
                for a in artists:
                    a.remove()
                artists = _draw_robots(ax, pos, label, reach, d, leader_index,
                                       np.array([k]), upto=int(k), headings=head,
                                       arrow_m=arrow)
                ax.set_title(f"t = {t[k]:.1f} s" if t is not None else f"step {k}")
                writer.grab_frame()
    return out


def save(fig: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write a figure (PNG by default, any suffix matplotlib knows) and return its path."""
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    return out
