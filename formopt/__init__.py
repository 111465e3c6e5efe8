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
from formopt.formation import Formation, Robot, formation_from_mapping, load_formation
from formopt.grid import OccupancyGrid

__version__ = "0.1.0"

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
