"""Rotating/scaling certificates against a brute-force simulation of the closed loop.

The simulation integrates the real follower law of :mod:`formopt.dynamics`
(``u_i = -kp (r_i - r_p - d_i(t)) - kd (ṙ_i - ṙ_p) + w_i`` [+ a_1]) with the offsets
``d_i(t) = s(t) R(θ(t)) d_i⁰`` driven by admissible heading/scale profiles (bang-bang
accelerations, saturated rates) and bang-bang disturbances, and checks the deviation
from the rotated, scaled perfect position against the certified radius at every step.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from formopt.exceptions import CertificationError, ScenarioError
from formopt.formation import load_formation
from formopt.rotation import FormationMotion, certify_rotating, motion_from_mapping
from formopt.rotation.certify import offset_rate_bounds
from verification.cases import chain

DT = 0.01


def profile(rng, T, v_max, a_max, lo=-math.inf, hi=math.inf, start=0.0, mode="random"):
    """An admissible (value, rate, accel) profile on the step grid: |rate| <= v_max,
    |accel| <= a_max, value kept in [lo, hi] by braking in time."""
    n = int(T / DT)
    x = np.empty(n + 1)
    v = np.empty(n + 1)
    acc = np.empty(n)
    x[0], v[0] = start, 0.0
    cmd = 1.0
    for k in range(n):
        if mode == "random" and rng.random() < 0.02:
            cmd = rng.choice([-1.0, 0.0, 1.0])
        a = float(np.clip(cmd * a_max, (-v_max - v[k]) / DT, (v_max - v[k]) / DT))
        # brake before a bound: after this step the stopping distance must still fit
        v1 = v[k] + a * DT
        x1 = x[k] + v[k] * DT + 0.5 * a * DT * DT
        stop = v1 * abs(v1) / (2 * a_max) if a_max > 0 else 0.0
        if x1 + stop > hi - 1e-3 * (hi - lo) and v1 > 0:
            a = -a_max
        if x1 + stop < lo + 1e-3 * (hi - lo) and v1 < 0:
            a = a_max
        a = float(np.clip(a, (-v_max - v[k]) / DT, (v_max - v[k]) / DT))
        acc[k] = a
        v[k + 1] = v[k] + a * DT
        x[k + 1] = x[k] + v[k] * DT + 0.5 * a * DT * DT
    return x, v, acc


def simulate(formation, theta, omega, alpha, s, sd, sdd, w_of, a_of):
    """RK4 of the closed loop; offsets evaluated exactly within each step (quadratic)."""
    n = formation.n
    par = np.array(formation.parent_indices)
    fol = np.nonzero(par >= 0)[0]
    p = par[fol]
    kp = np.array([formation.robots[i].kp for i in fol])[:, None]
    kd = np.array([formation.robots[i].kd for i in fol])[:, None]
    d0 = np.array([formation.robots[i].offset for i in fol])
    D0 = formation.offsets_from_leader()
    lead = formation.leader_index
    bc = formation.mode == "broadcast"
    P = D0.copy()
    V = np.zeros((n, 2))
    steps = len(alpha)
    dev = np.zeros((steps + 1, n))

    def offs(k, tau, base):
        th = theta[k] + omega[k] * tau + 0.5 * alpha[k] * tau * tau
        sc = s[k] + sd[k] * tau + 0.5 * sdd[k] * tau * tau
        c, si = math.cos(th), math.sin(th)
        R = sc * np.array([[c, -si], [si, c]])
        return base @ R.T

    def acc(P, V, k, tau, w, a):
        u = w.copy()
        u[fol] += -kp * (P[fol] - P[p] - offs(k, tau, d0)) - kd * (V[fol] - V[p])
        if bc:
            u[fol] += a
        u[lead] += a
        return u

    for k in range(steps):
        w, a = w_of(k), a_of(k)
        k1v, k1p = acc(P, V, k, 0, w, a), V
        k2v = acc(P + DT / 2 * k1p, V + DT / 2 * k1v, k, DT / 2, w, a)
        k2p = V + DT / 2 * k1v
        k3v = acc(P + DT / 2 * k2p, V + DT / 2 * k2v, k, DT / 2, w, a)
        k3p = V + DT / 2 * k2v
        k4v = acc(P + DT * k3p, V + DT * k3v, k, DT, w, a)
        k4p = V + DT * k3v
        P = P + DT / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        V = V + DT / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        y = P - P[lead] - offs(k + 1, 0.0, D0) if k + 1 < steps else None
        if y is not None:
            dev[k + 1] = np.hypot(y[:, 0], y[:, 1])
    return dev


def bang_bang(rng, formation, steps, switch=0.01):
    """Disturbances ||w_j|| = K_j, leader command ||a|| = a_max, random directions."""
    K = np.array([r.disturbance for r in formation.robots])
    amax = formation.leader_accel_max
    state = {"w": rng.normal(size=(formation.n, 2)), "a": rng.normal(size=2)}

    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    def w_of(k):
        if rng.random() < switch:
            state["w"] = rng.normal(size=(formation.n, 2))
        return K[:, None] * unit(state["w"])

    def a_of(k):
        if rng.random() < switch:
            state["a"] = rng.normal(size=2)
        return amax * unit(state["a"])

    return w_of, a_of


TRIANGLE = load_formation("examples/paper_triangle.toml")
STIFF = replace(TRIANGLE, robots=(TRIANGLE.robots[0],) + tuple(
    replace(r, kp=4.0, kd=3.0, disturbance=0.1) for r in TRIANGLE.robots[1:]))
MOTION = FormationMotion(rotate=True, heading_rate_max=math.radians(30),
                         heading_accel_max=math.radians(40), scale=(0.6, 1.2),
                         scale_rate_max=0.1, scale_accel_max=0.1)


@pytest.mark.parametrize("formation", [
    STIFF, replace(STIFF, mode="follow"), chain(3, kp=3.0, kd=2.0, disturbance=0.05),
    replace(chain(3, kp=3.0, kd=2.0, disturbance=0.05), mode="broadcast")],
    ids=["broadcast", "follow", "chain-follow", "chain-broadcast"])
def test_brute_force_deviation_stays_within_rotating_radius(formation):
    cert = certify_rotating(formation, MOTION)
    cert.check()
    rng = np.random.default_rng(7)
    T = 25.0
    worst = np.zeros(formation.n)
    for trial in range(4):
        mode = "max" if trial == 0 else "random"
        th, om, al = profile(rng, T, MOTION.heading_rate_max, MOTION.heading_accel_max,
                             mode=mode)
        s, sd, sdd = profile(rng, T, MOTION.scale_rate_max, MOTION.scale_accel_max,
                             *MOTION.scale, start=1.0, mode="random")
        assert np.abs(om).max() <= MOTION.heading_rate_max + 1e-12
        assert MOTION.scale[0] - 1e-9 <= s.min() and s.max() <= MOTION.scale[1] + 1e-9
        w_of, a_of = bang_bang(rng, formation, len(al))
        dev = simulate(formation, th, om, al, s, sd, sdd, w_of, a_of)
        worst = np.maximum(worst, dev.max(axis=0))
    radius = np.array(cert.radius)
    assert np.all(worst <= radius + 1e-9), (worst, radius)
    # the turning matters: the fixed-shape certificate would be violated
    fixed = np.array(cert.fixed.radius)
    fol = [i for i in range(formation.n) if formation.parent_indices[i] != -1]
    assert np.all(worst[fol] > fixed[fol]), (worst, fixed)
    # and the rotating bound is not vacuous: a random run gets within a factor 4
    assert np.all(worst[fol] >= 0.25 * radius[fol]), (worst, radius)


def test_no_motion_reproduces_the_fixed_certificate():
    cert = certify_rotating(STIFF, FormationMotion())
    assert np.allclose(cert.radius, cert.fixed.radius, rtol=1e-3)
    assert cert.offset_rate == (0.0,) * 3 and cert.offset_accel == (0.0,) * 3


def test_radius_grows_with_the_limits():
    slow = FormationMotion(rotate=True, heading_rate_max=0.1, heading_accel_max=0.1)
    fast = FormationMotion(rotate=True, heading_rate_max=0.3, heading_accel_max=0.3)
    r0 = certify_rotating(STIFF, slow).radius[1]
    r1 = certify_rotating(STIFF, fast).radius[1]
    assert certify_rotating(STIFF, FormationMotion()).radius[1] < r0 < r1


def test_offset_rate_bounds_are_the_maxima_over_the_limits():
    # |d'| and |d''| are maximal at a corner of the limit box: the bounds equal that max
    import itertools
    best1 = best2 = 0.0
    m = MOTION
    for sw, sa, ssd, ssdd, s in itertools.product((-1, 1), (-1, 1), (-1, 1), (-1, 1),
                                                  m.scale):
        w, a = sw * m.heading_rate_max, sa * m.heading_accel_max
        sd, sdd = ssd * m.scale_rate_max, ssdd * m.scale_accel_max
        best1 = max(best1, math.hypot(sd, s * w) * 2.0)
        best2 = max(best2, math.hypot(sdd - s * w * w, 2 * sd * w + s * a) * 2.0)
    d1, d2 = offset_rate_bounds(2.0, m)
    assert math.isclose(d1, best1, rel_tol=1e-12) and math.isclose(d2, best2, rel_tol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(500):  # and interior points stay below
        w, a, sd, sdd = rng.uniform(-1, 1, 4) * [m.heading_rate_max, m.heading_accel_max,
                                                 m.scale_rate_max, m.scale_accel_max]
        s = rng.uniform(*m.scale)
        assert math.hypot(sdd - s * w * w, 2 * sd * w + s * a) * 2.0 <= d2 + 1e-12


def test_check_refutes_a_tampered_radius():
    cert = certify_rotating(STIFF, MOTION)
    bad = replace(cert, radius=(0.0, cert.radius[1] * 0.9, cert.radius[2]))
    with pytest.raises(CertificationError, match="radius"):
        bad.check()
    slower = replace(cert, motion=replace(MOTION, heading_rate_max=0.1))
    with pytest.raises(CertificationError):
        slower.check()


@pytest.mark.parametrize("method", ["paper", "lemma", "ellipsoid"])
def test_other_methods_are_refused(method):
    with pytest.raises(CertificationError, match="only the exact method"):
        certify_rotating(STIFF, MOTION, method)


@pytest.mark.parametrize("table,match", [
    ({"rotate": True, "heading_rate_max": 10}, "heading_accel_max"),
    ({"rotate": False, "heading_rate_max": 10}, "rotate = false"),
    ({"scale": [1.2, 0.8]}, "s_min <= s_max"),
    ({"scale": [0.5, 1.0], "scale_rate_max": 0.1}, "scale_accel_max"),
    ({"spin": True}, "unknown key"),
    ({"scale": [0.5, 1.0], "scale_rate_max": 0.1, "scale_accel_max": 0.1,
      "start_scale": 2.0}, "start_scale"),
    ({"heading_bins": 0}, "heading_bins"),
])
def test_motion_table_rejects_inconsistent_limits(table, match):
    with pytest.raises(ScenarioError, match=match):
        motion_from_mapping(table)


def test_motion_table_units_are_degrees():
    m = motion_from_mapping({"rotate": True, "heading_rate_max": 30, "heading_accel_max": 60,
                             "goal_heading": 90})
    assert math.isclose(m.heading_rate_max, math.pi / 6)
    assert math.isclose(m.goal_heading, math.pi / 2)
    assert m.heading_bins == 36 and m.scale_levels == 1
