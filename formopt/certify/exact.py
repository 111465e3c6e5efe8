"""The ``exact`` method: L1 norms of the impulse responses, with a proven error bound.

For these linear dynamics the reachable set of ``y_i`` from perfect formation at rest
is (the closure of) a disc of radius ``Σ_j K_j ‖g_ij‖₁``, ``g_ij`` the scalar impulse
response from channel ``j`` to ``y_i`` (see :mod:`formopt.certify.dynamics`). We sample
the state ``x(t_k) = e^{A t_k} B`` exactly on a uniform grid (``Φ = e^{Ah}``) and, per
interval, the exact integral ``Δs_k = ∫ g`` (``Γ = ∫_0^h e^{Aτ} dτ``):

* ``Σ_k |Δs_k|`` is reached by the piecewise-constant bang-bang disturbance
  ``w_j = K_j sign(Δs_k)`` applied in reverse time: the witness, ``lower_bound``.
* On an interval where ``g`` provably keeps its sign (linear interpolant ``ℓ`` of one
  sign and ``min |g| > h² M₂ / 8``, ``M₂ ≥ sup |g''|``), ``∫|g| = |Δs_k|`` exactly;
  elsewhere ``∫|g| ≤ ∫|ℓ| + h³ M₂ / 12``.
* Past the horizon ``T``, ``∫_T^∞ |g| ≤ ‖c‖_* ‖x(T)‖_V / μ`` for a block-diagonal
  cascade Lyapunov function ``V`` with ``V̇ ≤ -2μV`` (built below).

The radius is the sum of these upper bounds; the horizon grows until the tail is
negligible and the step is refined until radius and witness agree within ``rtol``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from formopt.certify.certificate import Certificate
from formopt.certify.dynamics import ErrorModel, error_model
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["certify_exact", "cascade_lyapunov", "l1_norms", "ACCEL_ASSUMPTION"]

ACCEL_ASSUMPTION = (
    "the leader's planned acceleration satisfies ||a_1|| <= leader_accel_max and each "
    "disturbance satisfies ||w_i(t)|| <= K_i for all t (any measurable signal)"
)
_TAIL_RTOL = 2e-4  # tail budget, a fifth of the default 0.1 % accuracy
_STEP = 0.15       # h * |largest eigenvalue|: per-interval slack ~ (h w)^3 / 16


def _edge_blocks(formation: Formation, followers: tuple[int, ...]) -> list[np.ndarray]:
    out = []
    for i in followers:
        r = formation.robots[i]
        out.append(np.array([[0.0, 1.0], [-r.kp, -r.kd]]))
    return out


def cascade_lyapunov(formation: Formation, followers: tuple[int, ...]):
    """A block-diagonal Lyapunov function ``V = Σ c_k x_kᵀ P_k x_k`` with ``V̇ ≤ -2μV``.

    Each ``P_k`` solves ``(A_k + μI)ᵀP_k + P_k(A_k + μI) = -I``; the weights
    ``c_k = c_p / (4 ‖κ_p‖² ‖P_k b‖² n_children(p))`` make Young's inequality absorb the
    coupling ``b κ_pᵀ x_p`` from each parent (``κ = (kp, kd)``, ``b = (0, 1)``). The same
    inequality holds on every subtree-closed subset of edges, which the tail bound uses.

    Returns
    -------
    P : ndarray, (m, 2, 2)
    log_c : ndarray, (m,)
        ``log c_k`` (weights can be tiny for deep trees).
    mu : float
    """
    blocks = _edge_blocks(formation, followers)
    alphas = [-max(np.linalg.eigvals(a).real) for a in blocks]
    mu = 0.6 * min(alphas)
    P = np.empty((len(blocks), 2, 2))
    for q, a in enumerate(blocks):
        p = scipy.linalg.solve_continuous_lyapunov((a + mu * np.eye(2)).T, -np.eye(2))
        P[q] = 0.5 * (p + p.T)
        if np.linalg.eigvalsh(P[q])[0] <= 0:
            raise CertificationError("exact: edge Lyapunov equation has no positive solution")
    pos = {i: q for q, i in enumerate(followers)}
    parents = formation.parent_indices
    log_c = np.zeros(len(followers))
    for i in formation.topological_order():
        p = parents[i]
        if p == -1 or parents[p] == -1:
            continue
        q, qp = pos[i], pos[p]
        rp = formation.robots[p]
        kappa2 = rp.kp**2 + rp.kd**2
        pb2 = float(P[q][0, 1] ** 2 + P[q][1, 1] ** 2)
        log_c[q] = log_c[qp] - math.log(4.0 * kappa2 * pb2 * len(formation.children(p)))
    return P, log_c, mu


def l1_norms(formation: Formation, *, step: float = _STEP, tail_rtol: float = _TAIL_RTOL,
             horizon_max_s: float | None = None, model: ErrorModel | None = None):
    """Bounds on the L1 norms of the impulse responses of every follower's ``y`` and ``v``.

    Returns
    -------
    dict
        ``lower`` and ``upper``: ``(2m, n)`` arrays (rows: ``y`` of each follower, then
        ``v`` of each follower, feed-through excluded; columns: channels), ``dt``,
        ``horizon``, ``tail`` (the tail part of ``upper``), ``switches`` (for the witness:
        per y-row and channel, the interval indices where ``sign Δs`` changes, with signs).
    """
    model = model or error_model(formation)
    f = model.followers
    m, n = len(f), formation.n
    rows = np.concatenate([model.C[list(f)], model.C[[n + i for i in f]]])
    A, B = model.A, model.B
    omega = max(np.abs(np.linalg.eigvals(a)).max() for a in _edge_blocks(formation, f))
    h = step / omega
    big = scipy.linalg.expm(np.block([[A, np.eye(2 * m)], [np.zeros((2 * m, 4 * m))]]) * h)
    Phi, Gam = big[: 2 * m, : 2 * m], big[: 2 * m, 2 * m:]
    norm_a = float(np.linalg.norm(A, 2))
    r3 = np.linalg.norm(rows @ np.linalg.matrix_power(A, 3), axis=1) * math.exp(norm_a * h)
    stacked = np.concatenate([rows, rows @ A @ A, rows @ Gam])
    nr = rows.shape[0]

    P, log_c, mu = cascade_lyapunov(formation, f)
    pos = {i: q for q, i in enumerate(f)}
    anc = np.zeros((m, n))
    path = np.zeros((m, m))
    for q, i in enumerate(f):
        j = i
        while j != -1:
            anc[q, j] = 1.0
            j = formation.parent_indices[j]
        for k in formation.path_to_leader(i):
            path[q, pos[k]] = 1.0
    pinv = np.linalg.inv(P)
    dual_y = (path * (pinv[:, 0, 0] * np.exp(-log_c))[None, :]) @ anc  # ‖c_i‖_*² restricted
    kap = np.array([[formation.robots[i].kp, formation.robots[i].kd] for i in f])
    dual_v = np.einsum("qa,qab,qb->q", kap, pinv, kap)
    if horizon_max_s is None:
        horizon_max_s = 4000.0 / mu

    X = B.copy()
    g_prev, g2_prev, ds_prev = np.split(stacked @ X, 3)
    xn_prev = np.linalg.norm(X, axis=0)
    lower = np.zeros((nr, n))
    upper = np.zeros((nr, n))
    prev_sign = np.zeros((m, n))
    switches: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    weights = model.bounds[None, :]
    k = 0
    check_every = max(1, int(round(1.0 / (mu * h))))
    tail = np.zeros((nr, n))
    while True:
        X = Phi @ X
        g, g2, ds = np.split(stacked @ X, 3)
        # interval k = [t_k, t_k + h]: endpoints g_prev, g; exact integral ds_prev
        m2 = np.abs(g2_prev) + h * r3[:, None] * xn_prev[None, :]
        a, b = g_prev, g
        same = a * b > 0
        absa, absb = np.abs(a), np.abs(b)
        denom = absa + absb
        with np.errstate(invalid="ignore", divide="ignore"):
            lin = np.where(same, 0.5 * h * denom,
                           np.where(denom > 0, 0.5 * h * (a * a + b * b) / denom, 0.0))
        certified = same & (np.minimum(absa, absb) > h * h * m2 / 8.0)
        ads = np.abs(ds_prev)
        lower += ads
        upper += np.where(certified, ads, np.maximum(ads, lin + h**3 * m2 / 12.0))
        sgn = np.sign(ds_prev[:m])
        changed = (sgn != 0) & (sgn != prev_sign)
        if changed.any():
            ii, jj = np.nonzero(changed)
            switches.append((k, ii, jj, sgn[ii, jj]))
            prev_sign[ii, jj] = sgn[ii, jj]
        g_prev, g2_prev, ds_prev = g, g2, ds
        xn_prev = np.linalg.norm(X, axis=0)
        k += 1
        if k % check_every == 0:
            t = k * h
            # quadratic forms x_qᵀ P_q x_q per follower block and channel
            Xb = X.reshape(m, 2, n)
            qf = np.einsum("qan,qab,qbn->qn", Xb, P, Xb)
            with np.errstate(over="ignore"):
                xv_y = path @ (anc * np.exp(log_c)[:, None] * qf)
                tail[:m] = np.sqrt(dual_y * xv_y) / mu
                tail[m:] = np.sqrt(dual_v[:, None] * qf) * anc / mu
            ok = (tail * weights).sum(1) <= tail_rtol * (lower * weights).sum(1)
            if ok.all():
                break
            if t > horizon_max_s or not np.isfinite(tail).all():
                raise CertificationError(
                    f"exact: the response tail did not become negligible within {t:.0f} s"
                )
    return {"lower": lower, "upper": upper + tail, "tail": tail, "dt": h,
            "horizon": k * h, "switches": switches, "steps": k}


def _witness(formation: Formation, res: dict) -> dict:
    """Run-length bang-bang witness per follower, in forward time from perfect formation."""
    f = [i for i in range(formation.n) if formation.parent_indices[i] != -1]
    names = formation.names
    per_pair: dict[tuple[int, int], list[tuple[int, float]]] = {}
    for k, ii, jj, ss in res["switches"]:
        for a, j, s in zip(ii.tolist(), jj.tolist(), ss.tolist(), strict=True):
            per_pair.setdefault((a, j), []).append((k, s))
    h, steps = res["dt"], res["steps"]
    bounds = error_model(formation).bounds
    out = {}
    for a, i in enumerate(f):
        chans = []
        for j in range(formation.n):
            sw = per_pair.get((a, j))
            if not sw or bounds[j] == 0:
                continue
            # interval k of the response is applied at forward time T - (k+1) h ... T - k h
            segs = []
            for idx, (k, s) in enumerate(sw):
                k_end = sw[idx + 1][0] if idx + 1 < len(sw) else steps
                segs.append([(steps - k_end) * h, (steps - k) * h, s])
            segs.sort()
            chans.append({"robot": names[j], "bound": float(bounds[j]),
                          "segments": segs})
        out[names[i]] = {"direction": [1.0, 0.0], "channels": chans}
    return {"horizon_s": steps * h, "dt_s": h, "robots": out}


def certify_exact(formation: Formation, *, rtol: float = 1e-3) -> Certificate:
    """Tightest uncertainty regions: ``Σ_j K_j ‖g_ij‖₁``, proven, with a witness."""
    model = error_model(formation)
    n, f = formation.n, model.followers
    K = model.bounds
    leader = formation.leader_index
    a_ff = formation.leader_accel_max if formation.mode == "broadcast" else 0.0
    radius = np.zeros(n)
    lower = np.zeros(n)
    accel = np.zeros(n)
    accel[leader] = formation.leader_accel_max + formation.robots[leader].disturbance
    data: dict = {"channel_bounds": dict(zip(formation.names, K.tolist(), strict=True))}
    if f:
        step = _STEP
        for _ in range(4):
            res = l1_norms(formation, step=step, model=model)
            m = len(f)
            up_y, lo_y = res["upper"][:m] @ K, res["lower"][:m] @ K
            if np.all(up_y - lo_y <= rtol * lo_y + 1e-300):
                break
            step /= 2
        else:
            raise CertificationError(
                f"exact: could not reach {rtol:.1%} accuracy (gap {np.max(up_y - lo_y):.3g} m)"
            )
        radius[list(f)] = up_y
        lower[list(f)] = lo_y
        fi = list(f)
        accel[fi] = res["upper"][m:] @ K + K[fi] + a_ff
        l1 = {}
        for a, i in enumerate(f):
            l1[formation.names[i]] = {
                formation.names[j]: [float(res["lower"][a, j]), float(res["upper"][a, j])]
                for j in range(n) if res["upper"][a, j] > 0 or res["lower"][a, j] > 0
            }
        data.update(
            dt_s=res["dt"], horizon_s=res["horizon"], rtol=rtol,
            l1_bounds=l1, witness=_witness(formation, res),
        )
    offsets = formation.offsets_from_leader()
    return Certificate(
        method="exact",
        mode=formation.mode,
        names=formation.names,
        radius=tuple(radius.tolist()),
        lower_bound=tuple(lower.tolist()),
        accel_bound=tuple(accel.tolist()),
        offset_from_leader=tuple(map(tuple, offsets.tolist())),
        body_radius=tuple(formation.body_radii().tolist()),
        assumptions=(
            "the formation starts in perfect formation at rest (all e_i = 0, de_i/dt = 0)",
            ACCEL_ASSUMPTION,
            "radius = sum_j K_j * (proven upper bound on ||g_ij||_1): sampled exactly "
            "(matrix exponential), interval quadrature error and the tail past the "
            "horizon bounded explicitly; floating-point rounding is not bounded",
        ),
        data=data,
    )
