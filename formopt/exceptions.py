"""Exceptions raised by formopt.

Every error caused by user input derives from :class:`FormoptError`; the command line
prints its message as one line and exits with code 2.
"""

from __future__ import annotations

__all__ = [
    "FormoptError",
    "FormationError",
    "MapError",
    "ScenarioError",
    "InfeasibleError",
    "CertificationError",
    "SolverError",
]


class FormoptError(Exception):
    """Base class of all errors a user can cause (bad file, bad flag, bad value)."""


class FormationError(FormoptError, ValueError):
    """A formation file or :class:`~formopt.formation.Formation` is invalid."""


class MapError(FormoptError, ValueError):
    """A map file cannot be read or does not describe an occupancy grid."""


class ScenarioError(FormoptError, ValueError):
    """A scenario file is invalid (unknown key, wrong type, missing file...)."""


class InfeasibleError(FormoptError, ValueError):
    """The problem is well formed but cannot be solved as posed.

    Examples: the goal lies in an obstacle or in the FLO, or is not connected to the
    start; the leader's acceleration bound cannot decrease the control Lyapunov function.
    """


class CertificationError(FormoptError, ValueError):
    """A certificate cannot be produced for the given formation (e.g. unstable gains)."""


class SolverError(FormoptError, RuntimeError):
    """A numerical solver failed in a way the caller asked to be told about."""
