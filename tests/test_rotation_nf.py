"""Navigation function over the lifted graph: exact Bellman values, no local minima,
reachability, and the corridor a fixed shape cannot pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formopt.exceptions import InfeasibleError
from formopt.flo import Disc, leader_obstacles
from formopt.grid import OccupancyGrid
from formopt.navfn import navigation_function
from formopt.rotation.lifted import lifted_obstacles
from formopt.rotation.lifted_nf import lifted_navigation_function, neighbours

H = 0.1
ABREAST = [(0.0, 0.0), (0.0, 0.8), (0.0, -0.8), (0.0, 1.6)]  # line abreast, across x
RADII = [0.2, 0.25, 0.25, 0.25]


def corridor() -> OccupancyGrid:
    """Two rooms joined by a 1.6 m wide, 3 m long corridor along x."""
    occ = np.zeros((60, 90), dtype=bool)
    occ[:, 35:65] = True
    occ[22:38, 35:65] = False
    return OccupancyGrid(occ, H)


START, GOAL = (1.5, 3.0), (8.0, 3.0)


def test_fixed_shape_cannot_pass_but_the_rotating_one_can():
    g = corridor()
    flo = leader_obstacles(g, [Disc(o, r) for o, r in zip(ABREAST, RADII, strict=True)])
    nf0 = navigation_function(g, GOAL, free=flo.free)
    r, c = (int(x) for x in g.cell_of(np.array(START)))
    assert flo.free[r, c] and not math.isfinite(float(nf0.values[r, c]))
    lifted = lifted_obstacles(g, ABREAST, RADII, heading_bins=36)
    nf = lifted_navigation_function(lifted, GOAL, start=(START, 0.0, 1.0))
    assert math.isfinite(nf.at(START, 0.0))
    # inside the corridor only headings near ±90° (a column along x) are free
    mid = lifted.grid.cell_of(np.array([5.0, 3.0]))
    free_bins = np.nonzero(~lifted.blocked[0, :, int(mid[0]), int(mid[1])])[0]
    assert free_bins.size > 0
    assert np.all(np.abs(np.abs(((free_bins * 10 + 180) % 360) - 180) - 90) <= 20)


def test_values_satisfy_bellman_and_have_no_local_minima():
    g = corridor()
    lifted = lifted_obstacles(g, ABREAST, RADII, heading_bins=12, scale=(0.6, 1.0),
                              scale_levels=2)
    nf = lifted_navigation_function(lifted, GOAL, rotation_cost=0.5, scale_cost=2.0)
    free = ~lifted.blocked
    v = nf.value
    dtheta = 2 * math.pi / 12
    cost = {"turn": 0.5 * dtheta, "scale": 2.0 * 0.2}
    rng = np.random.default_rng(0)
    nodes = np.argwhere(np.isfinite(v))
    goal = g.cell_of(np.array(GOAL))
    assert len(nodes) > 1000
    for node in nodes[rng.choice(len(nodes), 3000, replace=False)]:
        node = tuple(int(x) for x in node)
        best = math.inf
        for nb, kind in neighbours(free, node):
            if kind == "move":
                w = H * (math.sqrt(2) if nb[2] != node[2] and nb[3] != node[3] else 1.0)
            else:
                w = cost[kind]
            best = min(best, v[nb] + w)
            assert v[node] <= v[nb] + w + 1e-9  # no edge shortcuts the value
        if (node[2], node[3]) == (int(goal[0]), int(goal[1])):
            assert v[node] == 0.0
            continue
        assert math.isclose(v[node], best, rel_tol=1e-12, abs_tol=1e-12)
        # a strictly lower neighbour: no local minimum on the graph
        assert any(v[nb] < v[node] for nb, _ in neighbours(free, node))
    # unreachable nodes have no finite neighbour
    for node in np.argwhere(free & ~np.isfinite(v))[:500]:
        assert all(not np.isfinite(v[nb]) for nb, _ in neighbours(free, tuple(node)))


def test_goal_heading_and_unreachable_start_are_enforced():
    g = corridor()
    lifted = lifted_obstacles(g, ABREAST, RADII, heading_bins=36)
    goal = (7.0, 3.0)  # a column along x fits here
    nf = lifted_navigation_function(lifted, goal, goal_heading=math.pi / 2)
    r, c = (int(x) for x in g.cell_of(np.array(goal)))
    assert nf.value[0, 9, r, c] == 0.0 and nf.value[0, 0, r, c] > 0
    walled = corridor()
    occ = walled.occupied.copy()
    occ[:, 45:47] = True  # close the corridor
    closed = lifted_obstacles(OccupancyGrid(occ, H), ABREAST, RADII, heading_bins=36)
    with pytest.raises(InfeasibleError, match="not connected"):
        lifted_navigation_function(closed, GOAL, start=(START, 0.0, 1.0))
