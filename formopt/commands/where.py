"""``formopt where SCENARIO.toml``: admissible leader starts and goals near a point.

On the FLO ``formopt run`` plans on (true map, the scenario's certification method,
unicycle bodies grown; :func:`formopt.pipeline.leader_maps`), says whether the
scenario's start and goal are admissible (and why not) and lists the nearest admissible
starts (connected to the goal) and goals (connected to the start), :mod:`formopt.where`.
"""

from __future__ import annotations

import argparse
from typing import Any

from formopt.commands._io import print_json
from formopt.exceptions import ScenarioError

__all__ = ["run"]


def _side(flo: Any, names: tuple[str, ...], name: str, xy: Any, other_name: str,
          other: Any, near: Any, count: int, min_margin: float) -> dict[str, Any]:
    from formopt.where import admissible_cell, admissible_near, component_of, endpoint_problem

    problem = endpoint_problem(flo, names, name, xy, other_name, other)
    anchored = admissible_cell(flo, other) is not None
    found = admissible_near(flo, near, component_of(flo, other), count,
                            min_margin_m=min_margin)
    return {
        "xy": [float(v) for v in xy],
        "admissible": problem is None,
        "problem": problem,
        "near": [float(v) for v in near],
        "connected_to": other_name if anchored else "largest free region",
        "candidates": [{"x": c.xy[0], "y": c.xy[1], "distance_m": c.distance_m,
                        "margin_m": c.margin_m} for c in found],
    }


def run(args: argparse.Namespace) -> int:
    """Compute the scenario's FLO, report its start/goal and admissible ones nearby."""
    from formopt.pipeline import leader_maps, true_grid
    from formopt.scenario import load_scenario
    from formopt.where import connected

    if args.count < 1:
        raise ScenarioError(f"--count: expected an integer >= 1, got {args.count}")
    if not args.min_margin >= 0:
        raise ScenarioError(f"--min-margin: expected a distance >= 0 m, "
                            f"got {args.min_margin}")
    sc = load_scenario(args.scenario)
    maps = leader_maps(true_grid(sc.grid), sc.formation, sc.certify_method, None, sc.robot)
    flo = maps.flo
    names = sc.formation.names
    start_near = sc.start if args.near is None else args.near
    goal_near = sc.goal if args.near is None else args.near
    out = {
        "start": _side(flo, names, "start", sc.start, "goal", sc.goal, start_near,
                       args.count, args.min_margin),
        "goal": _side(flo, names, "goal", sc.goal, "start", sc.start, goal_near,
                      args.count, args.min_margin),
        "connected": connected(flo, sc.start, sc.goal),
    }
    if args.json:
        print_json(out)
        return 0
    for name in ("start", "goal"):
        side = out[name]
        # A refusal line already starts with the name and the point.
        print(f"{name} {side['xy']}: admissible" if side["admissible"] else side["problem"])
        room = f", margin >= {args.min_margin:g} m" if args.min_margin > 0 else ""
        print(f"  admissible {name}s near {side['near']} (connected to the "
              f"{side['connected_to']}{room}):")
        if not side["candidates"]:
            print("    none")
        for c in side["candidates"]:
            print(f"    [{c['x']:.6g}, {c['y']:.6g}]  {c['distance_m']:.3f} m away, "
                  f"margin {c['margin_m']:.3f} m")
    if out["start"]["admissible"] and out["goal"]["admissible"] and not out["connected"]:
        print("start and goal are not connected in the free space of the FLO")
    return 0
