"""Unicycles: an undisturbed leader always has an admissible command (issue 9).

The unicycle's tracked point follows the planner's acceleration only up to the
integration of its feedback linearisation (~1e-11 m per period), so the state is never
exactly the one the previous plan predicted. The braking continuation is trusted within
a proven margin (``Window.trusted``); before, such deviations sent the braking path to
a re-check with other boxes, which could fail next to a wall: no admissible candidate.
"""

from __future__ import annotations

import numpy as np
import pytest

from formopt.grid import OccupancyGrid
from formopt.scenario import scenario_from_mapping
from formopt.simulate import simulate

ROBOT = {"model": "unicycle", "offset_m": 0.1, "mass": 4.0, "inertia": 0.08,
         "force_max": 60.0, "torque_max": 20.0, "heading_rad": 0.0}


def _clutter(seed: int, h: float = 0.1) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    n = int(12 / h)
    yy, xx = np.mgrid[0:n, 0:n] * h
    occ = np.zeros((n, n), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    for cx, cy, r in zip(rng.uniform(2, 10, 18), rng.uniform(2, 10, 18),
                         rng.uniform(0.2, 0.6, 18), strict=True):
        occ |= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    return OccupancyGrid(occ, h)


def _zigzag(turns: int, h: float = 0.1) -> OccupancyGrid:
    w, length = int(1.2 / h), int(8 / h)
    occ = np.zeros((turns * 2 * w + w + 2, length + 2 * w), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    for k in range(1, 2 * turns):  # walls from alternate sides
        if k % 2:
            occ[k * w, : -w - 1] = True
        else:
            occ[k * w, w + 1 :] = True
    return OccupancyGrid(occ, h)


# Maps and goals where the old exact-state trust left the leader without an admissible
# command (1 step on the zig-zag maze, 3 in the clutter, with the discrete planner).
CASES = {"clutter": (_clutter(1), (0.65, 11.35), (5.95, 5.35), 40.0),
         "zigzag": (_zigzag(3), (9.55, 2.85), (5.15, 6.55), 60.0)}


@pytest.mark.parametrize("case", sorted(CASES))
def test_unicycle_leader_always_has_an_admissible_command(case):
    grid, start, goal, duration = CASES[case]
    data = {"start": list(start), "goal": list(goal), "duration_s": duration, "dt_s": 0.01,
            "goal_tolerance_m": 0.1,
            "formation": {"mode": "follow", "leader_accel_max": 0.5,
                          "robots": [{"name": "robot", "body_radius": 0.15}]},
            "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 1.0,
                        "kp": 1.0},
            "disturbance": {"model": "none"}, "robot": ROBOT}
    result = simulate(scenario_from_mapping(data, grid=grid, base_dir=None))
    assert result.reached_goal
    assert int((result.admissible < 1).sum()) == 0
    s = result.summary()
    assert s["collisions"] == 0 and s["ur_violations"] == 0
