"""Formation rotation and expansion (issue 12): the paper's future work, certified.

The perfect formation gets a heading ``θ`` and a scale ``s``: every edge offset is
``d_i(θ, s) = s · R(θ) · d_i⁰``. Modules:

:mod:`formopt.rotation.motion`
    :class:`FormationMotion`, the ``[formation_motion]`` limits, validated.
:mod:`formopt.rotation.certify`
    Certified regions with time-varying offsets (``exact`` method).
:mod:`formopt.rotation.lifted`
    The lifted FLO over ``(x, y, θ[, s])`` bins.

Theory: ``docs/theory/rotation.md``.
"""

from formopt.rotation.certify import RotatingCertificate, certify_rotating, offset_rate_bounds
from formopt.rotation.lifted import LiftedFLO, lifted_obstacles
from formopt.rotation.motion import FormationMotion, motion_from_mapping

__all__ = ["FormationMotion", "motion_from_mapping", "RotatingCertificate", "certify_rotating",
           "offset_rate_bounds", "LiftedFLO", "lifted_obstacles"]
