"""Certified uncertainty regions of a formation from its gains, tree and bounds.

``certify(formation, method)`` returns a :class:`Certificate`: per robot a disc radius
around its perfect-formation position (paper Def. 2.9), a bound on its commanded
acceleration, the assumptions and the data needed to re-check it. Methods
(:data:`METHODS`, the one list of them):

``paper``
    Example 2.10's Lyapunov argument, generalised to any ``kp, kd > 0``.
``lemma``
    Lemma 2.11's ``√N · M`` composition along each robot's path.
``ellipsoid``
    Smallest invariant ellipsoids (Lyapunov equations + line search).
``exact``
    ``Σ_j K_j ‖g_ij‖₁``: the true worst case, proven within 0.1 %, with a witness.

Each method module owns its ``certify_*`` function and its ``check_*`` re-check; this
package is the only place that lists them. See ``docs/theory/certification.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from types import MappingProxyType
from typing import NamedTuple

from formopt.certify.certificate import (
    ACCEL_ASSUMPTION,
    ACCEL_DEFINITION,
    Certificate,
    PairBound,
    install_checks,
    require_separation,
)
from formopt.certify.dynamics import channel_bounds, error_dynamics, error_model
from formopt.certify.ellipsoid import certify_ellipsoid, check_ellipsoid
from formopt.certify.exact import certify_exact, check_exact
from formopt.certify.lemma import certify_lemma, check_lemma
from formopt.certify.paper import certify_paper, check_paper
from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = [
    "METHODS",
    "MAX_ROBOTS",
    "Method",
    "ACCEL_DEFINITION",
    "ACCEL_ASSUMPTION",
    "Certificate",
    "PairBound",
    "certify",
    "require_separation",
    "error_dynamics",
    "error_model",
    "channel_bounds",
]


class Method(NamedTuple):
    """A certification method: how it certifies and how it re-checks its certificate."""

    certify: Callable[[Formation], Certificate]
    check: Callable[[Certificate], None]


#: The certification methods, loosest first: the one source of truth for their names.
METHODS: MappingProxyType[str, Method] = MappingProxyType({
    "paper": Method(certify_paper, check_paper),
    "lemma": Method(certify_lemma, check_lemma),
    "ellipsoid": Method(certify_ellipsoid, check_ellipsoid),
    "exact": Method(certify_exact, check_exact),
})
install_checks({name: m.check for name, m in METHODS.items()})


#: Largest formation certified (every method; ``pairs`` alone has ``n(n-1)/2`` entries).
#: Measured on the shared 2-core machine: see docs/theory/certification.md, "Limits".
MAX_ROBOTS = 500


def certify(formation: Formation, method: str = "exact") -> Certificate:
    """Certified uncertainty regions of ``formation`` by ``method``.

    Parameters
    ----------
    formation : Formation
    method : {"paper", "lemma", "ellipsoid", "exact"}
        A key of :data:`METHODS`.

    Raises
    ------
    CertificationError
        Unknown method, more than :data:`MAX_ROBOTS` robots, or the method cannot
        certify this formation.
    """
    if not isinstance(formation, Formation):
        raise CertificationError(f"certify: expected a Formation, got {type(formation).__name__}")
    if method not in METHODS:
        raise CertificationError(
            f"certify: method must be one of {', '.join(METHODS)}, got {method!r}"
        )
    if formation.n > MAX_ROBOTS:
        raise CertificationError(
            f"certify: {formation.n} robots is above the supported {MAX_ROBOTS} "
            "(docs/theory/certification.md, Limits)")
    return METHODS[method].certify(formation)
