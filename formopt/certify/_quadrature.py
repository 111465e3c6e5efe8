"""Proven bounds on ``∫|g|`` over one sampling interval, shared by ``exact`` and ``pairs``.

On ``[t, t + h]`` the caller knows ``g`` at both ends, the exact integral ``Δs = ∫ g``
and ``M₂ ≥ sup |g''|``. If ``g`` provably keeps its sign (linear interpolant ``ℓ`` of one
sign and ``min |g| > h² M₂ / 8``), ``∫|g| = |Δs|``; otherwise
``∫|g| ≤ ∫|ℓ| + ∫|g - ℓ| ≤ ∫|ℓ| + h³ M₂ / 12``. ``|Δs| ≤ ∫|g|`` always.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["interval_l1", "norm2_bound", "witness_segments"]


def interval_l1(a: np.ndarray, b: np.ndarray, ds: np.ndarray, m2: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(|Δs|, upper)``: lower and upper bounds on ``∫|g|`` over the interval (elementwise).

    ``a``, ``b``: ``g`` at the interval's ends; ``ds``: ``∫ g``; ``m2 ≥ sup |g''|``.
    """
    same = a * b > 0
    absa, absb = np.abs(a), np.abs(b)
    denom = absa + absb
    with np.errstate(invalid="ignore", divide="ignore"):
        lin = np.where(same, 0.5 * h * denom,
                       np.where(denom > 0, 0.5 * h * (a * a + b * b) / denom, 0.0))
    certified = same & (np.minimum(absa, absb) > h * h * m2 / 8.0)
    ads = np.abs(ds)
    return ads, np.where(certified, ads, np.maximum(ads, lin + h**3 * m2 / 12.0))


def norm2_bound(M) -> float:
    """``‖M‖₂ ≤ √(‖M‖₁ ‖M‖_∞)``, cheap and rigorous (dense or sparse ``M``)."""
    absm = abs(M)
    return math.sqrt(float(absm.sum(0).max()) * float(absm.sum(1).max()))


def witness_segments(switches: list[tuple[float, float]], horizon: float
                     ) -> list[tuple[float, float, float]]:
    """Forward-time bang-bang segments ``(t0, t1, sign)`` from a response's sign changes.

    ``switches`` lists ``(t, new sign of Δs)`` along the impulse response; response time
    ``τ`` is driven by the disturbance at ``horizon - τ`` (convolution), so the segment
    of the response ``[t_a, t_b]`` is ``[horizon - t_b, horizon - t_a]``.
    """
    segs = []
    for idx, (t0, s) in enumerate(switches):
        t1 = switches[idx + 1][0] if idx + 1 < len(switches) else horizon
        segs.append((horizon - t1, horizon - t0, s))
    segs.sort()
    return segs
