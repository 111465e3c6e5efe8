"""The exact method against closed forms, quadrature and the other methods."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from formopt.certify import certify, error_dynamics, error_model
from formopt.certify.exact import cascade_lyapunov
from formopt.formation import load_formation
from verification.cases import chain, random_tree, single_edge

RTOL = 1e-3  # the method's promised accuracy: radius within 0.1 % of the true value


def coth_l1(kp: float, kd: float) -> float:
    """Closed form ‖g‖₁ of 1/(s² + kd s + kp), underdamped: coth(πζ/(2√(1-ζ²)))/kp."""
    zeta = kd / (2 * math.sqrt(kp))
    return 1.0 / math.tanh(math.pi * zeta / (2 * math.sqrt(1 - zeta**2))) / kp


def assert_brackets(cert, i: int, true: float) -> None:
    """The proven radius is above the true value, the witness below, both within 0.1 %."""
    assert cert.lower_bound[i] <= true * (1 + 1e-9)
    assert cert.radius[i] >= true * (1 - 1e-9)
    assert cert.radius[i] <= true * (1 + RTOL)


def test_critically_damped_l1_is_dc_gain():
    # kp = kd = 4: double pole at -2, g(t) = t e^{-2t} >= 0, so ‖g‖₁ = DC gain = 1/kp
    cert = certify(single_edge(4.0, 4.0, disturbance=1.0))
    assert_brackets(cert, 1, 0.25)


@pytest.mark.parametrize("kp,kd", [(1.0, 1.0), (4.0, 1.0), (2.0, 0.5), (0.5, 1.2)])
def test_underdamped_matches_coth_closed_form(kp, kd):
    cert = certify(single_edge(kp, kd, disturbance=0.3))
    assert_brackets(cert, 1, 0.3 * coth_l1(kp, kd))


def test_overdamped_l1_is_dc_gain():
    cert = certify(single_edge(1.0, 5.0, disturbance=2.0))
    assert_brackets(cert, 1, 2.0)


def test_paper_triangle_is_about_0_0579():
    cert = certify(load_formation("examples/paper_triangle.toml"))
    true = coth_l1(1.0, 1.0) / 24
    for i in (1, 2):
        assert_brackets(cert, i, true)
    assert cert.radius[0] == 0.0
    assert abs(cert.radius[1] - 0.0579) < 5e-5


def test_follow_mode_adds_leader_acceleration_as_disturbance():
    # depth 1, critically damped: channels leader (a_max + K_1) and own K_2 add up
    f = single_edge(4.0, 4.0, disturbance=0.05, mode="follow", leader_disturbance=0.02,
                    accel_max=0.3)
    cert = certify(f)
    assert_brackets(cert, 1, (0.05 + 0.3 + 0.02) / 4)
    b = replace(f, mode="broadcast")
    assert_brackets(certify(b), 1, (0.05 + 0.02) / 4)


def test_chain_depth_two_matches_quadrature_of_transfer_function():
    # chain of 3, broadcast; independent reference: python-control impulse response
    import control

    f = chain(3, kp=2.0, kd=1.5, disturbance=0.1, mode="broadcast")
    sys = error_dynamics(f)
    t = np.linspace(0, 80, 160001)
    total = 0.0
    for j in range(3):
        resp = control.impulse_response(sys[2, j], T=t)
        y = np.squeeze(resp.outputs)
        total += f.robots[j].disturbance * np.trapezoid(np.abs(y), t)
    cert = certify(f)
    # the trapezoid on a 0.5 ms grid is accurate to ~1e-6 relative for these smooth signals
    assert cert.lower_bound[2] <= total * (1 + 1e-5)
    assert cert.radius[2] >= total * (1 - 1e-5)
    assert cert.radius[2] <= total * (1 + RTOL)


@pytest.mark.parametrize("seed", range(4))
def test_random_trees_brackets_and_method_order(seed):
    f = random_tree(5, seed)
    certs = {m: certify(f, m) for m in ("exact", "ellipsoid", "lemma", "paper")}
    ex = certs["exact"]
    ex.check()
    for i in range(f.n):
        assert ex.lower_bound[i] <= ex.radius[i] <= ex.lower_bound[i] * (1 + RTOL) + 1e-15
        # exact is the true worst case, so no sound method can be below its witness
        for m in ("ellipsoid", "lemma", "paper"):
            assert certs[m].radius[i] >= ex.lower_bound[i]
            assert certs[m].accel_bound[i] >= ex.accel_bound[i] * (1 - RTOL)


def test_witness_segments_reach_lower_bound_in_closed_loop():
    from verification.falsify import ClosedLoop, witness_inputs

    f = random_tree(4, 11, mode="follow")
    cert = certify(f)
    loop = ClosedLoop(f)
    rng = np.random.default_rng(0)
    for i in range(f.n):
        if i == f.leader_index:
            continue
        times, inputs = witness_inputs(f, cert, f.names[i], rng)
        assert np.abs(inputs[:, 1:]).max() <= max(r.disturbance for r in f.robots) + 1e-12
        final = np.linalg.norm(loop.final_deviation(times, inputs)[i])
        assert final == pytest.approx(cert.lower_bound[i], rel=1e-9)


def test_cascade_lyapunov_decreases_along_free_trajectories():
    f = random_tree(6, 5)
    model = error_model(f)
    P, log_c, mu = cascade_lyapunov(f, model.followers)
    m = len(model.followers)
    big = np.zeros((2 * m, 2 * m))
    for q in range(m):
        big[2 * q:2 * q + 2, 2 * q:2 * q + 2] = np.exp(log_c[q]) * P[q]
    # V̇ + 2 μ V <= 0 as a matrix inequality: Aᵀ P + P A + 2 μ P ⪯ 0
    lhs = model.A.T @ big + big @ model.A + 2 * mu * big
    assert np.linalg.eigvalsh(0.5 * (lhs + lhs.T)).max() <= 1e-12 * np.abs(big).max()


def test_lone_leader():
    f = replace(single_edge(1, 1), robots=(single_edge(1, 1).robots[0],))
    cert = certify(f)
    assert cert.radius == (0.0,)
    assert cert.accel_bound == (f.leader_accel_max,)


def test_leader_accel_bound_and_accel_definition():
    f = load_formation("examples/tree7.toml")
    for m in ("exact", "ellipsoid", "lemma", "paper"):
        cert = certify(f, m)
        assert cert.accel_bound[0] == pytest.approx(0.5 + 0.02)
        # broadcast: every follower's total acceleration includes the feed-forward a_1
        assert min(cert.accel_bound[1:]) > 0.5


def test_accel_bound_closed_form_critically_damped():
    # v = S w with S = s²/(s+2)²: the measure δ - (4s+4)/(s+2)², and the impulse response
    # of (4s+4)/(s+2)² is 4e^{-2t}(1-t), whose L1 norm is 1 + 2e^{-2}. Total commanded
    # acceleration adds the broadcast feed-forward a_max = 0.5.
    cert = certify(single_edge(4.0, 4.0, disturbance=1.0, accel_max=0.5))
    true = 1.0 + 1.0 + 2 * math.exp(-2) + 0.5
    assert true * (1 - 1e-9) <= cert.accel_bound[1] <= true * (1 + RTOL)


def _repeated_gains(f, seed: int):
    """``f`` with each follower's gains drawn from a pool of three (signatures repeat)."""
    rng = np.random.default_rng(seed)
    pool = [(2.0, 1.5), (4.0, 4.0), (1.0, 1.0)]
    robots = [f.robots[0]] + [replace(r, kp=pool[k][0], kd=pool[k][1])
                              for r, k in zip(f.robots[1:], rng.integers(0, 3, f.n - 1),
                                              strict=True)]
    return replace(f, robots=tuple(robots))


@pytest.mark.parametrize("case", ["chain", "tree-follow", "tree-broadcast"])
def test_shared_signatures_agree_with_per_pair_computation(case):
    from formopt.certify.exact import l1_norms

    if case == "chain":
        f = chain(12)
    else:
        f = _repeated_gains(random_tree(16, 4, mode=case.split("-")[1]), 2)
    shared = l1_norms(f, share=True)
    alone = l1_norms(f, share=False)
    assert shared["shared"] and not alone["shared"]
    assert shared["responses"] < alone["responses"]
    m = f.n - 1
    if case == "chain":
        # one response per (entry kind, depth below the entry): 2 (n - 1)
        assert shared["responses"] == 2 * m
    same = alone["upper"] > 0
    assert np.array_equal(same, shared["upper"] > 0)
    # identical quantities sampled on the same grid: equal up to rounding
    assert shared["horizon"] == alone["horizon"]
    np.testing.assert_allclose(shared["lower"][same], alone["lower"][same], rtol=1e-12)
    # both are proven upper bounds of the same L1 norms (their tails may differ)
    assert np.all(shared["lower"][same] <= alone["upper"][same] * (1 + 1e-12))
    assert np.all(alone["lower"][same] <= shared["upper"][same] * (1 + 1e-12))
    np.testing.assert_allclose(shared["upper"][same], alone["upper"][same], rtol=1e-4)
    a, b = certify(f), certify_exact_alone(f)
    # the default shares when it at least halves the tracked pairs with a small trie
    assert a.data["shared_responses"] == (2 * shared["responses"] <= alone["responses"]
                                          and shared["responses"] <= 3 * m)
    assert not b.data["shared_responses"]
    np.testing.assert_allclose(a.radius, b.radius, rtol=RTOL)
    np.testing.assert_allclose(a.lower_bound, b.lower_bound, rtol=1e-12)
    if case == "chain":
        # the same switching times, re-indexed: the very same bang-bang witness
        assert a.data["witness"] == b.data["witness"]


def certify_exact_alone(f):
    from formopt.certify.exact import certify_exact

    return certify_exact(f, share=False)


def test_distinct_gains_are_not_shared():
    cert = certify(random_tree(12, 3))
    assert not cert.data["shared_responses"]
    assert cert.data["responses"] == sum(len(v) for v in cert.data["l1_bounds"].values())


def test_shared_witness_reaches_lower_bound_in_closed_loop():
    from formopt.certify.exact import certify_exact
    from verification.falsify import ClosedLoop, witness_inputs

    f = _repeated_gains(random_tree(6, 8, mode="follow"), 0)
    cert = certify_exact(f, share=True)
    assert cert.data["shared_responses"]
    loop = ClosedLoop(f)
    rng = np.random.default_rng(0)
    for i in range(1, f.n):
        times, inputs = witness_inputs(f, cert, f.names[i], rng)
        final = np.linalg.norm(loop.final_deviation(times, inputs)[i])
        assert final == pytest.approx(cert.lower_bound[i], rel=1e-9)


@pytest.mark.parametrize("kp,kd", [(4.0, 1.0), (0.5, 1.2)])
def test_shared_closed_forms_on_equal_gain_chain(kp, kd):
    # every edge has the same gains: y of the first follower is still the single edge
    from formopt.certify.exact import certify_exact

    f = chain(4, kp=kp, kd=kd, disturbance=0.3, mode="broadcast")
    f = replace(f, robots=(replace(f.robots[0], disturbance=0.0),) + f.robots[1:])
    cert = certify_exact(f, share=True)
    assert cert.data["shared_responses"]
    assert_brackets(cert, 1, 0.3 * coth_l1(kp, kd))


def test_sharing_with_children_listed_before_parents():
    from formopt.certify.exact import certify_exact
    from formopt.formation import Formation, Robot

    def rob(name, parent, dy=0.0):
        return Robot(name, parent=parent, offset=(-1.0, dy), kp=2.0, kd=1.5, disturbance=0.1)

    f = Formation((rob("c", "b"), Robot("L", disturbance=0.0), rob("b", "L"),
                   rob("d", "b", 1.0)), mode="follow", leader_accel_max=0.3)
    a, b = certify_exact(f, share=True), certify_exact(f, share=False)
    # c and d see the same signatures: (b, c) = (b, d), ditto from the leader and themselves
    assert a.data["responses"] == 4 and b.data["responses"] == 8
    np.testing.assert_allclose(a.lower_bound, b.lower_bound, rtol=1e-12)
    assert all(x <= y * (1 + 1e-12) for x, y in zip(a.lower_bound, b.radius, strict=True))
    assert all(x <= y * (1 + 1e-12) for x, y in zip(b.lower_bound, a.radius, strict=True))
    # L is robot 1; c and d share every response (sums differ only in rounding order)
    assert a.radius[1] == 0.0 and a.radius[3] == pytest.approx(a.radius[0], rel=1e-14)
