"""The ``ellipsoid`` method: smallest invariant ellipsoids, one per robot and channel.

By linearity ``y_i = Σ_j y_i^(j)``, ``y_i^(j)`` driven by channel ``j`` alone (bound
``K_j``). For one channel, ``E = {x : xᵀPx ≤ 1}`` is invariant whenever, for some
S-procedure multiplier ``α > 0``,

    M(P, α) = [[AᵀP + PA + αP, P b], [bᵀP, -α / K²]] ⪯ 0,

because then ``V̇ ≤ -α(V - 1)`` for every ``‖w‖ ≤ K`` (summed over the two axes, the same
holds in 2-D with ``‖w‖₂``). For fixed ``α`` the smallest such ellipsoid solves the
Lyapunov equation ``(A + α/2)Q + Q(A + α/2)ᵀ + K² bbᵀ/α = 0``, ``P = Q⁻¹``, and gives
``‖y^(j)‖ ≤ √(cᵀQc)``; a line search over ``α ∈ (0, 2·abscissa)`` minimises it. The
certificate stores ``(P, α)`` computed with a small margin so that ``M ≺ 0`` strictly and
survives rounding: it is re-checkable as a matrix inequality in exact arithmetic
(``verification/certify_recheck.py``). Only the edges between channel ``j`` and robot
``i`` are excited, so each problem lives on that part of the path.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

from formopt.certify.certificate import Certificate, Derived, build_certificate, evidence, fail
from formopt.certify.dynamics import error_model
from formopt.exceptions import CertificationError, FormoptError
from formopt.formation import Formation

__all__ = ["certify_ellipsoid", "check_ellipsoid", "invariant_ellipsoid", "matrix_inequality"]

_MARGIN = 1e-6  # relative inflation of Q so that M(P, α) ≺ 0 strictly
_START = ("the formation starts inside every invariant ellipsoid, e.g. in perfect "
          "formation at rest (x = 0)")
_HOW = ("radius_i = sum_j K_j sqrt(c^T P_ij^-1 c) over channels j (superposition); "
        "each (P, alpha) satisfies M(P, alpha) < 0 for a unit input bound")


def _lyap_q(A: np.ndarray, b: np.ndarray, alpha: float, extra: float = 0.0) -> np.ndarray:
    a = A + 0.5 * alpha * np.eye(len(A))
    rhs = -(1.0 + extra) * np.outer(b, b) / alpha - extra * np.eye(len(A)) * (b @ b) / alpha
    Q = scipy.linalg.solve_continuous_lyapunov(a, rhs)
    return 0.5 * (Q + Q.T)


def matrix_inequality(A: np.ndarray, b: np.ndarray, P: np.ndarray, alpha: float) -> np.ndarray:
    """``M(P, α)`` for a unit input bound (see module doc)."""
    top = np.hstack([A.T @ P + P @ A + alpha * P, (P @ b)[:, None]])
    bottom = np.hstack([(P @ b)[None, :], [[-alpha]]])
    return np.vstack([top, bottom])


def invariant_ellipsoid(
    A: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[float, np.ndarray, float]:
    """Best ``(bound, P, α)`` for ``ẋ = Ax + bw``, ``|w| ≤ 1``, output ``cᵀx``.

    Raises
    ------
    CertificationError
        If ``A`` is not Hurwitz or the line search finds no invariant ellipsoid.
    """
    abscissa = -float(np.max(np.linalg.eigvals(A).real))
    if not abscissa > 0:
        raise CertificationError("ellipsoid: the error dynamics are not stable")
    hi = 2.0 * abscissa

    def cost(alpha: float) -> float:
        try:
            Q = _lyap_q(A, b, alpha)
        except (np.linalg.LinAlgError, ValueError):
            return math.inf
        v = float(c @ Q @ c)
        return v if math.isfinite(v) and v >= 0 else math.inf

    res = minimize_scalar(cost, bounds=(1e-6 * hi, (1 - 1e-6) * hi), method="bounded",
                          options={"xatol": 1e-7 * hi})
    alpha = float(res.x)
    Q = _lyap_q(A, b, alpha, extra=_MARGIN)
    if not np.isfinite(Q).all() or np.linalg.eigvalsh(Q)[0] <= 0:
        raise CertificationError("ellipsoid: the line search found no invariant ellipsoid")
    P = np.linalg.inv(Q)
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(matrix_inequality(A, b, P, alpha))[-1] >= 0:
        raise CertificationError("ellipsoid: the invariance inequality M(P, alpha) < 0 fails")
    bound = math.sqrt(float(c @ np.linalg.solve(P, c))) * (1 + 1e-12)
    return bound, P, alpha


def certify_ellipsoid(formation: Formation) -> Certificate:
    """Sum over channels of the smallest invariant-ellipsoid bounds, per robot."""
    model = error_model(formation)
    n, K = formation.n, model.bounds
    radius = np.zeros(n)
    v_bounds = np.zeros(n)
    lead = formation.leader_index
    entries = []
    for i in model.followers:
        path = formation.path_to_leader(i)
        channels = list(path) + [lead]
        v_bound = K[i]  # feed-through of w_i into v_i
        for j in channels:
            if K[j] == 0:
                continue
            edges, idx = _chain(formation, model, i, j)
            A = model.A[np.ix_(idx, idx)]
            b = model.B[idx, j]
            for kind, row in (("y", i), ("v", n + i)):
                c = model.C[row, idx]
                bound, P, alpha = invariant_ellipsoid(A, b, c)
                if kind == "y":
                    radius[i] += K[j] * bound
                else:
                    v_bound += K[j] * bound
                entries.append({
                    "robot": formation.names[i], "output": kind, "channel": formation.names[j],
                    "channel_bound": float(K[j]),
                    "edges": [formation.names[k] for k in reversed(edges)],
                    "A": A.tolist(), "b": b.tolist(), "c": c.tolist(),
                    "alpha": alpha, "P": P.tolist(), "bound_per_unit": bound,
                })
        v_bounds[i] = v_bound
    return build_certificate(formation, "ellipsoid", radius, v_bounds,
                             assumptions=(_START, _HOW), data={"ellipsoids": entries})


def check_ellipsoid(cert: Certificate, formation: Formation) -> Derived:
    """Re-derive an ``ellipsoid`` certificate's radii and acceleration bounds from its data.

    Every (follower, output, channel with ``K_j > 0``) needs exactly one entry whose
    ``(A, b, c)`` is the formation's chain model, with ``P ≻ 0``, ``M(P, α) ≺ 0`` and
    ``bound² ≥ cᵀP⁻¹c``; the radius and ``‖v‖`` bounds are the ``K_j``-weighted sums.
    """
    model = error_model(formation)
    K, n = model.bounds, formation.n
    found = {}
    for e in evidence(cert, "ellipsoids", list):
        try:
            key = (formation.index(e["robot"]), e["output"], formation.index(e["channel"]))
            A, b, c, P = (np.asarray(e[k], dtype=float) for k in ("A", "b", "c", "P"))
            alpha, bound = float(e["alpha"]), float(e["bound_per_unit"])
        except (KeyError, TypeError, ValueError, FormoptError):
            fail(cert, f"ellipsoid entry {str(e)[:60]!r} is incomplete")
        if key in found:
            fail(cert, f"two ellipsoid entries for {key}")
        found[key] = (A, b, c, P, alpha, bound)
    radius, v_bound = np.zeros(n), K.copy()
    for (i, kind, j), (A, b, c, P, alpha, bound) in _required(formation, model, found, cert):
        where = f"robot {formation.names[i]!r} output {kind} channel {formation.names[j]!r}"
        if not alpha > 0 or P.shape != A.shape or np.linalg.eigvalsh(P)[0] <= 0:
            fail(cert, f"{where}: P is not positive definite or alpha <= 0")
        if np.linalg.eigvalsh(matrix_inequality(A, b, P, alpha))[-1] >= 0:
            fail(cert, f"{where}: M(P, alpha) is not negative definite")
        if bound**2 < float(c @ np.linalg.solve(P, c)) * (1 - 1e-12):
            fail(cert, f"{where}: bound below sqrt(c^T P^-1 c)")
        if kind == "y":
            radius[i] += K[j] * bound
        else:
            v_bound[i] += K[j] * bound
    return Derived(radius, v_bound, None, (_START, _HOW))


def _chain(formation: Formation, model, i: int, j: int) -> tuple[list[int], list[int]]:
    """Edges excited by channel ``j`` on robot ``i``'s path (at or below ``j``), state indices."""
    pos = {r: q for q, r in enumerate(model.followers)}
    path = formation.path_to_leader(i)
    edges = list(path[: path.index(j) + 1] if j != formation.leader_index else path)
    idx = [s for k in reversed(edges) for s in (2 * pos[k], 2 * pos[k] + 1)]
    return edges, idx


def _required(formation: Formation, model, found: dict, cert: Certificate):
    """Yield each required entry after checking it is the formation's chain model."""
    n, K = formation.n, model.bounds
    lead = formation.leader_index
    need = set()
    for i in model.followers:
        for j in list(formation.path_to_leader(i)) + [lead]:
            if K[j] == 0:
                continue
            _, idx = _chain(formation, model, i, j)
            for kind, row in (("y", i), ("v", n + i)):
                need.add((i, kind, j))
                if (i, kind, j) not in found:
                    fail(cert, f"no ellipsoid for robot {formation.names[i]!r} output "
                         f"{kind} channel {formation.names[j]!r}")
                A, b, c = found[(i, kind, j)][:3]
                if not (np.array_equal(A, model.A[np.ix_(idx, idx)])
                        and np.array_equal(b, model.B[idx, j])
                        and np.array_equal(c, model.C[row, idx])):
                    fail(cert, f"robot {formation.names[i]!r} output {kind} channel "
                         f"{formation.names[j]!r}: (A, b, c) is not the formation's")
                yield (i, kind, j), found[(i, kind, j)]
    if set(found) - need:
        fail(cert, "an ellipsoid entry belongs to no robot-channel pair of the formation")
