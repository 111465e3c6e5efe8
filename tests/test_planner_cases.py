"""Shared map builders for the planner tests (and a check of the builders themselves)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage

from formopt.flo import Disc, LeaderObstacleMap
from formopt.grid import OccupancyGrid, load_map
from formopt.navfn import navigation_function
from formopt.planner import PlannerConfig

H = 0.1  # m, the cell side of every small test map
# The tests' CLF weight. The consistency check needs only a_max >= (kp/2)·1 (the octile
# NF's slope); kp = 0.8 also keeps braking at a_max V-decreasing on the interpolant (≤ 2.2).
CONFIG = PlannerConfig(accel_max=1.0, kp=0.8, speed_max=1.0, control_period_s=0.1)


def shared_map_and_goal(path: Path) -> tuple[OccupancyGrid, np.ndarray]:
    """A map from tests/data (its loader warnings silenced) and a goal at the centre of
    the free cell a third of the way through its free cells."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(path)
    cells = np.argwhere(~grid.occupied)
    return grid, grid.cell_center(*cells[len(cells) // 3])


def boxed(rows: int, cols: int) -> np.ndarray:
    """An empty map with a one-cell wall around it."""
    occ = np.zeros((rows, cols), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def maps(occ: np.ndarray, goal, metric: str = "octile", h: float = H):
    """(flo, nf) for a goal, with the occupancy itself as the FLO.

    The FLO is given directly (a point leader whose blocked cells are exactly the
    occupied ones), so that one-cell corridors stay open in the tests.
    """
    grid = OccupancyGrid(occ, h)
    flo = LeaderObstacleMap(grid, (Disc((0.0, 0.0), 0.0),), occ)
    return flo, navigation_function(grid, goal, free=flo.free, metric=metric)


def u_trap():
    """A U open to the left with the start inside it and the goal behind its bottom."""
    occ = boxed(40, 40)
    occ[12:28, 24] = True
    occ[12, 14:25] = True
    occ[27, 14:25] = True
    return occ, (1.6, 2.0), (3.3, 2.0)


def narrow_passage():
    """Two rooms joined by a corridor one cell (0.1 m) wide and 1 m long."""
    occ = boxed(30, 40)
    occ[:, 19:21] = True
    occ[1:29, 15:25] = True
    occ[15, 15:25] = False
    return occ, (0.5, 1.5), (3.5, 1.55)


def random_map(seed: int, shape=(20, 20), density: float = 0.25):
    """Random obstacles; start and goal at cell centres of the largest free component."""
    rng = np.random.default_rng(seed)
    occ = rng.random(shape) < density
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    lab, n = ndimage.label(~occ)
    sizes = ndimage.sum(np.ones_like(lab), lab, index=range(1, n + 1))
    cells = np.argwhere(lab == 1 + int(np.argmax(sizes)))
    i, j = rng.choice(len(cells), 2, replace=False)
    start = ((cells[i][1] + 0.5) * H, (cells[i][0] + 0.5) * H)
    goal = ((cells[j][1] + 0.5) * H, (cells[j][0] + 0.5) * H)
    return occ, start, goal


def dense_path(position, velocity, accel, duration_s, accel_max, samples=4000, period_s=0.1):
    return dense_states(position, velocity, accel, duration_s, accel_max, samples, period_s)[0]


def dense_states(position, velocity, accel, duration_s, accel_max, samples=4000,
                 period_s=0.1):
    """Independent reference: positions (samples, 2) and speeds of a plan, densely.

    Constant ``accel`` for ``duration_s``, then uniform braking to rest over the fewest
    whole periods ``k`` with ``s/(k·period) ≤ accel_max``, by the closed forms of uniform
    acceleration (not the planner's code).
    """
    r0, v0, u = (np.asarray(x, dtype=float) for x in (position, velocity, accel))
    t = np.linspace(0.0, duration_s, samples // 2)[:, None]
    arc = r0 + v0 * t + 0.5 * u * t**2
    arc_speed = np.hypot(*(v0 + u * t).T)
    r1, v1 = arc[-1], v0 + u * duration_s
    speed = float(np.hypot(*v1))
    if speed == 0.0:
        return arc, arc_speed
    k = max(1, int(np.ceil(speed / (accel_max * period_s) - 1e-9)))
    b = speed / (k * period_s)
    tb = np.linspace(0.0, k * period_s, samples // 2)[:, None]
    brake = r1 + v1 * tb - 0.5 * b * (v1 / speed) * tb**2
    return np.concatenate([arc, brake]), np.concatenate([arc_speed, speed - b * tb[:, 0]])


def test_builders_make_connected_cases():
    for occ, start, goal in (u_trap(), narrow_passage(), random_map(0)):
        flo, nf = maps(occ, goal)
        assert flo.is_free(np.array(start)) and flo.is_free(np.array(goal))
        assert np.isfinite(nf.value(np.array(start)))


def test_dense_path_matches_kinematics():
    pts = dense_path((0, 0), (1.0, 0.0), (0.0, 0.0), 0.1, 0.5)
    # 0.1 m coasting, then 1 m/s braked uniformly over k = 20 periods: 1·2/2 = 1 m.
    assert np.allclose(pts[-1], (1.1, 0.0))
    pts = dense_path((0, 0), (0.12, 0.0), (0.0, 0.0), 0.1, 0.5)
    # 0.012 m coasting, then k = ceil(0.12/0.05) = 3 periods: 0.12·0.3/2 = 0.018 m.
    assert np.allclose(pts[-1], (0.03, 0.0))
