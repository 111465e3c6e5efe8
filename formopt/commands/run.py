"""``formopt run SCENARIO.toml``: simulate a scenario in closed loop, write its outputs.

Files in ``--out DIR`` (DESIGN.md): ``trajectory.npz`` (``t``, ``positions``,
``names``, ``body_radius`` and the monitors), ``summary.json`` (= what ``--json``
prints) and the figures ``run.png`` (paper Fig. 7), ``flo_nf_path.png`` (Fig. 8),
``deviation.png``, ``values.png``; ``--animate`` adds ``run.gif``, ``--csv``
``trajectory.csv`` (one row per step and robot). Unicycle runs also store
``unicycle_heading``, ``_speed``, ``_turn_rate``, ``_force``, ``_torque`` in the npz.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from formopt.commands._io import open_output_dir, print_json, record_outputs, to_json
from formopt.exceptions import FormoptError

__all__ = ["run", "write_outputs", "FILES", "FIGURES"]

# 8 s of animation at 10 fps: enough to follow a run, small enough to write quickly.
GIF_FRAMES = 80
FIGURES = ("run.png", "flo_nf_path.png", "deviation.png", "values.png")
FILES = ("trajectory.npz", "summary.json", *FIGURES)
CSV = "trajectory.csv"


def save_trajectory(path: Path, result: Any) -> None:
    """``trajectory.npz``: the DESIGN arrays plus what a reader needs to re-check the run."""
    np.savez_compressed(
        path,
        t=result.t,
        positions=result.positions,
        names=np.array(result.names),
        body_radius=result.body_radius,
        body_positions=result.body_positions,
        velocities=result.velocities,
        planning_body_radius=result.planning_body_radius,
        radius=result.radius,
        offsets_from_leader=result.offsets_from_leader,
        deviation=result.deviation,
        clearance=result.clearance,
        control_t=result.control_t,
        leader_accel=result.leader_accel,
        leader_values=result.leader_values,
        leader_plan_values=result.leader_plan_values,
        discrete_values=result.discrete_values,
        solve_s=result.solve_s,
        fallbacks=result.fallbacks,
        # Unicycles: heading, v, ω, force, torque per step and robot (result.unicycle_state).
        **{f"unicycle_{k}": a for k, a in (result.unicycle_state() or {}).items()},
    )


def write_figures(out: Path, result: Any, *, animate: bool, prefix: str = "") -> list[Path]:
    """The run's figures as PNG (and GIF) in ``out``; returns the written paths."""
    from formopt import plot

    # The figures of SimulationResult.plot(): one definition for the CLI and the library.
    figs = {f"{name}.png": fig for name, fig in result.plot().items()}
    sc = result.scenario
    grid = sc.grid
    flo = result.flo.blocked
    common = dict(offsets=result.offsets_from_leader, leader_index=result.leader_index,
                  goal=sc.goal)
    written = []
    for name, fig in figs.items():
        written.append(plot.save(fig, out / f"{prefix}{name}"))
    if animate:
        written.append(plot.animate_run(grid, flo, result.positions, result.names,
                                        result.radius, result.planning_body_radius,
                                        out / f"{prefix}run.gif", t=result.t,
                                        headings=result.headings,
                                        max_frames=GIF_FRAMES, **common))
    return written


def save_csv(path: Path, result: Any) -> None:
    """``trajectory.csv``: one row per step and robot (:meth:`SimulationResult.to_pandas`)."""
    result.to_pandas().to_csv(path, index=False)


def write_outputs(out: Path, result: Any, summary: dict, *, animate: bool,
                  csv: bool = False) -> list[Path]:
    """Write trajectory, summary and figures of one run into ``out`` (``csv``: the table)."""
    traj = out / "trajectory.npz"
    save_trajectory(traj, result)
    tables = []
    if csv:
        tables.append(out / CSV)
        save_csv(tables[0], result)
    summ = out / "summary.json"
    summ.write_text(to_json(summary), encoding="utf-8")
    paths = [traj, *tables, summ, *write_figures(out, result, animate=animate)]
    record_outputs(paths)
    return paths


def describe(summary: dict) -> str:
    """A few human-readable lines about a run."""
    goal = (f"reached the goal in {summary['time_to_goal_s']:.2f} s"
            if summary["reached_goal"] else "did not reach the goal")
    s = summary["solve_ms"]
    sensed = summary.get("sensor")
    seen = (f"\nsensor {sensed['range_m']:g} m: {sensed['scans']} scans, "
            f"{100 * sensed['known_fraction']:.0f} % of the map known at the end"
            if sensed else "")
    return (
        f"{summary['planner']} planner: {goal}; path {summary['path_length_m']:.2f} m; "
        f"collisions {summary['collisions']}, UR violations {summary['ur_violations']}, "
        f"actuator violations {summary['actuator_violations']}; min clearance "
        f"{summary['min_clearance_m']:.3f} m\n"
        f"solve ms median {s['median']:.2f} / p95 {s['p95']:.2f} / max {s['max']:.2f}; "
        f"fallbacks {summary['fallbacks']}; {summary['simulated_s']:.1f} s simulated in "
        f"{summary['wall_s']:.1f} s" + seen
    )


def _warn_fallbacks(summary: dict) -> None:
    import warnings

    from formopt.planner.config import fallback_warning

    msg = fallback_warning(summary["planner"], summary["fallbacks"], summary["control_steps"])
    if msg:
        warnings.warn(msg, stacklevel=2)


def run(args: argparse.Namespace) -> int:
    """Load, check feasibility, simulate, report; write outputs with ``--out``."""
    from formopt.pipeline import check_feasible
    from formopt.scenario import load_scenario
    from formopt.scenario_io import with_overrides, write_scenario
    from formopt.simulate import simulate

    csv = bool(getattr(args, "csv", False))
    if csv and args.out is None:
        raise FormoptError("--csv: writes DIR/trajectory.csv; expected --out DIR with it")
    scenario = with_overrides(load_scenario(args.scenario), planner=args.planner,
                              seed=getattr(args, "seed", None))
    motion = getattr(scenario, "formation_motion", None)
    if motion is not None and motion.moving:  # issue 12: a turning/scaling formation
        from formopt.rotation.scenario_run import run_cli

        return run_cli(args, scenario)
    # Fail on an infeasible scenario before creating any output directory; the run
    # starts from the same setup (maps computed once).
    setup = check_feasible(scenario)
    animation = ()
    if args.animate:
        from formopt.plot import animation_suffix  # MP4 with ffmpeg, else GIF

        animation = (f"run{animation_suffix()}",)
    names = (*FILES, "scenario.toml", *animation, *((CSV,) if csv else ()))
    # Checked, created and locked before simulating; outputs are staged and moved in
    # at the end (commit), so a failed or killed run leaves the folder as it was.
    out = open_output_dir(args.out, names, args.force) if args.out is not None else None
    result = simulate(scenario, setup, planner_kind=args.planner, progress=True)
    summary = result.summary()
    _warn_fallbacks(summary)
    summary["scenario"] = str(args.scenario)
    if out:
        write_outputs(out.staging, result, summary, animate=args.animate, csv=csv)
        # The resolved scenario: `formopt run DIR/scenario.toml` repeats this run.
        write_scenario(out.staging / "scenario.toml", result.scenario)
    written = out.commit() if out else []
    if args.json:
        print_json(summary)
    else:
        print(describe(summary))
        if written:
            print(f"wrote {len(written)} files to {out.path}")
    return 0
