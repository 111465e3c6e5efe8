"""What every planner kind shares: the maps it reads, the step it returns, its protocol.

:class:`Planner` is the interface the closed loop uses (``step``, ``with_maps``); the
three kinds (:mod:`~formopt.planner.discrete`, :mod:`~formopt.planner.continuous`,
:mod:`~formopt.planner.classic`) implement it independently, composing the shared
:class:`~formopt.planner.window.Window` rather than inheriting from each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from formopt.exceptions import InfeasibleError

if TYPE_CHECKING:
    from formopt.navfn import CellInterpolant
    from formopt.planner.config import PlannerConfig
    from formopt.planner.problem import Problem

__all__ = ["FreeMap", "NavField", "PlanStep", "Planner", "leader_state"]


class FreeMap(Protocol):
    """The FLO as the planner reads it (e.g. :class:`formopt.flo.LeaderObstacleMap`)."""

    @property
    def free(self) -> np.ndarray:
        """bool (rows, cols): cells the leader may occupy (closed cells)."""
        ...


class NavField(Protocol):
    """The NF as the planner reads it (:class:`formopt.navfn.NavigationFunction`)."""

    @property
    def values(self) -> np.ndarray:
        """float (rows, cols): path length to the goal, m (``inf`` unreachable)."""
        ...

    @property
    def free(self) -> np.ndarray:
        """bool (rows, cols): cells the NF was computed over."""
        ...

    @property
    def resolution_m(self) -> float:
        """Cell side, m."""
        ...

    @property
    def origin_xy(self) -> tuple[float, float]:
        """Lower-left corner of the grid, m."""
        ...

    @property
    def goal_xy(self) -> tuple[float, float]:
        """The goal, m."""
        ...

    def restricted(self, free: np.ndarray | None = None) -> CellInterpolant:
        """The bilinear interpolant on the reachable cells also in ``free``."""
        ...


@dataclass(frozen=True, eq=False)
class PlanStep:
    """The command of one control period and the checked plan it belongs to.

    Attributes
    ----------
    accel : float (2,)
        Leader acceleration, m/s², constant over the whole control period.
    accel_duration_s : float
        Always the control period (plans brake to rest exactly at a period's end).
    plan_positions : float (K, 2)
        Samples of the whole checked continuous path (arc, then braking to rest).
    stop_position : float (2,)
        Where the plan comes to rest.
    value : float
        ``V`` at rest of the applied plan, ``(kp/2)·NF(stop)``.
    discrete_value : float
        Best value among the sampled admissible candidates.
    continuous_value : float
        Value of the NLP's solution (before the fallback decision); NaN if none.
    solve_s : float
        Wall time of this step, s.
    fallback : bool
        The continuous planner applied another admissible plan than its NLP's solution
        (solver failure, check failure, or a worse value); always False for the others.
    candidates, admissible : int
        Candidates considered and how many were found admissible (the discrete search
        checks paths in order of value and stops at the first admissible one, so this
        is at least 1, not the full count; ``evaluate(best_only=False)`` gives that).
    fallback_reason : str
        Continuous planner: ``""`` (its NLP's plan), ``"solver"`` (the NLP failed),
        ``"check:bounds"``, ``"check:path"``, ``"check:value"`` (the exact check rejected
        every iterate, for that reason), ``"worse"`` (the shifted previous plan scored
        better), or ``"terminal"`` (resting in the goal's cell: not a fallback).
    nlp_s : float
        Wall time of the NLP solves alone (continuous planner), s; NaN otherwise.
    """

    accel: np.ndarray
    accel_duration_s: float
    plan_positions: np.ndarray
    stop_position: np.ndarray
    value: float
    discrete_value: float
    continuous_value: float
    solve_s: float
    fallback: bool
    candidates: int
    admissible: int
    fallback_reason: str = ""
    nlp_s: float = float("nan")

    def accel_at(self, t_s: float) -> np.ndarray:
        """Acceleration ``t_s`` seconds into the control period."""
        return self.accel if t_s < self.accel_duration_s else np.zeros(2)


@runtime_checkable
class Planner(Protocol):
    """A leader planner: built once for its maps, then one :meth:`step` per period.

    The state of a step is the leader's ``(position, velocity)``; the only memory a
    planner keeps between steps is its previous plan (:attr:`previous`).
    """

    kind: str
    config: PlannerConfig
    problem: Problem
    previous: PlanStep | None

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Plan from the leader state; return the command for the next period."""
        ...

    def with_maps(self, flo: FreeMap, nf: NavField) -> Planner:
        """The same planner on changed maps, keeping what it may still trust."""
        ...


def leader_state(position: Any, velocity: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(position, velocity)`` as finite float (2,) arrays, or InfeasibleError."""
    try:
        r = np.asarray(position, dtype=float).reshape(2)
        v = np.asarray(velocity, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise InfeasibleError(
            f"planner: expected the leader state as two (x, y) pairs, got "
            f"{position!r}, {velocity!r}"
        ) from None
    if not (np.isfinite(r).all() and np.isfinite(v).all()):
        raise InfeasibleError(
            f"planner: expected a finite leader state, got {r.tolist()}, {v.tolist()}"
        )
    return r, v
