"""One table of planner builders, keyed by kind (:data:`formopt.planner.KINDS`)."""

from __future__ import annotations

from collections.abc import Callable

from formopt.planner.classic import ClassicPlanner
from formopt.planner.config import PlannerConfig
from formopt.planner.discrete import DiscretePlanner
from formopt.planner.interface import FreeMap, NavField, Planner

__all__ = ["BUILDERS", "make_planner"]


def _continuous(config: PlannerConfig, flo: FreeMap, nf: NavField) -> Planner:
    from formopt.planner.continuous import ContinuousPlanner  # casadi: imported on use

    return ContinuousPlanner(config, flo, nf)


BUILDERS: dict[str, Callable[[PlannerConfig, FreeMap, NavField], Planner]] = {
    "discrete": DiscretePlanner,
    "continuous": _continuous,
    "classic": ClassicPlanner,
}


def make_planner(config: PlannerConfig, flo: FreeMap, nf: NavField) -> Planner:
    """Build the planner ``config.kind`` once for the maps ``flo`` and ``nf``.

    Raises
    ------
    InfeasibleError
        If ``a_max < (kp/2)·G``, ``G`` the NF's slope on the cell graph
        (:func:`nf_lipschitz`).
    """
    return BUILDERS[config.kind](config, flo, nf)
