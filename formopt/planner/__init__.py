"""Convergent dynamic window planners for the formation's leader (paper Sec. III).

``make_planner(config, flo, nf)`` builds one of three :class:`Planner` implementations
sharing one problem definition (:mod:`formopt.planner.problem`) and one sampled window
(:mod:`formopt.planner.window`): ``discrete`` (sampled window), ``continuous``
(receding-horizon CasADi NLP seeded by the discrete best, re-checked exactly) and
``classic`` (Fox–Burgard–Thrun objective, for comparison). The kinds are listed once,
in :data:`KINDS` (with their builders in :data:`BUILDERS`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from formopt.planner.config import KINDS, SOLVERS, PlannerConfig

# Eager: the function `rollout` must shadow the submodule of the same name (cheap: numpy).
from formopt.planner.rollout import Rollout, advance, rollout

if TYPE_CHECKING:  # the rest is imported on first use: `KINDS` must stay cheap to import
    from formopt.planner.builders import BUILDERS, make_planner
    from formopt.planner.classic import ClassicPlanner
    from formopt.planner.discrete import DiscretePlanner
    from formopt.planner.interface import FreeMap, NavField, Planner, PlanStep
    from formopt.planner.problem import (
        Evaluation,
        Problem,
        braking_command,
        cell_interpolant,
        check_consistency,
        check_reachable,
        nf_lipschitz,
    )
    from formopt.planner.window import Window, sample_window

_HOME = {
    "BUILDERS": "builders", "make_planner": "builders",
    "ClassicPlanner": "classic", "DiscretePlanner": "discrete",
    "FreeMap": "interface", "NavField": "interface", "Planner": "interface",
    "PlanStep": "interface",
    "Evaluation": "problem", "Problem": "problem", "braking_command": "problem",
    "cell_interpolant": "problem", "check_consistency": "problem",
    "check_reachable": "problem", "nf_lipschitz": "problem",
    "Window": "window", "sample_window": "window",
}


def __getattr__(name: str) -> Any:
    if name in _HOME:
        return getattr(importlib.import_module(f"formopt.planner.{_HOME[name]}"), name)
    raise AttributeError(f"module 'formopt.planner' has no attribute {name!r}")


__all__ = [
    "BUILDERS",
    "KINDS",
    "SOLVERS",
    "ClassicPlanner",
    "DiscretePlanner",
    "Evaluation",
    "FreeMap",
    "NavField",
    "PlanStep",
    "Planner",
    "PlannerConfig",
    "Problem",
    "Rollout",
    "Window",
    "advance",
    "braking_command",
    "cell_interpolant",
    "check_consistency",
    "check_reachable",
    "make_planner",
    "nf_lipschitz",
    "rollout",
    "sample_window",
]
