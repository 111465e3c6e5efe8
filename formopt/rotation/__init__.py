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

import importlib
from typing import Any

# Lazy: a scenario with [formation_motion] imports formopt.rotation.motion, and every
# `formopt run` checks for one; neither should pay for certify/scipy imports.
_WHERE = {
    "FormationMotion": "motion", "motion_from_mapping": "motion",
    "RotatingCertificate": "certify", "certify_rotating": "certify",
    "offset_rate_bounds": "certify", "LiftedFLO": "lifted", "lifted_obstacles": "lifted",
}

__all__ = list(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"formopt.rotation.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'formopt.rotation' has no attribute {name!r}")
