"""The ``paper`` method: Example 2.10's Lyapunov argument, for any ``kp, kd > 0``.

Per edge, with ``x = (e, ė)`` and input ``u = w_i - v_p`` (``‖u‖ ≤ U``):

* ``V = xᵀPx`` with ``P`` the solution of ``AᵀP + PA = -Q₀``,
  ``Q₀ = [[1, ½], [½, 2]]``. For ``kp = kd = 1`` this is exactly the paper's
  ``V = ½(r+ṙ)ᵀ(r+ṙ) + rᵀr + ṙᵀṙ`` (``P = [[3/2, ½], [½, 3/2]]``); for other gains it is
  the member of the same Lyapunov family with the same decrease ``-xᵀQ₀x``.
* ``V̇ = -xᵀQ₀x + 2xᵀPb·u ≤ -½‖x‖² + ‖2Pb‖ ‖x‖ ‖u‖`` (the paper drops
  ``½‖r+ṙ‖²``: ``Q₀ ⪰ ½I``), so ``V̇ < 0`` once ``‖x‖ > ρ = 2‖2Pb‖U``.
* Hence ``{V ≤ λ_max(P) ρ²}`` is invariant and ``‖e‖ ≤ ‖x‖ ≤ √(λ_max/λ_min) ρ = γ U``.
  For ``kp = kd = 1``: ``λ = 1, 2``, ``‖2Pb‖ = √10``, ``γ = √80 ≈ 8.94``, which the paper
  rounds up to 9; we round ``γ`` up to two significant figures likewise (the unrounded
  value is in the certificate).

Deeper robots: the parent's acceleration ``v_p = -κ_pᵀx_p + w_p`` is a bounded input to
the child's edge, ``‖v_p‖ ≤ K_p + √(level_p · κ_pᵀP_p⁻¹κ_p)`` on the parent's invariant
set; the leader's is its channel bound. Radii add along the path (triangle inequality).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from formopt.certify.certificate import (
    RTOL,
    START_AT_REST,
    Certificate,
    Derived,
    build_certificate,
    evidence,
    fail,
)
from formopt.certify.dynamics import channel_bounds
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["Q0", "DECAY", "EdgeGain", "edge_gain", "round_up", "edge_inputs", "certify_paper",
           "check_paper", "check_edges", "START_IN_LEVEL_SET"]

Q0 = np.array([[1.0, 0.5], [0.5, 2.0]])
DECAY = 0.5  # the paper's constant in V̇ ≤ -½‖x‖² + ...; valid since λ_min(Q0) ≈ 0.79
START_IN_LEVEL_SET = START_AT_REST + ", inside every edge's invariant level set"
_HOW = ("||y_i|| <= sum over the path of gain_paper * input_bound (triangle "
        "inequality); input_bound = K_i + bound on the parent's acceleration")


@dataclass(frozen=True)
class EdgeGain:
    """The Example 2.10 argument for one edge with gains ``kp, kd``.

    ``gain`` = ``γ`` with ``‖x‖ ≤ γ U``; ``level`` = ``λ_max ρ²/U²`` (invariant level per
    unit input squared); ``accel_gain`` = ``sup |κᵀx|`` on that level set per unit input.
    """

    kp: float
    kd: float
    P: np.ndarray
    lam_min: float
    lam_max: float
    pb_norm: float
    gain: float
    level: float
    accel_gain: float

    def to_dict(self) -> dict:
        """JSON-ready re-check data."""
        return {"kp": self.kp, "kd": self.kd, "P": self.P.tolist(), "lambda_min": self.lam_min,
                "lambda_max": self.lam_max, "norm_2Pb": self.pb_norm, "decay": DECAY,
                "gain_unrounded": self.gain, "gain_paper": round_up(self.gain),
                "level_per_unit_input2": self.level}


def edge_gain(kp: float, kd: float) -> EdgeGain:
    """Lyapunov ISS gain of one PD edge (see module doc)."""
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -Q0)
    P = 0.5 * (P + P.T)
    lam = np.linalg.eigvalsh(P)
    if lam[0] <= 0:
        raise CertificationError(f"paper: no Lyapunov function for kp={kp}, kd={kd}")
    pb = float(np.linalg.norm(2 * P[:, 1]))
    rho = pb / DECAY
    gain = math.sqrt(lam[1] / lam[0]) * rho
    level = float(lam[1]) * rho**2
    kappa = np.array([kp, kd])
    accel_gain = math.sqrt(level * float(kappa @ np.linalg.solve(P, kappa)))
    return EdgeGain(kp, kd, P, float(lam[0]), float(lam[1]), pb, gain, level, accel_gain)


def round_up(x: float) -> float:
    """Round ``x > 0`` up to two significant figures (the paper's √80 → 9)."""
    if x <= 0:
        return 0.0
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    up = math.ceil(x / scale)
    value = up * scale
    return value if value >= x else (up + 1) * scale


def edge_inputs(formation: Formation, gain_of) -> tuple[np.ndarray, np.ndarray]:
    """Per robot: bound ``U_i`` on its edge input and bound ``B_i`` on its ``v_i``.

    ``gain_of(i)`` returns the robot's :class:`EdgeGain`. The leader's ``U`` is 0.

    Raises
    ------
    CertificationError
        When the bounds overflow (they grow geometrically with depth: deep chains).
    """
    n = formation.n
    K = channel_bounds(formation)
    U, Bv = np.zeros(n), np.zeros(n)
    parents = formation.parent_indices
    for i in formation.topological_order():
        p = parents[i]
        if p == -1:
            Bv[i] = K[i]
            continue
        U[i] = formation.robots[i].disturbance + Bv[p]
        Bv[i] = formation.robots[i].disturbance + gain_of(i).accel_gain * U[i]
        if not math.isfinite(Bv[i] * gain_of(i).gain * 10.0 * formation.depth(i)):
            raise CertificationError(
                f"paper/lemma: the edge-by-edge bounds overflow at robot "
                f"{formation.names[i]!r} (depth {formation.depth(i)}); use method exact")
    return U, Bv


def _gains(formation: Formation) -> dict[int, EdgeGain]:
    cache: dict[tuple[float, float], EdgeGain] = {}
    out = {}
    for i, r in enumerate(formation.robots):
        if r.parent is not None:
            key = (r.kp, r.kd)
            if key not in cache:
                cache[key] = edge_gain(*key)
            out[i] = cache[key]
    return out


def certify_paper(formation: Formation) -> Certificate:
    """Example 2.10 per edge (gain rounded up as in the paper), radii added along paths."""
    gains = _gains(formation)
    U, Bv = edge_inputs(formation, gains.__getitem__)
    rho = {i: round_up(g.gain) * U[i] for i, g in gains.items()}
    radius = [sum(rho[k] for k in formation.path_to_leader(i)) for i in range(formation.n)]
    data = {
        "edges": {formation.names[i]: {**g.to_dict(), "input_bound": float(U[i]),
                                       "edge_radius": float(rho[i])}
                  for i, g in gains.items()},
    }
    return build_certificate(formation, "paper", radius, Bv,
                             assumptions=(START_IN_LEVEL_SET, _HOW), data=data)


def check_edges(cert: Certificate, formation: Formation) -> tuple[dict, np.ndarray]:
    """Re-derive the per-edge Example 2.10 data shared by ``paper`` and ``lemma``.

    Every follower needs an edge entry with the formation's gains and a ``P`` that
    solves ``AᵀP + PA = -Q₀``; ``γ``, its rounding and the acceleration gain are
    recomputed from ``P``, and the input bounds ``U`` along the tree.

    Returns
    -------
    edges : dict
        Robot index → its data entry (``input_bound`` checked against ``U``).
    v_bound : ndarray (n,)
        Re-derived acceleration bound ``B_i`` of every robot (the leader's channel).
    """
    edges = evidence(cert, "edges")
    parents = formation.parent_indices
    followers = [i for i in range(formation.n) if parents[i] != -1]
    if set(edges) != {formation.names[i] for i in followers}:
        fail(cert, "'edges' must have one entry per follower")
    entries, accel_gain = {}, {}
    for i in followers:
        name, r = formation.names[i], formation.robots[i]
        e = edges[name]
        where = f"edge {name!r}"
        try:
            kp, kd, P = float(e["kp"]), float(e["kd"]), np.asarray(e["P"], dtype=float)
            gain, paper = float(e["gain_unrounded"]), float(e["gain_paper"])
        except (KeyError, TypeError, ValueError):
            fail(cert, f"{where}: kp, kd, P, gain_unrounded or gain_paper missing")
        if (kp, kd) != (r.kp, r.kd) or P.shape != (2, 2) or not np.array_equal(P, P.T):
            fail(cert, f"{where}: gains differ from the formation's or P is not symmetric 2x2")
        A = np.array([[0.0, 1.0], [-kp, -kd]])
        if not np.allclose(A.T @ P + P @ A, -Q0, atol=1e-9):
            fail(cert, f"{where}: P does not solve A^T P + P A = -Q0")
        lam = np.linalg.eigvalsh(P)
        if not lam[0] > 0:
            fail(cert, f"{where}: P is not positive definite")
        rho = float(np.linalg.norm(2 * P[:, 1])) / DECAY
        if not np.isclose(math.sqrt(lam[1] / lam[0]) * rho, gain, rtol=RTOL, atol=0):
            fail(cert, f"{where}: gain {gain} != its re-derivation from P")
        if paper != round_up(gain):
            fail(cert, f"{where}: gain_paper {paper} != gain_unrounded rounded up")
        kappa = np.array([kp, kd])
        accel_gain[i] = math.sqrt(float(lam[1]) * rho**2 * float(kappa @ np.linalg.solve(P, kappa)))
        entries[i] = e
    K = channel_bounds(formation)
    U, Bv = np.zeros(formation.n), np.zeros(formation.n)
    for i in formation.topological_order():
        p = parents[i]
        if p == -1:
            Bv[i] = K[i]
            continue
        U[i] = K[i] + Bv[p]
        Bv[i] = K[i] + accel_gain[i] * U[i]
        if not np.isclose(entries[i].get("input_bound", math.nan), U[i], rtol=RTOL, atol=0):
            fail(cert, f"edge {formation.names[i]!r}: input_bound != its re-derivation "
                 f"{U[i]!r}")
    return entries, Bv


def check_paper(cert: Certificate, formation: Formation) -> Derived:
    """Re-derive a ``paper`` certificate's radii from its data (see :func:`check_edges`)."""
    entries, Bv = check_edges(cert, formation)
    rho = {i: float(e["gain_paper"]) * float(e["input_bound"]) for i, e in entries.items()}
    for i, e in entries.items():
        if not np.isclose(e.get("edge_radius", math.nan), rho[i], rtol=RTOL, atol=0):
            fail(cert, f"edge {formation.names[i]!r}: edge_radius != gain_paper * input_bound")
    radius = [sum(rho[k] for k in formation.path_to_leader(i)) for i in range(formation.n)]
    return Derived(np.array(radius), Bv, None, (START_IN_LEVEL_SET, _HOW))
