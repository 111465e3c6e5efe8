"""The classic dynamic window (Fox, Burgard & Thrun, 1997) over the same candidates.

Objective ``α·heading + β·clearance + γ·velocity`` (maximised) with the same exact
safety check (path in FLO-free cells, braking to rest, speed bound) but no ``V̇``
condition and no navigation function: it heads straight for the goal and so can be
trapped by a U-shaped obstacle, which is what the convergent version fixes.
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

__all__ = ["ClassicPlanner", "classic_scores"]


def classic_scores(problem: Problem, ev: Evaluation) -> np.ndarray:
    """Fox–Burgard–Thrun score of each candidate (``-inf`` where unsafe)."""
    cfg = problem.config
    goal = np.asarray(problem.nf.goal_xy, dtype=float)
    v1 = ev.velocity_end
    speed = np.hypot(v1[:, 0], v1[:, 1])
    r1 = ev.nodes[:, cfg.arc_pieces]
    to_goal = goal - r1
    cross = v1[:, 0] * to_goal[:, 1] - v1[:, 1] * to_goal[:, 0]
    dot = (v1 * to_goal).sum(-1)
    angle = np.abs(np.arctan2(cross, dot))
    heading = np.where(speed > 0, 1.0 - angle / np.pi, 0.0)
    clear_map = problem.clearance()
    row, col = problem.cell_index(ev.nodes)
    clearance = np.minimum(clear_map[row, col].min(axis=1), cfg.clearance_cap_m)
    score = (
        cfg.heading_weight * heading
        + cfg.clearance_weight * clearance / cfg.clearance_cap_m
        + cfg.velocity_weight * speed / cfg.speed_max
    )
    return np.where(ev.safe, score, -np.inf)


class ClassicPlanner:
    """Classic DWA: maximise heading, clearance and velocity among safe candidates."""

    kind = "classic"

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField, *,
                 problem: Problem | None = None, previous: PlanStep | None = None) -> None:
        self.config = config
        self.window = Window(config, flo, nf, problem=problem)
        self.problem = self.window.problem
        self.previous = previous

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
        if ev.admissible.any():
            best = int(np.argmax(classic_scores(self.problem, ev)))
        else:
            best = ev.accel.shape[0] - 1
        plan = Window.plan_step(ev, best, time.perf_counter() - start)
        self.previous = plan
        self.window.remember(plan, position, velocity)
        return plan
