"""paper, lemma and ellipsoid: the paper's numbers, closed forms, soundness, re-checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formopt.certify import Certificate, certify
from formopt.certify.ellipsoid import invariant_ellipsoid, matrix_inequality
from formopt.certify.paper import Q0, edge_gain, round_up
from formopt.exceptions import CertificationError
from formopt.formation import load_formation
from verification.cases import chain, random_tree, single_edge
from verification.certify_recheck import positive_definite, recheck_ellipsoid

TRIANGLE = "examples/paper_triangle.toml"


def test_paper_lyapunov_function_is_example_2_10_for_unit_gains():
    g = edge_gain(1.0, 1.0)
    # V = ½(r+ṙ)² + r² + ṙ² = xᵀ [[3/2, 1/2], [1/2, 3/2]] x
    np.testing.assert_allclose(g.P, [[1.5, 0.5], [0.5, 1.5]], atol=1e-14)
    assert (g.lam_min, g.lam_max) == pytest.approx((1.0, 2.0), abs=1e-14)
    assert g.pb_norm == pytest.approx(math.sqrt(10), abs=1e-14)
    assert g.gain == pytest.approx(math.sqrt(80), abs=1e-12)
    assert round_up(g.gain) == 9.0


def test_paper_gives_9_u_and_three_eighths_on_the_triangle():
    f = single_edge(1.0, 1.0, disturbance=1.0)
    assert certify(f, "paper").radius[1] == 9.0
    cert = certify(load_formation(TRIANGLE), "paper")
    assert cert.radius[1:] == pytest.approx((0.375, 0.375), abs=1e-15)
    assert cert.lower_bound == (None, None, None)


@pytest.mark.parametrize("x,expected", [(8.944, 9.0), (9.0, 9.0), (0.1234, 0.13),
                                         (123.4, 130.0), (1.0, 1.0)])
def test_round_up_two_significant_figures(x, expected):
    assert round_up(x) == pytest.approx(expected)
    assert round_up(x) >= x


@pytest.mark.parametrize("kp,kd", [(1.0, 1.0), (4.0, 4.0), (0.3, 2.0), (9.0, 0.5)])
def test_paper_family_decreases_with_q0_and_bounds_invariant_level(kp, kd):
    g = edge_gain(kp, kd)
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    np.testing.assert_allclose(A.T @ g.P + g.P @ A, -Q0, atol=1e-10)
    # V̇ <= -½‖x‖² needs Q0 ⪰ ½ I
    assert np.linalg.eigvalsh(Q0)[0] >= 0.5
    # sampled check of the invariance argument: on the level set boundary with the
    # worst input, V̇ <= 0
    rng = np.random.default_rng(0)
    level = g.level
    for _ in range(200):
        x = rng.normal(size=2)
        x *= math.sqrt(level / (x @ g.P @ x))
        u = -np.sign(2 * (g.P @ x)[1])  # |u| = 1, the worst sign
        vdot = x @ (A.T @ g.P + g.P @ A) @ x + 2 * (g.P @ x)[1] * u
        assert vdot <= 1e-9


def test_lemma_is_sqrt_n_m_and_first_level_is_unrounded_paper():
    cert = certify(load_formation(TRIANGLE), "lemma")
    assert cert.radius[1] == pytest.approx(math.sqrt(80) / 24, rel=1e-12)
    f = chain(3, kp=1.0, kd=1.0, disturbance=0.1, mode="broadcast")
    lem = certify(f, "lemma")
    e = lem.data["edges"]
    m3 = math.hypot(e["r1"]["iss_bound"], e["r2"]["iss_bound"])
    assert lem.radius[2] == pytest.approx(math.sqrt(2) * m3, rel=1e-12)


def test_ellipsoid_single_edge_inequality_and_bound():
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    b = np.array([0.0, 1.0])
    c = np.array([1.0, 0.0])
    bound, P, alpha = invariant_ellipsoid(A, b, c)
    assert np.linalg.eigvalsh(matrix_inequality(A, b, P, alpha)).max() < 0
    # sound: at least the true worst case coth(...) ≈ 1.3906; not absurdly loose
    assert 1.3906 <= bound <= 1.3 * 1.3906
    # sampled invariance: on the boundary, V̇ <= 0 for the worst input
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.normal(size=2)
        x /= math.sqrt(x @ P @ x)
        vdot = x @ (A.T @ P + P @ A) @ x + 2 * abs((P @ b) @ x)
        assert vdot <= 1e-9


def test_ellipsoid_exact_rational_recheck_passes_and_catches_tampering():
    cert = certify(load_formation(TRIANGLE), "ellipsoid")
    assert all(r["ok"] for r in recheck_ellipsoid(cert))
    bad = dict(cert.data)
    entry = dict(bad["ellipsoids"][0])
    entry["alpha"] = entry["alpha"] * 1e-3  # too small a multiplier breaks M ⪯ 0
    bad["ellipsoids"] = [entry] + list(bad["ellipsoids"][1:])
    tampered = Certificate(**{**cert.__dict__, "data": bad})
    assert not recheck_ellipsoid(tampered)[0]["ok"]
    with pytest.raises(CertificationError):
        tampered.check()


def test_positive_definite_exact():
    from fractions import Fraction as F

    assert positive_definite([[F(2), F(1)], [F(1), F(2)]])
    assert not positive_definite([[F(1), F(2)], [F(2), F(1)]])


@pytest.mark.parametrize("seed", range(3))
def test_all_methods_check_and_order_on_random_trees(seed):
    f = random_tree(5, 100 + seed)
    certs = {m: certify(f, m) for m in ("paper", "lemma", "ellipsoid", "exact")}
    for c in certs.values():
        c.check()
        assert c.radius[f.leader_index] == 0.0
        d = c.to_dict()
        assert [r["name"] for r in d["robots"]] == list(f.names)
    for i in range(f.n):
        assert certs["ellipsoid"].radius[i] >= certs["exact"].radius[i] * (1 - 1e-3)


def test_unknown_method_raises_one_line():
    with pytest.raises(CertificationError) as info:
        certify(single_edge(1, 1), "magic")
    assert "\n" not in str(info.value) and "magic" in str(info.value)


def test_ellipsoid_unstable_raises():
    A = np.array([[0.0, 1.0], [1.0, -1.0]])
    with pytest.raises(CertificationError):
        invariant_ellipsoid(A, np.array([0.0, 1.0]), np.array([1.0, 0.0]))


def test_certify_package_has_no_import_cycle():
    # every import statement, also those inside functions, between formopt.certify modules
    import ast
    from pathlib import Path

    import formopt.certify as pkg

    root = Path(pkg.__file__).parent
    graph: dict[str, set[str]] = {}
    for path in root.glob("*.py"):
        name = "formopt.certify" if path.stem == "__init__" else f"formopt.certify.{path.stem}"
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = {d for d in deps if d.startswith("formopt.certify")} - {name}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in graph.get(node, ()):
            assert state.get(dep) != 1, f"import cycle: {' -> '.join(stack + [node, dep])}"
            if dep not in state:
                visit(dep, stack + [node])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [])
    # the package lists every method once; the methods do not import the package
    assert set(pkg.METHODS) == {"paper", "lemma", "ellipsoid", "exact"}
    assert not any("formopt.certify" in deps for n, deps in graph.items()
                   if n != "formopt.certify")
