"""Figures of formopt.plot: artists, extents, conventions, edge cases, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.contour import ContourSet
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Circle
from PIL import Image

from formopt import plot
from formopt.exceptions import FormationError, FormoptError, MapError
from formopt.grid import OccupancyGrid

OFFSETS = np.array([[0.0, 0.0], [-1.5, 0.75], [-1.5, -0.75]])
RADII = np.array([0.0, 0.375, 0.375])
NAMES = ("leader", "left", "right")


@pytest.fixture
def grid() -> OccupancyGrid:
    occ = np.zeros((20, 40), dtype=bool)
    occ[0, :5] = True          # bottom-left corner: tells row 0 = bottom
    occ[8:12, 18:22] = True
    unknown = np.zeros_like(occ)
    unknown[15:, 30:] = True
    return OccupancyGrid(occ, 0.25, (-1.0, 2.0), unknown)


@pytest.fixture
def flo(grid: OccupancyGrid) -> np.ndarray:
    b = grid.occupied.copy()
    b[6:14, 16:28] = True
    return b


@pytest.fixture
def nf(grid: OccupancyGrid, flo: np.ndarray) -> np.ndarray:
    rows, cols = np.indices(grid.shape)
    values = grid.resolution_m * np.hypot(rows - 10, cols - 35)
    values[flo] = np.inf
    return values


def _run(steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 6.0, steps)
    leader = np.stack([1.0 + 0.9 * t, 4.0 + 0.1 * t], axis=-1)
    return t, leader[:, None, :] + OFFSETS[None]


def _images(fig: Figure) -> list[AxesImage]:
    return [a for ax in fig.axes for a in ax.get_images()]


def _contours(fig: Figure) -> list:
    return [c for ax in fig.axes for c in ax.collections if isinstance(c, ContourSet)]


def _circles(fig: Figure) -> list[Circle]:
    return [p for p in fig.axes[0].patches if isinstance(p, Circle)]


# --- maps ----------------------------------------------------------------------------
def test_map_image_colours_and_precedence(grid: OccupancyGrid, flo: np.ndarray) -> None:
    img = plot.map_image(grid, flo)
    assert img.shape == (*grid.shape, 3)
    np.testing.assert_array_equal(img[grid.occupied], np.broadcast_to(plot.OCCUPIED_RGB,
                                                                      (grid.occupied.sum(), 3)))
    only_flo = flo & ~grid.occupied & ~grid.unknown
    assert only_flo.any()
    assert np.all(img[only_flo] == plot.FLO_RGB)
    assert np.all(img[grid.unknown] == plot.UNKNOWN_RGB)
    free = ~flo & ~grid.occupied & ~grid.unknown
    assert np.all(img[free] == 1.0)


def test_plot_map_uses_extent_origin_lower_equal_aspect(grid: OccupancyGrid) -> None:
    fig = plot.plot_map(grid, start=(0.0, 3.0), goal=(8.0, 5.0))
    assert isinstance(fig, Figure)
    (im,) = _images(fig)
    assert im.origin == "lower"
    assert tuple(im.get_extent()) == pytest.approx(grid.extent)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx(grid.extent[:2])
    assert ax.get_ylim() == pytest.approx(grid.extent[2:])
    assert ax.get_aspect() == 1.0
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    # Row 0 of the array is drawn at the bottom: the occupied bottom-left cells are dark.
    data = np.asarray(im.get_array())
    assert np.all(data[0, :5] == plot.OCCUPIED_RGB)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "unknown" in labels and "goal" in labels


def test_plot_flo_rejects_wrong_shape(grid: OccupancyGrid) -> None:
    with pytest.raises(MapError, match=r"shape \(20, 40\)"):
        plot.plot_flo(grid, np.zeros((3, 3), dtype=bool))


def test_plot_navfn_levels_inside_finite_range(grid: OccupancyGrid, nf: np.ndarray,
                                               flo: np.ndarray) -> None:
    fig = plot.plot_navfn(grid, nf, flo_blocked=flo, levels=10)
    (cs,) = _contours(fig)
    finite = nf[np.isfinite(nf)]
    assert len(cs.levels) == 10
    assert finite.min() < min(cs.levels) and max(cs.levels) <= finite.max()
    assert len(fig.axes) == 2  # the map and its colorbar


@pytest.mark.parametrize("fill", [np.inf, np.nan, 3.0])
def test_plot_navfn_degenerate_values_draw_no_contours(grid: OccupancyGrid, fill: float) -> None:
    values = np.full(grid.shape, fill)
    fig = plot.plot_navfn(grid, values)
    assert _contours(fig) == []
    assert len(_images(fig)) == 1


def test_plot_navfn_explicit_levels_outside_range_are_dropped(grid: OccupancyGrid,
                                                              nf: np.ndarray) -> None:
    fig = plot.plot_navfn(grid, nf, levels=[-5.0, 1.0, 2.0, 1e6], colorbar=False)
    (cs,) = _contours(fig)
    assert list(cs.levels) == [1.0, 2.0]


def test_plot_flo_nf_path_draws_leader(grid: OccupancyGrid, flo: np.ndarray,
                                       nf: np.ndarray) -> None:
    _, pos = _run()
    fig = plot.plot_flo_nf_path(grid, flo, nf, pos[:, 0], goal=(8.0, 4.5))
    ax = fig.axes[0]
    leader = [ln for ln in ax.get_lines() if ln.get_label() == "leader"]
    assert len(leader) == 1
    np.testing.assert_allclose(leader[0].get_xydata(), pos[:, 0])
    assert len(_contours(fig)) == 1


# --- regions -------------------------------------------------------------------------
def test_plot_regions_disc_radii_and_centres() -> None:
    fig = plot.plot_regions(OFFSETS, RADII, 0.1, names=NAMES, parents=[None, 0, 0])
    circles = _circles(fig)
    shaded = [c for c in circles if c.get_fill() and c.get_alpha() is not None]
    assert sorted(c.radius for c in shaded) == pytest.approx(sorted(RADII + 0.1))
    for c in shaded:
        assert any(np.allclose(c.center, d) for d in OFFSETS)
    dashed = [c for c in circles if not c.get_fill()]
    assert sorted(c.radius for c in dashed) == pytest.approx([0.375, 0.375])
    assert fig.axes[0].get_aspect() == 1.0


def test_plot_regions_cells_cover_discs_and_only_touching_cells() -> None:
    """Fig. 5 discretisation: a cell is shown iff its square meets some disc."""
    h = 0.1
    fig = plot.plot_regions(OFFSETS, RADII, 0.1, cell_m=h)
    (im,) = _images(fig)
    cells = np.isfinite(np.ma.filled(im.get_array(), np.nan))
    x0, x1, y0, y1 = im.get_extent()
    assert cells.shape == (round((y1 - y0) / h), round((x1 - x0) / h))
    reach = RADII + 0.1
    # Independent check on dense samples: every point of a disc lies in a shown cell...
    rng = np.random.default_rng(1)
    for d, r in zip(OFFSETS, reach, strict=True):
        ang, rad = rng.uniform(0, 2 * np.pi, 4000), r * np.sqrt(rng.uniform(0, 1, 4000))
        pts = d + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
        col = np.floor((pts[:, 0] - x0) / h).astype(int)
        row = np.floor((pts[:, 1] - y0) / h).astype(int)
        assert cells[row, col].all()
    # ...and every shown cell has a corner or edge point within some disc.
    rows, cols = np.nonzero(cells)
    lo = np.stack([x0 + cols * h, y0 + rows * h], axis=-1)
    near = np.clip(OFFSETS[:, None, :], lo[None], lo[None] + h)
    dist = np.linalg.norm(near - OFFSETS[:, None, :], axis=-1)
    assert np.all((dist <= reach[:, None] + 1e-12).any(axis=0))


def test_plot_regions_bad_input() -> None:
    with pytest.raises(FormationError, match="one value per robot"):
        plot.plot_regions(OFFSETS, [0.1, 0.2], 0.1)
    with pytest.raises(FormationError, match=r"\(n, 2\)"):
        plot.plot_regions(np.zeros(3), RADII, 0.1)
    with pytest.raises(FormationError, match=">= 0"):
        plot.plot_regions(OFFSETS, [0.0, -0.1, 0.1], 0.1)
    with pytest.raises(FormationError, match="3 names"):
        plot.plot_regions(OFFSETS, RADII, 0.1, names=("a",))


# --- runs ----------------------------------------------------------------------------
def test_deviations_from_positions_closed_form() -> None:
    t, pos = _run(10)
    shift = np.zeros_like(pos)
    shift[:, 1, 0] = 0.3 * np.sin(t)
    shift[:, 2, 1] = -0.2
    dev = plot.deviations_from_positions(pos + shift, OFFSETS)
    np.testing.assert_allclose(dev[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(dev[:, 1], 0.3 * np.abs(np.sin(t)), atol=1e-12)
    np.testing.assert_allclose(dev[:, 2], 0.2, atol=1e-12)
    with pytest.raises(FormationError):
        plot.deviations_from_positions(pos, OFFSETS[:2])


def test_plot_run_circles_at_reference_positions(grid: OccupancyGrid, flo: np.ndarray) -> None:
    _, pos = _run()
    fig = plot.plot_run(grid, flo, pos, NAMES, RADII, 0.1, offsets=OFFSETS, circles=5)
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() in NAMES]
    assert len(lines) == 3
    circles = _circles(fig)
    assert len(circles) == 3 * 5
    assert sorted({round(c.radius, 9) for c in circles}) == pytest.approx([0.1, 0.475])
    for c in circles:
        # Every circle centre is the leader's position plus one robot's offset.
        assert any(np.allclose(np.asarray(c.center) - o, pos[k, 0])
                   for o in OFFSETS for k in range(pos.shape[0]))


def test_plot_run_circles_evenly_along_path_not_in_time(grid: OccupancyGrid) -> None:
    """A leader that stalls for most of the run must not pile its circles up."""
    steps = 200
    x = np.concatenate([np.linspace(0.0, 8.0, 20), np.full(steps - 20, 8.0)])
    pos = np.stack([x, np.full(steps, 4.0)], axis=-1)[:, None, :]
    fig = plot.plot_run(grid, None, pos, ["leader"], [0.2], 0.1, circles=5)
    xs = sorted(c.center[0] for c in _circles(fig))
    assert xs == pytest.approx([0.0, 2.0, 4.0, 6.0, 8.0], abs=0.45)


def test_plot_run_every_s_and_single_step(grid: OccupancyGrid) -> None:
    t, pos = _run(61)
    fig = plot.plot_run(grid, None, pos, NAMES, RADII, [0.1, 0.1, 0.1], t=t, every_s=2.0)
    assert len(_circles(fig)) == 3 * 4          # t = 0, 2, 4, 6
    fig = plot.plot_run(grid, None, pos[:1], NAMES, RADII, 0.1)
    assert len(_circles(fig)) == 3


def test_plot_run_bad_input(grid: OccupancyGrid) -> None:
    _, pos = _run()
    with pytest.raises(FormoptError, match=r"\(steps, n, 2\)"):
        plot.plot_run(grid, None, pos[..., :1], NAMES, RADII, 0.1)
    with pytest.raises(FormationError, match="one value per robot"):
        plot.plot_run(grid, None, pos, NAMES, RADII[:2], 0.1)


def test_plot_deviation_skips_leader_and_marks_excess() -> None:
    t = np.linspace(0, 10, 101)
    dev = np.stack([np.zeros_like(t), 0.3 * np.sin(t) ** 2, 0.1 + 0.05 * t], axis=-1)
    fig = plot.plot_deviation(t, dev, RADII, NAMES)
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert not any(lab.startswith("leader") for lab in labels)
    assert "left deviation" in labels and "right deviation" in labels
    assert "right outside its region" in labels       # 0.1 + 0.05 t exceeds 0.375
    assert "left outside its region" not in labels
    marks = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "right outside its region"]
    assert np.all(marks[0].get_ydata() > 0.375)
    with pytest.raises(FormoptError, match="deviations"):
        plot.plot_deviation(t[:5], dev, RADII, NAMES)


def test_plot_values_several_planners_own_times() -> None:
    t = {"discrete": np.arange(5.0), "continuous": np.arange(3.0)}
    v = {"discrete": np.array([4, 3, 2, 1, np.inf]), "continuous": np.array([4, 2, 0.0])}
    fig = plot.plot_values(t, v)
    lines = fig.axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["discrete", "continuous"]
    np.testing.assert_array_equal(lines[1].get_ydata(), [4, 2, 0])
    with pytest.raises(FormoptError, match="one per time"):
        plot.plot_values(np.arange(4.0), {"a": np.arange(3.0)})
    with pytest.raises(FormoptError, match="at least one"):
        plot.plot_values(np.arange(4.0), {})


def test_plot_compare_one_line_per_planner(grid: OccupancyGrid, flo: np.ndarray,
                                           nf: np.ndarray) -> None:
    _, pos = _run()
    fig = plot.plot_compare(grid, flo, nf, {"discrete": pos, "classic": pos[:, 0] + 0.2})
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert labels.count("discrete") == 1 and labels.count("classic") == 1
    with pytest.raises(FormoptError):
        plot.plot_compare(grid, flo, nf, {})


def test_new_figure_shape() -> None:
    fig, axes = plot.new_figure(2, 3)
    assert axes.shape == (2, 3) and len(fig.axes) == 6


# --- files ---------------------------------------------------------------------------
def test_save_writes_png(tmp_path: Path, grid: OccupancyGrid) -> None:
    out = plot.save(plot.plot_map(grid), tmp_path / "map.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out) as im:
        assert im.width > 300 and im.height > 100


def test_animate_run_gif_frames(tmp_path: Path, grid: OccupancyGrid, flo: np.ndarray) -> None:
    t, pos = _run(40)
    out = plot.animate_run(grid, flo, pos, NAMES, RADII, 0.1, tmp_path / "run.gif", t=t,
                           offsets=OFFSETS, max_frames=8, fps=5, fmt="gif")
    assert out == tmp_path / "run.gif"
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == 8
    with pytest.raises(FormoptError, match="max_frames"):
        plot.animate_run(grid, flo, pos, NAMES, RADII, 0.1, tmp_path / "x.gif", max_frames=0)


def test_no_pyplot_state_left_behind(grid: OccupancyGrid) -> None:
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plot.plot_map(grid)
    assert plt.get_fignums() == before


def test_animation_is_mp4_with_ffmpeg_and_gif_without(tmp_path: Path, grid: OccupancyGrid,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.animation import FFMpegWriter

    t, pos = _run(20)
    heads = np.zeros(pos.shape[:2])
    if FFMpegWriter.isAvailable():
        out = plot.animate_run(grid, None, pos, NAMES, RADII, 0.1, tmp_path / "run.gif", t=t,
                               headings=heads, max_frames=5)
        assert out.suffix == ".mp4" and out.read_bytes()[4:8] == b"ftyp"
    monkeypatch.setattr(FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    assert plot.animation_suffix() == ".gif"
    out = plot.animate_run(grid, None, pos, NAMES, RADII, 0.1, tmp_path / "b.mp4", t=t,
                           headings=heads, max_frames=5)
    assert out == tmp_path / "b.gif"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 5
    with pytest.raises(FormoptError, match="headings"):
        plot.animate_run(grid, None, pos, NAMES, RADII, 0.1, tmp_path / "c.gif",
                         headings=heads[:, :2])


def test_headings_drawn_as_arrows_along_theta() -> None:
    from formopt._plot_base import _draw_robots

    fig, axes = plot.new_figure()
    ax = axes[0, 0]
    _, pos = _run(10)
    theta = np.tile([0.0, np.pi / 2, -np.pi / 4], (10, 1))
    artists = _draw_robots(ax, pos, NAMES, np.full(3, 0.2), None, 0, np.array([9]),
                           headings=theta, arrow_m=0.5)
    arrows = [a for a in artists if hasattr(a, "xyann")]
    assert len(arrows) == 3
    for i, a in enumerate(arrows):
        d = np.subtract(a.xy, a.xyann)
        np.testing.assert_allclose(d, 0.5 * np.array([np.cos(theta[9, i]), np.sin(theta[9, i])]),
                                   atol=1e-12)


def test_view_extent_crops_to_known_cells_and_points() -> None:
    occ = np.zeros((100, 100), dtype=bool)
    unknown = np.ones_like(occ)
    unknown[40:60, 30:50] = False         # known: x in [3, 5), y in [4, 6) at 0.1 m cells
    g = OccupancyGrid(occ, 0.1, (0.0, 0.0), unknown)
    x0, x1, y0, y1 = plot.view_extent(g, margin_m=0.0)
    assert (x0, x1, y0, y1) == pytest.approx((3.0, 5.0, 4.0, 6.0))
    x0, x1, y0, y1 = plot.view_extent(g, np.array([[7.0, 5.0]]), margin_m=0.5)
    assert (x0, x1, y0, y1) == pytest.approx((2.5, 7.5, 3.5, 6.5))
    fig = plot.plot_map(g)
    assert fig.axes[0].get_xlim() == pytest.approx((2.8, 5.2))   # pad: two cells
    # A mostly known map keeps its full frame.
    mostly = OccupancyGrid(occ, 0.1, (0.0, 0.0), np.zeros_like(occ))
    assert plot.view_extent(mostly) == pytest.approx(mostly.extent)


def test_plot_run_marks_unseen_cells_and_explains_circles(grid: OccupancyGrid,
                                                          flo: np.ndarray) -> None:
    _, pos = _run()
    known = np.zeros(grid.shape, dtype=bool)
    known[:, :20] = True
    fig = plot.plot_run(grid, flo, pos, NAMES, RADII, 0.1, offsets=OFFSETS, known=known)
    labels = [h.get_label() for h in fig.axes[0].get_legend().legend_handles]
    assert "never seen by the sensors" in labels
    assert any(lab.startswith("certified region + body") for lab in labels)
    assert "start" in labels and "FLO" in labels
    hatched = [c for c in _contours(fig) if c.hatches and c.hatches[0]]
    assert len(hatched) == 1
    # The hatched area is the unseen cells: its edge lies between col 19 and col 20.
    x_edge = grid.origin_xy[0] + 20 * grid.resolution_m
    verts = np.concatenate([p.vertices for p in hatched[0].get_paths()])
    assert verts[:, 0].min() == pytest.approx(x_edge, abs=grid.resolution_m / 2 + 1e-9)
    fig = plot.plot_run(grid, flo, pos, NAMES, RADII, 0.1, known=np.ones(grid.shape, bool))
    assert not [c for c in _contours(fig) if c.hatches and c.hatches[0]]
    with pytest.raises(MapError, match="known"):
        plot.plot_run(grid, flo, pos, NAMES, RADII, 0.1, known=known[:, :3])


def test_plot_regions_legend_and_labels_outside_discs() -> None:
    fig = plot.plot_regions(OFFSETS, RADII, 0.1, names=NAMES, parents=[None, 0, 0], cell_m=0.1,
                            title="paper's bound (Example 2.10): (exact (formopt))")
    ax = fig.axes[0]
    labels = [h.get_label() for h in ax.get_legend().legend_handles]
    for expected in ("body", "certified UR radius", "UR + body (kept off obstacles)",
                     "cells it touches (0.1 m grid, Fig. 5)", "tree edge (parent → robot)"):
        assert expected in labels
    texts = [a for a in ax.texts if a.get_text()]
    assert len(texts) == 3
    for a, centre, r in zip(texts, OFFSETS, RADII + 0.1, strict=True):
        assert np.hypot(*(np.asarray(a.xy) - centre)) > r   # never under the disc
    assert "((" not in ax.get_title() and "))" not in ax.get_title()
    assert ax.get_title() == "paper's bound (Example 2.10): (exact, formopt)"


def test_plot_deviation_identical_curves_stay_distinguishable() -> None:
    t = np.linspace(0, 10, 101)
    same = 0.05 * np.sin(t) ** 2
    dev = np.stack([np.zeros_like(t), same, same], axis=-1)
    ax = plot.plot_deviation(t, dev, RADII, NAMES).axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    left, right = lines["left deviation"], lines["right deviation (on top of left)"]
    assert left.get_linestyle() != right.get_linestyle()
    assert left.get_marker() != right.get_marker()
    assert right.get_zorder() > left.get_zorder() and right.get_alpha() < 1
    radius_lines = [lab for lab in lines if lab.startswith("certified radius")]
    assert radius_lines == ["certified radius 0.375 m (left, right)"]


def test_plot_values_marks_rises_and_updates() -> None:
    t = np.arange(6.0)
    v = np.array([5.0, 4.0, 4.5, 3.0, 3.2, 1.0])
    ax = plot.plot_values(t, {"V": v}, mark_rises=True, updates=[2.0, 4.0]).axes[0]
    rises = [ln for ln in ax.get_lines() if "V rose" in ln.get_label()]
    assert len(rises) == 1
    np.testing.assert_array_equal(rises[0].get_xdata(), [2.0, 4.0])
    ticks = [ln for ln in ax.get_lines() if ln.get_label() == "map updates"]
    np.testing.assert_array_equal(ticks[0].get_xdata(), [2.0, 4.0])
    quiet = plot.plot_values(t, {"V": np.sort(v)[::-1]}, mark_rises=True).axes[0]
    assert not any("V rose" in ln.get_label() for ln in quiet.get_lines())
