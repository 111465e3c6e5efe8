"""``formopt compare SCENARIO.toml``: discrete, continuous and classic side by side.

The three planners run on the same scenario. Besides each run's summary, the report
gives each run's terminal values ``V(x(T))`` (the value at rest of the applied plan, one
per control step) and ``terminal_value_le_discrete_fraction``: in the continuous run,
the fraction of control steps whose applied value is ``<=`` the best discrete
candidate's from the same state (the continuous solver is warm-started there, so it
should rarely be worse; a fallback applies the discrete best, which counts as equal).
``solver_value_le_discrete_fraction`` is the same fraction for the NLP's own checked
solution before any fallback (a failed or rejected solve counts as worse): the honest
measure of the continuous optimiser against the sampled window.

With ``--out DIR``: ``DIR/<planner>/`` holds each run's ``trajectory.npz``,
``summary.json`` and figures; ``DIR/compare.json`` (= ``--json``), ``DIR/compare.png``
(the leader paths over the FLO and the NF level curves) and ``DIR/values.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from formopt.commands._io import output_dir, print_json, record_outputs
from formopt.planner.config import KINDS

__all__ = ["run", "compare", "PLANNERS", "VALUE_TOLERANCE"]

PLANNERS = KINDS
# Values are path lengths (m) times kp/2; the continuous solution is re-evaluated by the
# same exact code as the discrete one, so ties agree to rounding (~1e-12).
VALUE_TOLERANCE = 1e-9
_KEYS = ("reached_goal", "time_to_goal_s", "path_length_m", "min_clearance_m", "solve_ms",
         "fallbacks", "collisions", "ur_violations")


def compare(results: dict[str, Any]) -> dict[str, Any]:
    """The comparison object (``--json``) from runs keyed by planner kind."""
    from formopt.planner.diagnose import run_figures

    out: dict[str, Any] = {
        "planners": {k: {**{key: r.summary()[key] for key in _KEYS}, **run_figures(r)}
                     for k, r in results.items()},
        "terminal_values": {k: [float(v) for v in r.leader_plan_values]
                            for k, r in results.items() if k != "classic"},
    }
    cont = results.get("continuous")
    # The receding-horizon planner computes the discrete best only when it has no
    # shifted plan to start from: compare on those steps (NaN elsewhere).
    known = None if cont is None else np.isfinite(cont.discrete_values)
    if cont is not None and known.any():
        disc = cont.discrete_values[known]
        le = cont.leader_plan_values[known] <= disc + VALUE_TOLERANCE
        out["terminal_value_le_discrete_fraction"] = float(le.mean())
        out["terminal_value_gain_median"] = float(
            np.median(disc - cont.leader_plan_values[known]))
        # The solver's own solution, before any fallback: how often the NLP alone is at
        # least as good as the sampled window (a failed or unchecked solve counts as not).
        own = np.nan_to_num(cont.continuous_values[known], nan=np.inf)
        out["solver_value_le_discrete_fraction"] = float(
            (own <= disc + VALUE_TOLERANCE).mean())
    else:
        out["terminal_value_le_discrete_fraction"] = None
        out["solver_value_le_discrete_fraction"] = None
    return out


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
        if p["not_reached_reason"]:
            lines.append(f"{kind} did not reach the goal: {p['not_reached_reason']}")
    frac = report["terminal_value_le_discrete_fraction"]
    lines.append(f"terminal_value_le_discrete_fraction: {fmt(frac)}")
    own = report.get("solver_value_le_discrete_fraction")
    lines.append(f"solver_value_le_discrete_fraction (NLP alone, before fallback): {fmt(own)}")
    return "\n".join(lines)


def _figures(out: Path, results: dict[str, Any]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
        plt.close(fig)
    return written


def run(args: argparse.Namespace) -> int:
    """Run every planner on the scenario, report side by side, write outputs."""
    from formopt.commands import run as run_cmd
    from formopt.scenario import load_scenario
    from formopt.simulate import check_feasible, simulate

    scenario = load_scenario(args.scenario)
    check_feasible(scenario)
    if args.out:
        out = output_dir(args.out, ("compare.json", "compare.png", "values.png", "speed.png"),
                         args.force)
        for kind in PLANNERS:
            output_dir(out / kind, run_cmd.FILES, args.force)
    results = {kind: simulate(scenario, planner_kind=kind, progress=True) for kind in PLANNERS}
    for result in results.values():
        run_cmd._warn_fallbacks(result.summary())
    report = {"scenario": str(args.scenario), **compare(results)}
    if args.out:
        written = []
        for kind, result in results.items():
            summary = result.summary()
            summary["scenario"] = str(args.scenario)
            written += run_cmd.write_outputs(out / kind, result, summary, animate=False)
        cj = out / "compare.json"
        cj.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        extra = [cj, *_figures(out, results)]
        record_outputs(extra)
        written += extra
    if args.json:
        print_json(report)
    else:
        print(describe(report))
        if args.out:
            print(f"wrote {len(written)} files to {args.out}")
    return 0
