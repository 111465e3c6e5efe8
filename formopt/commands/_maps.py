"""What ``formopt flo`` and ``formopt navfn`` compute from: a map + formation, or a scenario.

``MAP --formation F.toml`` certifies the formation as written; ``SCENARIO.toml`` takes
the map, formation, certification method, goal and robot model from the scenario and
goes through :func:`formopt.pipeline.leader_maps` exactly as ``formopt run`` does (the
true map, unicycle bodies grown by their offset), so the FLO and NF shown are the run's.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formopt.exceptions import ScenarioError

__all__ = ["Inputs", "is_scenario", "load_inputs"]

DEFAULT_METHOD = "exact"


@dataclass(frozen=True)
class Inputs:
    """The grid, formation (or none), method, goal and robot model of a flo/navfn call."""

    grid: Any
    formation: Any | None
    method: str
    goal: np.ndarray | None
    robot: Any | None
    scenario: Any | None


def is_scenario(path: str | Path) -> bool:
    """Whether the positional argument names a scenario file (``.toml``)."""
    return Path(path).suffix.lower() == ".toml"


def load_inputs(args: argparse.Namespace, command: str) -> Inputs:
    """Read the command's inputs; refuse options that a scenario already defines.

    Raises
    ------
    ScenarioError
        ``--formation``, ``--goal`` or ``--resolution`` given with a scenario, or
        ``--formation`` missing with a map (``flo``).
    """
    method = getattr(args, "method", None)
    goal = getattr(args, "goal", None)
    if is_scenario(args.map):
        from formopt.pipeline import true_grid
        from formopt.scenario import load_scenario

        for flag, value in (("--formation", args.formation), ("--goal", goal),
                            ("--resolution", args.resolution)):
            if value is not None:
                raise ScenarioError(f"{command}: {flag} is taken from the scenario "
                                    f"{args.map}; expected it only with a MAP")
        sc = load_scenario(args.map)
        return Inputs(true_grid(sc.grid), sc.formation, method or sc.certify_method,
                      np.asarray(sc.goal, dtype=float), sc.robot, sc)
    from formopt.grid import load_map

    if command == "flo" and args.formation is None:
        raise ScenarioError("flo: expected --formation F.toml with a MAP (or a SCENARIO.toml)")
    if command == "navfn" and goal is None:
        raise ScenarioError("navfn: expected --goal X Y with a MAP (or a SCENARIO.toml)")
    grid = load_map(args.map, args.resolution)
    formation = None
    if args.formation is not None:
        from formopt.formation import load_formation

        formation = load_formation(args.formation)
    return Inputs(grid, formation, method or DEFAULT_METHOD,
                  None if goal is None else np.asarray(goal, dtype=float), None, None)
