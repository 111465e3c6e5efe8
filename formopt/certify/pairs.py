"""Certified robot-to-robot separation: bounds on ``(r_a - r_b) - d_ab`` for every pair.

In the frame of the perfect formation, ``r_a - r_b - (D_a - D_b) = y_a - y_b``, so any
method's radii give ``‖y_a - y_b‖ ≤ ρ_a + ρ_b`` (triangle inequality; ``ρ_b`` alone when
``a`` is the leader). For ``exact`` the difference is itself a linear output,
``y_a - y_b = Σ_j (g_aj - g_bj) * w_j``, so its worst case is ``Σ_j K_j ‖g_aj - g_bj‖₁``
(:mod:`formopt.certify.dynamics` for why the 2-D worst case is the scalar one): smaller
than ``ρ_a + ρ_b`` whenever the two robots move together (a channel driving both
through identical gains cancels exactly, e.g. the leader's channel on two siblings with
equal gains). :func:`difference_l1` bounds those norms with the quadrature of
:mod:`formopt.certify.exact` on the formation's whole state:

* the samples ``x(t_k) = e^{A t_k} B`` and interval integrals are exact (``e^{Ah}``,
  ``Γ = A⁻¹(e^{Ah} - I)``); :func:`._quadrature.interval_l1` bounds each interval;
* past the horizon ``T``, with ``AᵀP + PA = -I``: ``V = xᵀPx`` decays as
  ``V̇ ≤ -V/λ_max(P)``, so ``∫_T^∞ |cᵀx| ≤ √(cᵀP⁻¹c) √V(T) · 2λ_max(P)``;
* the bang-bang disturbance ``w_j = K_j sign(Δs_k)`` in reverse time reaches the lower
  bound ``Σ_j K_j Σ_k |Δs_kj|`` exactly: the pair's witness.

The state is dense (``2m`` for ``m`` followers), so this runs up to
:data:`PAIR_L1_MAX_ROBOTS` robots; larger formations keep the sum of radii.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from formopt.certify._quadrature import interval_l1, norm2_bound, witness_segments
from formopt.certify.certificate import Certificate, fail
from formopt.certify.dynamics import ErrorModel, channel_bounds, signature_trie
from formopt.formation import Formation

__all__ = ["PAIR_L1_MAX_ROBOTS", "WITNESS_PAIRS", "follower_pairs", "difference_l1", "output_l1",
           "pair_witness", "leader_pairs", "exact_pairs", "check_exact_pairs"]

#: Up to this many robots ``exact`` bounds each pair's difference response itself.
PAIR_L1_MAX_ROBOTS = 24
#: Witnesses are stored for this many pairs, those with the smallest certified gap.
WITNESS_PAIRS = 10


def follower_pairs(formation: Formation, model: ErrorModel) -> list[tuple[int, int, list[int]]]:
    """``(a, b, channels)`` for every pair of followers ``a < b``.

    ``channels``: robots whose channel reaches ``a`` or ``b`` with a nonzero bound and
    does not cancel (same gain signature from that channel to both: identical
    responses, see :func:`.signature_trie`).
    """
    _, sig = signature_trie(formation, model)
    pos = {i: q for q, i in enumerate(model.followers)}
    K = model.bounds
    out = []
    for qa, a in enumerate(model.followers):
        for b in model.followers[qa + 1:]:
            qb = pos[b]
            chans = [j for j in range(formation.n) if K[j] > 0
                     and (sig[qa, j] >= 0 or sig[qb, j] >= 0) and sig[qa, j] != sig[qb, j]]
            out.append((a, b, chans))
    return out


def difference_l1(formation: Formation, model: ErrorModel, *, step: float = 0.1,
                  tail_rtol: float = 5e-5, max_steps: int = 200_000) -> dict | None:
    """Proven ``[lower, upper]`` on ``‖g_aj - g_bj‖₁`` for every follower pair and channel.

    Returns
    -------
    dict or None
        ``pairs`` (from :func:`follower_pairs`), ``lower`` and ``upper`` ``(P, n)``
        arrays (zero for channels that do not act), ``horizon`` and ``switches`` (per
        pair and channel, the times where ``sign Δs`` changes and the new sign, for
        :func:`pair_witness`); ``None`` when the tail did not become negligible within
        ``max_steps`` (the caller keeps the sum of radii).
    """
    pairs = follower_pairs(formation, model)
    C = np.array([model.C[a] - model.C[b] for a, b, _ in pairs])
    active = np.zeros((len(pairs), formation.n), dtype=bool)
    for p, (_, _, chans) in enumerate(pairs):
        active[p, chans] = True
    res = output_l1(model, C, active, step=step, tail_rtol=tail_rtol, max_steps=max_steps)
    if res is not None:
        res["pairs"] = pairs
    return res


def output_l1(model: ErrorModel, C: np.ndarray, active: np.ndarray, *, step: float = 0.1,
              tail_rtol: float = 5e-5, max_steps: int = 200_000) -> dict | None:
    """Proven ``[lower, upper]`` on ``‖c_pᵀ e^{At} b_j‖₁`` for outputs ``C`` and channels.

    Dense: for formations of at most :data:`PAIR_L1_MAX_ROBOTS` robots. ``active[p, j]``
    marks the (output, channel) pairs to bound (the others come back 0). Returns
    ``lower``, ``upper``, ``horizon``, ``dt`` and ``switches``, or ``None`` when the
    tail did not become negligible within ``max_steps``.
    """
    A, B = model.A, model.B
    K = model.bounds
    omega = float(np.abs(np.linalg.eigvals(A)).max())
    h = step / omega
    phi = scipy.linalg.expm(A * h)
    gam = np.linalg.solve(A, phi - np.eye(len(A)))
    C2 = C @ A @ A
    a4 = np.linalg.norm(C2 @ A @ A, axis=1)
    sup_exp = math.exp(norm2_bound(A) * h)
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(len(A)))
    P = 0.5 * (P + P.T)
    lam = np.linalg.eigvalsh(P)
    if not lam[0] > 0:
        return None
    dual = np.sqrt(np.einsum("pi,ij,pj->p", C, np.linalg.inv(P), C))
    X = B.copy()
    g_prev, g2_prev, ds_prev = C @ X, C2 @ X, C @ (gam @ X)
    pn_prev = np.linalg.norm(X, axis=0)
    lower = np.zeros(active.shape)
    upper = np.zeros(active.shape)
    prev_sign = np.zeros(active.shape)
    gmax = np.abs(g_prev)
    switches: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
    h0, t, next_check = h, 0.0, lam[-1]
    for k in range(1, max_steps + 1):
        X = phi @ X
        g, g2 = C @ X, C2 @ X
        m2 = (np.maximum(np.abs(g2_prev), np.abs(g2))
              + (h * h / 8.0 * sup_exp) * a4[:, None] * pn_prev[None, :])
        ads, up = interval_l1(g_prev, g, ds_prev, m2, h)
        lower += ads
        upper += up
        sgn = np.sign(ds_prev)
        changed = (sgn != 0) & (sgn != prev_sign) & active
        if changed.any():
            pi, ji = np.nonzero(changed)
            switches.append((t, pi, ji, sgn[pi, ji]))
            prev_sign[pi, ji] = sgn[pi, ji]
        np.maximum(gmax, np.abs(g), out=gmax)
        g_prev, g2_prev = g, g2
        pn_prev = np.linalg.norm(X, axis=0)
        t += h
        if k % 32 == 0 and 2 * h <= 64 * h0:
            # as in exact: double h while (2h)·(frequency left in the response) stays small
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                ratio = np.where(active & (gmax > 0), m2 / gmax, 0.0)
            if 2 * h * math.sqrt(float(ratio.max())) <= 0.5 * step:
                sup_exp *= max(1.0, norm2_bound(phi))
                phi, gam, h = phi @ phi, gam + phi @ gam, 2 * h
        ds_prev = C @ (gam @ X)
        if t >= next_check:
            next_check = t + max(lam[-1], 0.25 * t)
            vx = np.sqrt(np.maximum(np.einsum("in,ij,jn->n", X, P, X), 0.0))
            tail = 2.0 * lam[-1] * dual[:, None] * vx[None, :]
            weighted = lambda M: (np.where(active, M, 0.0) * K).sum(axis=1)  # noqa: E731
            if np.all(weighted(tail) <= tail_rtol * weighted(lower)):
                upper += tail
                return {"lower": np.where(active, lower, 0.0),
                        "upper": np.where(active, upper, 0.0), "horizon": t,
                        "switches": switches, "dt": h0}
    return None


def pair_witness(formation: Formation, res: dict, which: list[int]) -> list[dict]:
    """Bang-bang witnesses of the pairs ``which`` (indices into ``res["pairs"]``).

    Same format as the per-robot witness of :mod:`formopt.certify.exact`: per channel,
    forward-time segments ``(t0, t1, sign)`` on ``[0, T]``; applied in ``direction``
    from perfect formation at rest, ``(y_a - y_b)(T)`` reaches the pair's lower bound.
    """
    T = res["horizon"]
    K = channel_bounds(formation)
    lists: dict[tuple[int, int], list[tuple[float, float]]] = {}
    wanted = set(which)
    for t0, pi, ji, s in res["switches"]:
        for p, j, v in zip(pi.tolist(), ji.tolist(), s.tolist(), strict=True):
            if p in wanted:
                lists.setdefault((p, j), []).append((t0, v))
    names = formation.names
    out = []
    for p in which:
        a, b, chans = res["pairs"][p]
        channels = []
        for j in chans:
            segs = witness_segments(lists.get((p, j), []), T)
            if segs:
                channels.append({"robot": names[j], "bound": float(K[j]), "segments": segs})
        out.append({"a": names[a], "b": names[b], "direction": [1.0, 0.0],
                    "channels": channels})
    return out


def leader_pairs(formation: Formation, radius, lower) -> dict:
    """Pairs with the leader: ``y_b`` itself, so the robot's own radius and witness."""
    lead = formation.leader_index
    return {(min(lead, b), max(lead, b)): (float(radius[b]), float(lower[b]))
            for b in range(formation.n) if b != lead}


def exact_pairs(formation: Formation, model: ErrorModel, radius, lower, *,
                rtol: float) -> tuple[dict, dict]:
    """Pair bounds of an ``exact`` certificate and their re-check data.

    Returns ``(own, data)``: ``own`` maps ``(a, b)`` to ``(radius, lower_bound)`` with
    ``radius = min(Σ_j K_j U_abj, ρ_a + ρ_b)`` (both are proven bounds); ``data`` holds
    ``pair_l1_bounds`` and ``pair_witness`` (empty beyond :data:`PAIR_L1_MAX_ROBOTS`).
    The step is halved (up to twice) until every pair's gap is within ``rtol``; a gap
    left wider only makes the bound looser, never wrong.
    """
    own = leader_pairs(formation, radius, lower)
    if len(model.followers) < 2 or formation.n > PAIR_L1_MAX_ROBOTS:
        return own, {}
    K = model.bounds
    step, res = 0.1, None
    for _ in range(3):
        res = difference_l1(formation, model, step=step)
        if res is None or np.all((res["upper"] - res["lower"]) @ K
                                 <= rtol * (res["lower"] @ K) + 1e-300):
            break
        step /= 2
    if res is None:
        return own, {}
    names = formation.names
    D, body = formation.offsets_from_leader(), formation.body_radii()
    up, lo = res["upper"] @ K, res["lower"] @ K
    entries, gaps = [], []
    lo_l, up_l = res["lower"].tolist(), res["upper"].tolist()
    for p, (a, b, chans) in enumerate(res["pairs"]):
        r = min(float(up[p]), float(radius[a]) + float(radius[b]))
        own[(a, b)] = (r, float(lo[p]))
        gaps.append(float(np.hypot(*(D[a] - D[b]))) - r - body[a] - body[b])
        entries.append({"a": names[a], "b": names[b],
                        "channels": {names[j]: [lo_l[p][j], up_l[p][j]] for j in chans}})
    closest = [int(p) for p in np.argsort(gaps, kind="stable")[:WITNESS_PAIRS]]
    data = {"pair_l1_bounds": entries,
            "pair_witness": {"horizon_s": res["horizon"],
                             "pairs": pair_witness(formation, res, closest)}}
    return own, data


def check_exact_pairs(cert: Certificate, formation: Formation, model: ErrorModel, radius, lower,
                      l1: dict) -> dict:
    """Re-derive the pair bounds of an ``exact`` certificate (see :func:`exact_pairs`).

    Every follower pair needs an entry with ``0 <= lower <= upper`` for each channel of
    :func:`follower_pairs`; a channel reaching only one of the two must overlap that
    robot's own ``l1_bounds`` (both bracket the same norm).
    """
    own = leader_pairs(formation, radius, lower)
    entries = cert.data.get("pair_l1_bounds")
    if entries is None:
        return own
    pairs = follower_pairs(formation, model)
    if not isinstance(entries, list) or len(entries) != len(pairs):
        fail(cert, f"pair_l1_bounds must have {len(pairs)} follower pairs")
    K, names = model.bounds, formation.names
    reach = {i: set(formation.path_to_leader(i)) | {formation.leader_index}
             for i in model.followers}
    for e, (a, b, chans) in zip(entries, pairs, strict=True):
        where = f"pair {names[a]!r}-{names[b]!r}"
        got = e.get("channels") if isinstance(e, dict) else None
        if (e.get("a"), e.get("b")) != (names[a], names[b]) or not isinstance(got, dict) \
                or set(got) != {names[j] for j in chans}:
            fail(cert, f"{where}: pair_l1_bounds entry missing or for other channels")
        lo = up = 0.0
        for j in chans:
            bl, bu = got[names[j]]
            if not 0 <= bl <= bu:
                fail(cert, f"{where}: channel {names[j]!r} bounds are not 0 <= lower <= upper")
            only = [i for i in (a, b) if j in reach[i]]
            if len(only) == 1:
                ol, ou = l1[names[only[0]]][names[j]]
                if bl > ou * (1 + 1e-9) or ol > bu * (1 + 1e-9):
                    fail(cert, f"{where}: channel {names[j]!r} bounds contradict "
                         f"robot {names[only[0]]!r}'s own")
            lo += K[j] * bl
            up += K[j] * bu
        own[(a, b)] = (min(up, float(radius[a]) + float(radius[b])), lo)
    return own
