"""The classic dynamic window approach (Fox, Burgard & Thrun, 1997), for comparison.

As in PythonRobotics' ``dynamic_window_approach.py`` (the version users copy), adapted
to the point-mass leader:

* **dynamic window**: the velocities reachable in one control period,
  ``v1 = v0 + u·Δt`` with ``‖u‖ ≤ a_max`` (the sampled window of every planner here);
* **objective** (minimised): ``to_goal_gain·|heading error| + speed_gain·(v_max − ‖v1‖)
  + obstacle_gain / clearance``, over the trajectory predicted at constant ``v1`` for
  ``predict_time_s`` (3 s): the heading error is the angle between ``v1`` and the
  direction to the goal from the predicted end, the clearance the smallest distance
  from the predicted trajectory to a FLO cell; a prediction that enters the FLO is
  excluded (PythonRobotics' infinite obstacle cost). Gains 0.15, 1, 1 (its defaults);
* **admissibility** (Fox et al.'s braking-distance condition): the candidate's path
  with braking to rest passes the same exact check as the convergent planners.

No navigation function and no ``V̇`` condition: it heads for the goal and so can be
trapped by a U-shaped obstacle, which is what the convergent planners fix.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from formopt.planner.config import PlannerConfig
from formopt.planner.interface import FreeMap, NavField, PlanStep, leader_state
from formopt.planner.problem import Evaluation, Problem
from formopt.planner.window import Window

__all__ = ["ClassicPlanner", "classic_costs"]


def obstacle_distance(problem: Problem) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest obstacle cell's centre.

    The map's obstacles when the FLO carries its grid (PythonRobotics measures from the
    robot's centre to obstacle points), else the FLO's blocked cells.
    """
    from scipy import ndimage

    grid = getattr(problem.flo, "grid", None)
    occupied = getattr(grid, "occupied", None)
    if occupied is None or np.shape(occupied) != problem.cells.valid.shape:
        return problem.clearance()
    free = ~np.asarray(occupied, dtype=bool)
    return ndimage.distance_transform_edt(np.pad(free, 1))[1:-1, 1:-1] * problem.resolution_m


def classic_costs(problem: Problem, ev: Evaluation,
                  distance: np.ndarray | None = None) -> np.ndarray:
    """The DWA cost of each candidate (``inf`` where unsafe or predicted to collide).

    ``distance``: :func:`obstacle_distance` (computed if not given).
    """
    cfg = problem.config
    goal = np.asarray(problem.nf.goal_xy, dtype=float)
    v1 = ev.velocity_end
    speed = np.hypot(v1[:, 0], v1[:, 1])
    r1 = ev.nodes[:, cfg.arc_pieces]
    steps = max(1, int(round(cfg.predict_time_s / cfg.control_period_s)))
    t = cfg.control_period_s * np.arange(steps + 1)
    traj = r1[:, None, :] + v1[:, None, :] * t[None, :, None]  # (M, P+1, 2)
    to_goal = goal - traj[:, -1]
    err = np.abs(np.arctan2(v1[:, 0] * to_goal[:, 1] - v1[:, 1] * to_goal[:, 0],
                            (v1 * to_goal).sum(-1)))
    err = np.where(speed > 0, err, np.pi)  # no heading at rest
    clear_map = obstacle_distance(problem) if distance is None else distance
    row, col = problem.cell_index(traj)
    inside = problem.point_free(traj).all(axis=1)
    clearance = clear_map[row, col].min(axis=1)
    obstacle = np.where(inside & (clearance > 0), 1.0 / np.maximum(clearance, 1e-300), np.inf)
    cost = (cfg.heading_weight * err + cfg.velocity_weight * (cfg.speed_max - speed)
            + cfg.clearance_weight * obstacle)
    return np.where(ev.safe, cost, np.inf)


class ClassicPlanner:
    """Classic DWA: the least-cost safe candidate of the dynamic window (module doc)."""

    kind = "classic"

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField, *,
                 problem: Problem | None = None, previous: PlanStep | None = None) -> None:
        self.config = config
        self.window = Window(config, flo, nf, problem=problem)
        self.problem = self.window.problem
        self.previous = previous
        self.distance = obstacle_distance(self.problem)

    def with_maps(self, flo: FreeMap, nf: NavField) -> ClassicPlanner:
        """The same planner on changed maps, keeping the previous plan."""
        window = self.window.rebased(flo, nf)
        out = ClassicPlanner(self.config, flo, nf, problem=window.problem,
                             previous=self.previous)
        out.window.expected = window.expected
        return out

    def evaluate(self, position: np.ndarray, velocity: np.ndarray) -> Evaluation:
        """Evaluate every candidate; 'admissible' here means safe (no ``V̇`` condition)."""
        ev = self.window.evaluate(position, velocity, best_only=False)
        return dataclasses.replace(ev, admissible=ev.safe)

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Plan from the leader state; return the command for the next period."""
        start = time.perf_counter()
        position, velocity = leader_state(position, velocity)
        ev = self.evaluate(position, velocity)
        cost = classic_costs(self.problem, ev, self.distance)
        # Nothing predicted collision-free (or nothing safe): keep braking, the
        # always-admissible continuation (the last candidate).
        best = int(np.argmin(cost)) if np.isfinite(cost).any() else ev.accel.shape[0] - 1
        plan = Window.plan_step(ev, best, time.perf_counter() - start)
        self.previous = plan
        self.window.remember(plan, position, velocity)
        return plan
