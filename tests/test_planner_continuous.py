"""Continuous planner: the receding-horizon CLF NLP, its exact re-check and fallbacks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_planner_cases import CONFIG, H, maps, u_trap

from formopt.planner import PlannerConfig, advance, make_planner, rollout
from formopt.planner import continuous as cont
from formopt.planner.continuous import ContinuousPlanner, solver_options
from formopt.planner.horizon import V_ROUND, check_plan, plan_states, shift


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


def dense_plan(r0, v0, accel, period_s, accel_max, samples=200):
    """Independent reference of a horizon plan's path: closed-form arcs, then braking."""
    pos, vel, k = plan_states(r0, v0, accel, period_s, accel_max)
    t = np.linspace(0.0, period_s, samples)[:, None]
    arcs = [pos[j] + vel[j] * t + 0.5 * accel[j] * t**2 for j in range(len(accel))]
    n = len(accel)
    s = float(np.hypot(*vel[n]))
    if s > 0:
        b = s / (k * period_s)
        tb = np.linspace(0.0, k * period_s, samples)[:, None]
        arcs.append(pos[n] + vel[n] * tb - 0.5 * b * (vel[n] / s) * tb**2)
    return np.concatenate(arcs)


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_max_iter_reaches_the_solver(trap, solver):
    flo, nf, _, _ = trap
    free = make_planner(_config(solver=solver, max_iter=50), flo, nf)
    free.step(*STATE)
    assert free.last_stats["iter_count"] > 1
    one = make_planner(_config(solver=solver, max_iter=1), flo, nf)
    one.step(*STATE)
    assert one.last_stats["iter_count"] <= 1


def test_solver_options_override_defaults_and_reach_the_solver(trap):
    flo, nf, _, _ = trap
    cfg = _config(solver="ipopt", max_iter=50, solver_options={"ipopt.max_iter": 1})
    assert solver_options(cfg)["ipopt.max_iter"] == 1
    planner = make_planner(cfg, flo, nf)
    planner.step(*STATE)
    assert planner.last_stats["iter_count"] <= 1
    sqp = solver_options(_config(solver="sqpmethod"))
    assert sqp["qpsol"] == "daqp" and sqp["max_iter"] == 4


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_u_trap_continuous_reaches_safely_and_mostly_on_its_own(trap, solver):
    flo, nf, start, goal = trap
    planner = make_planner(_config(solver=solver), flo, nf)
    assert isinstance(planner, ContinuousPlanner)
    ro = rollout(planner, start, goal, 300, goal_tolerance_m=2 * H)
    assert ro.reached
    # V never increases from one control instant to the next (the V-decrease rows).
    assert np.all(np.diff(ro.values) <= V_ROUND)
    for k, plan in enumerate(ro.plans):
        # The applied period, densely, by closed forms: never in the FLO.
        t = np.linspace(0.0, CONFIG.control_period_s, 400)[:, None]
        arc = ro.positions[k] + ro.velocities[k] * t + 0.5 * plan.accel * t**2
        assert flo.is_free(arc).all()
        if plan.fallback:
            assert plan.fallback_reason in ("solver", "worse") or plan.fallback_reason.startswith(
                "check:")
        elif plan.fallback_reason != "terminal":  # terminal: resting in the goal's cell
            assert plan.fallback_reason == "" and plan.value == plan.continuous_value
    assert planner.fallbacks == sum(p.fallback for p in ro.plans)
    assert sum(planner.reasons.values()) == planner.fallbacks
    # Measured 86-90 % on this map (sqpmethod and ipopt): the NLP's own plan is the rule.
    assert sum(not p.fallback for p in ro.plans) >= 0.75 * len(ro.plans)


def test_every_applied_plan_is_admissible_and_its_shift_stays_admissible(trap):
    """Recursive feasibility, checked: undisturbed, the shifted previous plan passes the
    exact check from the state it predicted, and its whole path is free (dense)."""
    flo, nf, start, goal = trap
    planner = make_planner(_config(), flo, nf)
    r, v = np.array(start), np.zeros(2)
    tau, a = CONFIG.control_period_s, CONFIG.accel_max
    for _ in range(50):
        planner.step(r, v)
        plan = planner.last_plan
        assert plan is not None and plan.ok
        assert check_plan(planner.problem, r, v, plan.accel).ok
        assert flo.is_free(dense_plan(r, v, plan.accel, tau, a)).all()
        step = planner.previous
        r, v = advance(r, v, step, tau)
        nxt = check_plan(planner.problem, r, v, shift(plan, tau))
        assert nxt.ok
        # The same instants (a plan at rest by the horizon's end gains one at rest).
        m = len(plan.values) - 1
        assert np.all(np.abs(nxt.values[:m] - plan.values[1:]) <= 1e-9)
        assert np.all(np.abs(nxt.values[m:] - plan.values[-1]) <= 1e-9)


def test_failed_solves_fall_back_and_stay_safe(trap, monkeypatch):
    flo, nf, start, goal = trap
    planner = make_planner(_config(), flo, nf)

    def fail(*args, **kwargs):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(planner.nlp, "solve", fail)
    ro = rollout(planner, start, goal, 40, goal_tolerance_m=2 * H)
    assert planner.fallbacks == len(ro.plans) == 40
    assert planner.reasons == {"solver": 40}
    assert np.all(np.diff(ro.values) <= V_ROUND)
    for k, plan in enumerate(ro.plans):
        t = np.linspace(0.0, CONFIG.control_period_s, 200)[:, None]
        assert flo.is_free(ro.positions[k] + ro.velocities[k] * t + 0.5 * plan.accel * t**2).all()
    assert ro.positions[-1][0] != ro.positions[0][0]  # the fallbacks still make progress


def test_map_updates_reuse_the_nlp(trap, monkeypatch):
    """Built once: with_maps changes parameters, never the graph (no rebuild)."""
    flo, nf, start, goal = trap
    builds = []
    real = cont.HorizonNLP.__init__

    def counting(self, *args, **kwargs):
        builds.append(1)
        real(self, *args, **kwargs)

    monkeypatch.setattr(cont.HorizonNLP, "__init__", counting)
    planner = make_planner(_config(), flo, nf)
    r, v = np.array(start), np.zeros(2)
    # A newly blocked cell far from the leader (as a sensor would reveal one).
    rows, cols = np.nonzero(flo.free)
    far = int(np.argmax(np.hypot(cols * H - start[0], rows * H - start[1])))
    blocked = flo.blocked.copy()
    blocked[rows[far], cols[far]] = True
    flo2 = dataclasses.replace(flo, blocked=blocked)
    assert flo2.free.sum() == flo.free.sum() - 1
    for _ in range(10):
        plan = planner.step(r, v)
        r, v = advance(r, v, plan, CONFIG.control_period_s)
        planner = planner.with_maps(flo2, nf)
    assert len(builds) == 1
    assert planner.last_plan is not None and planner.last_plan.ok


def test_continuous_is_faster_than_discrete_on_the_u_trap(trap):
    """What the horizon buys: it need not keep a straight braking path free each step."""
    flo, nf, start, goal = trap
    steps = {}
    for kind in ("discrete", "continuous"):
        cfg = _config() if kind == "continuous" else PlannerConfig(
            **{**{f: getattr(CONFIG, f) for f in CONFIG.__dataclass_fields__}, "kind": kind})
        ro = rollout(make_planner(cfg, flo, nf), start, goal, 300, goal_tolerance_m=2 * H)
        assert ro.reached
        steps[kind] = ro.steps_to_goal
    assert steps["continuous"] <= 0.95 * steps["discrete"]


def test_a_solver_that_returns_its_warm_start_is_not_counted_as_its_own(trap):
    flo, nf, start, goal = trap
    planner = make_planner(_config(solver_options={"max_iter": 0}), flo, nf)
    ro = rollout(planner, start, goal, 30, goal_tolerance_m=2 * H)
    moving = [p for p in ro.plans if p.fallback_reason != "terminal"]
    assert all(p.fallback for p in moving) and planner.fallbacks == len(moving)
    assert np.all(np.diff(ro.values) <= V_ROUND)


def test_run_warns_when_more_than_a_tenth_of_steps_fell_back(tmp_path, capsys):
    import shutil
    from pathlib import Path

    from formopt.cli import main
    from formopt.planner.config import fallback_warning

    assert fallback_warning("continuous", 10, 100) is None
    assert "11 of 100" in fallback_warning("continuous", 11, 100)
    examples = Path(__file__).resolve().parents[1] / "examples"
    (tmp_path / "maps").mkdir()
    shutil.copy(examples / "maps" / "u_trap.npz", tmp_path / "maps" / "u_trap.npz")
    text = (examples / "u_trap.toml").read_text(encoding="utf-8")
    text = text.replace("duration_s = 60.0", "duration_s = 3.0").replace(
        'kind = "discrete"', 'kind = "continuous"\nsolver_options = { max_iter = 0 }')
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(tmp_path / "s.toml"), "--json"]) == 0
    # The CLI prints warnings as one stderr line (or they are recorded, under pytest).
    said = capsys.readouterr().err + " ".join(str(w.message) for w in caught)
    assert "did not apply its NLP's solution" in said
