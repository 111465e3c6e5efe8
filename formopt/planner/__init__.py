"""Convergent dynamic window planners for the formation's leader (paper Sec. III).

``make_planner(config, flo, nf)`` builds one of three planners sharing one problem
definition (:mod:`formopt.planner.problem`): ``discrete`` (sampled window), ``continuous``
(CasADi NLP warm-started from the discrete best, re-checked exactly) and ``classic``
(Fox–Burgard–Thrun objective, for comparison).
"""

from __future__ import annotations

from typing import Any

from formopt.planner.classic import ClassicPlanner
from formopt.planner.config import KINDS, SOLVERS, PlannerConfig
from formopt.planner.discrete import DiscretePlanner, PlanStep, sample_window
from formopt.planner.problem import (
    CellNavigation,
    Evaluation,
    Problem,
    braking_command,
    check_consistency,
    check_reachable,
    nf_lipschitz,
)
from formopt.planner.rollout import Rollout, advance, rollout

__all__ = [
    "KINDS",
    "SOLVERS",
    "CellNavigation",
    "ClassicPlanner",
    "DiscretePlanner",
    "Evaluation",
    "PlanStep",
    "Planner",
    "PlannerConfig",
    "Problem",
    "Rollout",
    "advance",
    "braking_command",
    "check_consistency",
    "check_reachable",
    "make_planner",
    "nf_lipschitz",
    "rollout",
    "sample_window",
]

Planner = DiscretePlanner  # the common interface: step(), with_maps(), previous, problem


def make_planner(config: PlannerConfig, flo: Any, nf: Any) -> DiscretePlanner:
    """Build the planner ``config.kind`` once for the maps ``flo`` and ``nf``.

    Raises
    ------
    InfeasibleError
        If ``a_max < (kp/2)·G``, ``G`` the NF's slope on the cell graph
        (:func:`nf_lipschitz`).
    """
    if config.kind == "classic":
        return ClassicPlanner(config, flo, nf)
    if config.kind == "continuous":
        from formopt.planner.continuous import ContinuousPlanner

        return ContinuousPlanner(config, flo, nf)
    return DiscretePlanner(config, flo, nf)
