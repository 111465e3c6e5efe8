"""Leader-only closed loop: exact double-integrator integration of the planner's commands."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from formopt.planner.interface import PlanStep

__all__ = ["Rollout", "advance", "rollout"]


def advance(
    position: np.ndarray, velocity: np.ndarray, plan: PlanStep, period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """State after one control period under ``plan`` (constant accel, then zero)."""
    tau = min(plan.accel_duration_s, period_s)
    u = plan.accel
    r = position + velocity * tau + 0.5 * u * tau**2
    v = velocity + u * tau
    rest = period_s - tau
    return r + v * rest, v


@dataclass(frozen=True, eq=False)
class Rollout:
    """A leader-only run: states at every control step and the plans applied."""

    positions: np.ndarray  # (K+1, 2)
    velocities: np.ndarray  # (K+1, 2)
    values: np.ndarray  # (K+1,) V(x) along the run
    plans: tuple[PlanStep, ...]
    reached: bool
    steps_to_goal: int | None


def rollout(
    planner: Any,
    start: Any,
    goal: Any,
    steps: int,
    *,
    goal_tolerance_m: float,
    start_velocity: Any = (0.0, 0.0),
) -> Rollout:
    """Run ``planner`` from rest at ``start`` for up to ``steps`` control periods.

    Stops early once the leader is within ``goal_tolerance_m`` of ``goal`` and at rest
    (speed below 1e-9 m/s: the planner's plans end at exact rest).
    """
    period = planner.config.control_period_s
    r = np.asarray(start, dtype=float).reshape(2).copy()
    v = np.asarray(start_velocity, dtype=float).reshape(2).copy()
    goal = np.asarray(goal, dtype=float).reshape(2)
    pos, vel, plans = [r], [v], []
    reached_at = None
    for k in range(steps):
        if np.hypot(*(r - goal)) <= goal_tolerance_m and np.hypot(*v) < 1e-9:
            reached_at = k
            break
        plan = planner.step(r, v)
        plans.append(plan)
        r, v = advance(r, v, plan, period)
        pos.append(r)
        vel.append(v)
    else:
        if np.hypot(*(r - goal)) <= goal_tolerance_m and np.hypot(*v) < 1e-9:
            reached_at = steps
    positions = np.array(pos)
    velocities = np.array(vel)
    values = planner.problem.clf(positions, velocities)
    return Rollout(positions, velocities, values, tuple(plans), reached_at is not None, reached_at)
