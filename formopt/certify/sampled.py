"""Exact ℓ1 certificate of the sampled-data formation loop (``[controller] period_s``).

Every feedback (the followers' PD, a tracking leader's PD) is computed at the controller
instants ``t_k = kT`` from the sampled state and held; the disturbances act in
continuous time. Per axis, with ``x = (e_q, ė_q)`` over the edges ``q`` (the leader's
tracking edge first when it tracks a reference),

    ẋ(t) = A₀ x(t) + K x(t_k) + E w(t),      t ∈ [t_k, t_k + T),

``A₀`` the edges' integrators (nilpotent, ``A₀² = 0``), ``K`` the held accelerations
(each edge's PD minus its parent edge's), ``E`` the disturbance channels (each robot's
``w_j``, and the plan's acceleration in ``follow`` mode). So ``x(t_k + θ) = M(θ) x_k +
∫₀^θ (I + A₀(θ−σ)) E w dσ`` with ``M(θ) = I + θ(A₀ + K) + θ²A₀K/2``, ``x_{k+1} = A_d x_k
+ ∫₀^T g(σ) w dσ``, ``A_d = M(T)``, ``g(σ) = (I + A₀(T−σ))E``. The deviation of robot
``i`` at phase ``θ`` is driven by the kernel ``c_i A₀ E (θ−σ)`` (this period) and
``c_i M(θ) A_d^m g(σ)`` (``m`` periods back), affine in ``σ``: its ℓ1 norm over a
period has a closed form. The worst case over all inputs ``‖w_j‖ ≤ K_j`` is

    ρ_i = sup_θ Σ_j K_j Λ_ij(θ),    Λ_ij(θ) = ∫₀^θ |c_i A₀ E_j|(θ−σ) dσ + Σ_m ∫₀^T |·| dσ.

Computed: ``Λ`` on a grid of phases (a lower bound: a bang-bang input attains it), plus
a Lipschitz bound in ``θ`` times half the grid step, plus a Lyapunov bound on the
tail ``Σ_{m≥m*}``: a proven upper bound (``docs/theory/sampled-data.md``). The 2-D
disc radius equals the scalar bound, as for the continuous certificates.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from formopt.certify.certificate import Certificate, pair_bounds
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["SampledModel", "sampled_model", "certify_sampled"]

_RTOL = 1e-3          # target gap between the lower and the upper bound
_TAIL_RTOL = 1e-7     # the series is summed until its proven tail is this small
_MAX_PERIODS = 2_000_000
_PAIR_ROWS_MAX_ROBOTS = 30  # above, pairs get the sum of the two radii


class SampledModel:
    """The per-axis sampled-data model of a formation at controller period ``T``.

    Attributes
    ----------
    A0, K, E : ndarray
        ``(2M, 2M)``, ``(2M, 2M)``, ``(2M, C)`` (see the module doc).
    C, F : ndarray
        ``(n, 2M)``: each robot's deviation row and its held-feedback row.
    bounds : ndarray
        ``(C,)`` channel bounds: each robot's ``K_j``, then ``a_max`` (follow mode).
    """

    def __init__(self, formation: Formation, period_s: float,
                 tracking: tuple[float, float] | None) -> None:
        n, ld = formation.n, formation.leader_index
        parents = formation.parent_indices
        order = [i for i in formation.topological_order() if parents[i] != -1]
        edges = ([ld] if tracking is not None else []) + order
        pos = {i: q for q, i in enumerate(edges)}
        M = len(edges)
        follow = formation.mode == "follow"
        C_ch = n + (1 if follow else 0)
        A0, K = np.zeros((2 * M, 2 * M)), np.zeros((2 * M, 2 * M))
        E = np.zeros((2 * M, C_ch))
        C, F = np.zeros((n, 2 * M)), np.zeros((n, 2 * M))
        gains = {}
        for q, i in enumerate(edges):
            kp, kd = tracking if i == ld else (formation.robots[i].kp,
                                                formation.robots[i].kd)
            gains[q] = (float(kp), float(kd))
            A0[2 * q, 2 * q + 1] = 1.0
            K[2 * q + 1, 2 * q], K[2 * q + 1, 2 * q + 1] = -kp, -kd
            F[i, 2 * q], F[i, 2 * q + 1] = -kp, -kd
            E[2 * q + 1, i] += 1.0
            p = parents[i]
            if p == -1:
                continue  # the tracking edge: a_plan is fed forward and cancels
            E[2 * q + 1, p] -= 1.0  # the parent's own disturbance moves it
            if p in pos:
                kpp, kdp = gains[pos[p]]
                K[2 * q + 1, 2 * pos[p]] += kpp  # minus the parent's held PD
                K[2 * q + 1, 2 * pos[p] + 1] += kdp
            elif follow:
                E[2 * q + 1, n] -= 1.0  # the untracked leader's acceleration a_plan
            if follow and p == ld and p in pos:
                E[2 * q + 1, n] -= 1.0  # the tracked leader still carries a_plan
        for i in range(n):
            j = i
            while j != -1:
                if j in pos:
                    C[i, 2 * pos[j]] = 1.0
                j = parents[j] if j != ld else -1
        bounds = np.array([r.disturbance for r in formation.robots]
                          + ([formation.leader_accel_max] if follow else []), dtype=float)
        self.A0, self.K, self.E, self.C, self.F, self.bounds = A0, K, E, C, F, bounds
        self.T = float(period_s)
        I2 = np.eye(2 * M)
        self.M1, self.M2 = A0 + K, A0 @ K / 2
        self.Ad = I2 + self.T * self.M1 + self.T**2 * self.M2
        self.G0, self.G1 = (I2 + self.T * A0) @ E, -A0 @ E
        self.edges = tuple(edges)

    def rows(self, theta: np.ndarray) -> np.ndarray:
        """``C M(θ)`` for every phase, ``(len(θ), n, 2M)``."""
        th = np.asarray(theta, dtype=float)[:, None, None]
        return self.C[None] + th * (self.C @ self.M1)[None] + th**2 * (self.C @ self.M2)[None]


def sampled_model(formation: Formation, period_s: float,
                  tracking: tuple[float, float] | None = None) -> SampledModel:
    """The sampled-data model (see :class:`SampledModel`)."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise CertificationError(f"sampled: period must be > 0, got {period_s!r}")
    return SampledModel(formation, period_s, tracking)


def _abs_affine(a: np.ndarray, b: np.ndarray, T: float) -> np.ndarray:
    """``∫₀^T |a + bσ| dσ``, elementwise (closed form)."""
    end = a + b * T
    same = a * end >= 0
    safe = np.where(same, 1.0, np.abs(b))
    return np.where(same, np.abs(a + end) * T / 2, (a * a + end * end) / (2 * safe))


def _series(model: SampledModel, theta: np.ndarray) -> dict[str, np.ndarray]:
    """``Σ_m`` of the closed-form ℓ1 integrals, with proven tail bounds."""
    Ad, T = model.Ad, model.T
    rad = float(np.max(np.abs(np.linalg.eigvals(Ad)))) if Ad.size else 0.0
    if rad >= 1.0:
        raise CertificationError(
            f"sampled: the loop sampled every {T:g} s is unstable (spectral radius "
            f"{rad:.6g} >= 1 of the one-period map); expected a shorter [controller] "
            f"period_s or softer gains")
    rows = {"y": model.rows(theta), "m1": (model.C @ model.M1)[None],
            "m2": (model.C @ model.M2)[None], "f": model.F[None]}
    acc = {k: np.zeros((r.shape[0], r.shape[1], model.E.shape[1])) for k, r in rows.items()}
    # ‖A_d^j‖ ≤ √κ(P) γ^j from A_dᵀ P A_d − P = −I, so Σ_j ‖A_d^j‖ ≤ S = √κ/(1 − γ) and
    # the tail past m is at most ‖A_d^m‖ S.
    P = scipy.linalg.solve_discrete_lyapunov(Ad.T, np.eye(Ad.shape[0]))
    lam = np.linalg.eigvalsh((P + P.T) / 2)
    gamma = math.sqrt(max(0.0, 1.0 - 1.0 / lam[-1]))
    S = math.sqrt(lam[-1] / lam[0]) / (1.0 - gamma)
    g_int = T * np.maximum(np.linalg.norm(model.G0, axis=0),
                           np.linalg.norm(model.G0 + T * model.G1, axis=0))  # ∫‖g_j‖
    row_norm = {k: np.linalg.norm(r, axis=2).max(axis=0) for k, r in rows.items()}  # (n,)
    K = model.bounds
    nx = Ad.shape[0]
    # Periods are summed in blocks of B: PB[b] = A_d^b, one vectorised pass per block.
    B = 64
    PB = np.empty((B, nx, nx))
    PB[0] = np.eye(nx)
    for b in range(1, B):
        PB[b] = PB[b - 1] @ Ad
    AdB = PB[-1] @ Ad
    G = np.concatenate([model.G0, model.G1], axis=1)
    PBG = PB @ G  # (B, nx, 2C)
    nC = model.E.shape[1]
    Pm = np.eye(nx)
    m = 0
    while True:
        V = Pm @ PBG  # (B, nx, 2C): A_d^(m+b) [G0 G1]
        for k, r in rows.items():
            a = np.matmul(r[None], V[:, None, :, :nC])  # (B, θ, n, C)
            bb = np.matmul(r[None], V[:, None, :, nC:])
            acc[k] += _abs_affine(a, bb, T).sum(axis=0)
        m += B
        Pm = Pm @ AdB
        tail_sum = float(np.linalg.norm(Pm, 2)) * S
        tail = {k: tail_sum * np.outer(row_norm[k], g_int) for k in rows}  # (n, C)
        y_now = (acc["y"] @ K).max(axis=0)
        if np.all(tail["y"] @ K <= _TAIL_RTOL * np.maximum(y_now, 1e-300)) and \
                np.all(tail["f"] @ K <= _TAIL_RTOL * np.maximum((acc["f"][0] @ K), 1e-300)):
            break
        if m >= _MAX_PERIODS:
            raise CertificationError(
                f"sampled: the series did not converge within {_MAX_PERIODS} periods "
                f"(slowest one-period decay {rad:.9f}); expected faster decaying gains")
    return {**{k: v for k, v in acc.items()}, **{f"tail_{k}": v for k, v in tail.items()},
            "periods": np.array(m)}


def sampled_bounds(model: SampledModel, rtol: float = _RTOL) -> dict[str, np.ndarray]:
    """Lower and upper bounds on each robot's worst-case deviation and held feedback."""
    T, K = model.T, model.bounds
    s = (model.C @ model.A0 @ model.E)  # this period's kernel slope c_i A₀ E_j, (n, C)
    points = 33
    while True:
        theta = np.linspace(0.0, T, points)
        res = _series(model, theta)
        lam = res["y"] + np.abs(s)[None] * (theta**2 / 2)[:, None, None]  # (θ, n, C)
        per_theta = lam @ K  # (θ, n)
        lower = per_theta.max(axis=0)
        # d/dθ Λ ≤ |s| θ + Σ ∫|C(M1 + 2θ M2) A_d^m g|: a Lipschitz constant over [0, T].
        lip = (np.abs(s) * T + res["m1"][0] + res["tail_m1"]
               + 2 * T * (res["m2"][0] + res["tail_m2"])) @ K
        upper = lower + (res["tail_y"] @ K) + lip * (T / (points - 1)) / 2
        if np.all(upper - lower <= rtol * lower + 1e-15) or points >= 1025:
            break
        # the grid the Lipschitz margin needs, from this pass's constants (one more pass)
        need = lip * T / (2 * np.maximum(rtol * lower - (upper - lower - lip * T
                                                         / (points - 1) / 2), 1e-300))
        points = int(min(1025, max(2 * points - 1, math.ceil(float(need.max())) + 2)))
    held = (res["f"][0] + res["tail_f"]) @ K
    return {"lower": lower, "upper": upper, "held_feedback": held,
            "theta_worst": theta[per_theta.argmax(axis=0)], "phases": np.array(points),
            "periods": res["periods"]}


def certify_sampled(formation: Formation, period_s: float,
                    tracking: tuple[float, float] | None = None) -> Certificate:
    """Certified regions of the sampled-data loop at controller period ``period_s``.

    With ``tracking`` (the leader's gains) the regions are around the reference
    ``r_ref + D_i`` and the leader's radius is its tube; otherwise around the leader.
    ``accel_bound`` bounds each robot's applied acceleration: held feedback, ``K_i``,
    and the plan's ``a_max`` where it is applied (the leader; every robot in broadcast).
    """
    model = sampled_model(formation, period_s, tracking)
    n, ld = formation.n, formation.leader_index
    # Pairs are more outputs of the same loop: (r_a − r_b) − d_ab = ŷ_a − ŷ_b.
    ia, ib = np.triu_indices(n, 1) if n <= _PAIR_ROWS_MAX_ROBOTS else (np.zeros(0, int),) * 2
    model.C = np.concatenate([model.C, model.C[ia] - model.C[ib]])
    b = sampled_bounds(model)
    own = {(int(a), int(c)): (float(b["upper"][n + k]), float(b["lower"][n + k]))
           for k, (a, c) in enumerate(zip(ia, ib, strict=True))}
    b = {k: (v[:n] if k in ("lower", "upper", "theta_worst") else v) for k, v in b.items()}
    a_max = formation.leader_accel_max
    K = np.array([r.disturbance for r in formation.robots], dtype=float)
    ff = np.full(n, a_max if formation.mode == "broadcast" else 0.0)
    ff[ld] = a_max
    accel = b["held_feedback"] + K + ff
    names = formation.names
    data = {"sampled": {
        "period_s": float(period_s),
        "tracking": None if tracking is None else {"kp": tracking[0], "kd": tracking[1]},
        "rtol": _RTOL, "phases": int(b["phases"]), "periods_summed": int(b["periods"]),
        "lower": dict(zip(names, b["lower"].tolist(), strict=True)),
        "theta_worst_s": dict(zip(names, b["theta_worst"].tolist(), strict=True)),
    }}
    return Certificate(
        method="exact", mode=formation.mode, names=names,
        radius=tuple(b["upper"].tolist()), lower_bound=tuple(b["lower"].tolist()),
        accel_bound=tuple(accel.tolist()),
        offset_from_leader=tuple(map(tuple, formation.offsets_from_leader().tolist())),
        body_radius=tuple(formation.body_radii().tolist()),
        pairs=pair_bounds(formation, b["upper"], own),
        assumptions=(
            "the formation starts in perfect formation at rest",
            f"every feedback is computed every {period_s:g} s from the sampled state and "
            f"held (zero-order hold); disturbances act in continuous time",
            "radius = sup over the phase of sum_j K_j ||kernel_ij||_1 of the sampled-data "
            "loop: closed-form per period, phase grid + Lipschitz bound, Lyapunov tail; "
            "floating-point rounding is not bounded",
            *(() if tracking is None else (
                "the leader tracks a reference integrated exactly with the planner's "
                "acceleration; radii are around r_ref + D_i",)),
        ),
        data=data,
    )
