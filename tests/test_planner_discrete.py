"""Discrete and classic planners: guarantees of Theorems 3.1 and 3.3 as tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_planner_cases import (
    CONFIG,
    H,
    dense_path,
    maps,
    narrow_passage,
    random_map,
    u_trap,
)

from formopt.exceptions import InfeasibleError
from formopt.flo import Disc, leader_obstacles
from formopt.grid import load_map
from formopt.navfn import navigation_function
from formopt.planner import (
    DiscretePlanner,
    PlannerConfig,
    advance,
    check_consistency,
    check_reachable,
    make_planner,
    rollout,
)

# Rounding allowance on V(x_{k+1}) - V(x_k): both are sums of O(1) terms.
V_ROUND = 1e-12
GOAL_TOL = 2 * H  # the leader comes to rest at a cell vertex next to the goal cell


def _assert_guarantees(flo, planner, ro):
    """Never in the FLO (dense reference), V non-increasing, a command every step."""
    assert np.all(np.diff(ro.values) <= V_ROUND)
    for k, plan in enumerate(ro.plans):
        assert plan.admissible >= 1
        pts = dense_path(ro.positions[k], ro.velocities[k], plan.accel,
                         plan.accel_duration_s, planner.config.accel_max, samples=400)
        assert flo.is_free(pts).all()


# DESIGN.md's example: a_max = (kp/2)·1 exactly, for a path-length NF of slope 1.
DESIGN = PlannerConfig(accel_max=0.5, kp=1.0, speed_max=1.0, control_period_s=0.1)


def _turtlebot():
    grid = load_map(Path(__file__).resolve().parent / "data/ros/turtlebot3_world/map.yaml")
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.15)])
    goal = (2.0, 0.0)
    return flo, navigation_function(grid, goal, free=flo.free), (-1.975, 0.025), goal


@pytest.mark.parametrize("case", ["u_trap", "turtlebot3_world"])
def test_design_kp_passes_and_keeps_every_guarantee(case):
    """kp = 1, a_max = 0.5 pass the consistency check although the interpolant V uses is
    steeper than 2·a_max/kp near walls; the run still has V non-increasing, stays out of
    the FLO, has an admissible command at every step, and reaches the goal."""
    if case == "u_trap":
        occ, start, goal = u_trap()
        flo, nf = maps(occ, goal)
    else:
        flo, nf, start, goal = _turtlebot()
    check_consistency(DESIGN, nf, flo)
    planner = make_planner(DESIGN, flo, nf)
    assert planner.problem.cells.max_gradient_norm() > 1.7 > 2 * DESIGN.accel_max / DESIGN.kp
    ro = rollout(planner, start, goal, 600, goal_tolerance_m=2 * nf.resolution_m)
    _assert_guarantees(flo, planner, ro)
    assert ro.reached


def test_window_has_at_least_1000_candidates():
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    plan = planner.step(start, (0.0, 0.0))
    assert plan.candidates >= 1000
    assert isinstance(planner, DiscretePlanner)


@pytest.mark.parametrize("seed", range(5))
def test_pruned_search_equals_full_check(seed):
    occ, start, goal = random_map(seed)
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    rng = np.random.default_rng(seed)
    for _ in range(10):
        v = rng.uniform(-0.6, 0.6, 2)
        full = planner.evaluate(start, v, best_only=False)
        fast = planner.evaluate(start, v, best_only=True)
        vf = np.where(full.admissible, full.value, np.inf)
        vp = np.where(fast.admissible, fast.value, np.inf)
        assert vf.min() == vp.min()
        if np.isfinite(vf.min()):
            assert fast.admissible[int(np.argmin(vp))] and full.admissible[int(np.argmin(vp))]


def test_u_trap_discrete_reaches_classic_is_stuck():
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    check_reachable(flo, nf, start, goal)
    discrete = make_planner(CONFIG, flo, nf)
    ro = rollout(discrete, start, goal, 300, goal_tolerance_m=GOAL_TOL)
    assert ro.reached
    _assert_guarantees(flo, discrete, ro)
    classic = make_planner(PlannerConfig(**{**_kw(CONFIG), "kind": "classic"}), flo, nf)
    rc = rollout(classic, start, goal, 300, goal_tolerance_m=GOAL_TOL)
    assert not rc.reached
    # Stuck inside the U, pressed against its bottom wall at x = 2.4.
    assert 1.4 < rc.positions[-1][0] <= 2.4 and 1.2 < rc.positions[-1][1] < 2.7
    # Classic is still safe: the same exact check guards it.
    assert flo.is_free(rc.positions).all()


def _kw(cfg):
    return {f: getattr(cfg, f) for f in cfg.__dataclass_fields__}


@pytest.mark.parametrize("metric", ["octile", "euclidean"])
def test_narrow_passage_is_traversed(metric):
    occ, start, goal = narrow_passage()
    flo, nf = maps(occ, goal, metric=metric)
    check_reachable(flo, nf, start, goal)
    planner = make_planner(CONFIG, flo, nf)
    ro = rollout(planner, start, goal, 600, goal_tolerance_m=GOAL_TOL)
    assert ro.reached
    _assert_guarantees(flo, planner, ro)


@pytest.mark.parametrize("seed", range(8))
def test_random_maps_reach_the_goal(seed):
    occ, start, goal = random_map(seed)
    flo, nf = maps(occ, goal)
    check_reachable(flo, nf, start, goal)
    planner = make_planner(CONFIG, flo, nf)
    ro = rollout(planner, start, goal, 600, goal_tolerance_m=GOAL_TOL)
    assert ro.reached
    _assert_guarantees(flo, planner, ro)


@pytest.mark.slow
@pytest.mark.parametrize("metric", ["octile", "euclidean"])
def test_many_random_maps(metric):
    """Over 60 random maps: every run is safe with V non-increasing; the goal is reached
    in all but a measured few octile runs (stalls beside walls, docs/theory/cdwa.md)."""
    reached = 0
    for seed in range(8, 68):
        occ, start, goal = random_map(seed)
        flo, nf = maps(occ, goal, metric=metric)
        planner = make_planner(CONFIG, flo, nf)
        ro = rollout(planner, start, goal, 600, goal_tolerance_m=GOAL_TOL)
        assert np.all(np.diff(ro.values) <= V_ROUND)
        assert flo.is_free(ro.positions).all()
        assert min((p.admissible for p in ro.plans), default=1) >= 1
        reached += ro.reached
    assert reached >= (60 if metric == "euclidean" else 58)


def test_braking_continuation_after_each_step_is_admissible():
    """The safe command of the proof: after applying a plan, braking from the new state
    is admissible (full check, not only the pruned search) at every step of a run, it
    ends where the previous plan came to rest, and a dense reference of its path stays
    out of the FLO."""
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    r, v = np.array(start), np.zeros(2)
    plan = None
    for k in range(60):
        if plan is not None:
            ev = planner.evaluate(r, v, best_only=False)
            assert ev.admissible[-1], k  # the last candidate is the continuation
            assert np.allclose(ev.stop[-1], plan.stop_position, atol=1e-9)
            pts = dense_path(r, v, ev.accel[-1], ev.duration_s[-1], CONFIG.accel_max)
            assert flo.is_free(pts).all()
        plan = planner.step(r, v)
        r, v = advance(r, v, plan, CONFIG.control_period_s)


def test_with_maps_keeps_previous_plan():
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    plan = planner.step(start, (0.0, 0.0))
    occ2 = occ.copy()
    occ2[30, 30] = True
    flo2, nf2 = maps(occ2, goal)
    again = planner.with_maps(flo2, nf2)
    assert again.previous is plan and again.problem.flo is flo2


@pytest.mark.parametrize("state", [((np.nan, 1.0), (0.0, 0.0)), ((1.0, 1.0), (0.0,)),
                                   ((1.0, 1.0), "fast")])
def test_bad_leader_state_is_rejected(state):
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    with pytest.raises(InfeasibleError, match="planner: expected"):
        planner.step(*state)
