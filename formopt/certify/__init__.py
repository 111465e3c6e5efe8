"""Certified uncertainty regions of a formation from its gains, tree and bounds.

``certify(formation, method)`` returns a :class:`Certificate`: per robot a disc radius
around its perfect-formation position (paper Def. 2.9), a bound on its commanded
acceleration, the assumptions and the data needed to re-check it. Methods:

``paper``
    Example 2.10's Lyapunov argument, generalised to any ``kp, kd > 0``.
``lemma``
    Lemma 2.11's ``√N · M`` composition along each robot's path.
``ellipsoid``
    Smallest invariant ellipsoids (Lyapunov equations + line search).
``exact``
    ``Σ_j K_j ‖g_ij‖₁``: the true worst case, proven within 0.1 %, with a witness.

See ``docs/theory/certification.md``.
"""

from __future__ import annotations

from formopt.certify.certificate import ACCEL_DEFINITION, METHODS, Certificate
from formopt.certify.dynamics import channel_bounds, error_dynamics, error_model
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = [
    "METHODS",
    "ACCEL_DEFINITION",
    "Certificate",
    "certify",
    "error_dynamics",
    "error_model",
    "channel_bounds",
]


def certify(formation: Formation, method: str = "exact") -> Certificate:
    """Certified uncertainty regions of ``formation`` by ``method``.

    Parameters
    ----------
    formation : Formation
    method : {"exact", "ellipsoid", "lemma", "paper"}

    Raises
    ------
    CertificationError
        Unknown method, or the method cannot certify this formation.
    """
    if not isinstance(formation, Formation):
        raise CertificationError(f"certify: expected a Formation, got {type(formation).__name__}")
    if method == "exact":
        from formopt.certify.exact import certify_exact

        return certify_exact(formation)
    if method == "ellipsoid":
        from formopt.certify.ellipsoid import certify_ellipsoid

        return certify_ellipsoid(formation)
    if method == "lemma":
        from formopt.certify.lemma import certify_lemma

        return certify_lemma(formation)
    if method == "paper":
        from formopt.certify.paper import certify_paper

        return certify_paper(formation)
    raise CertificationError(
        f"certify: method must be one of {', '.join(METHODS)}, got {method!r}"
    )
