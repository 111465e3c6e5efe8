"""The shared CDWA problem: config, NF interpolant, exact path check, V̇ bound, checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_planner_cases import (
    CONFIG,
    H,
    boxed,
    dense_path,
    dense_states,
    maps,
    random_map,
    shared_map_and_goal,
    u_trap,
)

from formopt.exceptions import InfeasibleError, ScenarioError
from formopt.navfn import navigation_function
from formopt.planner import (
    PlannerConfig,
    Problem,
    braking_command,
    cell_interpolant,
    check_consistency,
    check_reachable,
    make_planner,
    nf_lipschitz,
    rollout,
)

# Relative rounding allowance for equalities between two float evaluations of one value.
ROUND = 1e-9


# --- config ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {"kind": "fast"},
        {"solver": "snopt"},
        {"accel_max": 0.0},
        {"speed_max": -1.0},
        {"kp": float("nan")},
        {"control_period_s": True},
        {"angles": 2},
        {"radii": 1.5},
        {"solver_options": 3},
    ],
)
def test_config_rejects_bad_values(kwargs):
    with pytest.raises(ScenarioError, match="planner: "):
        PlannerConfig(**kwargs)


def test_config_is_frozen_and_counts_candidates():
    cfg = PlannerConfig()
    assert cfg.candidates == 48 * 24 + 1 >= 1000
    with pytest.raises(AttributeError):
        cfg.kp = 2.0  # type: ignore[misc]


# --- cell-wise bilinear NF -----------------------------------------------------------
def _slow_corners(values, valid):
    """Brute force of the corner rule: mean over the valid cells at a vertex that are
    linked to this cell through shared edges around it."""
    rows, cols = values.shape
    out = np.full((4, rows, cols), np.nan)
    for r in range(rows):
        for c in range(cols):
            if not valid[r, c]:
                continue
            for k, (di, dj) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
                vi, vj = r + di, c + dj  # vertex index
                around = [(vi - 1, vj - 1), (vi - 1, vj), (vi, vj), (vi, vj - 1)]  # a cycle
                ok = [0 <= a < rows and 0 <= b < cols and valid[a, b] for a, b in around]
                comp, frontier = {(r, c)}, [(r, c)]
                while frontier:
                    cur = frontier.pop()
                    i = around.index(cur)
                    for nb in (around[(i + 1) % 4], around[(i - 1) % 4]):
                        if ok[around.index(nb)] and nb not in comp:
                            comp.add(nb)
                            frontier.append(nb)
                out[k, r, c] = np.mean([values[a, b] for a, b in comp])
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_corner_values_match_brute_force(seed):
    occ, _, goal = random_map(seed, shape=(9, 11), density=0.3)
    flo, nf = maps(occ, goal)
    cells = cell_interpolant(nf, flo)
    ref = _slow_corners(np.asarray(nf.values), cells.valid)
    assert np.allclose(cells.corners, ref, equal_nan=True, rtol=0, atol=1e-12)


def test_value_is_continuous_across_shared_free_edges_and_gradient_bounds_hold():
    occ, _, goal = random_map(3)
    flo, nf = maps(occ, goal)
    cells = cell_interpolant(nf, flo)
    rng = np.random.default_rng(0)
    rows, cols = occ.shape
    for r, c in np.argwhere(cells.valid):
        # Continuity: both sides of the right edge agree when the neighbour is valid.
        if c + 1 < cols and cells.valid[r, c + 1]:
            y = (r + rng.random()) * H
            left = cells.value(np.array([(c + 1) * H - 1e-12, y]))
            right = cells.value(np.array([(c + 1) * H + 1e-12, y]))
            assert abs(left - right) < 1e-9
        # Finite-difference gradients at interior points lie in the cell's rectangle.
        for s, t in rng.uniform(0.05, 0.95, size=(3, 2)):
            p = np.array([(c + s) * H, (r + t) * H])
            d = 1e-7
            gx = (cells.value(p + [d, 0]) - cells.value(p - [d, 0])) / (2 * d)
            gy = (cells.value(p + [0, d]) - cells.value(p - [0, d])) / (2 * d)
            assert cells.grad_lo[0, r, c] - 1e-5 <= gx <= cells.grad_hi[0, r, c] + 1e-5
            assert cells.grad_lo[1, r, c] - 1e-5 <= gy <= cells.grad_hi[1, r, c] + 1e-5
    # The exact maximum norm is attained at some cell corner and bounds every sample.
    assert cells.max_gradient_norm() > 0.9


def test_value_outside_valid_cells_is_inf():
    occ = boxed(6, 6)
    flo, nf = maps(occ, (0.3, 0.3))
    cells = cell_interpolant(nf, flo)
    assert np.isinf(cells.value(np.array([0.05, 0.3])))  # a wall cell
    assert np.isinf(cells.value(np.array([-1.0, 0.3])))  # off the map
    assert np.isfinite(cells.value(np.array([0.3, 0.3])))


# --- consistency and reachability ----------------------------------------------------
def test_consistency_names_both_numbers():
    occ, _, goal = u_trap()
    flo, nf = maps(occ, goal)
    g = nf_lipschitz(nf.values, cell_interpolant(nf, flo).valid, nf.resolution_m)
    assert abs(g - 1.0) <= 1e-12  # octile: straight steps have slope exactly 1
    need = (r"accel_max >= \(kp/2\)·G = 2 m/s² \(kp = 4, G = 1 .*largest admissible kp "
            r"is 1\).*got accel_max = 0.5 m/s²")
    with pytest.raises(InfeasibleError, match=need):
        check_consistency(PlannerConfig(accel_max=0.5, kp=4.0), nf, flo)
    with pytest.raises(InfeasibleError, match=need):
        make_planner(PlannerConfig(accel_max=0.5, kp=4.0), flo, nf)
    # DESIGN.md's example: exactly a_max = (kp/2)·1, although the interpolant V uses is
    # steeper than 2·a_max/kp near the walls.
    check_consistency(PlannerConfig(accel_max=0.5, kp=1.0), nf, flo)
    assert cell_interpolant(nf, flo).max_gradient_norm() > 1.5
    with pytest.raises(InfeasibleError, match="kp = 1.001"):
        check_consistency(PlannerConfig(accel_max=0.5, kp=1.001), nf, flo)


def _slow_lipschitz(values, valid, h):
    """Brute force: every cell, every 8-neighbour, corner cutting tested cell by cell."""
    rows, cols = values.shape
    best = 0.0
    for r in range(rows):
        for c in range(cols):
            if not valid[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= rr < rows and 0 <= cc < cols):
                        continue
                    if not valid[rr, cc] or (dr and dc and not (valid[r, cc] and valid[rr, c])):
                        continue
                    dist = h * (2**0.5 if dr and dc else 1.0)
                    best = max(best, abs(values[rr, cc] - values[r, c]) / dist)
    return best


@pytest.mark.parametrize("seed", range(3))
def test_nf_lipschitz_matches_brute_force(seed):
    occ, _, goal = random_map(seed, shape=(16, 18))
    flo, nf = maps(occ, goal)
    rng = np.random.default_rng(seed)
    valid = cell_interpolant(nf, flo).valid
    # Arbitrary values (not an NF) so that diagonal and corner-cutting moves matter.
    values = np.where(valid, rng.uniform(0.0, 3.0, valid.shape), np.inf)
    fast = nf_lipschitz(values, valid, 0.1)
    assert fast == pytest.approx(_slow_lipschitz(values, valid, 0.1), rel=1e-14)
    ref = _slow_lipschitz(nf.values, valid, 0.1)
    assert nf_lipschitz(nf.values, valid, 0.1) == pytest.approx(ref, rel=1e-14)
    assert 0.99 <= ref <= 1 + 1e-12
    # A wall cell between two diagonal cells forbids their move: a huge jump across it
    # does not count, while the same jump between edge neighbours does.
    v = np.zeros((2, 2))
    v[1, 1] = 100.0
    cut = np.array([[True, False], [True, True]])
    assert nf_lipschitz(v, cut, 1.0) == 100.0  # (1, 0)–(1, 1) is a straight move
    cut = np.array([[True, False], [False, True]])
    assert nf_lipschitz(v, cut, 1.0) == 0.0


DATA = Path(__file__).resolve().parent / "data"


@pytest.mark.parametrize("path", sorted(DATA.rglob("*.yaml")) + sorted(DATA.rglob("*.map")),
                         ids=lambda p: p.name)
def test_octile_nf_slope_is_at_most_one_on_every_map(path):
    grid, goal = shared_map_and_goal(path)
    nf = navigation_function(grid, goal)
    valid = cell_interpolant(nf).valid
    g = nf_lipschitz(nf.values, valid, nf.resolution_m)
    assert 1 - 1e-12 <= g <= 1 + 1e-12
    # The interpolant the planner scores is steeper: the old check's number.
    assert cell_interpolant(nf).max_gradient_norm() > 1.7


def test_check_reachable_reasons():
    occ = boxed(12, 20)
    occ[:, 10] = True  # a full wall: two rooms
    flo, nf = maps(occ, (0.5, 0.5))
    check_reachable(flo, nf, (0.35, 0.55), (0.5, 0.5))
    with pytest.raises(InfeasibleError, match="not connected"):
        check_reachable(flo, nf, (1.5, 0.5), (0.5, 0.5))
    with pytest.raises(InfeasibleError, match="start .* lies in the FLO"):
        check_reachable(flo, nf, (1.05, 0.5), (0.5, 0.5))
    with pytest.raises(InfeasibleError, match="start .* lies in the FLO"):
        check_reachable(flo, nf, (1.0, 0.5), (0.5, 0.5))  # on the wall's closed boundary
    with pytest.raises(InfeasibleError, match="goal .* lies outside the map"):
        check_reachable(flo, nf, (0.5, 0.5), (5.0, 0.5))


def test_diagonal_pinch_is_not_connected():
    occ = boxed(8, 8)
    occ[:, 4] = True
    occ[3, 4] = False
    occ[3, 3] = True
    occ[4, 4] = True
    occ[4, 3] = False  # free cells (4, 3) and (3, 4) touch only at a corner... and (3, 5)
    occ[3, 5] = False
    occ[4, 5] = True
    flo, nf = maps(occ, (0.15, 0.15))
    # The NF (no corner cutting) does not reach the right room, and neither may the leader.
    with pytest.raises(InfeasibleError):
        check_reachable(flo, nf, (0.65, 0.35), (0.15, 0.15))


# --- the exact path check -------------------------------------------------------------
def _brute_safe(flo, pts):
    return bool(flo.is_free(pts).all())


@pytest.mark.parametrize("seed", range(4))
def test_path_check_is_sound_against_dense_sampling(seed):
    """Never admit a path that a dense sampling finds in a blocked cell; and the
    check is not vacuous: it admits many paths and rejects many."""
    occ, start, goal = random_map(seed, density=0.3)
    flo, nf = maps(occ, goal)
    prob = Problem(CONFIG, flo, nf)
    rng = np.random.default_rng(seed)
    admitted = rejected = 0
    for _ in range(30):
        p = np.array(start) + rng.uniform(-0.3, 0.3, 2)
        if not flo.is_free(p):
            continue
        v = rng.uniform(-0.7, 0.7, 2)
        u = rng.uniform(-1, 1, (40, 2))
        u = u[np.hypot(u[:, 0], u[:, 1]) <= 1]
        ev = prob.evaluate(p, v, u)
        for i in range(len(u)):
            if ev.safe[i]:
                admitted += 1
                pts = dense_path(p, v, u[i], 0.1, CONFIG.accel_max)
                assert _brute_safe(flo, pts), (p, v, u[i])
            else:
                rejected += 1
    assert admitted > 50 and rejected > 50


def test_path_check_accepts_paths_far_from_walls_and_rejects_a_grazing_one():
    occ = boxed(20, 20)
    flo, nf = maps(occ, (1.0, 1.0))
    prob = Problem(CONFIG, flo, nf)
    ev = prob.evaluate((1.0, 1.0), (0.3, 0.0), np.array([[0.0, 0.0], [0.5, 0.5]]))
    assert ev.safe.all()
    # At 1 m/s toward the wall at x = 1.9: 0.1 m coasting, then 1²/(2·1) = 0.5 m of
    # braking. From x = 1.35 it ends 0.05 m inside the wall cell; from 1.25, 0.05 short.
    bad = prob.evaluate((1.35, 1.0), (1.0, 0.0), np.zeros((1, 2)))
    ok = prob.evaluate((1.25, 1.0), (1.0, 0.0), np.zeros((1, 2)))
    assert not bad.safe[0] and ok.safe[0]
    # Coming to rest exactly on the wall's boundary counts as touching it (closed cells).
    touch = prob.evaluate((1.3, 1.0), (1.0, 0.0), np.zeros((1, 2)))
    assert not touch.safe[0]


def test_speed_bound_is_enforced():
    occ = boxed(40, 40)
    flo, nf = maps(occ, (2.0, 2.0))
    prob = Problem(CONFIG, flo, nf)
    ev = prob.evaluate((1.0, 2.0), (0.95, 0.0), np.array([[1.0, 0.0], [0.4, 0.0], [-1.0, 0.0]]))
    assert list(ev.safe) == [False, True, True]


# --- V̇ bound ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
def test_vdot_bound_is_sound_along_dense_arcs(seed):
    """For admitted candidates V̇ = ṙ·u + (kp/2)∇NF·ṙ ≤ 0 at dense samples of the arc,
    with ∇NF from finite differences of the interpolant (an independent evaluation)."""
    occ, start, goal = random_map(seed)
    flo, nf = maps(occ, goal)
    prob = Problem(CONFIG, flo, nf)
    cells = prob.cells
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(20):
        p = np.array(start) + rng.uniform(-0.2, 0.2, 2)
        if not flo.is_free(p):
            continue
        v = rng.uniform(-0.5, 0.5, 2)
        u = np.concatenate([rng.uniform(-1, 1, (200, 2)) * 0.5, -v[None, :] * 2])
        ev = prob.evaluate(p, v, u)
        for i in np.flatnonzero(ev.admissible):
            t = np.linspace(0, 0.1, 60)[1:-1, None]
            r = p + v * t + 0.5 * u[i] * t**2
            rd = v + u[i] * t
            d = 1e-8
            g = np.stack([(cells.value(r + [d, 0]) - cells.value(r - [d, 0])) / (2 * d),
                          (cells.value(r + [0, d]) - cells.value(r - [0, d])) / (2 * d)], -1)
            vdot = (rd * u[i]).sum(-1) + 0.5 * CONFIG.kp * (g * rd).sum(-1)
            # Finite differences straddling a cell edge see a mix of two gradients; both
            # are in the bound, so only rounding of the difference quotient is allowed.
            assert vdot.max() <= 1e-5
            checked += 1
    assert checked > 20


def test_admitted_braking_decreases_v_along_dense_paths():
    """Braking candidates (uniform deceleration to rest at a period's end) that the
    check admits have V non-increasing at dense samples of their whole path."""
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    prob = make_planner(CONFIG, flo, nf).problem
    a, dt = CONFIG.accel_max, CONFIG.control_period_s
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(60):
        p = np.array(start) + rng.uniform(-0.5, 0.5, 2)
        v = rng.uniform(-0.6, 0.6, 2)
        u, tau = braking_command(v, a, dt)
        assert tau == dt and np.hypot(*u) <= a * (1 + 1e-12)
        ev = prob.evaluate(p, v, u[None, :], np.array([tau]))
        if not ev.admissible[0]:
            continue
        s0 = float(np.hypot(*v))
        k = int(np.ceil(s0 / (a * dt) - 1e-9))
        b = s0 / (k * dt)
        assert np.isclose(np.hypot(*u), b, rtol=1e-12)
        tb = np.linspace(0.0, k * dt, 3000)[:, None]
        pts = p + v * tb - 0.5 * b * (v / s0) * tb**2
        speed = s0 - b * tb[:, 0]
        values = 0.5 * speed**2 + 0.5 * CONFIG.kp * prob.cells.value(pts)
        assert np.all(np.diff(values) <= 1e-12)
        assert np.allclose(ev.stop[0], pts[-1], atol=1e-12)
        checked += 1
    assert checked >= 10
    assert a >= 0.5 * CONFIG.kp * prob.cells.max_gradient_norm()


def test_rollout_values_never_increase_and_plans_are_exactly_checked():
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(CONFIG, flo, nf)
    ro = rollout(planner, start, goal, 40, goal_tolerance_m=2 * H)
    assert np.all(np.diff(ro.values) <= ROUND * np.abs(ro.values[:-1]) + 1e-12)
    for k, plan in enumerate(ro.plans):
        pts = dense_path(ro.positions[k], ro.velocities[k], plan.accel, plan.accel_duration_s,
                         CONFIG.accel_max)
        assert _brute_safe(flo, pts)
        assert plan.admissible >= 1


@pytest.mark.parametrize("seed", range(3))
def test_v_is_non_increasing_along_whole_admitted_plans(seed):
    """For admitted candidates, V = ½‖ṙ‖² + (kp/2)NF at dense samples of the whole plan
    (arc and braking, from closed forms) never increases."""
    occ, start, goal = random_map(seed)
    flo, nf = maps(occ, goal)
    prob = Problem(CONFIG, flo, nf)
    rng = np.random.default_rng(10 + seed)
    checked = 0
    for _ in range(15):
        p = np.array(start) + rng.uniform(-0.2, 0.2, 2)
        if not flo.is_free(p):
            continue
        v = rng.uniform(-0.5, 0.5, 2)
        u = np.concatenate([rng.uniform(-0.6, 0.6, (150, 2)), [[0.0, 0.0]]])
        ev = prob.evaluate(p, v, u)
        for i in np.flatnonzero(ev.admissible):
            pts, speed = dense_states(p, v, u[i], 0.1, CONFIG.accel_max, samples=1000)
            values = 0.5 * speed**2 + 0.5 * CONFIG.kp * prob.cells.value(pts)
            assert np.all(np.diff(values) <= 1e-12)
            checked += 1
    assert checked > 20


def test_braking_check_rejects_full_braking_that_climbs_a_steep_interpolant():
    """With DESIGN's kp = 1, a_max = 0.5 the interpolant is steeper than 2·a_max/kp = 1
    near the U's walls, so braking at exactly a_max can raise V there. The per-candidate
    braking check (exact per-cell gradient bounds) must reject every such plan, whatever
    the global condition says, and admit only plans whose V never increases."""
    cfg = PlannerConfig(accel_max=0.5, kp=1.0, speed_max=1.0, control_period_s=0.1)
    occ, _, goal = u_trap()
    flo, nf = maps(occ, goal)
    prob = make_planner(cfg, flo, nf).problem
    a, dt = cfg.accel_max, cfg.control_period_s
    rng = np.random.default_rng(0)
    climbing = admitted = 0
    for _ in range(1200):
        p = rng.uniform([1.2, 1.0], [2.7, 3.0])  # around the U's walls and corners
        if not flo.is_free(p):
            continue
        k = int(rng.integers(1, 6))
        d = np.array([np.cos(th := rng.uniform(0, 2 * np.pi)), np.sin(th)])
        s0 = k * a * dt  # braking lasts exactly k periods at b = a_max
        u, tau = braking_command(s0 * d, a, dt)
        b = float(np.hypot(*u))
        assert b == pytest.approx(a, rel=1e-12)
        tb = np.linspace(0.0, k * dt, 2000)[:, None]
        pts = p + s0 * d * tb - 0.5 * b * d * tb**2
        if not flo.is_free(pts).all():
            continue
        values = 0.5 * (s0 - b * tb[:, 0]) ** 2 + 0.5 * cfg.kp * prob.cells.value(pts)
        climbs = np.diff(values).max() > 1e-9
        ok = prob.evaluate(p, s0 * d, u[None, :], np.array([tau])).admissible[0]
        assert not (ok and climbs)
        climbing += climbs
        admitted += ok
    # Both kinds occur: the check is not vacuous, and it is not rejecting everything.
    assert climbing >= 20 and admitted >= 200
