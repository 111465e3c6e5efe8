"""The lifted FLO against exact fixed-heading FLOs and against direct geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formopt.exceptions import FormoptError
from formopt.flo import Disc, leader_obstacles
from formopt.grid import OccupancyGrid
from formopt.rotation.lifted import heading_bin_edges, lifted_obstacles

H = 0.1
OFFSETS = [(0.0, 0.0), (-1.5, 0.75), (-1.5, -0.75), (-2.0, 0.1)]
RADII = [0.25, 0.35, 0.35, 0.45]


def random_grid(seed: int, shape=(70, 80), boxes=14) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occ = np.zeros(shape, dtype=bool)
    for _ in range(boxes):
        r, c = rng.integers(0, shape[0] - 3), rng.integers(0, shape[1] - 3)
        occ[r:r + rng.integers(1, 6), c:c + rng.integers(1, 6)] = True
    occ |= rng.random(shape) < 0.003
    return OccupancyGrid(occ, H, origin_xy=(-1.3, 0.4))


def exact(grid, theta, s, radii=RADII):
    c, si = math.cos(theta), math.sin(theta)
    discs = [Disc((s * (c * x - si * y), s * (si * x + c * y)), r)
             for (x, y), r in zip(OFFSETS, radii, strict=True)]
    return leader_obstacles(grid, discs).blocked


@pytest.mark.parametrize("seed,scale,levels", [(0, (1.0, 1.0), 1), (1, (1.0, 1.0), 1),
                                               (2, (0.7, 1.1), 2)])
def test_every_heading_of_a_bin_is_covered_and_the_cover_is_tight(seed, scale, levels):
    grid = random_grid(seed)
    bins = 24
    lifted = lifted_obstacles(grid, OFFSETS, RADII, heading_bins=bins, scale=scale,
                              scale_levels=levels)
    assert lifted.blocked.shape == (levels, bins) + grid.shape
    edges = heading_bin_edges(bins)
    se = lifted.scale_edges
    rng = np.random.default_rng(seed)
    inflated = [r + 2.5 * H for r in RADII]
    for lv in range(levels):
        for k in range(bins):
            got = lifted.blocked[lv, k]
            # soundness: the exact FLO at any heading/scale of the bin is inside it
            for th, s in [(edges[k, 0], se[lv]), (edges[k, 1], se[lv + 1])] + [
                    (rng.uniform(*edges[k]), rng.uniform(se[lv], se[lv + 1]))
                    for _ in range(3)]:
                missed = exact(grid, th, s) & ~got
                assert not missed.any(), (lv, k, th, s, np.argwhere(missed)[:3])
            # tightness: within 2.5 cells of the swept regions (dense heading samples)
            union = np.zeros(grid.shape, dtype=bool)
            n_t = math.ceil((edges[k, 1] - edges[k, 0]) * 2.5 * scale[1] / (0.5 * H)) + 1
            n_s = 1 if levels == 1 else math.ceil((se[lv + 1] - se[lv]) * 2.5 / (0.5 * H)) + 1
            for th in np.linspace(*edges[k], n_t):
                for s in np.linspace(se[lv], se[lv + 1], n_s):
                    union |= exact(grid, th, s, inflated)
            assert not (got & ~union).any(), (lv, k)


def test_free_poses_are_safe_by_direct_geometry():
    grid = random_grid(5, shape=(110, 120), boxes=25)
    bins = 12
    lifted = lifted_obstacles(grid, OFFSETS, RADII, heading_bins=bins)
    edges = heading_bin_edges(bins)
    rng = np.random.default_rng(3)
    occ = np.argwhere(grid.occupied)
    lo = np.array(grid.origin_xy)
    hi = lo + H * np.array([grid.cols, grid.rows])
    boxes_lo = lo + H * occ[:, ::-1]
    free = np.argwhere(~lifted.blocked[0])
    assert len(free) > 500
    for k, r, c in free[rng.choice(len(free), 600, replace=False)]:
        xy = lo + H * (np.array([c, r]) + rng.random(2))  # a point of the free cell
        th = rng.uniform(*edges[k])                        # a heading of the free bin
        assert lifted.is_free(xy, th) or lifted.heading_bin(th) != k
        cs, sn = math.cos(th), math.sin(th)
        for (dx, dy), rad in zip(OFFSETS, RADII, strict=True):
            p = xy + np.array([cs * dx - sn * dy, sn * dx + cs * dy])
            assert np.all(p - rad >= lo) and np.all(p + rad <= hi)
            gap = np.maximum(0, np.maximum(boxes_lo - p, p - (boxes_lo + H)))
            assert np.hypot(gap[:, 0], gap[:, 1]).min() > rad


def test_fixed_heading_single_bin_matches_the_exact_flo_up_to_a_cell():
    grid = random_grid(7)
    one = lifted_obstacles(grid, OFFSETS, RADII, heading_bins=720).blocked[0, 0]
    ex = exact(grid, 0.0, 1.0)
    assert not (ex & ~one).any()
    assert not (one & ~exact(grid, 0.0, 1.0, [r + 1.5 * H for r in RADII])).any()


def test_bins_of_a_boundary_heading_are_both_neighbours():
    grid = random_grid(0)
    lifted = lifted_obstacles(grid, OFFSETS, RADII, heading_bins=36)
    d = 2 * math.pi / 36
    assert lifted.heading_bin(0.0) == 0 and lifted.heading_bin(-0.01) == 0
    assert lifted.heading_bin(2 * math.pi) == 0 and lifted.heading_bin(d) == 1
    assert lifted.bins_of(d / 2) == [(0, 0), (0, 1)]
    assert lifted.bins_of(0.0, scale=1.5) == []


def test_bad_input_is_refused():
    grid = random_grid(0)
    with pytest.raises(FormoptError, match="radius"):
        lifted_obstacles(grid, OFFSETS, RADII[:2])
    with pytest.raises(FormoptError, match="heading_bins"):
        lifted_obstacles(grid, OFFSETS, RADII, heading_bins=0)
