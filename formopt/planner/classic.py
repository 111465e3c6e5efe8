"""The classic dynamic window (Fox, Burgard & Thrun, 1997) over the same candidates.

Objective ``α·heading + β·clearance + γ·velocity`` (maximised) with the same exact
safety check (path in FLO-free cells, braking to rest, speed bound) but no ``V̇``
condition and no navigation function: it heads straight for the goal and so can be
trapped by a U-shaped obstacle, which is what the convergent version fixes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formopt.planner.discrete import DiscretePlanner
from formopt.planner.problem import Evaluation

__all__ = ["ClassicPlanner", "classic_scores"]


def classic_scores(planner: DiscretePlanner, ev: Evaluation, position: np.ndarray) -> np.ndarray:
    """Fox–Burgard–Thrun score of each candidate (``-inf`` where unsafe)."""
    cfg = planner.config
    prob = planner.problem
    goal = np.asarray(planner.problem.nf.goal_xy, dtype=float)
    v1 = ev.velocity_end
    speed = np.hypot(v1[:, 0], v1[:, 1])
    r1 = ev.nodes[:, cfg.arc_pieces]
    to_goal = goal - r1
    cross = v1[:, 0] * to_goal[:, 1] - v1[:, 1] * to_goal[:, 0]
    dot = (v1 * to_goal).sum(-1)
    angle = np.abs(np.arctan2(cross, dot))
    heading = np.where(speed > 0, 1.0 - angle / np.pi, 0.0)
    clear_map = prob.clearance()
    row, col = prob.cell_index(ev.nodes)
    clearance = np.minimum(clear_map[row, col].min(axis=1), cfg.clearance_cap_m)
    score = (
        cfg.heading_weight * heading
        + cfg.clearance_weight * clearance / cfg.clearance_cap_m
        + cfg.velocity_weight * speed / cfg.speed_max
    )
    return np.where(ev.safe, score, -np.inf)


class ClassicPlanner(DiscretePlanner):
    """Classic DWA: maximise heading, clearance and velocity among safe candidates."""

    kind = "classic"

    def evaluate(
        self, position: np.ndarray, velocity: np.ndarray, *, best_only: bool = False
    ) -> Evaluation:
        """Evaluate candidates; 'admissible' here means safe (no ``V̇`` condition)."""
        ev = super().evaluate(position, velocity, best_only=False)
        return dataclasses.replace(ev, admissible=ev.safe)

    def _choose(self, ev: Evaluation, position: np.ndarray) -> int:
        return int(np.argmax(classic_scores(self, ev, position)))
