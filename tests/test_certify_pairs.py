"""Robot-to-robot separation: pair bounds, their witnesses and the V of issue 10."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from formopt.certify import METHODS, certify
from formopt.certify.pairs import PAIR_L1_MAX_ROBOTS
from formopt.formation import load_formation
from verification.cases import chain, random_tree
from verification.certify_recheck import recheck_pairs
from verification.falsify import ClosedLoop, pair_witness_inputs, random_inputs

V5 = "tests/data/v5_follow.toml"
RTOL = 1e-3


def pair(cert, a, b):
    return next(p for p in cert.pairs if (p.a, p.b) == (a, b))


def test_the_v_of_issue_10():
    f = load_formation(V5)
    ex = certify(f, "exact")
    r = dict(zip(ex.names, ex.radius, strict=True))
    assert r["L1"] == pytest.approx(0.30, abs=0.005) and r["L2"] == pytest.approx(0.68, abs=0.005)
    for method in ("paper", "lemma", "ellipsoid"):
        c = certify(f, method)
        p = pair(c, "L1", "L2")
        rr = dict(zip(c.names, c.radius, strict=True))
        assert p.radius == rr["L1"] + rr["L2"]  # what these methods can prove
        assert p.min_distance_m == pytest.approx(1.0 - p.radius - 0.36, abs=1e-12)
        assert p.min_distance_m < 0  # contact cannot be excluded
    # sum of the exact radii: 0.98 + 0.36 > 1 m; the pair's own L1 norm is far smaller
    p = pair(ex, "L1", "L2")
    assert r["L1"] + r["L2"] + 0.36 > 1.0
    assert p.radius < 0.6 * (r["L1"] + r["L2"])
    assert p.min_distance_m > 0.2
    # siblings with equal gains: the leader's channel cancels in their difference
    assert pair(ex, "L1", "R1").radius < 0.25 * 2 * r["L1"]
    assert all(q.min_distance_m > 0 for q in ex.pairs)


@pytest.mark.parametrize("seed", [2, 6])
def test_pair_witness_reaches_the_pair_radius_in_independent_simulation(seed):
    f = random_tree(5, seed, mode="follow")
    cert = certify(f)
    loop = ClosedLoop(f)
    rng = np.random.default_rng(0)
    idx = {x: i for i, x in enumerate(f.names)}
    witnesses = cert.data["pair_witness"]["pairs"]
    assert witnesses
    for w in witnesses:
        p = pair(cert, w["a"], w["b"])
        times, inputs = pair_witness_inputs(f, cert, w["a"], w["b"], rng)
        y = loop.final_deviation(times, inputs)
        dev = float(np.linalg.norm(y[idx[w["a"]]] - y[idx[w["b"]]]))
        assert dev == pytest.approx(p.lower_bound, rel=1e-9)
        assert p.lower_bound <= p.radius <= p.lower_bound * (1 + RTOL) + 1e-15


def test_pair_bounds_agree_with_independent_quadrature_and_sampling():
    f = random_tree(5, 4, mode="broadcast")
    cert = certify(f)
    rows = recheck_pairs(f, cert, extra_s=5.0)
    assert [r for r in rows if r["kind"] == "l1"] and all(r["ok"] for r in rows)
    # random bounded disturbances never push a pair past its radius
    loop = ClosedLoop(f)
    rng = np.random.default_rng(1)
    times, inputs = random_inputs(f, rng, duration=30.0, kind="bang-bang", switch_s=1.5)
    z = np.zeros((2 * f.n, 2))
    worst = np.zeros(len(cert.pairs))
    ia, ib = np.triu_indices(f.n, 1)
    for k in range(len(times) - 1):
        E, G = loop._maps(times[k + 1] - times[k])
        z = E @ z + G @ inputs[k]
        y = z[: f.n]
        worst = np.maximum(worst, np.linalg.norm(y[ia] - y[ib], axis=1))
    assert np.all(worst <= np.array([p.radius for p in cert.pairs]) * (1 + 1e-9))


def test_pair_radius_is_never_above_the_sum_of_radii_and_exact_is_tightest():
    f = random_tree(6, 9, mode="follow")
    certs = {m: certify(f, m) for m in METHODS}
    ex = certs["exact"]
    for c in certs.values():
        c.check()
        assert len(c.pairs) == f.n * (f.n - 1) // 2
        for q, p in enumerate(c.pairs):
            a, b = c.names.index(p.a), c.names.index(p.b)
            assert p.radius <= c.radius[a] + c.radius[b]
            # no sound method certifies less than the exact pair witness
            assert p.radius >= ex.pairs[q].lower_bound * (1 - 1e-12)


def test_large_formations_keep_the_sum_of_radii():
    f = chain(PAIR_L1_MAX_ROBOTS + 1, mode="follow")
    cert = certify(f)
    assert "pair_l1_bounds" not in cert.data
    cert.check()
    p = pair(cert, "r1", "r2")
    assert p.radius == cert.radius[1] + cert.radius[2] and p.lower_bound is None


def test_single_robot_has_no_pairs_and_identical_robots_cancel():
    assert certify(chain(1)).pairs == ()
    f = load_formation("examples/paper_triangle.toml")
    f = replace(f, mode="follow")
    cert = certify(f)
    p = pair(cert, "left", "right")
    # equal gains: the leader's channel (a_max + K_1, the largest) cancels exactly
    entry = cert.data["pair_l1_bounds"][0]
    assert (entry["a"], entry["b"]) == ("left", "right")
    assert set(entry["channels"]) == {"left", "right"}
    assert p.radius < 0.5 * (cert.radius[1] + cert.radius[2])
    own = math.hypot(*f.offsets_from_leader()[1] - f.offsets_from_leader()[2])
    assert p.nominal_distance_m == pytest.approx(own)


def test_require_separation_names_the_pair():
    from formopt.certify import require_separation
    from formopt.exceptions import InfeasibleError

    f = load_formation(V5)
    require_separation(certify(f, "exact"))  # exact proves the V separated
    with pytest.raises(InfeasibleError, match=r"'L1' and 'L2' may touch \(1 more pair too\)"):
        require_separation(certify(f, "ellipsoid"))


def test_robot_contacts_counts_overlaps_against_brute_force():
    from formopt.monitors import robot_contacts, robot_gaps

    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 2, (50, 4, 2))
    body = np.array([0.1, 0.2, 0.15, 0.3])
    gaps = robot_gaps(pos, body)
    count, smallest = 0, math.inf
    for k in range(50):
        for q, (a, b) in enumerate(zip(*np.triu_indices(4, 1), strict=True)):
            g = math.dist(pos[k, a], pos[k, b]) - body[a] - body[b]
            assert gaps[k, q] == pytest.approx(g, abs=1e-12)
            count += g < 0
            smallest = min(smallest, g)
    assert robot_contacts(pos, body, chunk_steps=7) == (count, pytest.approx(smallest))
    assert count > 0
    assert robot_contacts(pos[:, :1], body[:1]) == (0, None)
