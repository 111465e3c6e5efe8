"""The verification scripts' core functions on small cases (the full runs are scripts)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formopt.certify import certify
from formopt.formation import load_formation
from verification.cases import chain, random_tree
from verification.certify_recheck import (
    pair_system,
    recheck,
    recheck_ellipsoid,
    recheck_exact,
)
from verification.example_2_10 import comparison_rows, markdown_table, reproduce
from verification.falsify import falsify


def test_example_2_10_reproduced():
    checks = reproduce()
    assert all(ok for _, ok, _ in checks), [c for c in checks if not c[1]]


def test_comparison_table_has_all_cases_and_order():
    rows = comparison_rows(("paper_triangle.toml",))
    assert [r["mode"] for r in rows] == ["follow", "broadcast"]
    for r in rows:
        assert r["witness"] <= r["exact"] <= r["ellipsoid"]
        assert r["exact"] <= r["lemma"] and r["exact"] <= r["paper"]
    assert "| paper_triangle | broadcast | 0.375 |" in markdown_table(rows)


def test_exact_l1_norms_agree_with_independent_quadrature():
    f = random_tree(4, 7, mode="follow")
    results = recheck_exact(f, certify(f, "exact"), extra_s=5.0)
    assert results and all(r["ok"] for r in results)


@pytest.mark.parametrize("method", ["paper", "lemma", "ellipsoid", "exact"])
def test_independent_recheck_passes_every_method_and_catches_a_consistent_forgery(method):
    f = random_tree(4, 5, mode="follow")
    cert = certify(f, method)
    results = recheck(f, cert)
    assert results and all(r["ok"] for r in results)
    # a forgery that check() cannot see (radius and its evidence shrunk together)
    if method in ("paper", "lemma"):
        forged = replace(cert, radius=tuple(0.9 * r for r in cert.radius))
    elif method == "ellipsoid":
        entries = [dict(e, bound_per_unit=0.5 * e["bound_per_unit"])
                   for e in cert.data["ellipsoids"]]
        forged = replace(cert, data={**cert.data, "ellipsoids": entries})
    else:
        l1 = {r: {c: [0.5 * lo, 0.5 * up] for c, (lo, up) in per.items()}
              for r, per in cert.data["l1_bounds"].items()}
        forged = replace(cert, data={**cert.data, "l1_bounds": l1})
    assert not all(r["ok"] for r in recheck(f, forged))


def test_ellipsoid_exact_recheck_on_a_chain():
    f = chain(3, kp=2.0, kd=2.0, disturbance=0.1)
    results = recheck_ellipsoid(certify(f, "ellipsoid"))
    assert len(results) == 2 * (2 + 3)  # y and v, for 2 + 3 (robot, channel) pairs
    assert all(r["ok"] for r in results)


def test_pair_system_matches_the_model_output():
    # independent construction vs the library model: same impulse response L1 bounds
    f = chain(3, kp=1.5, kd=1.0, disturbance=0.2, mode="broadcast")
    A, b, c = pair_system(f, 2, 0, "y")
    assert A.shape == (4, 4) and b[1] == -1.0 and list(c) == [1, 0, 1, 0]


@pytest.mark.parametrize("mode", ["follow", "broadcast"])
def test_falsification_finds_no_excess_on_small_random_trees(mode):
    rng = np.random.default_rng(3)
    for seed in (1, 2):
        f = replace(random_tree(4, seed), mode=mode)
        res = falsify(f, rng, runs=1, duration=20.0)
        assert res["witness_error"] < 1e-8
        for m in ("paper", "lemma", "ellipsoid", "exact"):
            assert res[m]["max_dev_ratio"] <= 1.0
            assert res[m]["max_accel_ratio"] <= 1.0
            assert res[m]["max_pair_ratio"] <= 1.0
        # the witnesses drive exact to its bounds: the falsifier is not toothless
        assert res["exact"]["max_dev_ratio"] > 0.99
        assert res["exact"]["max_pair_ratio"] > 0.99


def test_falsifier_detects_an_unsound_radius():
    f = load_formation("examples/paper_triangle.toml")
    cert = certify(f, "exact")
    from verification.falsify import ClosedLoop, witness_inputs

    times, inputs = witness_inputs(f, cert, "left", np.random.default_rng(0))
    y, _ = ClosedLoop(f).run(times, inputs)
    # a radius 1 % below the certified one is violated by the witness
    assert y[:, 1].max() > 0.99 * cert.radius[1]
