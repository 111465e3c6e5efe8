"""``formopt compare SCENARIO.toml``: discrete, continuous and classic side by side.

The three planners run on the same scenario, from one certificate, FLO and NF; the
runs and the metrics are in :mod:`formopt.compare`, this module only prints and writes.

With ``--out DIR``: ``DIR/<planner>/`` holds each run's ``trajectory.npz``,
``summary.json`` and figures; ``DIR/compare.json`` (= ``--json``), ``DIR/compare.png``
(the leader paths over the FLO and the NF level curves) and ``DIR/values.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from formopt.commands._io import open_output_dir, print_json, to_json
from formopt.compare import PLANNERS, VALUE_TOLERANCE, compare, run_planners

__all__ = ["run", "compare", "PLANNERS", "VALUE_TOLERANCE"]

def describe(report: dict[str, Any]) -> str:
    """A side-by-side table."""
    rows = [("", *report["planners"])]

    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "no"
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    for key in ("reached_goal", "time_to_goal_s", "path_length_m", "mean_speed_m_s",
                "min_clearance_m", "fallbacks", "fallback_rate", "collisions",
                "ur_violations"):
        rows.append((key, *(fmt(p[key]) for p in report["planners"].values())))
    for stat in ("median", "p95", "max"):
        rows.append((f"solve_ms {stat}",
                     *(fmt(p["solve_ms"][stat]) for p in report["planners"].values())))
    width = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, width, strict=True)) for r in rows]
    for kind, p in report["planners"].items():
        if p.get("not_reached_reason"):
            lines.append(f"{kind} did not reach the goal: {p['not_reached_reason']}")
    frac = report["terminal_value_le_discrete_fraction"]
    lines.append(f"terminal_value_le_discrete_fraction: {fmt(frac)}")
    own = report.get("solver_value_le_discrete_fraction")
    lines.append(f"solver_value_le_discrete_fraction (NLP alone, before fallback): {fmt(own)}")
    return "\n".join(lines)


def _figures(out: Path, results: dict[str, Any]) -> list[Path]:
    from formopt import plot

    any_run = next(iter(results.values()))
    sc = any_run.scenario
    ld = any_run.leader_index
    paths = {k: r.positions[:, ld] for k, r in results.items()}
    figs = {
        "compare.png": plot.plot_compare(sc.grid, any_run.flo.blocked, any_run.nf.values,
                                         paths, goal=sc.goal),
        "values.png": plot.plot_values({k: r.control_t for k, r in results.items()},
                                       {k: r.leader_values for k, r in results.items()},
                                       ylabel="V(x(t)) = ½‖ṙ‖² + (kp/2)·NF(r)"),
        "speed.png": plot.plot_values({k: r.t for k, r in results.items()},
                                      {k: np.hypot(*r.velocities[:, ld].T)
                                       for k, r in results.items()},
                                      ylabel="leader speed ‖ṙ‖, m/s",
                                      title="leader speed along the run"),
    }
    written = []
    for name, fig in figs.items():
        written.append(plot.save(fig, out / name))
    return written


def run(args: argparse.Namespace) -> int:
    """Run every planner on the scenario, report side by side, write outputs."""
    from formopt.commands import run as run_cmd
    from formopt.pipeline import check_feasible
    from formopt.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    setup = check_feasible(scenario)
    if args.out is not None:
        # One locked, staged folder for all planners (committed at the end).
        out = open_output_dir(args.out, ("compare.json", "compare.png", "values.png", "speed.png",
                                         *(f"{k}/{n}" for k in PLANNERS for n in run_cmd.FILES)),
                              args.force)
    results = run_planners(scenario, PLANNERS, setup, progress=True)
    for result in results.values():
        run_cmd._warn_fallbacks(result.summary())
    report = {"scenario": str(args.scenario), **compare(results)}
    if args.out is not None:
        for kind, result in results.items():
            summary = result.summary()
            summary["scenario"] = str(args.scenario)
            run_cmd.write_outputs(out.sub(kind), result, summary, animate=False)
        cj = out.staging / "compare.json"
        cj.write_text(to_json(report), encoding="utf-8")
        _figures(out.staging, results)
        written = out.commit()
    if args.json:
        print_json(report)
    else:
        print(describe(report))
        if args.out:
            print(f"wrote {len(written)} files to {args.out}")
    return 0
