"""End to end: a line abreast turns into a column through a corridor, certified.

Certificate (rotating, exact) -> lifted FLO -> lifted NF -> rotating discrete planner
-> closed loop with PD followers on rotating offsets and bang-bang disturbances at
their bounds. Checked every step with independent geometry: each follower's deviation
from its rotated perfect position against its certified radius, every body against
the occupied cells and the map edge; V at rest never increases.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from formopt.exceptions import InfeasibleError
from formopt.flo import Disc, leader_obstacles
from formopt.formation import Formation, Robot
from formopt.grid import OccupancyGrid
from formopt.navfn import navigation_function
from formopt.rotation import FormationMotion, certify_rotating, lifted_obstacles
from formopt.rotation.closed_loop import run_rotating
from formopt.rotation.lifted_nf import lifted_navigation_function
from formopt.rotation.planner import Pose, RotatingPlanner

FORMATION = Formation(robots=(
    Robot("lead", disturbance=0.0, body_radius=0.15),
    Robot("a", parent="lead", offset=(0.0, 1.0), kp=9.0, kd=5.0, disturbance=0.05,
          body_radius=0.15),
    Robot("b", parent="lead", offset=(0.0, -1.0), kp=9.0, kd=5.0, disturbance=0.05,
          body_radius=0.15),
    Robot("c", parent="lead", offset=(0.0, 2.0), kp=9.0, kd=5.0, disturbance=0.05,
          body_radius=0.15)), mode="follow", leader_accel_max=0.3)
MOTION = FormationMotion(rotate=True, heading_rate_max=math.radians(10),
                         heading_accel_max=math.radians(10))
START, GOAL = (1.8, 3.0), (8.0, 3.0)


def corridor() -> OccupancyGrid:
    occ = np.zeros((60, 100), dtype=bool)
    occ[:, 38:62] = True
    occ[21:39, 38:62] = False  # 1.8 m wide: less than the line abreast's 3.8 m
    return OccupancyGrid(occ, 0.1)


def worst_disturbance(seed: int, formation: Formation = FORMATION):
    rng = np.random.default_rng(seed)
    K = np.array([r.disturbance for r in formation.robots])
    state = {"w": rng.normal(size=(formation.n, 2))}

    def w(k, n):
        if rng.random() < 0.02:  # bang-bang at the bound, random switching directions
            state["w"] = rng.normal(size=(n, 2))
        return K[:, None] * state["w"] / np.linalg.norm(state["w"], axis=1, keepdims=True)

    return w


@pytest.fixture(scope="module")
def setup():
    cert = certify_rotating(FORMATION, MOTION)
    cert.check()
    cert.require_separation()
    grid = corridor()
    rho = [r + b for r, b in zip(cert.radius, cert.body_radius, strict=True)]
    lifted = lifted_obstacles(grid, cert.offset_from_leader, rho, heading_bins=36)
    nf = lifted_navigation_function(lifted, GOAL, start=(START, 0.0, 1.0), rotation_cost=0.5)
    return cert, grid, rho, nf


def test_the_fixed_shape_is_not_connected(setup):
    cert, grid, rho, _ = setup
    flo = leader_obstacles(grid, [Disc(o, r) for o, r in
                                  zip(cert.fixed.offset_from_leader, rho, strict=True)])
    nf = navigation_function(grid, GOAL, free=flo.free)
    r, c = (int(x) for x in grid.cell_of(np.array(START)))
    assert flo.free[r, c] and not math.isfinite(float(nf.values[r, c]))


def test_the_rotating_formation_reaches_the_goal_safely(setup):
    cert, grid, _, nf = setup
    planner = RotatingPlanner(nf, MOTION, accel_max=FORMATION.leader_accel_max,
                              speed_max=0.5, period_s=0.5)
    start = Pose(np.array(START), np.zeros(2), 0.0, 0.0, 1.0, 0.0)
    run = run_rotating(FORMATION, planner, start, GOAL, duration_s=90.0,
                       disturbance=worst_disturbance(3))
    assert run.reached
    radius = np.array(cert.radius)
    assert np.all(run.deviation <= radius[None] + 1e-9), run.deviation.max(axis=0)
    assert run.clearance.min() > 0
    assert np.all(np.diff(run.values) <= 1e-12)
    assert run.values[-1] == 0.0
    # it turned into a column (±90°) to pass, within the rate limits
    assert abs(abs(math.degrees(run.heading[np.argmax(np.abs(run.heading))])) - 90) < 10
    dt = np.diff(run.t)
    assert np.all(np.abs(np.diff(run.heading)) <= MOTION.heading_rate_max * dt + 1e-9)
    # the disturbances mattered: the deviation is well above the fixed-shape one at rest
    fol = [1, 2, 3]
    assert np.all(run.deviation.max(axis=0)[fol] > np.array(cert.fixed.radius)[fol])


def test_braking_continuation_and_blocked_start(setup):
    _, _, _, nf = setup
    planner = RotatingPlanner(nf, MOTION, accel_max=0.3, speed_max=0.5, period_s=0.5)
    pose = Pose(np.array(START), np.zeros(2), 0.0, 0.0, 1.0, 0.0)
    plan, off = planner.step(pose)
    assert off == 0.0 and planner.path_free(plan)
    # at the goal (V = 0) nothing is better: the checked plan continues, one period on
    at_goal = Pose(np.array(GOAL), np.zeros(2), 0.0, 0.0, 1.0, 0.0)
    rest, off0 = planner.step(at_goal)
    assert rest.value == 0.0 and off0 == 0.0
    again, off2 = planner.step(at_goal, (rest, 0.0))
    assert again is rest and off2 == planner.T
    with pytest.raises(InfeasibleError, match="start pose"):
        planner.step(Pose(np.array([5.0, 0.5]), np.zeros(2), 0.0, 0.0, 1.0, 0.0))


def test_planner_step_time(setup):
    _, _, _, nf = setup
    planner = RotatingPlanner(nf, MOTION, accel_max=0.3, speed_max=0.5, period_s=0.5)
    pose = Pose(np.array(START), np.zeros(2), 0.0, 0.0, 1.0, 0.0)
    prev = None
    times = []
    for _ in range(20):
        t = time.perf_counter()
        plan, off = planner.step(pose, prev)
        times.append(time.perf_counter() - t)
        prev = (plan, off)
        end = plan.at(np.array([off + planner.T]))
        pose = Pose(end["p"][0], end["v"][0], float(end["theta"][0]),
                    float(end["omega"][0]), float(end["s"][0]), float(end["sdot"][0]))
    print(f"rotating planner step median {np.median(times) * 1e3:.1f} ms")
    assert np.median(times) < 2.0  # generous on the shared machine; see the report


TRIANGLE = Formation(robots=(
    Robot("lead", disturbance=0.0, body_radius=0.12),
    Robot("l", parent="lead", offset=(-1.2, 0.9), kp=9.0, kd=5.0, disturbance=0.03,
          body_radius=0.12),
    Robot("r", parent="lead", offset=(-1.2, -0.9), kp=9.0, kd=5.0, disturbance=0.03,
          body_radius=0.12)), mode="broadcast", leader_accel_max=0.3)
SHRINK = FormationMotion(scale=(0.4, 1.0), scale_rate_max=0.05, scale_accel_max=0.05)


def gap_map() -> OccupancyGrid:
    occ = np.zeros((60, 110), dtype=bool)
    occ[:, 50:54] = True
    occ[20:40, 50:54] = False  # a 2 m gap: the full triangle (2.14 m wide) cannot pass
    return OccupancyGrid(occ, 0.1)


def test_a_triangle_shrinks_through_a_gap_and_grows_back():
    cert = certify_rotating(TRIANGLE, SHRINK)
    cert.check()
    cert.require_separation()
    grid = gap_map()
    rho = [r + b for r, b in zip(cert.radius, cert.body_radius, strict=True)]
    flo = leader_obstacles(grid, [Disc(o, r) for o, r in
                                  zip(cert.offset_from_leader, rho, strict=True)])
    start, goal = (2.0, 3.0), (9.5, 3.0)
    nf0 = navigation_function(grid, goal, free=flo.free)
    r, c = (int(x) for x in grid.cell_of(np.array(start)))
    assert not math.isfinite(float(nf0.values[r, c]))  # fixed shape: not connected
    lifted = lifted_obstacles(grid, cert.offset_from_leader, rho, fixed_heading=0.0,
                              scale=SHRINK.scale, scale_levels=4)
    nf = lifted_navigation_function(lifted, goal, goal_scale=1.0, start=(start, 0.0, 1.0),
                                    scale_cost=2.0)
    planner = RotatingPlanner(nf, SHRINK, accel_max=0.3, speed_max=0.5, period_s=0.5)
    run = run_rotating(TRIANGLE, planner, Pose(np.array(start), np.zeros(2), 0.0, 0.0, 1.0,
                                               0.0), goal, duration_s=120.0,
                       disturbance=worst_disturbance(5, TRIANGLE))
    assert run.reached
    assert np.all(run.deviation <= np.array(cert.radius)[None] + 1e-9)
    assert run.clearance.min() > 0
    assert np.all(np.diff(run.values) <= 1e-12)
    assert run.scale.min() < 0.75 and run.scale[-1] >= 0.75  # shrank, then grew back
