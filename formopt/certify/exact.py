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
import scipy.sparse

from formopt.certify.certificate import Certificate
from formopt.certify.dynamics import ErrorModel, error_model
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["certify_exact", "cascade_lyapunov", "l1_norms", "ACCEL_ASSUMPTION"]

ACCEL_ASSUMPTION = (
    "the leader's planned acceleration satisfies ||a_1|| <= leader_accel_max and each "
    "disturbance satisfies ||w_i(t)|| <= K_i for all t (any measurable signal)"
)
_TAIL_RTOL = 5e-5  # tail budget, a twentieth of the default 0.1 % accuracy
_STEP = 0.1        # h * |largest eigenvalue|: per-interval slack ~ (h w)^3 / 16
_DOUBLE = 0.5      # double h once 2 h * (frequency left in the response) <= _DOUBLE * _STEP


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


def _structure(formation: Formation, followers: tuple[int, ...]):
    """Ancestor and path incidence of the followers (edges named by their child)."""
    n, m = formation.n, len(followers)
    pos = {i: q for q, i in enumerate(followers)}
    anc = np.zeros((m, n))   # anc[q, j]: robot j is follower q or one of its ancestors
    path = np.zeros((m, m))  # path[a, q]: edge q lies on follower a's path to the leader
    for q, i in enumerate(followers):
        j = i
        while j != -1:
            anc[q, j] = 1.0
            j = formation.parent_indices[j]
        for k in formation.path_to_leader(i):
            path[q, pos[k]] = 1.0
    return anc, path


def _masked_logsumexp(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``log Σ_q mask[q, j] exp(values[q, j])`` per column, ``-inf`` for an empty mask."""
    v = np.where(mask > 0, values, -np.inf)
    top = v.max(axis=0)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return safe + np.log(np.exp(v - safe).sum(axis=0))


def _norm2_bound(M) -> float:
    """``‖M‖₂ ≤ √(‖M‖₁ ‖M‖_∞)``, cheap and rigorous (dense or sparse ``M``)."""
    absm = abs(M)
    return math.sqrt(float(absm.sum(0).max()) * float(absm.sum(1).max()))


def _dense(M) -> np.ndarray:
    return M.toarray() if scipy.sparse.issparse(M) else np.asarray(M)


def _compact(M):
    """CSR when sparse enough to pay off, else a dense array (BLAS beats CSR when dense)."""
    dense = _dense(M)
    if np.count_nonzero(dense) > 0.1 * dense.size:
        return dense
    return scipy.sparse.csr_matrix(dense)


class _Stepper:
    """Exact one-step maps for a step ``h`` (tree-structured, stored sparse).

    ``sup_exp`` bounds ``sup_{τ≤h} ‖e^{Aτ}‖``. :meth:`doubled` squares the maps exactly:
    ``Φ(2h) = Φ(h)²``, ``Γ(2h) = Γ(h) + Φ(h)Γ(h)``.
    """

    def __init__(self, phi, gam, rows, a2_rows, h: float, sup_exp: float) -> None:
        self.phi, self.gam, self.rows, self.a2_rows = phi, gam, rows, a2_rows
        self.h, self.sup_exp = h, sup_exp
        self.rows2 = _compact(np.vstack([_dense(rows), _dense(a2_rows)]))

    def outputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``g = R x``, ``g'' = R A² x`` and ``∫_0^h g = R Γ x`` for every column of ``X``."""
        G = self.rows2 @ X
        nr = G.shape[0] // 2
        # R (Γ X): Γ X is as sparse as Φ X, whereas R Γ fills in along deep paths
        return G[:nr], G[nr:], self.rows @ (self.gam @ X)

    @classmethod
    def first(cls, A: np.ndarray, rows: np.ndarray, mask: np.ndarray, h: float) -> _Stepper:
        phi = scipy.linalg.expm(A * h) * mask
        gam = np.linalg.solve(A, phi - np.eye(len(A))) * mask
        return cls(_compact(phi), _compact(gam), _compact(rows), _compact(rows @ A @ A), h,
                   math.exp(_norm2_bound(A) * h))

    def doubled(self) -> _Stepper:
        sup = self.sup_exp * max(1.0, _norm2_bound(self.phi))
        return _Stepper(_compact(self.phi @ self.phi), _compact(self.gam + self.phi @ self.gam),
                        self.rows, self.a2_rows, 2 * self.h, sup)


def l1_norms(formation: Formation, *, step: float = _STEP, tail_rtol: float = _TAIL_RTOL,
             horizon_max_s: float | None = None, model: ErrorModel | None = None):
    """Bounds on the L1 norms of the impulse responses of every follower's ``y`` and ``v``.

    The step starts at ``step / |fastest eigenvalue|`` and doubles once the response's
    frequency content allows (the bounds hold for any step; the step only sets the gap).
    Only the pairs (output, channel) with a nonzero response are tracked: channel ``j``
    reaches robot ``i`` only if ``j`` is ``i`` or one of its ancestors.

    Returns
    -------
    dict
        ``lower`` and ``upper``: ``(2m, n)`` arrays (rows: ``y`` of each follower, then
        ``v`` of each follower, feed-through excluded; columns: channels), ``dt`` (first
        step), ``horizon``, ``tail`` (the tail part of ``upper``), ``switches`` (for the
        witness: per y-row and channel, the interval start times where ``sign Δs``
        changes, with the new signs).
    """
    model = model or error_model(formation)
    f = model.followers
    m, n = len(f), formation.n
    rows = np.concatenate([model.C[list(f)], model.C[[n + i for i in f]]])
    A, B = model.A, model.B
    omega = max(np.abs(np.linalg.eigvals(a)).max() for a in _edge_blocks(formation, f))
    anc, path = _structure(formation, f)
    mask = np.kron(anc[:, list(f)], np.ones((2, 2)))  # e^{At} is tree-structured
    a4_rows = np.linalg.norm(rows @ np.linalg.matrix_power(A, 4), axis=1)
    # R A⁴ reads the whole path of the row's robot (A couples parents into children)
    row_path_s = _compact(np.concatenate([path, path]))
    nr = rows.shape[0]
    stepper = _Stepper.first(A, rows, mask, step / omega)
    h0 = stepper.h
    # the tracked pairs (row r, channel j): j is an ancestor-or-self of the row's robot
    rel = np.concatenate([anc, anc]) > 0
    ridx, cidx = np.nonzero(rel)
    is_y = ridx < m
    ny = int(is_y.sum())  # y pairs come first (row-major order)
    a4 = a4_rows[ridx]

    P, log_c, mu = cascade_lyapunov(formation, f)
    pinv = np.linalg.inv(P)
    log_dual_y_q = np.log(pinv[:, 0, 0]) - log_c
    kap = np.array([[formation.robots[i].kp, formation.robots[i].kd] for i in f])
    log_dual_v = np.log(np.einsum("qa,qab,qb->q", kap, pinv, kap)) - log_c
    path_sets = [np.nonzero(path[a])[0] for a in range(m)]
    if horizon_max_s is None:
        horizon_max_s = 4000.0 / mu

    flat = ridx * n + cidx

    def evaluate(X: np.ndarray):
        G0, G2, DS = stepper.outputs(X)
        g, g2, ds = G0.take(flat), G2.take(flat), DS.take(flat)
        blocks = (X.reshape(m, 2, n) ** 2).sum(axis=1)
        pn = np.sqrt(np.asarray(row_path_s @ blocks).take(flat))
        return g, g2, ds, pn

    def tail_bounds(X: np.ndarray) -> np.ndarray:
        Xb = X.reshape(m, 2, n)
        qf = np.maximum(np.einsum("qan,qab,qbn->qn", Xb, P, Xb), 0.0)
        with np.errstate(divide="ignore"):
            log_x = log_c[:, None] + np.log(qf)
        out = np.zeros((nr, n))
        for a_row in range(m):
            # restricted to path(a) ∩ subtree(j), a subtree-closed set of edges
            q = path_sets[a_row]
            sel = anc[q]
            ld = _masked_logsumexp(np.broadcast_to(log_dual_y_q[q][:, None], sel.shape), sel)
            lx = _masked_logsumexp(log_x[q], sel)
            with np.errstate(over="ignore"):
                out[a_row] = np.exp(0.5 * (ld + lx)) / mu
                # v_a reads block a only, but the decaying quantity is V on the same set
                out[m + a_row] = np.exp(0.5 * (log_dual_v[a_row] + lx)) / mu * anc[a_row]
        return out

    X = B.copy()
    g_prev, g2_prev, ds_prev, pn_prev = evaluate(X)
    lower = np.zeros(len(ridx))
    upper = np.zeros(len(ridx))
    gmax = np.abs(g_prev)
    prev_sign = np.zeros(ny)
    switches: list[tuple[float, np.ndarray, np.ndarray]] = []
    weights = model.bounds[cidx]
    t, k, next_check, doublings = 0.0, 0, 1.0 / mu, 0
    tail = np.zeros((nr, n))
    while True:
        h = stepper.h
        X = stepper.phi @ X
        g, g2, ds_next, pn = evaluate(X)
        # interval [t, t + h]: endpoints g_prev, g; exact integral ds_prev;
        # sup|g''| <= max of the endpoint values + h²/8 sup|g⁗| (interpolation error)
        m2 = (np.maximum(np.abs(g2_prev), np.abs(g2))
              + (h * h / 8.0 * stepper.sup_exp) * a4 * pn_prev)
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
        sgn = np.sign(ds_prev[:ny])
        changed = (sgn != 0) & (sgn != prev_sign)
        if changed.any():
            idx = np.nonzero(changed)[0]
            switches.append((t, idx, sgn[idx]))
            prev_sign[idx] = sgn[idx]
        np.maximum(gmax, np.abs(g), out=gmax)
        g_prev, g2_prev, ds_prev, pn_prev = g, g2, ds_next, pn
        t += h
        k += 1
        if k % 32 == 0 and 2 * h <= 64 * h0:
            # frequency content left: |g''| / max|g| ~ ω²; double h while (2h)ω stays small
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.where(gmax > 0, m2 / gmax, 0.0)
            if 2 * h * math.sqrt(float(ratio.max())) <= _DOUBLE * step:
                stepper = stepper.doubled()
                doublings += 1
                _, g2_prev, ds_prev, _ = evaluate(X)
        if t >= next_check:
            # checks cost O(m·depth·n): space them geometrically once t >> 1/μ
            next_check = t + max(1.0 / mu, 0.25 * t)
            tail = tail_bounds(X)
            if np.isfinite(tail).all():
                tail_pairs = tail[ridx, cidx] * weights
                lo = np.bincount(ridx, lower * weights, minlength=nr)
                tl = np.bincount(ridx, tail_pairs, minlength=nr)
                if np.all(tl <= tail_rtol * lo):
                    break
            if t > horizon_max_s:
                raise CertificationError(
                    f"exact: the response tail did not become negligible within {t:.0f} s"
                )
    lower_full = np.zeros((nr, n))
    upper_full = np.zeros((nr, n))
    lower_full[ridx, cidx] = lower
    upper_full[ridx, cidx] = upper
    # switches as (row, channel) pairs
    sw = [(t0, ridx[idx], cidx[idx], s) for t0, idx, s in switches]
    return {"lower": lower_full, "upper": upper_full + tail, "tail": tail, "dt": h0,
            "horizon": t, "switches": sw, "steps": k, "doublings": doublings}


def _witness(formation: Formation, res: dict) -> dict:
    """Run-length bang-bang witness per follower, in forward time from perfect formation.

    The response interval ``[t_a, t_b]`` of channel ``j`` is driven by the disturbance
    on ``[T - t_b, T - t_a]`` (convolution), ``T`` the horizon; the witness deviation at
    time ``T`` in ``direction`` is the certificate's ``lower_bound``.
    """
    f = [i for i in range(formation.n) if formation.parent_indices[i] != -1]
    names = formation.names
    per_pair: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for t0, ii, jj, ss in res["switches"]:
        for a, j, s in zip(ii.tolist(), jj.tolist(), ss.tolist(), strict=True):
            per_pair.setdefault((a, j), []).append((t0, s))
    T = res["horizon"]
    bounds = error_model(formation).bounds
    out = {}
    for a, i in enumerate(f):
        chans = []
        for j in range(formation.n):
            sw = per_pair.get((a, j))
            if not sw or bounds[j] == 0:
                continue
            segs = []
            for idx, (t0, s) in enumerate(sw):
                t1 = sw[idx + 1][0] if idx + 1 < len(sw) else T
                segs.append([T - t1, T - t0, s])
            segs.sort()
            chans.append({"robot": names[j], "bound": float(bounds[j]), "segments": segs})
        out[names[i]] = {"direction": [1.0, 0.0], "channels": chans}
    return {"horizon_s": T, "robots": out}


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
