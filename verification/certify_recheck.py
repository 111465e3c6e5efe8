"""Independent re-checks of certificates of all four methods.

* ``paper`` and ``lemma``: each edge's Lyapunov matrix is solved again in exact
  rationals from the formation's gains (``AᵀP + PA = -Q₀`` is three linear equations),
  ``Q₀ ⪰ ½I`` is checked exactly, and the gain ``γ``, the acceleration gain, the input
  bounds along the tree and every radius are recomputed with 40-digit decimals; the
  certificate's numbers must agree to ``1e-12`` and the rounded gain must be ``≥ γ``.

* ``ellipsoid``: every stored ``(P, α)`` is converted to exact rationals and the matrix
  inequality ``M(P, α) = [[AᵀP + PA + αP, Pb], [bᵀP, -α]] ≺ 0``, ``P ≻ 0`` and
  ``bound² ≥ cᵀP⁻¹c`` are checked in exact arithmetic (:class:`fractions.Fraction`,
  LDLᵀ pivots), sharing no code with :mod:`formopt.certify`.
* ``exact``: each L1 norm ``‖g_ij‖₁`` is re-integrated by adaptive quadrature
  (:func:`scipy.integrate.quad`) of ``g(t) = cᵀe^{At}b`` on the pair's own path chain,
  built here from the formation (not from :mod:`formopt.certify.dynamics`), and must lie
  in the certificate's ``[lower, upper]`` up to the quadrature's error estimate; so must
  every pair's difference-response L1 norm (:func:`recheck_pairs`), integrated on the
  absolute closed loop of :mod:`verification.falsify`.

Run ``python -m verification.certify_recheck`` for the three example formations.
"""

from __future__ import annotations

import decimal
import math
import sys
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from formopt.certify import METHODS, Certificate, certify
from formopt.formation import Formation, load_formation

__all__ = ["positive_definite", "recheck_paper", "recheck_ellipsoid", "pair_system", "l1_quad",
           "recheck_exact", "recheck_pairs", "recheck"]

Matrix = list[list[Fraction]]


def _frac(M) -> Matrix:
    return [[Fraction(float(x)) for x in row] for row in M]


def positive_definite(M: Matrix) -> bool:
    """Exact test: a symmetric rational matrix is positive definite (all LDLᵀ pivots > 0)."""
    n = len(M)
    a = [row[:] for row in M]
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            if f:
                for j in range(k, n):
                    a[i][j] -= f * a[k][j]
    return True


def _solve(M: Matrix, v: list[Fraction]) -> list[Fraction]:
    n = len(M)
    a = [M[i][:] + [v[i]] for i in range(n)]
    for k in range(n):
        piv = next(i for i in range(k, n) if a[i][k] != 0)
        a[k], a[piv] = a[piv], a[k]
        for i in range(n):
            if i != k and a[i][k] != 0:
                f = a[i][k] / a[k][k]
                a[i] = [x - f * y for x, y in zip(a[i], a[k], strict=True)]
    return [a[i][n] / a[i][i] for i in range(n)]


def _dec(x: Fraction) -> Decimal:
    return Decimal(x.numerator) / Decimal(x.denominator)


def _edge_gains(kp: float, kd: float) -> tuple[Decimal, Decimal]:
    """``(γ, accel_gain)`` of one PD edge, from the exact rational Lyapunov solution."""
    a, b = Fraction(kp), Fraction(kd)
    q11, q12, q22 = Fraction(1), Fraction(1, 2), Fraction(2)
    # A = [[0, 1], [-a, -b]]; AᵀP + PA = -Q₀ entrywise, P = [[p, r], [r, s]]:
    # (1,1): -2a r = -q11; (1,2): p - b r - a s = -q12; (2,2): 2 r - 2 b s = -q22
    r = q11 / (2 * a)
    s = (2 * r + q22) / (2 * b)
    p = -q12 + b * r + a * s
    # the decay ½: Q₀ - ½I must be positive semidefinite (exact 2x2 test)
    if not (q11 - Fraction(1, 2) >= 0
            and (q11 - Fraction(1, 2)) * (q22 - Fraction(1, 2)) >= q12**2):
        raise ValueError("Q0 - I/2 is not positive semidefinite: the decay 1/2 is wrong")
    tr, det = p + s, p * s - r * r
    if not (p > 0 and det > 0):
        raise ValueError(f"kp={kp}, kd={kd}: the Lyapunov solution P is not positive definite")
    disc = _dec(tr * tr - 4 * det).sqrt()
    lam_max, lam_min = (_dec(tr) + disc) / 2, (_dec(tr) - disc) / 2
    pb = (4 * (_dec(r) ** 2 + _dec(s) ** 2)).sqrt()  # ‖2Pb‖, b = (0, 1)
    rho = pb / Decimal("0.5")
    gain = (lam_max / lam_min).sqrt() * rho
    # κᵀP⁻¹κ with κ = (kp, kd), P⁻¹ = [[s, -r], [-r, p]] / det
    kpk = (s * a * a - 2 * r * a * b + p * b * b) / det
    accel = (lam_max * rho * rho * _dec(kpk)).sqrt()
    return gain, accel


def recheck_paper(formation: Formation, cert: Certificate) -> list[dict]:
    """Recompute a ``paper`` or ``lemma`` certificate in exact rationals / 40 digits."""
    with decimal.localcontext() as ctx:
        ctx.prec = 40
        return _recheck_paper(formation, cert)


def _recheck_paper(formation: Formation, cert: Certificate) -> list[dict]:
    parents = formation.parent_indices
    K = [Decimal(r.disturbance) for r in formation.robots]
    lead = formation.leader_index
    if formation.mode == "follow":
        K[lead] += Decimal(formation.leader_accel_max)
    gains = {i: _edge_gains(r.kp, r.kd) for i, r in enumerate(formation.robots)
             if parents[i] != -1}
    U, Bv = {}, {}
    for i in formation.topological_order():
        if parents[i] == -1:
            Bv[i] = K[i]
            continue
        U[i] = K[i] + Bv[parents[i]]
        Bv[i] = K[i] + gains[i][1] * U[i]
    out = []
    edges = cert.data["edges"]
    for i in range(formation.n):
        path = formation.path_to_leader(i)
        if cert.method == "paper":
            true = sum((Decimal(edges[formation.names[k]]["gain_paper"]) * U[k]
                        for k in path), Decimal(0))
        else:
            m2 = sum(((gains[k][0] * U[k]) ** 2 for k in path), Decimal(0))
            true = (Decimal(len(path)) * m2).sqrt()
        rounded_ok = all(Decimal(edges[formation.names[k]]["gain_paper"]) >= gains[k][0]
                         for k in path)
        rel = abs(Decimal(cert.radius[i]) - true) / max(true, Decimal("1e-300"))
        ok = rel <= Decimal("1e-12") and rounded_ok
        if parents[i] != -1:
            a_ff = Decimal(formation.leader_accel_max if formation.mode == "broadcast" else 0)
            acc = Bv[i] + a_ff
            ok = ok and abs(Decimal(cert.accel_bound[i]) - acc) <= Decimal("1e-12") * acc
        out.append({"robot": formation.names[i], "radius": cert.radius[i],
                    "recomputed": float(true), "ok": bool(ok)})
    return out


def recheck_ellipsoid(cert: Certificate) -> list[dict]:
    """Exact-arithmetic check of every ellipsoid of an ``ellipsoid`` certificate."""
    out = []
    for e in cert.data["ellipsoids"]:
        A, P = _frac(e["A"]), _frac(e["P"])
        b = [Fraction(float(x)) for x in e["b"]]
        c = [Fraction(float(x)) for x in e["c"]]
        alpha = Fraction(float(e["alpha"]))
        n = len(A)
        # P is stored from floats; symmetrise exactly (the inequality is for symmetric P)
        P = [[(P[i][j] + P[j][i]) / 2 for j in range(n)] for i in range(n)]
        Pb = [sum(P[i][k] * b[k] for k in range(n)) for i in range(n)]
        neg_m = [[-(sum(A[k][i] * P[k][j] + P[i][k] * A[k][j] for k in range(n))
                    + alpha * P[i][j]) for j in range(n)] + [-Pb[i]] for i in range(n)]
        neg_m.append([-x for x in Pb] + [alpha])
        pinv_c = _solve(P, c)
        quad = sum(ci * xi for ci, xi in zip(c, pinv_c, strict=True))
        bound = Fraction(float(e["bound_per_unit"]))
        ok_p = positive_definite(P)
        ok_m = positive_definite(neg_m)
        ok_b = bound * bound >= quad
        out.append({"robot": e["robot"], "output": e["output"], "channel": e["channel"],
                    "P_pos_def": ok_p, "M_neg_def": ok_m, "bound_ok": ok_b,
                    "ok": ok_p and ok_m and ok_b})
    return out


def pair_system(formation: Formation, i: int, j: int, output: str = "y"):
    """``(A, b, c)`` of the chain of edges from channel ``j`` down to robot ``i`` (per axis).

    Built directly from the control law ``ë_k = -kp_k e_k - kd_k ė_k + w_k - v_parent``
    (independent of :mod:`formopt.certify.dynamics`). ``output`` is ``"y"`` (deviation of
    ``i`` from its perfect position) or ``"v"`` (``i``'s acceleration, feed-through
    excluded).
    """
    path = list(formation.path_to_leader(i))  # i, p(i), ..., child of the leader
    lead = formation.leader_index
    if j != lead:
        path = path[: path.index(j) + 1]
    chain = path[::-1]  # from the excited edge down to i
    L = len(chain)
    A = np.zeros((2 * L, 2 * L))
    b = np.zeros(2 * L)
    for s, k in enumerate(chain):
        r = formation.robots[k]
        A[2 * s, 2 * s + 1] = 1.0
        A[2 * s + 1, 2 * s] = -r.kp
        A[2 * s + 1, 2 * s + 1] = -r.kd
        if s > 0:  # -v_parent = kp_p e_p + kd_p ė_p (the parent's own w is not this channel)
            rp = formation.robots[chain[s - 1]]
            A[2 * s + 1, 2 * s - 2] = rp.kp
            A[2 * s + 1, 2 * s - 1] = rp.kd
    if j == lead:
        b[1] = -1.0  # the leader's channel enters the first edge through -v_1
    else:
        b[1] = 1.0   # w_j drives its own edge ...
        if L > 1:
            b[3] = -1.0  # ... and, through -v_j, the next one
    c = np.zeros(2 * L)
    if output == "y":
        c[0::2] = 1.0
    else:
        ri = formation.robots[i]
        c[-2:] = (-ri.kp, -ri.kd)
    return A, b, c


def l1_quad(A: np.ndarray, b: np.ndarray, c: np.ndarray, horizon: float,
            piece: float) -> tuple[float, float]:
    """``∫_0^horizon |cᵀe^{At}b| dt`` by adaptive quadrature between the zeros of ``g``.

    ``g(t)`` is evaluated from its eigen-decomposition when that is well conditioned,
    else from states stored on a fine grid (``e^{A dt}`` powers) advanced by a Taylor
    series over less than one grid step (repeated poles: chains with equal gains).
    Returns (value, quadrature error estimate).
    """
    w, V = np.linalg.eig(A)
    norm_a = float(np.linalg.norm(A, 2))
    dt = min(piece / 16, 0.5 / norm_a)
    count = int(np.ceil(horizon / dt)) + 1
    if np.linalg.cond(V) < 1e6:
        left = c @ V
        right = np.linalg.solve(V, b)

        def g(t: float) -> float:
            return float(np.real(left @ (np.exp(w * t) * right)))

        values = np.array([g(k * dt) for k in range(count)])
    else:
        step = scipy.linalg.expm(A * dt)
        states = np.empty((count, len(A)))
        states[0] = b
        for k in range(1, count):
            states[k] = step @ states[k - 1]
        values = states @ c

        def g(t: float) -> float:
            k = min(int(t / dt), count - 1)
            tau = t - k * dt
            term, acc = states[k].copy(), states[k].copy()
            for q in range(1, 30):  # ‖A τ‖ <= 0.5: 30 terms reach round-off
                term = A @ term * (tau / q)
                acc += term
            return float(c @ acc)

    grid = np.arange(count) * dt
    # |g| has kinks at the zeros of g, which fool quadrature error estimates: locate
    # them (sign changes on the grid, refined by brentq) and integrate between them.
    cuts = [0.0]
    for k in np.nonzero(values[:-1] * values[1:] < 0)[0]:
        if grid[k + 1] > horizon:
            continue
        lo, hi = grid[k], grid[k + 1]
        if g(lo) * g(hi) < 0:
            cuts.append(scipy.optimize.brentq(g, lo, hi, xtol=1e-15))
        else:  # a zero within rounding of a grid point: any cut point is valid
            cuts.append(lo if abs(values[k]) < abs(values[k + 1]) else hi)
    cuts.append(horizon)
    cuts = sorted(set(cuts))
    fine = []
    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        pieces = max(1, int(np.ceil((hi - lo) / piece)))
        fine.extend(np.linspace(lo, hi, pieces + 1)[:-1])
    fine.append(horizon)
    total, err = 0.0, 0.0
    for t0, t1 in zip(fine[:-1], fine[1:], strict=True):
        v, e = scipy.integrate.quad(lambda t: abs(g(t)), t0, t1, limit=200,
                                    epsabs=1e-14, epsrel=1e-10)
        total += v
        err += e
    return total, err


def recheck_exact(formation: Formation, cert: Certificate, *, extra_s: float = 20.0) -> list[dict]:
    """Re-integrate every L1 norm (``y`` and ``v``) of an ``exact`` certificate.

    Each must lie in its ``[lower, upper]`` up to the quadrature's error estimate.
    """
    out = []
    horizon = float(cert.data["horizon_s"]) + extra_s
    for output, key in (("y", "l1_bounds"), ("v", "accel_l1_bounds")):
        for name, per in cert.data[key].items():
            i = formation.index(name)
            for cname, (lo, up) in per.items():
                j = formation.index(cname)
                A, b, c = pair_system(formation, i, j, output)
                fastest = float(np.abs(np.linalg.eigvals(A)).max())
                val, err = l1_quad(A, b, c, horizon, piece=1.0 / fastest)
                ok = lo - err - 1e-12 <= val <= up + err + 1e-12
                out.append({"robot": name, "output": output, "channel": cname, "lower": lo,
                            "quad": val, "upper": up, "quad_err": err, "ok": ok})
    return out


def recheck_pairs(formation: Formation, cert: Certificate, *, extra_s: float = 20.0
                  ) -> list[dict]:
    """Re-check every pair of a certificate against the robots' own radii and, for
    ``exact``, re-integrate each difference response ``‖g_aj - g_bj‖₁``.

    The difference system is the absolute closed loop of :class:`verification.falsify.
    ClosedLoop` (not the certify model): output ``r̃_a - r̃_b``, input column ``w_j``.
    Every pair radius must be at most ``ρ_a + ρ_b`` and its ``min_distance_m`` the
    nominal distance minus radius and bodies.
    """
    from verification.falsify import ClosedLoop

    out = []
    idx = {x: i for i, x in enumerate(formation.names)}
    D = formation.offsets_from_leader()
    body = formation.body_radii()
    for p in cert.pairs:
        a, b = idx[p.a], idx[p.b]
        nominal = float(np.hypot(*(D[a] - D[b])))
        ok = (abs(p.nominal_distance_m - nominal) <= 1e-12 * max(1.0, nominal)
              and p.radius <= (cert.radius[a] + cert.radius[b]) * (1 + 1e-12)
              and abs(p.min_distance_m - (nominal - p.radius - body[a] - body[b])) <= 1e-9)
        out.append({"pair": (p.a, p.b), "kind": "geometry", "ok": bool(ok)})
    entries = cert.data.get("pair_l1_bounds", []) if cert.method == "exact" else []
    if not entries:
        return out
    loop = ClosedLoop(formation)
    n = formation.n
    horizon = float(cert.data["pair_witness"]["horizon_s"]) + extra_s
    fastest = float(np.abs(np.linalg.eigvals(loop.M)).max())
    for e in entries:
        c = np.zeros(2 * n)
        c[idx[e["a"]]], c[idx[e["b"]]] = 1.0, -1.0
        for cname, (lo, up) in e["channels"].items():
            bvec = loop.N[:, 1 + idx[cname]]
            val, err = l1_quad(loop.M, bvec, c, horizon, piece=1.0 / fastest)
            ok = lo - err - 1e-12 <= val <= up + err + 1e-12
            out.append({"pair": (e["a"], e["b"]), "kind": "l1", "channel": cname,
                        "lower": lo, "quad": val, "upper": up, "quad_err": err, "ok": ok})
    return out


def recheck(formation: Formation, cert: Certificate) -> list[dict]:
    """The independent re-check of ``cert``'s method and pairs (one dict per check)."""
    if cert.method in ("paper", "lemma"):
        rows = recheck_paper(formation, cert)
    elif cert.method == "ellipsoid":
        rows = recheck_ellipsoid(cert)
    else:
        rows = recheck_exact(formation, cert)
    return rows + recheck_pairs(formation, cert)


def main(argv: list[str] | None = None) -> int:
    """Re-check the example formations; print one line per check, exit 1 on a failure."""
    root = Path(__file__).resolve().parent.parent / "examples"
    files = argv or [str(root / f) for f in ("paper_triangle.toml", "chain5.toml", "tree7.toml")]
    failures = 0
    for path in files:
        formation = load_formation(path)
        results = {m: recheck(formation, certify(formation, m)) for m in METHODS}
        bad = [r for rows in results.values() for r in rows if not r["ok"]]
        failures += len(bad)
        own = {m: [r for r in rows if "pair" not in r] for m, rows in results.items()}
        pair_l1 = [r for r in results["exact"] if r.get("kind") == "l1"]
        ex = own["exact"] + pair_l1
        worst = max((r["quad"] - r["upper"]) / r["upper"] for r in ex) if ex else math.nan
        print(f"{Path(path).name}: paper {len(own['paper'])} and lemma {len(own['lemma'])} "
              f"radii recomputed exactly, ellipsoid {len(own['ellipsoid'])} matrix "
              f"inequalities exact-checked, exact {len(own['exact'])} robot and "
              f"{len(pair_l1)} pair L1 norms re-integrated, max (quad - upper)/upper = "
              f"{worst:.2e}; failures {len(bad)}")
        for r in bad:
            print(f"  FAIL {r}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
