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
Pairs whose responses are provably identical (same gain signature, see
:func:`.signature_trie`) share one computation: the bounds above are computed once, on a
trie of signatures, and re-indexed to every pair.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.sparse

from formopt.certify._quadrature import interval_l1, norm2_bound, witness_segments
from formopt.certify.certificate import (
    START_AT_REST,
    Certificate,
    Derived,
    build_certificate,
    evidence,
    fail,
)
from formopt.certify.dynamics import (
    EdgeForest,
    ErrorModel,
    error_model,
    signature_trie,
    tree_edges,
)
from formopt.certify.pairs import check_exact_pairs, exact_pairs
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["certify_exact", "check_exact", "cascade_lyapunov", "l1_norms", "edge_l1"]

_HOW = ("radius = sum_j K_j * (proven upper bound on ||g_ij||_1): sampled exactly "
        "(matrix exponential), interval quadrature error and the tail past the "
        "horizon bounded explicitly; floating-point rounding is not bounded")
_TAIL_RTOL = 5e-5  # tail budget, a twentieth of the default 0.1 % accuracy
_STEP = 0.1        # h * |largest eigenvalue|: per-interval slack ~ (h w)^3 / 16
_DENSE_ABOVE = 0.1    # density above which one-step maps are stored dense (many columns)
_DENSE_ABOVE_1 = 0.6  # the same for one column (shared signatures)
_DOUBLE = 0.5      # double h once 2 h * (frequency left in the response) <= _DOUBLE * _STEP


def _edge_blocks(kp: np.ndarray, kd: np.ndarray) -> list[np.ndarray]:
    return [np.array([[0.0, 1.0], [-a, -b]]) for a, b in zip(kp, kd, strict=True)]


def _cascade(edges: EdgeForest):
    blocks = _edge_blocks(edges.kp, edges.kd)
    alphas = [-max(np.linalg.eigvals(a).real) for a in blocks]
    mu = 0.6 * min(alphas)
    P = np.empty((len(blocks), 2, 2))
    for q, a in enumerate(blocks):
        p = scipy.linalg.solve_continuous_lyapunov((a + mu * np.eye(2)).T, -np.eye(2))
        P[q] = 0.5 * (p + p.T)
        if np.linalg.eigvalsh(P[q])[0] <= 0:
            raise CertificationError(
                f"exact: edge Lyapunov equation has no positive solution for the edge with "
                f"kp = {edges.kp[q]:g}, kd = {edges.kd[q]:g}")
    parent = edges.parent
    nchild = np.bincount(parent[parent >= 0], minlength=edges.size)
    depth = np.zeros(edges.size, dtype=int)
    for q in range(edges.size):
        p = int(parent[q])
        while p != -1:
            depth[q] += 1
            p = int(parent[p])
    log_c = np.zeros(edges.size)
    for q in np.argsort(depth, kind="stable"):
        p = int(parent[q])
        if p == -1:
            continue
        kappa2 = edges.kp[p] ** 2 + edges.kd[p] ** 2
        pb2 = float(P[q][0, 1] ** 2 + P[q][1, 1] ** 2)
        log_c[q] = log_c[p] - math.log(4.0 * kappa2 * pb2 * int(nchild[p]))
    return P, log_c, mu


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
    model = error_model(formation)
    if tuple(followers) != model.followers:
        raise CertificationError(
            f"exact: followers must be {model.followers} (formation order), got {followers}")
    return _cascade(tree_edges(formation, model))


def _masked_logsumexp(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``log Σ_q mask[q, j] exp(values[q, j])`` per column, ``-inf`` for an empty mask."""
    v = np.where(mask > 0, values, -np.inf)
    top = v.max(axis=0)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return safe + np.log(np.exp(v - safe).sum(axis=0))


def _dense(M) -> np.ndarray:
    return M.toarray() if scipy.sparse.issparse(M) else np.asarray(M)


def _compact(M, dense_above: float = 0.1):
    """CSR when sparse enough to pay off, else a dense array (BLAS beats CSR when dense)."""
    dense = _dense(M)
    if np.count_nonzero(dense) > dense_above * dense.size:
        return dense
    return scipy.sparse.csr_matrix(dense)


class _Stepper:
    """Exact one-step maps for a step ``h`` (tree-structured, stored sparse).

    ``sup_exp`` bounds ``sup_{τ≤h} ‖e^{Aτ}‖``. :meth:`doubled` squares the maps exactly:
    ``Φ(2h) = Φ(h)²``, ``Γ(2h) = Γ(h) + Φ(h)Γ(h)``. ``dense_above``: the density above
    which a map is stored dense (multithreaded BLAS matrix-vector products on a shared
    machine lose to CSR well above the usual 10 % when ``X`` has one column).
    """

    def __init__(self, phi, gam, rows, a2_rows, h: float, sup_exp: float,
                 dense_above: float) -> None:
        self.phi, self.gam, self.rows, self.a2_rows = phi, gam, rows, a2_rows
        self.h, self.sup_exp, self.dense_above = h, sup_exp, dense_above
        self.rows2 = _compact(np.vstack([_dense(rows), _dense(a2_rows)]), dense_above)

    def outputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``g = R x``, ``g'' = R A² x`` and ``∫_0^h g = R Γ x`` for every column of ``X``."""
        G = self.rows2 @ X
        nr = G.shape[0] // 2
        # R (Γ X): Γ X is as sparse as Φ X, whereas R Γ fills in along deep paths
        return G[:nr], G[nr:], self.rows @ (self.gam @ X)

    @classmethod
    def first(cls, A: np.ndarray, rows: np.ndarray, mask: np.ndarray, h: float,
              dense_above: float = 0.1) -> _Stepper:
        phi = scipy.linalg.expm(A * h) * mask
        gam = np.linalg.solve(A, phi - np.eye(len(A))) * mask
        d = dense_above
        return cls(_compact(phi, d), _compact(gam, d), _compact(rows, d),
                   _compact(rows @ A @ A, d), h, math.exp(norm2_bound(A) * h), d)

    def doubled(self) -> _Stepper:
        sup = self.sup_exp * max(1.0, norm2_bound(self.phi))
        d = self.dense_above
        return _Stepper(_compact(self.phi @ self.phi, d),
                        _compact(self.gam + self.phi @ self.gam, d),
                        self.rows, self.a2_rows, 2 * self.h, sup, d)


def _l1_core(edges: EdgeForest, group: scipy.sparse.csr_matrix, *, step: float,
             tail_rtol: float, horizon_max_s: float | None) -> dict:
    """Proven L1 bounds of every tracked (row, column) pair of ``edges``.

    Pairs: ``y`` rows then ``v`` rows, each with every column that reaches the row's
    edge (row-major). The horizon stops when, for every row of ``group @ pairs`` (the
    caller's outputs as weighted sums of pairs), the tail is below ``tail_rtol`` times
    the lower bound.
    """
    M, n = edges.size, edges.B.shape[1]
    A, B = edges.matrix(), edges.B
    path = edges.path()
    rows = edges.rows(path)
    omega = max(np.abs(np.linalg.eigvals(a)).max() for a in _edge_blocks(edges.kp, edges.kd))
    anc = edges.reach
    mask = np.kron(path, np.ones((2, 2)))  # e^{At} is tree-structured
    a4_rows = np.linalg.norm(rows @ np.linalg.matrix_power(A, 4), axis=1)
    # R A⁴ reads the whole path of the row's edge (A couples parents into children)
    row_path_s = _compact(np.concatenate([path, path]))
    nr = rows.shape[0]
    stepper = _Stepper.first(A, rows, mask, step / omega,
                             _DENSE_ABOVE if n > 1 else _DENSE_ABOVE_1)
    h0 = stepper.h
    rel = np.concatenate([anc, anc]) > 0
    ridx, cidx = np.nonzero(rel)
    is_y = ridx < M
    ny = int(is_y.sum())  # y pairs come first (row-major order)
    a4 = a4_rows[ridx]

    P, log_c, mu = _cascade(edges)
    pinv = np.linalg.inv(P)
    log_dual_y_q = np.log(pinv[:, 0, 0]) - log_c
    kap = np.stack([edges.kp, edges.kd], axis=1)
    log_dual_v = np.log(np.einsum("qa,qab,qb->q", kap, pinv, kap)) - log_c
    path_sets = [np.nonzero(path[a])[0] for a in range(M)]
    if horizon_max_s is None:
        horizon_max_s = 4000.0 / mu

    flat = ridx * n + cidx

    def evaluate(X: np.ndarray):
        G0, G2, DS = stepper.outputs(X)
        g, g2, ds = G0.take(flat), G2.take(flat), DS.take(flat)
        blocks = (X.reshape(M, 2, n) ** 2).sum(axis=1)
        pn = np.sqrt(np.asarray(row_path_s @ blocks).take(flat))
        return g, g2, ds, pn

    def tail_bounds(X: np.ndarray) -> np.ndarray:
        Xb = X.reshape(M, 2, n)
        qf = np.maximum(np.einsum("qan,qab,qbn->qn", Xb, P, Xb), 0.0)
        with np.errstate(divide="ignore"):
            log_x = log_c[:, None] + np.log(qf)
        out = np.zeros((nr, n))
        for a_row in range(M):
            # restricted to path(a) ∩ (edges the column drives), a parent-closed set
            q = path_sets[a_row]
            sel = anc[q]
            ld = _masked_logsumexp(np.broadcast_to(log_dual_y_q[q][:, None], sel.shape), sel)
            lx = _masked_logsumexp(log_x[q], sel)
            with np.errstate(over="ignore"):
                out[a_row] = np.exp(0.5 * (ld + lx)) / mu
                # v_a reads block a only, but the decaying quantity is V on the same set
                out[M + a_row] = np.exp(0.5 * (log_dual_v[a_row] + lx)) / mu * anc[a_row]
        return out[ridx, cidx]

    X = B.copy()
    g_prev, g2_prev, ds_prev, pn_prev = evaluate(X)
    lower = np.zeros(len(ridx))
    upper = np.zeros(len(ridx))
    gmax = np.abs(g_prev)
    prev_sign = np.zeros(ny)
    switches: list[tuple[float, np.ndarray, np.ndarray]] = []
    t, k, next_check, doublings = 0.0, 0, 1.0 / mu, 0
    tail = np.zeros(len(ridx))
    while True:
        h = stepper.h
        X = stepper.phi @ X
        g, g2, ds_next, pn = evaluate(X)
        # interval [t, t + h]: endpoints g_prev, g; exact integral ds_prev;
        # sup|g''| <= max of the endpoint values + h²/8 sup|g⁗| (interpolation error)
        m2 = (np.maximum(np.abs(g2_prev), np.abs(g2))
              + (h * h / 8.0 * stepper.sup_exp) * a4 * pn_prev)
        ads, up = interval_l1(g_prev, g, ds_prev, m2, h)
        lower += ads
        upper += up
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
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                ratio = np.where(gmax > 0, m2 / gmax, 0.0)
            if 2 * h * math.sqrt(float(ratio.max())) <= _DOUBLE * step:
                stepper = stepper.doubled()
                doublings += 1
                _, g2_prev, ds_prev, _ = evaluate(X)
        if t >= next_check:
            # checks cost O(M·depth·n): space them geometrically once t >> 1/μ
            next_check = t + max(1.0 / mu, 0.25 * t)
            tail = tail_bounds(X)
            if np.isfinite(tail).all():
                if np.all(group @ tail <= tail_rtol * (group @ lower)):
                    break
            if t > horizon_max_s:
                raise CertificationError(
                    f"exact: the response tail did not become negligible within {t:.0f} s"
                )
    return {"ridx": ridx, "cidx": cidx, "lower": lower, "upper": upper + tail, "tail": tail,
            "dt": h0, "horizon": t, "switches": switches, "steps": k,
            "doublings": doublings, "ny": ny}


def _switch_lists(core: dict) -> list[list[tuple[float, float]]]:
    """Per y pair of ``core``: ``(t, new sign)`` of every change of ``sign Δs``."""
    out: list[list[tuple[float, float]]] = [[] for _ in range(core["ny"])]
    for t0, idx, s in core["switches"]:
        for a, v in zip(idx.tolist(), s.tolist(), strict=True):
            out[a].append((t0, v))
    return out


def l1_norms(formation: Formation, *, step: float = _STEP, tail_rtol: float = _TAIL_RTOL,
             horizon_max_s: float | None = None, model: ErrorModel | None = None,
             share: bool | None = None):
    """Bounds on the L1 norms of the impulse responses of every follower's ``y`` and ``v``.

    The step starts at ``step / |fastest eigenvalue|`` and doubles once the response's
    frequency content allows (the bounds hold for any step; the step only sets the gap).
    Only the pairs (output, channel) with a nonzero response are tracked: channel ``j``
    reaches robot ``i`` only if ``j`` is ``i`` or one of its ancestors. With ``share``
    (default: when that at least halves the pairs and the trie has at most ``3m``
    nodes), pairs with the same gain signature (see :func:`.signature_trie`) share one
    computed response, bounds and witness.

    Returns
    -------
    dict
        ``lower`` and ``upper``: ``(2m, n)`` arrays (rows: ``y`` of each follower, then
        ``v`` of each follower, feed-through excluded; columns: channels), ``dt`` (first
        step), ``horizon``, ``tail`` (the tail part of ``upper``), ``switch_lists`` and
        ``switch_of`` (for the witness: ``switch_lists[switch_of[q, j]]`` lists the
        interval start times where ``sign Δs`` of y-pair ``(q, j)`` changes, with the new
        signs; ``-1``: no response), ``shared`` (whether signatures were shared),
        ``responses`` (number of distinct responses computed).
    """
    model = model or error_model(formation)
    f = model.followers
    m, n = len(f), formation.n
    tree = tree_edges(formation, model)
    K = model.bounds
    trie, sig = (None, None)
    if share is not False:
        trie, sig = signature_trie(formation, model)
        # the trie's setup (dense expm of its 2M states) must stay within a small factor
        # of the per-pair one's (2m states)
        if share is None and (2 * trie.size > int(tree.reach.sum()) or trie.size > 3 * m):
            trie = None
    lower = np.zeros((2 * m, n))
    upper = np.zeros((2 * m, n))
    tail = np.zeros((2 * m, n))
    switch_of = -np.ones((m, n), dtype=int)
    if trie is None:
        ridx, cidx = np.nonzero(np.concatenate([tree.reach, tree.reach]) > 0)
        group = scipy.sparse.csr_matrix((K[cidx], (ridx, np.arange(len(ridx)))),
                                        shape=(2 * m, len(ridx)))
        core = _l1_core(tree, group, step=step, tail_rtol=tail_rtol,
                        horizon_max_s=horizon_max_s)
        lower[ridx, cidx] = core["lower"]
        upper[ridx, cidx] = core["upper"]
        tail[ridx, cidx] = core["tail"]
        ny = core["ny"]
        switch_of[ridx[:ny], cidx[:ny]] = np.arange(ny)
    else:
        M = trie.size
        qq, jj = np.nonzero(sig >= 0)
        s = sig[qq, jj]
        # trie pairs: y of node s is pair s, v of node s is pair M + s (one column)
        rows = np.concatenate([qq, m + qq])
        cols = np.concatenate([s, M + s])
        group = scipy.sparse.csr_matrix((np.concatenate([K[jj], K[jj]]), (rows, cols)),
                                        shape=(2 * m, 2 * M))
        core = _l1_core(trie, group, step=step, tail_rtol=tail_rtol,
                        horizon_max_s=horizon_max_s)
        for key in ("lower", "upper", "tail"):
            out = {"lower": lower, "upper": upper, "tail": tail}[key]
            out[qq, jj] = core[key][s]
            out[m + qq, jj] = core[key][M + s]
        switch_of[qq, jj] = s
    return {"lower": lower, "upper": upper, "tail": tail, "dt": core["dt"],
            "horizon": core["horizon"], "switch_lists": _switch_lists(core),
            "switch_of": switch_of, "steps": core["steps"], "doublings": core["doublings"],
            "shared": trie is not None, "responses": core["ny"]}


def _witness(formation: Formation, res: dict) -> dict:
    """Run-length bang-bang witness per follower, in forward time from perfect formation.

    The response interval ``[t_a, t_b]`` of channel ``j`` is driven by the disturbance
    on ``[T - t_b, T - t_a]`` (convolution), ``T`` the horizon; the witness deviation at
    time ``T`` in ``direction`` is the certificate's ``lower_bound``.
    """
    f = [i for i in range(formation.n) if formation.parent_indices[i] != -1]
    names = formation.names
    T = res["horizon"]
    bounds = error_model(formation).bounds
    lists, switch_of = res["switch_lists"], res["switch_of"]
    # one segment list per computed response, copied (immutable segments) to its pairs
    cache: dict[int, list[tuple[float, float, float]]] = {}
    out = {}
    for a, i in enumerate(f):
        chans = []
        for j in range(formation.n):
            src = int(switch_of[a, j])
            if src < 0 or not lists[src] or bounds[j] == 0:
                continue
            if src not in cache:
                cache[src] = witness_segments(lists[src], T)
            chans.append({"robot": names[j], "bound": float(bounds[j]),
                          "segments": list(cache[src])})
        out[names[i]] = {"direction": [1.0, 0.0], "channels": chans}
    return {"horizon_s": T, "robots": out}


def certify_exact(formation: Formation, *, rtol: float = 1e-3,
                  share: bool | None = None) -> Certificate:
    """Tightest uncertainty regions: ``Σ_j K_j ‖g_ij‖₁``, proven, with a witness.

    ``share`` is passed to :func:`l1_norms` (pairs with equal gain signatures share one
    computed response; the default decides by the saving).
    """
    model = error_model(formation)
    n, f = formation.n, model.followers
    K = model.bounds
    radius = np.zeros(n)
    lower = np.zeros(n)
    v_bound = np.zeros(n)
    data: dict = {"channel_bounds": dict(zip(formation.names, K.tolist(), strict=True))}
    if f:
        step = _STEP
        for _ in range(4):
            res = l1_norms(formation, step=step, model=model, share=share)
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
        v_bound[fi] = res["upper"][m:] @ K + K[fi]
        names = formation.names
        tables = []
        for rows in (slice(0, m), slice(m, 2 * m)):
            lo_l, up_l = res["lower"][rows].tolist(), res["upper"][rows].tolist()
            tables.append({names[i]: {names[j]: [lo_l[a][j], up_l[a][j]]
                                      for j in range(n) if up_l[a][j] > 0 or lo_l[a][j] > 0}
                           for a, i in enumerate(f)})
        data.update(
            dt_s=res["dt"], horizon_s=res["horizon"], rtol=rtol,
            shared_responses=bool(res["shared"]), responses=int(res["responses"]),
            l1_bounds=tables[0], accel_l1_bounds=tables[1], witness=_witness(formation, res),
        )
    pairs, pair_data = exact_pairs(formation, model, radius, lower, rtol=rtol)
    return build_certificate(formation, "exact", radius, v_bound, assumptions=(START_AT_REST, _HOW),
                             data={**data, **pair_data}, lower_bound=lower, pairs=pairs)


def edge_l1(kp: float, kd: float) -> float:
    """``‖g‖₁`` of ``g = L⁻¹[1/(s² + kd s + kp)]``: ``1/kp`` unless underdamped, else
    ``coth(πζ/(2√(1-ζ²)))/kp`` (``g`` alternates with a fixed decay per half period)."""
    zeta = kd / (2 * math.sqrt(kp))
    if zeta >= 1:
        return 1.0 / kp
    return 1.0 / math.tanh(math.pi * zeta / (2 * math.sqrt(1 - zeta**2))) / kp


def check_exact(cert: Certificate, formation: Formation) -> Derived:
    """Re-derive an ``exact`` certificate's radii, witnesses and acceleration bounds.

    Every (follower, channel reaching it with ``K_j > 0``) needs ``[lower, upper]`` L1
    bounds of its ``y`` and ``v`` responses, ``lower <= upper`` within ``rtol``; radius,
    lower bound and ``‖v‖`` bound are their ``K_j``-weighted sums. The L1 bounds
    themselves are re-integrated independently in ``verification/certify_recheck.py``.
    """
    model = error_model(formation)
    K, n = model.bounds, formation.n
    names = formation.names
    stored = evidence(cert, "channel_bounds")
    if [stored.get(x) for x in names] != K.tolist():
        fail(cert, "channel_bounds differ from the formation's")
    radius, lower, v_bound = np.zeros(n), np.zeros(n), K.copy()
    if model.followers:
        rtol = float(evidence(cert, "rtol", float))
        tables = (evidence(cert, "l1_bounds"), evidence(cert, "accel_l1_bounds"))
        lead = formation.leader_index
        for i in model.followers:
            reach = set(formation.path_to_leader(i)) | {lead}
            for what, table in zip(("y", "v"), tables, strict=True):
                per = table.get(names[i], {})
                if not isinstance(per, dict) or not set(per) <= {names[j] for j in reach}:
                    fail(cert, f"robot {names[i]!r}: {what} L1 bounds name a channel that "
                         "does not reach it")
                lo = up = 0.0
                for j in sorted(reach):
                    bounds = per.get(names[j])
                    if bounds is None:
                        if K[j] > 0:
                            fail(cert, f"robot {names[i]!r}: no {what} L1 bound for "
                                 f"channel {names[j]!r}")
                        continue
                    if not (0 <= bounds[0] <= bounds[1]):
                        fail(cert, f"robot {names[i]!r}: {what} L1 bounds {bounds} of "
                             f"channel {names[j]!r} are not 0 <= lower <= upper")
                    lo += K[j] * bounds[0]
                    up += K[j] * bounds[1]
                own = per.get(names[i])
                if what == "y" and own is not None:
                    # channel i drives edge i alone: 1/(s² + kd s + kp), a closed form
                    true = edge_l1(formation.robots[i].kp, formation.robots[i].kd)
                    if not own[0] * (1 - 1e-9) <= true <= own[1] * (1 + 1e-9):
                        fail(cert, f"robot {names[i]!r}: L1 bounds {own} of its own channel "
                             f"miss the closed form {true!r} for its gains")
                if up - lo > rtol * lo + 1e-300 and what == "y":
                    fail(cert, f"robot {names[i]!r}: gap {up - lo:.3g} exceeds rtol {rtol}")
                if what == "y":
                    radius[i], lower[i] = up, lo
                else:
                    v_bound[i] += up
    pairs = check_exact_pairs(cert, formation, model, radius, lower,
                              cert.data.get("l1_bounds", {}))
    return Derived(radius, v_bound, lower, (START_AT_REST, _HOW), pairs)
