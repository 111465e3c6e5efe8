"""Method-specific re-checks behind :meth:`Certificate.check` (floating point).

The independent, exact-arithmetic re-checks live in ``verification/certify_recheck.py``.
"""

from __future__ import annotations

import numpy as np

from formopt.exceptions import CertificationError

__all__ = ["check_data"]


def _fail(cert, what: str) -> None:
    raise CertificationError(f"certificate ({cert.method}): {what}")


def check_data(cert) -> None:
    """Dispatch to the re-check of ``cert.method``; raise CertificationError on failure."""
    leader_rows = [i for i, r in enumerate(cert.radius) if r == 0.0]
    if not leader_rows:
        _fail(cert, "no robot has radius 0 (the leader's)")
    fn = globals().get(f"_check_{cert.method}")
    if fn is not None:
        fn(cert)


def _check_exact(cert) -> None:
    data = cert.data
    if "l1_bounds" not in data:
        return
    K = data["channel_bounds"]
    rtol = data["rtol"]
    for name, per in data["l1_bounds"].items():
        i = cert.names.index(name)
        lo = sum(K[j] * v[0] for j, v in per.items())
        up = sum(K[j] * v[1] for j, v in per.items())
        if any(v[0] > v[1] for v in per.values()):
            _fail(cert, f"robot {name!r}: an L1 lower bound exceeds its upper bound")
        if not np.isclose(up, cert.radius[i], rtol=1e-12, atol=0):
            _fail(cert, f"robot {name!r}: radius {cert.radius[i]} != sum K_j U_ij = {up}")
        if not np.isclose(lo, cert.lower_bound[i], rtol=1e-12, atol=0):
            _fail(cert, f"robot {name!r}: lower bound != sum K_j L_ij")
        if up - lo > rtol * lo + 1e-300:
            _fail(cert, f"robot {name!r}: gap {up - lo:.3g} exceeds rtol {rtol}")


def _check_ellipsoid(cert) -> None:
    from formopt.certify.ellipsoid import matrix_inequality

    totals: dict[str, float] = {}
    for e in cert.data.get("ellipsoids", []):
        A, b, c, P = (np.asarray(e[k], dtype=float) for k in ("A", "b", "c", "P"))
        alpha = float(e["alpha"])
        where = f"robot {e['robot']!r} output {e['output']} channel {e['channel']!r}"
        if alpha <= 0 or np.linalg.eigvalsh(P)[0] <= 0:
            _fail(cert, f"{where}: P is not positive definite or alpha <= 0")
        if np.linalg.eigvalsh(matrix_inequality(A, b, P, alpha))[-1] >= 0:
            _fail(cert, f"{where}: M(P, alpha) is not negative definite")
        if e["bound_per_unit"] ** 2 < float(c @ np.linalg.solve(P, c)) * (1 - 1e-12):
            _fail(cert, f"{where}: bound below sqrt(c^T P^-1 c)")
        if e["output"] == "y":
            totals[e["robot"]] = totals.get(e["robot"], 0.0) + e["channel_bound"] * e[
                "bound_per_unit"]
    for name, total in totals.items():
        i = cert.names.index(name)
        if not np.isclose(total, cert.radius[i], rtol=1e-12, atol=0):
            _fail(cert, f"robot {name!r}: radius {cert.radius[i]} != sum of ellipsoid bounds")


def _check_paper_like(cert, per_edge_key: str) -> None:
    from formopt.certify.paper import edge_gain

    for name, e in cert.data.get("edges", {}).items():
        g = edge_gain(e["kp"], e["kd"])
        P = np.asarray(e["P"], dtype=float)
        A = np.array([[0.0, 1.0], [-e["kp"], -e["kd"]]])
        from formopt.certify.paper import Q0

        if not np.allclose(A.T @ P + P @ A, -Q0, atol=1e-9):
            _fail(cert, f"edge {name!r}: P does not solve A^T P + P A = -Q0")
        if not np.isclose(g.gain, e["gain_unrounded"], rtol=1e-9):
            _fail(cert, f"edge {name!r}: gain {e['gain_unrounded']} != recomputed {g.gain}")
        if e["gain_paper"] < e["gain_unrounded"]:
            _fail(cert, f"edge {name!r}: rounded gain below the unrounded one")
        if per_edge_key in e and e[per_edge_key] < 0:
            _fail(cert, f"edge {name!r}: negative {per_edge_key}")


def _check_paper(cert) -> None:
    _check_paper_like(cert, "edge_radius")


def _check_lemma(cert) -> None:
    _check_paper_like(cert, "iss_bound")
