"""formopt: certified obstacle avoidance in formation.

Implements and extends Ögren & Leonard, *Obstacle Avoidance in Formation* (ICRA 2003).
The data flow: ``certify`` (uncertainty regions) → ``flo`` (formation-leader obstacle
map) → ``navfn`` (navigation function) → ``planner`` (convergent dynamic window) →
``simulate`` (closed loop). See ``docs/architecture.md``.
"""

from __future__ import annotations

from formopt.exceptions import (
    CertificationError,
    FormationError,
    FormoptError,
    InfeasibleError,
    MapError,
    ScenarioError,
    SolverError,
)

__version__ = "0.1.0"

# NumPy-backed names load on first use (PEP 562), so ``import formopt`` (and the CLI's
# start-up, which guards Ctrl-C only once its own module runs) stays instant.
_LAZY = {
    "Formation": "formopt.formation",
    "Robot": "formopt.formation",
    "formation_from_mapping": "formopt.formation",
    "load_formation": "formopt.formation",
    "OccupancyGrid": "formopt.grid",
}

__all__ = [
    "__version__",
    "CertificationError",
    "FormationError",
    "FormoptError",
    "InfeasibleError",
    "MapError",
    "ScenarioError",
    "SolverError",
    "Formation",
    "Robot",
    "formation_from_mapping",
    "load_formation",
    "OccupancyGrid",
]


def __getattr__(name: str) -> object:
    """Load the NumPy-backed public names on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'formopt' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
