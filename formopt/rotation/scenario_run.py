"""``formopt run`` / ``formopt flo`` for a scenario with a moving ``[formation_motion]``.

:func:`rotating_setup` certifies the turning/scaling formation (``exact`` only), builds
the lifted FLO and its navigation function (checking at load that the start is
connected), and the rotating discrete planner; :func:`run_scenario` runs the closed
loop and :func:`write_outputs` writes ``trajectory.npz`` (with ``heading`` and
``scale``), ``summary.json`` (per robot the certified radius used) and the figures.
The goal pose requires ``goal_heading`` when given and the start scale (the formation
returns to its size).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formopt.exceptions import ScenarioError
from formopt.rotation.certify import RotatingCertificate, certify_rotating, rotation_matrix
from formopt.rotation.closed_loop import RotatingRun, run_rotating
from formopt.rotation.lifted import LiftedFLO, lifted_obstacles
from formopt.rotation.lifted_nf import LiftedNF, lifted_navigation_function
from formopt.rotation.planner import Pose, RotatingPlanner

__all__ = ["RotatingSetup", "is_moving", "rotating_setup", "run_scenario", "write_outputs",
           "FILES"]

FILES = ("trajectory.npz", "summary.json", "poses.png", "heading_scale.png", "deviation.png")


def is_moving(scenario: Any) -> bool:
    """Whether the scenario's formation may turn or scale."""
    m = getattr(scenario, "formation_motion", None)
    return m is not None and m.moving


@dataclass(frozen=True)
class RotatingSetup:
    """Certificate, lifted maps and planner of a rotating scenario."""

    scenario: Any
    cert: RotatingCertificate
    lifted: LiftedFLO
    nf: LiftedNF
    planner: RotatingPlanner
    compute_s: dict


def rotating_setup(scenario: Any) -> RotatingSetup:
    """Certify, lift, build the NF (start connected?) and the planner.

    Raises
    ------
    FormoptError
        Unsupported options (sensor, unicycle robots, a planner other than discrete, a
        disturbed leader), a method other than exact, touching robots, or a goal not
        connected to the start even when turning/scaling.
    """
    from formopt.pipeline import true_grid

    m = scenario.formation_motion
    where = "[formation_motion]"
    if scenario.sensor is not None:
        raise ScenarioError(f"{where}: a [sensor] is not supported with a moving formation yet")
    if scenario.robot is not None:
        raise ScenarioError(f"{where}: [robot] unicycles are not supported with a moving "
                            "formation yet (double integrators only)")
    if scenario.planner.kind != "discrete":
        raise ScenarioError(f"{where}: only the discrete planner supports a moving formation, "
                            f"got [planner] kind = {scenario.planner.kind!r}")
    f = scenario.formation
    if f.robots[f.leader_index].disturbance != 0:
        raise ScenarioError(f"{where}: the leader's disturbance must be 0 with a moving "
                            "formation (the followers are certified relative to it)")
    t0 = time.perf_counter()
    cert = certify_rotating(f, m, scenario.certify_method)
    cert.require_separation()
    t1 = time.perf_counter()
    rho = [r + b for r, b in zip(cert.radius, cert.body_radius, strict=True)]
    grid = true_grid(scenario.grid)
    lifted = lifted_obstacles(grid, cert.offset_from_leader, rho, heading_bins=m.heading_bins,
                              scale=m.scale, scale_levels=m.scale_levels,
                              fixed_heading=None if m.rotate else m.start_heading)
    t2 = time.perf_counter()
    nf = lifted_navigation_function(
        lifted, scenario.goal, goal_heading=m.goal_heading if m.rotate else None,
        goal_scale=m.start_scale if m.scaling else None,
        start=(scenario.start, m.start_heading, m.start_scale))
    t3 = time.perf_counter()
    planner = RotatingPlanner(nf, m, accel_max=f.leader_accel_max,
                              speed_max=scenario.planner.speed_max,
                              period_s=scenario.planner.control_period_s, kp=scenario.planner.kp)
    return RotatingSetup(scenario, cert, lifted, nf, planner,
                         {"certify": t1 - t0, "lifted_flo": t2 - t1, "lifted_nf": t3 - t2})


def _disturbance(scenario: Any):
    model, seed = scenario.disturbance.model, scenario.disturbance.seed
    if model == "none":
        return None
    rng = np.random.default_rng(seed)
    K = np.array([r.disturbance for r in scenario.formation.robots])
    state = {"w": rng.normal(size=(scenario.formation.n, 2))}

    def w(k: int, n: int) -> np.ndarray:
        if model == "random":
            d = rng.normal(size=(n, 2))
            return K[:, None] * rng.random((n, 1)) * d / np.linalg.norm(d, axis=1,
                                                                          keepdims=True)
        if rng.random() < 0.02:  # worst: at the bound, switching directions
            state["w"] = rng.normal(size=(n, 2))
        return K[:, None] * state["w"] / np.linalg.norm(state["w"], axis=1, keepdims=True)

    return w


def run_scenario(setup: RotatingSetup) -> tuple[RotatingRun, dict]:
    """Run the closed loop; return the run and its ``summary.json`` dict."""
    sc, m = setup.scenario, setup.scenario.formation_motion
    t0 = time.perf_counter()
    start = Pose(np.asarray(sc.start, dtype=float), np.zeros(2), m.start_heading, 0.0,
                 m.start_scale, 0.0)
    run = run_rotating(sc.formation, setup.planner, start, sc.goal, duration_s=sc.duration_s,
                       dt_s=sc.dt_s, disturbance=_disturbance(sc),
                       goal_tolerance_m=max(sc.goal_tolerance_m,
                                            sc.grid.resolution_m * math.sqrt(2)))
    wall = time.perf_counter() - t0
    radius = np.array(setup.cert.radius)
    ur = int(np.count_nonzero(np.any(run.deviation > radius[None] + 1e-9, axis=1)))
    names = sc.formation.names
    solve = run.solve_s * 1e3
    from formopt import __version__

    summary = {
        "planner": "discrete (rotating)",
        "formopt_version": __version__,
        "seed": sc.disturbance.seed,
        "reached_goal": bool(run.reached),
        "time_to_goal_s": float(run.t[-1]) if run.reached else None,
        "collisions": int(np.count_nonzero(np.any(run.clearance <= 0, axis=1))),
        "ur_violations": ur,
        "min_clearance_m": float(run.clearance.min()),
        "v_non_increasing": bool(np.all(np.diff(run.values) <= 1e-12)),
        "simulated_s": float(run.t[-1]),
        "wall_s": wall,
        "solve_ms": {"median": float(np.median(solve)), "p95": float(np.percentile(solve, 95)),
                     "max": float(solve.max())},
        "heading_deg": {"min": math.degrees(float(run.heading.min())),
                        "max": math.degrees(float(run.heading.max())),
                        "final": math.degrees(float(run.heading[-1]))},
        "scale": {"min": float(run.scale.min()), "max": float(run.scale.max()),
                  "final": float(run.scale[-1])},
        "motion": m.to_dict(),
        "compute_s": setup.compute_s,
        "robots": [{"name": names[i], "certified_radius": float(radius[i]),
                    "fixed_shape_radius": float(setup.cert.fixed.radius[i]),
                    "max_deviation": float(run.deviation[:, i].max()),
                    "min_clearance_m": float(run.clearance[:, i].min())}
                   for i in range(sc.formation.n)],
    }
    return run, summary


def write_outputs(out: Path, setup: RotatingSetup, run: RotatingRun, summary: dict
                  ) -> list[Path]:
    """``trajectory.npz``, ``summary.json`` and the figures (:data:`FILES`) in ``out``."""
    cert = setup.cert
    traj = out / "trajectory.npz"
    np.savez_compressed(traj, t=run.t, positions=run.positions,
                        names=np.array(cert.names), heading=run.heading, scale=run.scale,
                        deviation=run.deviation, clearance=run.clearance,
                        radius=np.array(cert.radius), body_radius=np.array(cert.body_radius),
                        offsets_from_leader=np.array(cert.offset_from_leader),
                        plan_values=run.values, solve_s=run.solve_s)
    summ = out / "summary.json"
    summ.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return [traj, summ, *_figures(out, setup, run)]


def _figures(out: Path, setup: RotatingSetup, run: RotatingRun) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from formopt import plot

    cert, grid = setup.cert, setup.scenario.grid
    lead = setup.scenario.formation.leader_index
    x0, x1, y0, y1 = grid.extent
    fig, ax = plt.subplots(figsize=(8, 8 * (y1 - y0) / max(x1 - x0, 1e-9) + 0.5))
    ax.imshow(grid.occupied, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys",
              interpolation="nearest")
    ax.plot(run.positions[:, lead, 0], run.positions[:, lead, 1], "b-", lw=1, label="leader")
    D0 = np.asarray(cert.offset_from_leader)
    for k in np.linspace(0, len(run.t) - 1, 9).astype(int):
        centre = run.positions[k, lead] + D0 @ (run.scale[k]
                                                * rotation_matrix(run.heading[k])).T
        for i in range(cert.n):
            ax.add_patch(Circle(centre[i], cert.radius[i] + cert.body_radius[i], fill=False,
                                color="tab:orange", lw=0.8))
            ax.plot(*run.positions[k, i], "k.", ms=3)
    ax.set_aspect("equal")
    ax.set_title("formation poses with their certified regions (rotated, scaled)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    paths = [plot.save(fig, out / "poses.png")]
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    a1.plot(run.t, np.degrees(run.heading))
    a1.set_ylabel("heading (deg)")
    a2.plot(run.t, run.scale)
    a2.set_ylabel("scale")
    a2.set_xlabel("t (s)")
    fig.tight_layout()
    paths.append(plot.save(fig, out / "heading_scale.png"))
    paths.append(plot.save(plot.plot_deviation(run.t, run.deviation, cert.radius, cert.names),
                           out / "deviation.png"))
    plt.close("all")
    return paths


def run_cli(args: Any, scenario: Any) -> int:
    """``formopt run`` of a moving-formation scenario (called by formopt.commands.run)."""
    from formopt import __version__
    from formopt.commands._io import open_output_dir, print_json
    from formopt.scenario_io import scenario_sha256, write_scenario

    if getattr(args, "planner", None) not in (None, "discrete"):
        raise ScenarioError(f"--planner {args.planner}: only the discrete planner supports a "
                            "moving formation")
    if getattr(args, "animate", False):
        raise ScenarioError("--animate is not supported with a moving formation yet")
    if getattr(args, "csv", False):
        raise ScenarioError("--csv is not supported with a moving formation yet")
    setup = rotating_setup(scenario)  # refuses before any output directory exists
    # Locked and staged like every run folder: committed (manifest last) at the end.
    out = (open_output_dir(args.out, (*FILES, "scenario.toml"), args.force)
           if args.out else None)
    run, summary = run_scenario(setup)
    summary.update(formopt_version=__version__, seed=int(scenario.disturbance.seed),
                   scenario_sha256=scenario_sha256(scenario), scenario=str(args.scenario))
    if out:
        write_outputs(out.staging, setup, run, summary)
        write_scenario(out.staging / "scenario.toml", scenario)
    written = out.commit() if out else []
    if args.json:
        print_json(summary)
    else:
        goal = (f"reached the goal in {summary['time_to_goal_s']:.2f} s"
                if summary["reached_goal"] else "did not reach the goal")
        h, s = summary["heading_deg"], summary["scale"]
        print(f"discrete planner (rotating): {goal}; collisions {summary['collisions']}, "
              f"UR violations {summary['ur_violations']}; min clearance "
              f"{summary['min_clearance_m']:.3f} m; heading {h['min']:.0f}..{h['max']:.0f} "
              f"deg, scale {s['min']:.2f}..{s['max']:.2f}; solve ms median "
              f"{summary['solve_ms']['median']:.1f}")
        if written:
            print(f"wrote {len(written)} files to {out.path}")
    return 0


def flo_cli(args: Any, scenario: Any) -> int:
    """``formopt flo SCENARIO.toml --heading DEG`` / ``--all-headings --out flo.npz``."""
    from formopt.commands._io import atomic_output, output_path, print_json

    if not is_moving(scenario):
        raise ScenarioError("flo: --heading/--all-headings need a scenario whose "
                            "[formation_motion] rotates or scales")
    if args.all_headings and args.heading is not None:
        raise ScenarioError("flo: give --heading DEG or --all-headings, not both")
    if args.all_headings and (args.out is None or not args.out.lower().endswith(".npz")):
        raise ScenarioError("flo: --all-headings writes the lifted array: expected --out "
                            "FLO.npz")
    out = output_path(args.out, (".npz", ".png"), args.force) if args.out else None
    setup = rotating_setup(scenario)
    lifted, m = setup.lifted, scenario.formation_motion
    grid = lifted.grid
    if args.all_headings:
        with atomic_output(out, args.force) as tmp:
            np.savez_compressed(tmp, flo=lifted.blocked,
                                heading_edges_deg=np.degrees(lifted.heading_edges),
                                scale_edges=lifted.scale_edges, occupied=grid.occupied,
                                resolution=np.float64(grid.resolution_m),
                                origin=np.asarray(grid.origin_xy, dtype=float))
        blocked = lifted.blocked
    else:
        theta = math.radians(args.heading) if args.heading is not None else m.start_heading
        bins = lifted.bins_of(theta, m.start_scale)
        if not bins:
            raise ScenarioError(f"flo: heading {args.heading} deg is not allowed "
                                "(the formation does not rotate)")
        blocked = np.zeros(grid.shape, dtype=bool)
        for lv, k in bins:
            blocked |= lifted.blocked[lv, k]
        if out is not None and out.suffix.lower() == ".npz":
            with atomic_output(out, args.force) as tmp:
                np.savez_compressed(tmp, flo=blocked, occupied=grid.occupied,
                                    resolution=np.float64(grid.resolution_m),
                                    origin=np.asarray(grid.origin_xy, dtype=float))
        elif out is not None:
            from formopt.plot import plot_flo, save

            heading = math.degrees(theta)
            with atomic_output(out, args.force) as tmp:
                save(plot_flo(grid, blocked, title=f"lifted FLO, heading {heading:g} deg "
                              "bin"), tmp)
    cells = int(blocked.sum())
    if args.json:
        print_json({"rows": grid.rows, "cols": grid.cols, "flo_cells": cells,
                    "heading_bins": lifted.heading_bins, "scale_levels": lifted.scale_levels,
                    "compute_s": setup.compute_s["lifted_flo"]})
    else:
        print(f"lifted FLO: {cells} of {blocked.size} blocked ({100 * cells / blocked.size:.1f}"
              f" %), {lifted.scale_levels} x {lifted.heading_bins} bins, "
              f"{setup.compute_s['lifted_flo']:.3f} s" + (f"; wrote {out}" if out else ""))
    return 0
