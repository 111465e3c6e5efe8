"""Continuous planner: CasADi NLP warm-started from the discrete best, re-checked."""

from __future__ import annotations

import numpy as np
import pytest
from test_planner_cases import CONFIG, H, dense_path, maps, u_trap

from formopt.planner import PlannerConfig, advance, make_planner, rollout
from formopt.planner.continuous import ContinuousPlanner, solver_options

V_ROUND = 1e-12  # rounding allowance on V differences of O(1) values


def _config(**kw):
    base = {f: getattr(CONFIG, f) for f in CONFIG.__dataclass_fields__}
    base.update(kind="continuous", **kw)
    return PlannerConfig(**base)


@pytest.fixture(scope="module")
def trap():
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    return flo, nf, start, goal


# A state in open space, moving: the NLP needs several iterations from the warm start.
STATE = (np.array([1.0, 3.3]), np.array([0.3, -0.2]))


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_max_iter_reaches_the_solver(trap, solver):
    flo, nf, _, _ = trap
    free = make_planner(_config(solver=solver, max_iter=50), flo, nf)
    free.step(*STATE)
    assert free.last_stats["iter_count"] > 1
    one = make_planner(_config(solver=solver, max_iter=1), flo, nf)
    one.step(*STATE)
    assert one.last_stats["iter_count"] <= 1
    assert not one.last_stats["success"]


def test_solver_options_override_defaults_and_reach_the_solver(trap):
    flo, nf, _, _ = trap
    cfg = _config(solver="ipopt", max_iter=50, solver_options={"ipopt.max_iter": 1})
    assert solver_options(cfg)["ipopt.max_iter"] == 1
    planner = make_planner(cfg, flo, nf)
    planner.step(*STATE)
    assert planner.last_stats["iter_count"] <= 1
    sqp = solver_options(_config(solver="sqpmethod"))
    assert sqp["qpsol"] == "osqp" and sqp["max_iter"] == 10


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_u_trap_continuous_reaches_safely(trap, solver):
    flo, nf, start, goal = trap
    planner = make_planner(_config(solver=solver), flo, nf)
    assert isinstance(planner, ContinuousPlanner)
    ro = rollout(planner, start, goal, 300, goal_tolerance_m=2 * H)
    assert ro.reached
    assert np.all(np.diff(ro.values) <= V_ROUND)
    for k, plan in enumerate(ro.plans):
        pts = dense_path(ro.positions[k], ro.velocities[k], plan.accel,
                         plan.accel_duration_s, CONFIG.accel_max, samples=400)
        assert flo.is_free(pts).all()
        # Never worse than the discrete best; a non-fallback step applies the NLP's value.
        assert plan.value <= plan.discrete_value
        if not plan.fallback:
            assert plan.value == plan.continuous_value and plan.fallback_reason == ""
        else:
            assert plan.fallback_reason in ("solver", "check", "worse")
    assert planner.fallbacks == sum(p.fallback for p in ro.plans)
    # The NLP improves on the sampled window in a fair share of the steps.
    assert sum(not p.fallback for p in ro.plans) >= len(ro.plans) // 4


def test_applied_command_passes_the_exact_check(trap):
    """Re-evaluate every applied NLP command with the full exact check from its state."""
    flo, nf, start, goal = trap
    planner = make_planner(_config(), flo, nf)
    r, v = np.array(start), np.zeros(2)
    applied = 0
    for _ in range(40):
        plan = planner.step(r, v)
        if not plan.fallback:
            ev = planner.problem.evaluate(r, v, plan.accel[None, :])
            assert ev.admissible[0]
            assert ev.value[0] == plan.value
            applied += 1
        r, v = advance(r, v, plan, CONFIG.control_period_s)
    assert applied > 5


def test_failed_solves_fall_back_and_stay_safe(trap):
    flo, nf, start, goal = trap
    planner = make_planner(_config(max_iter=1), flo, nf)
    ro = rollout(planner, start, goal, 40, goal_tolerance_m=2 * H)
    assert planner.fallbacks > 0
    assert np.all(np.diff(ro.values) <= V_ROUND)
    assert flo.is_free(ro.positions).all()


def test_spline_reproduces_affine_functions():
    """The quasi-interpolant B-spline is exact on affine data (checks knot placement and
    coefficient order against a closed form)."""
    import casadi as ca

    from formopt.planner.continuous import _spline

    x0, y0, h = 0.05, -1.0, 0.1
    xs, ys = x0 + h * np.arange(12), y0 + h * np.arange(9)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    f = _spline("f", x0, y0, h, 2.0 * X - 3.0 * Y + 0.5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        # Two samples in from the edge, where the edge padding does not reach.
        p = (rng.uniform(xs[2], xs[-3]), rng.uniform(ys[2], ys[-3]))
        assert abs(float(f(ca.DM(p))) - (2.0 * p[0] - 3.0 * p[1] + 0.5)) < 1e-12
