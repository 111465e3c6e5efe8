"""Discrete convergent dynamic window: sampled accelerations, vectorised exact check."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from formopt.planner.config import PlannerConfig
from formopt.planner.interface import FreeMap, NavField, PlanStep, leader_state
from formopt.planner.problem import Evaluation, Problem
from formopt.planner.window import Window, least_value, sample_window

__all__ = ["PlanStep", "DiscretePlanner", "leader_state", "sample_window"]


class DiscretePlanner:
    """Choose, among sampled admissible candidates, the one with least ``V`` at rest.

    Built once from its config and maps; :meth:`step` needs nothing else. The only
    state is the previous plan (:attr:`previous`).
    """

    kind = "discrete"

    def __init__(
        self,
        config: PlannerConfig,
        flo: FreeMap,
        nf: NavField,
        *,
        problem: Problem | None = None,
        previous: PlanStep | None = None,
    ) -> None:
        self.config = config
        self.window = Window(config, flo, nf, problem=problem)
        self.problem = self.window.problem
        self.previous = previous

    def with_maps(self, flo: FreeMap, nf: NavField) -> DiscretePlanner:
        """The same planner on changed maps, keeping the previous plan.

        The previous plan's braking stays trusted only if no cell became blocked.
        """
        window = self.window.rebased(flo, nf)
        out = DiscretePlanner(self.config, flo, nf, problem=window.problem,
                              previous=self.previous)
        out.window.expected = window.expected
        return out

    def evaluate(
        self, position: np.ndarray, velocity: np.ndarray, *, best_only: bool = True
    ) -> Evaluation:
        """Evaluate the candidates of this step (``best_only``: pruned exact check)."""
        return self.window.evaluate(position, velocity, best_only=best_only)

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Plan from the leader state; return the command for the next period."""
        start = time.perf_counter()
        position, velocity = leader_state(position, velocity)
        ev = self.evaluate(position, velocity)
        plan = Window.plan_step(ev, least_value(ev), time.perf_counter() - start)
        self.previous = plan
        self.window.remember(plan, position, velocity)
        return plan
