"""Tests of the unicycle model (formopt.robot) and the closed-loop dynamics (formopt.dynamics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from formopt.dynamics import Disturbance, FormationLaw, LinearFormation, UnicycleFormation
from formopt.exceptions import ScenarioError
from formopt.formation import load_formation
from formopt.robot import (
    UnicycleParams,
    inflated_body_radii,
    initial_unicycle_state,
    linearizing_inputs,
    point_state,
    unicycle_derivative,
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# Central differences with eps = 1e-6 on O(1) states: truncation ~1e-12, rounding ~1e-10.
FD_TOL = 1e-6


finite = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(x=finite, y=finite, th=st.floats(-4, 4), v=finite, w=finite, ux=finite, uy=finite,
       L=st.floats(0.02, 0.5))
def test_feedback_linearisation_gives_double_integrator(x, y, th, v, w, ux, uy, L):
    """p̈ computed by differentiating ṗ along the unicycle's flow equals the requested u."""
    params = UnicycleParams(offset_m=L, mass=2.0, inertia=0.3)
    S = np.array([[x, y, th, v, w]])
    u = np.array([[ux, uy]])
    F, tau, sat = linearizing_inputs(S, u, params)
    assert not sat.any()
    f = unicycle_derivative(S, F, tau, params)
    eps = 1e-6
    # F and tau are held: p̈ is the derivative of ṗ along the flow with those inputs.
    _, dp_plus = point_state(S + eps * f, L)
    _, dp_minus = point_state(S - eps * f, L)
    pdd = (dp_plus - dp_minus) / (2 * eps)
    np.testing.assert_allclose(pdd, u, atol=FD_TOL)


def test_point_is_offset_ahead_of_the_axis_and_body_margin():
    params = UnicycleParams(offset_m=0.25, heading_rad=0.7)
    pts = np.array([[1.0, 2.0], [3.0, -1.0]])
    S = initial_unicycle_state(pts, params)
    p, dp = point_state(S, params.offset_m)
    np.testing.assert_allclose(p, pts, atol=1e-15)
    np.testing.assert_array_equal(dp, 0.0)
    # The body centre is exactly L from the point, so the body disc of radius rho lies in
    # the disc of radius rho + L around the point: the margin used by certify/FLO.
    np.testing.assert_allclose(np.linalg.norm(p - S[:, :2], axis=1), 0.25, rtol=1e-14)
    np.testing.assert_allclose(inflated_body_radii(np.array([0.1, 0.2]), params), [0.35, 0.45])
    np.testing.assert_array_equal(inflated_body_radii(np.array([0.1]), None), [0.1])


def test_saturation_is_flagged_and_applied():
    params = UnicycleParams(offset_m=0.1, mass=1.0, inertia=0.1, force_max=0.5, torque_max=10.0)
    S = np.zeros((1, 5))
    F, tau, sat = linearizing_inputs(S, np.array([[2.0, 0.0]]), params)
    assert sat[0] and F[0] == 0.5
    F, tau, sat = linearizing_inputs(S, np.array([[0.2, 0.0]]), params)
    assert not sat[0] and math.isclose(F[0], 0.2)


@pytest.mark.parametrize("bad", [
    {"offset_m": 0.0}, {"offset_m": -0.1}, {"offset_m": "0.1"}, {"offset_m": 0.1, "mass": 0},
    {"offset_m": 0.1, "inertia": math.inf}, {"offset_m": 0.1, "force_max": -1.0},
    {"offset_m": 0.1, "heading_rad": math.nan}, {"offset_m": True},
])
def test_unicycle_params_reject_bad_values(bad):
    with pytest.raises(ScenarioError, match=r"\[robot\]"):
        UnicycleParams(**bad)


def _triangle():
    return load_formation(EXAMPLES / "paper_triangle.toml")


def test_linear_formation_matches_an_ode_solver():
    """Exact discretisation against scipy's RK45 at tight tolerance (independent)."""
    f = _triangle()
    law = FormationLaw(f)
    D = f.offsets_from_leader()
    dt = 0.05
    lin = LinearFormation(law, dt)
    rng = np.random.default_rng(0)
    z = np.concatenate([(np.array([1.0, 2.0]) + D).ravel(), rng.normal(size=6) * 0.1])
    a = np.array([0.3, -0.2])
    w = rng.normal(size=(3, 2)) * 0.04

    def rhs(_t, zz):
        P, V = zz[:6].reshape(3, 2), zz[6:].reshape(3, 2)
        return np.concatenate([V.ravel(), law.accel(P, V, a, w).ravel()])

    ref = solve_ivp(rhs, (0, 40 * dt), z, rtol=1e-12, atol=1e-13, t_eval=[40 * dt]).y[:, -1]
    zz = z.copy()
    for _ in range(40):
        zz = lin.step(zz, lin.inputs(a, w))
    np.testing.assert_allclose(zz, ref, atol=1e-9)


@pytest.mark.parametrize("mode", ["follow", "broadcast"])
def test_broadcast_cancels_leader_acceleration(mode):
    """Broadcast: a translating formation stays perfect; follow: it lags (Remark 2.6)."""
    f = _triangle()
    f = type(f)(robots=f.robots, mode=mode, leader_accel_max=f.leader_accel_max)
    law = FormationLaw(f)
    D = f.offsets_from_leader()
    lin = LinearFormation(law, 0.01)
    z = np.concatenate([D.ravel(), np.zeros(6)])
    for _ in range(100):
        z = lin.step(z, lin.inputs(np.array([0.5, 0.0]), np.zeros((3, 2))))
    P = z[:6].reshape(3, 2)
    dev = np.linalg.norm(P - P[0] - D, axis=1)
    if mode == "broadcast":
        assert dev.max() < 1e-12
    else:
        assert dev[1] > 0.05 and dev[2] > 0.05


def test_unicycle_points_follow_the_linear_closed_loop():
    """Feedback-linearised unicycles reproduce the double-integrator formation (RK4)."""
    f = _triangle()
    law = FormationLaw(f)
    D = f.offsets_from_leader()
    dt = 0.01
    lin = LinearFormation(law, dt)
    uni = UnicycleFormation(law, UnicycleParams(offset_m=0.15, heading_rad=0.4), dt)
    P0 = np.array([2.0, 3.0]) + D
    z = np.concatenate([P0.ravel(), np.zeros(6)])
    S = uni.initial(P0)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(50):
        a = rng.normal(size=2) * 0.2
        for _ in range(10):
            w = rng.normal(size=(3, 2)) * 0.02
            z = lin.step(z, lin.inputs(a, w))
            S, sat, _, _ = uni.step(S, a, w)
            assert not sat.any()
            P, _ = point_state(S, 0.15)
            worst = max(worst, float(np.abs(P - z[:6].reshape(3, 2)).max()))
    # RK4 global error over 5 s at dt = 0.01 (measured 3e-10); far below a cell.
    assert worst < 1e-6


@pytest.mark.parametrize("model", ["random", "worst"])
def test_disturbances_respect_their_bounds(model):
    f = load_formation(EXAMPLES / "tree7.toml")
    law = FormationLaw(f)
    D = f.offsets_from_leader()
    dist = Disturbance(model, law, D, seed=3, hold=5)
    rng = np.random.default_rng(0)
    K = np.array([r.disturbance for r in f.robots])
    norms = []
    for k in range(200):
        w = dist(k, rng.normal(size=(f.n, 2)), rng.normal(size=(f.n, 2)))
        norms.append(np.linalg.norm(w, axis=1))
    norms = np.array(norms)
    assert np.all(norms <= K * (1 + 1e-12))
    if model == "worst":  # bang-bang: every disturbed robot sits at its bound
        on = K > 0
        np.testing.assert_allclose(norms[:, on], np.broadcast_to(K[on], (200, on.sum())),
                                   rtol=1e-12)
    else:  # seeded: the same seed gives the same sequence, a new seed another one
        again = Disturbance(model, law, D, seed=3, hold=5)
        other = Disturbance(model, law, D, seed=4, hold=5)
        z = np.zeros((f.n, 2))
        assert np.array_equal(again(0, z, z), Disturbance(model, law, D, 3, 5)(0, z, z))
        assert not np.array_equal(again(5, z, z), other(5, z, z))
