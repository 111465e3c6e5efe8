"""Why a run did not reach the goal, and a planner run's headline figures (for compare)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["STALL_S", "not_reached_reason", "run_figures"]

# V unchanged (to 1e-9) and the leader at rest for this long counts as a stall.
STALL_S = 2.0


def not_reached_reason(result: Any) -> str | None:
    """``None`` if the run reached the goal, else why not, in one line.

    ``"no admissible candidate in K control steps"`` (the planner had to brake blind),
    ``"stalled: V constant at X for the last T s, at rest D m from the goal"``, or
    ``"still moving at the time limit (S m/s, D m from the goal)"``; otherwise
    ``"at rest D m from the goal at the time limit, V still decreasing"``.
    """
    if result.reached_goal:
        return None
    ld = result.leader_index
    goal = np.asarray(result.scenario.goal, dtype=float)
    dist = float(np.hypot(*(result.positions[-1, ld] - goal)))
    speed = float(np.hypot(*result.velocities[-1, ld]))
    none = int((np.asarray(result.admissible) < 1).sum())
    if none:
        return f"no admissible candidate in {none} control steps"
    values = np.asarray(result.leader_values, dtype=float)
    period = result.scenario.planner.control_period_s
    tail = max(2, int(round(STALL_S / period)))
    tol = result.scenario.goal_tolerance_m
    if speed <= tol:
        last = values[-tail:]
        if values.size >= tail and np.all(np.abs(last - last[-1]) <= 1e-9):
            return (f"stalled: V constant at {last[-1]:.6g} for the last {STALL_S:g} s, "
                    f"at rest {dist:.2f} m from the goal")
        return f"at rest {dist:.2f} m from the goal at the time limit, V still decreasing"
    return f"still moving at the time limit ({speed:.2f} m/s, {dist:.2f} m from the goal)"


def run_figures(result: Any) -> dict[str, Any]:
    """Fallback rate, mean speed and the reason for not reaching the goal, of one run."""
    steps = int(np.asarray(result.fallbacks).size)
    summary = result.summary()
    duration = summary["time_to_goal_s"] or summary["simulated_s"]
    return {
        "fallback_rate": float(np.asarray(result.fallbacks).mean()) if steps else 0.0,
        "mean_speed_m_s": float(summary["path_length_m"] / duration) if duration else 0.0,
        "not_reached_reason": not_reached_reason(result),
    }
