"""A disturbed leader tracking its reference: tube radius, certificate and closed loop."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from formopt.certify import certify
from formopt.certify.tracking import (
    DEFAULT_LEADER_KD,
    DEFAULT_LEADER_KP,
    edge_l1,
    leader_tracking,
    tracking_bounds,
)
from formopt.control import ControlLoop
from formopt.dynamics import FormationLaw
from formopt.exceptions import FormationError
from formopt.formation import Formation, Robot, formation_from_mapping
from formopt.grid import OccupancyGrid
from formopt.leader import certify_tracked
from formopt.scenario import scenario_from_mapping
from formopt.simulate import prepare, simulate

GAINS = [(4.0, 4.0), (1.0, 1.0), (9.0, 1.0), (4.0, 6.0), (2.0, 0.5), (4.0, 4.0 + 1e-7)]


def _quad_l1(kp: float, kd: float) -> list[float]:
    """‖g‖₁, ‖ġ‖₁, ‖g̈‖₁ by the exact ZOH-free matrix exponential on a fine grid."""
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0], [-kp, -kd]])
    T = 40.0 / min(kd / 2, kp / kd)  # many time constants of the slowest mode
    t = np.linspace(0.0, T, 200_001)
    E = expm(A * (t[1] - t[0]))
    x = np.zeros((t.size, 2))
    x[0] = (0.0, 1.0)  # g(0) = 0, ġ(0) = 1
    for k in range(1, t.size):
        x[k] = E @ x[k - 1]
    acc = -kp * x[:, 0] - kd * x[:, 1]
    return [float(np.trapezoid(np.abs(f), t)) for f in (x[:, 0], x[:, 1], acc)]


@pytest.mark.parametrize("kp,kd", GAINS)
def test_edge_l1_matches_quadrature(kp, kd):
    ref = _quad_l1(kp, kd)
    got = [edge_l1(kp, kd, k) for k in range(3)]
    np.testing.assert_allclose(got, ref, rtol=2e-5)


def test_edge_l1_closed_forms():
    # Critically damped ω = 2: g = t e^{-2t} >= 0 so ‖g‖₁ = 1/kp; ‖g̈‖₁ = TV(ġ) = 1 + 2e⁻².
    assert edge_l1(4.0, 4.0, 0) == pytest.approx(0.25, rel=1e-14)
    assert edge_l1(4.0, 4.0, 2) == pytest.approx(1 + 2 * math.exp(-2), rel=1e-14)
    # Under-damped: ‖g‖₁ = coth(πα / 2ω) / kp.
    kp, kd = 9.0, 1.0
    a, w = kd / 2, math.sqrt(kp - kd * kd / 4)
    assert edge_l1(kp, kd, 0) == pytest.approx(1 / math.tanh(math.pi * a / (2 * w)) / kp,
                                               rel=1e-13)


def _pair(mode: str, K1: float = 0.05, **leader) -> Formation:
    return Formation(
        robots=(Robot("a", disturbance=K1, body_radius=0.1, **leader),
                Robot("b", parent="a", offset=(-0.4, 0.0), kp=3.0, kd=3.0,
                      disturbance=0.05, body_radius=0.1),
                Robot("c", parent="b", offset=(-0.4, 0.0), kp=2.0, kd=1.5,
                      disturbance=0.02, body_radius=0.1)),
        mode=mode, leader_accel_max=0.5)


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_tube_radius_matches_the_independent_closed_form(mode):
    f = _pair(mode, kp=6.0, kd=3.0)
    tb = leader_tracking(f, disturbed=True)
    cert = certify_tracked(f, "exact", tb)
    # exact certifies within 0.1 %, from above
    assert tb.radius == pytest.approx(0.05 * edge_l1(6.0, 3.0, 0))
    assert tb.radius <= cert.radius[0] <= tb.radius * (1 + 1e-3)
    assert cert.accel_bound[0] == pytest.approx(0.5 + tb.accel, rel=1e-3)


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_reference_regions_are_no_larger_than_the_grown_ones(mode):
    # The followers' regions around the reference are at most the regions relative to the
    # actual leader (its acceleration channel bounded by accel_gain · K_1) grown by ρ₁.
    f = _pair(mode)
    tb = leader_tracking(f, disturbed=True)
    robots = list(f.robots)
    robots[0] = dataclasses.replace(robots[0], disturbance=tb.accel)
    grown = np.asarray(certify(dataclasses.replace(f, robots=tuple(robots))).radius)
    ref = np.asarray(certify_tracked(f, "exact", tb).radius)
    assert np.all(ref[1:] <= grown[1:] + tb.radius * (1 + 1e-3))
    quiet = certify(_pair(mode, K1=0.0)).radius  # the leader's w_1 counts
    assert np.all(ref[1:] > np.asarray(quiet)[1:])


def test_leader_gains_from_the_formation_file():
    data = {"leader_accel_max": 1.0, "robots": [
        {"name": "a", "kp": 9.0, "kd": 5.0, "disturbance": 0.1},
        {"name": "b", "parent": "a", "offset": [-1, 0], "kp": 1, "kd": 1}]}
    f = formation_from_mapping(data)
    assert (f.leader.kp, f.leader.kd) == (9.0, 5.0)
    assert formation_from_mapping(f.to_dict()) == f
    tb = leader_tracking(f, disturbed=True)
    assert (tb.kp, tb.kd) == (9.0, 5.0)
    del data["robots"][0]["kp"], data["robots"][0]["kd"]
    tb = leader_tracking(formation_from_mapping(data), disturbed=True)
    assert (tb.kp, tb.kd) == (DEFAULT_LEADER_KP, DEFAULT_LEADER_KD)
    data["robots"][0]["kp"] = -1.0
    with pytest.raises(FormationError, match="robot 'a': kp must be > 0"):
        formation_from_mapping(data)
    assert leader_tracking(f, disturbed=False) is None


def _bang_bang_tube(kp, kd, K, T, dt, period=None):
    """The leader alone (a = 0) under w = K sign(g(T − t)) x̂; its tube error over time."""
    f = Formation((Robot("a", disturbance=K),), leader_accel_max=1.0)
    loop = ControlLoop(FormationLaw(f), dt, np.zeros(2), (kp, kd), period)
    z = np.zeros(4)
    n = int(round(T / dt))
    err = []
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0], [-kp, -kd]])
    for k in range(n):
        # sign of g at the remaining time (mid-step), g = first state of e^{A τ} (0, 1)
        tau = T - (k + 0.5) * dt
        g = (expm(A * tau) @ np.array([0.0, 1.0]))[0]
        w = np.array([[K * np.sign(g), 0.0]])
        z = loop.step_linear(z, k, np.zeros(2), w)
        err.append(loop.tube_error(z[:2].reshape(1, 2)))
    return np.array(err)


@pytest.mark.parametrize("kp,kd", [(4.0, 4.0), (9.0, 1.0)])
def test_bang_bang_witness_reaches_but_never_exceeds_the_tube(kp, kd):
    K = 0.1
    rho = tracking_bounds(kp, kd, K).radius
    err = _bang_bang_tube(kp, kd, K, T=16.0, dt=0.004)
    assert err.max() <= rho * (1 + 1e-9)
    assert err[-1] >= 0.995 * rho  # the witness reaches the radius: it is the worst case


def _tb3_grid() -> OccupancyGrid:
    from formopt.grid import load_map

    data = Path(__file__).parent / "data" / "ros" / "turtlebot3_world" / "map.yaml"
    g = load_map(data)
    r0, r1, c0, c1 = 140, 260, 135, 260
    h = g.resolution_m
    return OccupancyGrid(g.occupied[r0:r1, c0:c1], h,
                         (g.origin_xy[0] + c0 * h, g.origin_xy[1] + r0 * h),
                         g.unknown[r0:r1, c0:c1])


def _scenario(mode: str, model: str, K1: float, **over):
    data = {
        "start": [-1.5, -0.55], "goal": [1.6, 0.55], "duration_s": 25.0, "dt_s": 0.01,
        "formation": {"mode": mode, "leader_accel_max": 0.5, "robots": [
            {"name": "a", "body_radius": 0.1, "disturbance": K1},
            {"name": "b", "parent": "a", "offset": [-0.4, 0.0], "kp": 3.0, "kd": 3.0,
             "disturbance": 0.05, "body_radius": 0.1}]},
        "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 0.5, "kp": 0.5},
        "disturbance": {"model": model, "seed": 1},
        **over,
    }
    return scenario_from_mapping(data, Path("."), grid=_tb3_grid())


def _check_against_reference(res):
    """Independent re-check: every robot within its radius of r_ref + D_i, every step."""
    sc = res.scenario
    ref = res.extras["reference_positions"]
    D = sc.formation.offsets_from_leader()
    dev = np.linalg.norm(res.positions - ref[:, None, :] - D[None], axis=-1)
    assert np.all(dev <= np.asarray(res.certificate.radius)[None] + 1e-6)
    return dev


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
@pytest.mark.parametrize("model", ["worst", "random"])
def test_disturbed_leader_run_is_certified(mode, model):
    # Refused before (open-loop braking); now the leader tracks the planner's reference.
    sc = _scenario(mode, model, K1=0.05)  # 0.1 · a_max
    res = simulate(sc)
    s = res.summary()
    assert s["reached_goal"] and s["collisions"] == 0
    assert s["ur_violations"] == 0 and s["tube_violations"] == 0
    assert s["actuator_violations"] == 0
    dev = _check_against_reference(res)
    rho = s["robots"][0]["certified_radius_m"]
    assert rho == pytest.approx(0.05 / 4, rel=1e-3)  # default gains: K_1 / kp_1
    assert s["robots"][0]["max_deviation_m"] == pytest.approx(dev[:, 0].max())
    if model == "worst":  # the worst case pushes the leader's error close to the tube
        assert dev[:, 0].max() > 0.8 * rho


def test_leader_without_disturbance_runs_as_before():
    # K_1 = 0: no tracking loop, the leader is the reference (the paper's loop, unchanged).
    sc = _scenario("broadcast", "worst", K1=0.0)
    assert prepare(sc).tracking is None
    res = simulate(sc)
    assert "reference_positions" not in res.extras
    assert np.all(res.deviation[:, 0] == 0.0)
    s = res.summary()
    assert s["tube_violations"] == 0 and s["robots"][0]["certified_radius_m"] == 0.0


@pytest.mark.parametrize("method", ["paper", "lemma", "ellipsoid"])
@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_every_method_bounds_the_exact_worst_case_around_the_reference(method, mode):
    f = _pair(mode)
    tb = leader_tracking(f, disturbed=True)
    exact = certify_tracked(f, "exact", tb)
    other = certify_tracked(f, method, tb)
    assert other.method == method
    assert np.all(np.asarray(other.radius) >= np.asarray(exact.lower_bound) * (1 - 1e-9))


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_tracked_pairs_are_bounded_by_their_parts(mode):
    # Each pair's bound is the reference tree's pair bound (+ the plan channel's): never
    # above the sum of the two radii, and at least the larger witness deviation's gap.
    f = _pair(mode)
    tb = leader_tracking(f, disturbed=True)
    cert = certify_tracked(f, "exact", tb)
    idx = {name: i for i, name in enumerate(f.names)}
    assert len(cert.pairs) == 3
    for p in cert.pairs:
        ra, rb = cert.radius[idx[p.a]], cert.radius[idx[p.b]]
        assert p.radius <= ra + rb + 1e-12
        assert p.lower_bound is not None and p.lower_bound <= p.radius * (1 + 1e-9)


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_tracked_speed_bounds_hold_in_a_worst_case_run(mode):
    from formopt.leader import tracked_speed_bounds

    sc = _scenario(mode, "worst", K1=0.05)
    res = simulate(sc)
    tb = leader_tracking(sc.formation, disturbed=True)
    bound = tracked_speed_bounds(sc.formation, tb, sc.planner.speed_max)
    speed = np.linalg.norm(res.velocities, axis=-1).max(axis=0)
    assert np.all(speed <= bound + 1e-9)
    assert bound[0] == pytest.approx(sc.planner.speed_max + tb.speed, rel=2e-3)
