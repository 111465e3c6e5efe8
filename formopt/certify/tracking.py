"""The leader's tracking loop: exact ℓ1 norms of one PD edge, in closed form.

The leader tracks a reference (virtual leader) ``r_ref`` that the planner integrates
exactly with its own acceleration; with ``u_1 = a_plan − kp e − kd ė + w_1`` the
tracking error ``e = r_1 − r_ref`` obeys ``ë = −kp e − kd ė + w_1``, the error dynamics
of one PD edge (``docs/theory/disturbed-leader.md``). With ``G(s) = 1/(s² + kd s + kp)``
and impulse response ``g``:

- position ``e = G w``: worst case ``K ‖g‖₁`` (the tube radius ρ₁),
- velocity ``ė = s G w``: ``K ‖ġ‖₁``,
- acceleration ``ë = s² G w``: ``s²G ↔ δ + g̈``, so ``K (1 + ‖g̈‖₁)``; the leader's
  actual acceleration is ``a_plan + ë``.

Each of ``g, ġ, g̈`` is ``e^{−αt}(A cos ωt + B sin ωt)`` (under-damped) or a sum of two
decaying exponentials (over-/critically damped) with a closed-form antiderivative, so
``∫|f|`` is the sum of ``|F(t_{k+1}) − F(t_k)|`` between the zeros of ``f``: finitely many
zeros when over-damped, equally spaced zeros with a geometric ratio ``e^{−απ/ω}`` when
under-damped. The 2-D bound equals the scalar one (the response is ``g·I₂``; see
:mod:`formopt.certify.dynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["DEFAULT_LEADER_KP", "DEFAULT_LEADER_KD", "TrackingBounds", "edge_l1",
           "tracking_bounds", "leader_gains", "leader_tracking"]

#: Default tracking gains of a disturbed leader whose formation entry sets none:
#: critically damped at ω = 2 rad/s (ρ₁ = K₁/4, acceleration gain 1 + 1 + 2e⁻²).
DEFAULT_LEADER_KP = 4.0
DEFAULT_LEADER_KD = 4.0

# Relative size of kd² − 4 kp below which the roots count as double: the norms are
# analytic in (kp, kd), so the critical formula's error is of the same relative order.
_CRITICAL_RTOL = 1e-12


def _l1_oscillating(alpha: float, w: float, A: float, B: float) -> float:
    """``∫₀^∞ |e^{−αt}(A cos ωt + B sin ωt)| dt`` for ``α, ω > 0``."""
    den = alpha * alpha + w * w
    P, Q = -(alpha * A + w * B) / den, (w * A - alpha * B) / den

    def F(t: float) -> float:  # antiderivative, F(∞) = 0
        return math.exp(-alpha * t) * (P * math.cos(w * t) + Q * math.sin(w * t))

    # f = R e^{−αt} cos(ωt − φ): zeros at ωt = φ + π/2 + kπ; f(t + π/ω) = −e^{−απ/ω} f(t).
    phi = math.atan2(B, A)
    t0 = math.fmod(phi + math.pi / 2, math.pi)
    t0 = (t0 + math.pi if t0 < 0 else t0) / w
    half = math.pi / w
    ratio = math.exp(-alpha * half)
    return abs(F(t0) - F(0.0)) + abs(F(t0 + half) - F(t0)) / (1.0 - ratio)


def _l1_exponentials(terms: list[tuple[float, float, float]]) -> float:
    """``∫₀^∞ |Σ (c + d t) e^{−λt}| dt`` for at most two terms, ``λ > 0``."""

    def F(t: float) -> float:
        return sum(-math.exp(-lam * t) * (c / lam + d / lam**2 + d * t / lam)
                   for c, d, lam in terms)

    zeros: list[float] = []
    if len(terms) == 1:
        c, d, _ = terms[0]
        if d != 0 and -c / d > 0:
            zeros.append(-c / d)
    else:
        (c1, _, l1), (c2, _, l2) = terms
        if c1 != 0 and -c2 / c1 > 0:
            t = math.log(-c2 / c1) / (l2 - l1)
            if t > 0:
                zeros.append(t)
    pts = [0.0, *zeros]
    total = sum(abs(F(b) - F(a)) for a, b in zip(pts[:-1], pts[1:], strict=True))
    return total + abs(F(pts[-1]))  # F(∞) = 0


def edge_l1(kp: float, kd: float, derivative: int) -> float:
    """``‖dᵏg/dtᵏ‖₁`` of ``G = 1/(s² + kd s + kp)`` for ``k = derivative ∈ {0, 1, 2}``.

    For ``k = 2`` this is the function part only (``s²G ↔ δ + g̈``: add 1 for the atom).
    """
    if not (math.isfinite(kp) and math.isfinite(kd) and kp > 0 and kd > 0):
        raise CertificationError(
            f"tracking: expected finite gains kp, kd > 0, got kp={kp!r}, kd={kd!r}")
    if derivative not in (0, 1, 2):
        raise CertificationError(f"tracking: derivative must be 0, 1 or 2, got {derivative!r}")
    alpha = kd / 2
    disc = kd * kd - 4 * kp
    if disc < -_CRITICAL_RTOL * kd * kd:
        w = math.sqrt(-disc) / 2
        # g = e^{−αt} sin(ωt)/ω and its derivatives, as (A cos + B sin) coefficients.
        A, B = 0.0, 1.0 / w
        for _ in range(derivative):
            A, B = -alpha * A + w * B, -alpha * B - w * A
        return _l1_oscillating(alpha, w, A, B)
    if disc <= _CRITICAL_RTOL * kd * kd:
        lam = alpha  # g = t e^{−λt}; (c + d t)' = (d − λc) − λ d t
        c, d = 0.0, 1.0
        for _ in range(derivative):
            c, d = d - lam * c, -lam * d
        return _l1_exponentials([(c, d, lam)])
    root = math.sqrt(disc) / 2
    l1, l2 = alpha - root, alpha + root  # g = (e^{−l1 t} − e^{−l2 t})/(l2 − l1)
    c1, c2 = 1.0 / (l2 - l1), -1.0 / (l2 - l1)
    for _ in range(derivative):
        c1, c2 = -l1 * c1, -l2 * c2
    return _l1_exponentials([(c1, 0.0, l1), (c2, 0.0, l2)])


@dataclass(frozen=True)
class TrackingBounds:
    """Certified bounds of a leader tracking its reference under ``‖w_1‖ ≤ K``.

    Attributes
    ----------
    kp, kd, disturbance : float
        Tracking gains and the leader's disturbance bound ``K``.
    radius : float
        ``ρ₁ = K ‖g‖₁``: the tube radius around the reference, m.
    speed : float
        ``K ‖ġ‖₁``: bound on ``‖ṙ_1 − ṙ_ref‖``, m/s.
    accel_gain : float
        ``1 + ‖g̈‖₁``: the ℓ1 norm of ``s²G``.
    accel : float
        ``accel_gain · K``: bound on ``‖r̈_1 − a_plan‖``, m/s² (the leader's acceleration
        channel beyond the plan, seen by its children).
    """

    kp: float
    kd: float
    disturbance: float
    radius: float
    speed: float
    accel_gain: float
    accel: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready fields."""
        return {"kp": self.kp, "kd": self.kd, "disturbance": self.disturbance,
                "radius": self.radius, "speed": self.speed, "accel_gain": self.accel_gain,
                "accel": self.accel}


def tracking_bounds(kp: float, kd: float, disturbance: float) -> TrackingBounds:
    """Tube radius, speed and acceleration bounds of the leader's tracking loop."""
    K = float(disturbance)
    if not (math.isfinite(K) and K >= 0):
        raise CertificationError(f"tracking: disturbance must be finite and >= 0, got {K!r}")
    gain = 1.0 + edge_l1(kp, kd, 2)
    return TrackingBounds(float(kp), float(kd), K, K * edge_l1(kp, kd, 0),
                          K * edge_l1(kp, kd, 1), gain, K * gain)


def leader_gains(formation: Formation) -> tuple[float, float]:
    """The leader's tracking gains: its formation entry's ``kp, kd`` or the defaults."""
    r = formation.leader
    kp = DEFAULT_LEADER_KP if math.isnan(r.kp) else float(r.kp)
    kd = DEFAULT_LEADER_KD if math.isnan(r.kd) else float(r.kd)
    return kp, kd


def leader_tracking(formation: Formation, disturbed: bool) -> TrackingBounds | None:
    """The leader's tracking bounds, or ``None`` when it needs no tracking loop.

    ``disturbed``: the disturbance model acts (not ``none``). With ``K_1 = 0`` or no
    disturbance the leader is its own reference, driven open loop as in the paper.
    """
    K = formation.leader.disturbance
    if not disturbed or K == 0:
        return None
    return tracking_bounds(*leader_gains(formation), K)
