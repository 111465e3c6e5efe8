"""Tests of the range sensor and the known-map bookkeeping (formopt.sensing)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formopt.grid import OccupancyGrid
from formopt.sensing import KnownMap, RangeSensor, sensor_footprint, true_obstacles

H = 0.1


def _room(rows=40, cols=60):
    occ = np.zeros((rows, cols), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return OccupancyGrid(occ, H, (0.0, 0.0))


def _square_distance(grid, origin):
    """Distance from ``origin`` to every cell square (brute force, independent)."""
    rows, cols = np.indices(grid.shape)
    x0 = cols * H
    y0 = rows * H
    dx = np.maximum.reduce([x0 - origin[0], np.zeros_like(x0, dtype=float),
                            origin[0] - (x0 + H)])
    dy = np.maximum.reduce([y0 - origin[1], np.zeros_like(y0, dtype=float),
                            origin[1] - (y0 + H)])
    return np.hypot(dx, dy)


def test_open_room_reveals_the_disc_and_nothing_beyond():
    grid = _room()
    km = KnownMap(grid)
    origin = np.array([3.03, 2.01])
    R = 1.5
    rows, cols = km.sense(RangeSensor(R, H), origin[None])
    known = km.known
    assert known[rows, cols].all() and known.sum() == rows.size
    # Everything whose centre is a cell short of the range is seen (nothing occludes)...
    assert known[sensor_footprint(grid, origin, R - H)].all()
    # ...and no cell is revealed whose square lies beyond the range.
    assert not known[_square_distance(grid, origin) > R + 1e-12].any()
    g = km.grid()
    assert not g.occupied.any() and np.array_equal(g.unknown, ~known)


def test_walls_occlude_what_lies_behind():
    occ = np.zeros((40, 60), dtype=bool)
    occ[5:35, 30] = True                      # a wall at x in [3.0, 3.1]
    grid = OccupancyGrid(occ, H, (0.0, 0.0))
    km = KnownMap(grid)
    km.sense(RangeSensor(3.0, H), np.array([[2.0, 2.0]]))
    known = km.known
    # The wall's facing cells are seen as occupied...
    assert known[15:25, 30].all() and km.grid().occupied[15:25, 30].all()
    # ...cells right behind it, in its shadow, are not.
    assert not known[12:28, 31:40].any()
    # Sensing again from the same place reveals nothing new.
    rows, _ = km.sense(RangeSensor(3.0, H), np.array([[2.0, 2.0]]))
    assert rows.size == 0


def test_map_unknown_cells_count_as_obstacles_in_the_truth():
    occ = np.zeros((5, 5), dtype=bool)
    unk = np.zeros((5, 5), dtype=bool)
    unk[2, 3] = True
    grid = OccupancyGrid(occ, H, (0.0, 0.0), unk)
    assert true_obstacles(grid)[2, 3] and true_obstacles(grid).sum() == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.0, 0.4),
       fx=st.floats(0.05, 0.95), fy=st.floats(0.05, 0.95), R=st.floats(0.3, 2.0))
def test_revealed_cells_show_the_truth_and_lie_in_range(seed, density, fx, fy, R):
    rng = np.random.default_rng(seed)
    occ = rng.random((20, 25)) < density
    grid = OccupancyGrid(occ, H, (-1.0, 0.5))
    x0, x1, y0, y1 = grid.extent
    origin = np.array([x0 + fx * (x1 - x0), y0 + fy * (y1 - y0)])
    km = KnownMap(grid)
    km.sense(RangeSensor(R, H), origin[None])
    known = km.known
    g = km.grid()
    np.testing.assert_array_equal(g.occupied, occ & known)
    np.testing.assert_array_equal(g.unknown, ~known)
    shifted = OccupancyGrid(occ, H, (0.0, 0.0))
    dist = _square_distance(shifted, origin - np.array([-1.0, 0.5]))
    assert not known[dist > R + 1e-12].any()
    # A ray stops at the first obstacle: a free known cell is never reached through the
    # cell containing the sensor when that cell is itself occupied.
    r, c = grid.cell_of(origin)
    if occ[r, c]:
        assert known.sum() <= 1
