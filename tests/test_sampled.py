"""The sampled-data loop (``[controller] period_s``): certificate, witness, closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formopt.certify import certify
from formopt.certify.sampled import certify_sampled, sampled_bounds, sampled_model
from formopt.certify.tracking import tracking_bounds
from formopt.control import ControlLoop
from formopt.dynamics import FormationLaw
from formopt.exceptions import CertificationError, InfeasibleError, ScenarioError
from formopt.formation import Formation, Robot
from formopt.leader import certify_tracked
from formopt.simulate import simulate


def _tree(mode: str, K1: float = 0.0) -> Formation:
    return Formation(
        robots=(Robot("a", disturbance=K1),
                Robot("b", parent="a", offset=(-1.0, 0.0), kp=3.0, kd=3.0, disturbance=0.05),
                Robot("c", parent="b", offset=(-1.0, 0.0), kp=1.0, kd=1.0, disturbance=0.04),
                Robot("d", parent="a", offset=(0.0, 1.0), kp=9.0, kd=1.5, disturbance=0.1)),
        mode=mode, leader_accel_max=0.5)


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_short_period_converges_to_the_continuous_certificate(mode):
    # The sampled radius tends to the continuous one as O(T) (one held period delays
    # the feedback by T/2 on average); measured slope <= 2.6 /s for the lightly damped d.
    f = _tree(mode)
    cont = np.asarray(certify(f).radius)[1:]
    err = [np.abs(np.asarray(certify_sampled(f, T).radius)[1:] / cont - 1) for T in
           (0.002, 0.001)]
    assert np.all(err[1] <= 3.0 * 0.001)
    assert err[1].max() < err[0].max()


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
def test_tracked_sampled_matches_the_tracked_composition(mode):
    # Two independent derivations: the reference tree + plan channel (continuous) and
    # one sampled-data model with the leader's tracking edge, at a very short period.
    f = _tree(mode, K1=0.05)
    tb = tracking_bounds(4.0, 4.0, 0.05)
    cont = np.asarray(certify_tracked(f, "exact", tb).radius)
    fine = np.asarray(certify_sampled(f, 0.001, (4.0, 4.0)).radius)
    np.testing.assert_allclose(fine, cont, rtol=3.0 * 0.001)  # O(T), as above
    assert fine[0] == pytest.approx(tb.radius, rel=2e-3)


def _witness_run(f: Formation, T: float, dt: float, robot: int, periods: int):
    """Simulate the sampled loop under the bang-bang worst case for ``robot`` at the
    certificate's worst phase; return (deviations over time, bounds)."""
    model = sampled_model(f, T)
    b = sampled_bounds(model)
    theta = float(b["theta_worst"][robot])
    t_end = periods * T + theta
    c = model.C[robot]
    R = c + theta * (c @ model.M1) + theta**2 * (c @ model.M2)
    # kernel of w_j at "lag" from t_end: this period (lag < θ) or m periods back
    pw = [np.linalg.matrix_power(model.Ad, m) for m in range(periods)]

    def kernel(t: float) -> np.ndarray:
        lag = t_end - t
        if lag < theta:
            return (c @ model.A0 @ model.E) * lag
        k = int((t - 0.0) // T)
        sigma = t - k * T
        m = periods - 1 - k
        return R @ pw[m] @ (model.G0 + sigma * model.G1)

    law = FormationLaw(f)
    loop = ControlLoop(law, dt, np.zeros(2), None, int(round(T / dt)))
    n = f.n
    D = f.offsets_from_leader()
    z = np.concatenate([D.ravel(), np.zeros(2 * n)])
    K = np.array([r.disturbance for r in f.robots])
    ld = f.leader_index
    dev = []
    steps = int(round(t_end / dt))
    for k in range(steps):
        w = np.zeros((n, 2))
        ker = kernel((k + 0.5) * dt)
        w[:, 0] = K * np.sign(ker[:n])
        if f.mode == "follow":  # the plan's channel: the untracked leader's u_1 = a + w_1
            w[ld, 0] += f.leader_accel_max * np.sign(ker[n])
        z = loop.step_linear(z, k, np.zeros(2), w)
        P = z[: 2 * n].reshape(n, 2)
        dev.append(np.linalg.norm(P - P[0] - D, axis=1))
    return np.array(dev), b


def test_worst_case_disturbance_stays_in_the_sampled_region_at_50_ms():
    # Robot d (kp = 9, kd = 1.5: lightly damped) with its PD held for 0.05 s: the
    # bang-bang input built from the sampled-data kernel drives it to the certified
    # radius, which lies above the continuous-time certificate: the margin is needed.
    f = _tree("broadcast")
    T = 0.05
    cert = certify_sampled(f, T)
    dev, b = _witness_run(f, T, dt=0.001, robot=3, periods=160)
    assert np.all(dev <= np.asarray(cert.radius)[None] + 1e-9)
    assert dev[-1, 3] >= 0.99 * cert.lower_bound[3]
    assert cert.radius[3] <= cert.lower_bound[3] * (1 + 1e-3) + 1e-15
    continuous = certify(f).radius[3]
    assert dev[:, 3].max() > continuous * 1.01  # the continuous certificate would fail


def test_unstable_sampling_is_refused():
    f = _tree("broadcast")
    with pytest.raises(CertificationError, match="unstable"):
        certify_sampled(f, 0.8)


@pytest.mark.parametrize("mode", ["broadcast", "follow"])
@pytest.mark.parametrize("K1", [0.0, 0.05])
def test_sampled_run_stays_in_its_certified_regions(mode, K1):
    from test_tracking import _check_against_reference, _scenario

    sc = _scenario(mode, "worst", K1=K1, controller={"period_s": 0.05})
    res = simulate(sc)
    s = res.summary()
    assert s["reached_goal"] and s["collisions"] == 0
    assert s["ur_violations"] == 0 and s["tube_violations"] == 0
    assert s["actuator_violations"] == 0
    assert res.certificate.data["sampled"]["period_s"] == 0.05
    if K1 > 0:
        _check_against_reference(res)


def test_controller_period_is_validated():
    from test_tracking import _scenario

    for bad, match in ((0.015, "whole multiple of dt_s"), (0.03, "divisor"),
                       (-1.0, "> 0")):
        with pytest.raises(ScenarioError, match=match):
            _scenario("broadcast", "worst", K1=0.0, controller={"period_s": bad})
    with pytest.raises(ScenarioError, match="unknown key 'hz'"):
        _scenario("broadcast", "worst", K1=0.0, controller={"hz": 2})
    sc = _scenario("broadcast", "worst", K1=0.0, controller={"period_s": 0.05},
                   certify={"method": "lemma"})
    with pytest.raises(InfeasibleError, match="exact method only"):
        simulate(sc)


def test_worst_case_in_follow_mode_reaches_the_sampled_bound():
    # A follow-mode chain (the plan's acceleration drives it too), end robot, 0.05 s.
    from verification.cases import chain

    f = chain(4, kp=4.0, kd=4.0, disturbance=0.05)
    cert = certify_sampled(f, 0.05)
    dev, _ = _witness_run(f, 0.05, dt=0.001, robot=3, periods=200)
    assert np.all(dev <= np.asarray(cert.radius)[None] + 1e-9)
    assert dev[-1, 3] >= 0.99 * cert.lower_bound[3]


def test_sampled_unicycles_with_force_limits_are_refused():
    # The force/torque check needs speed bounds, certified for continuous feedback only.
    from test_tracking import _scenario

    robot = {"model": "unicycle", "offset_m": 0.02, "force_max": 50.0}
    sc = _scenario("broadcast", "worst", K1=0.0, controller={"period_s": 0.05}, robot=robot)
    with pytest.raises(InfeasibleError, match="certified for continuous feedback only"):
        simulate(sc)


def test_resolved_scenario_keeps_the_controller_period_and_leader_gains():
    from test_tracking import _scenario

    from formopt.scenario_io import scenario_from_toml, scenario_to_toml

    sc = _scenario("broadcast", "worst", K1=0.05, controller={"period_s": 0.05})
    sc = dataclasses.replace(sc, formation=dataclasses.replace(sc.formation, robots=(
        dataclasses.replace(sc.formation.robots[0], kp=6.0, kd=4.0),
        *sc.formation.robots[1:])))
    back = scenario_from_toml(scenario_to_toml(sc), grid=sc.grid)
    assert back.controller_period_s == 0.05
    assert (back.formation.leader.kp, back.formation.leader.kd) == (6.0, 4.0)
