"""``formopt paper [--out DIR]``: the paper's Section IV reproduced end to end.

Writes the inputs (``DIR/inputs/``: scenario, formation, ROS map; rerun any of it with
``formopt run DIR/inputs/paper.toml``), the figures of the paper for the paper's own
uncertainty bound and for the exact one, and ``DIR/report.md`` with the numbers and
what produced each. The numerics live in :mod:`formopt.paper`; this module only
draws and writes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from formopt.commands._io import open_output_dir

__all__ = ["run", "FIGURES", "INPUTS", "OUTPUT_NAMES", "render_report"]

FIGURES = {
    "obstacles": "fig4_obstacles.png",
    "regions": "fig2_5_uncertainty_regions.png",
    "flo": "fig6_flo.png",
    "trajectories": "fig7_trajectories.png",
    "trajectories_exact": "fig7_trajectories_exact.png",
    "flo_nf_path": "fig8_flo_nf_path.png",
    "flo_nf_path_exact": "fig8_flo_nf_path_exact.png",
    "deviation": "deviation.png",
    "values": "lyapunov.png",
}
INPUTS = ("inputs/paper.toml", "inputs/paper_triangle.toml", "inputs/maps/paper.yaml",
          "inputs/maps/paper.pgm")
OUTPUT_NAMES = (*FIGURES.values(), "report.md", *INPUTS)
METHODS = ("paper", "exact")
LABEL = {"paper": "paper's bound (Example 2.10)", "exact": "exact bound (formopt)"}


def run(args: argparse.Namespace) -> int:
    """Reproduce Section IV into ``args.out``; refuse to overwrite a user's file."""
    from formopt.paper import reproduce, write_inputs
    from formopt.scenario import load_scenario

    t0 = time.perf_counter()
    # Checked, created and locked now; everything is staged and moved in at the end.
    staged = open_output_dir(args.out, OUTPUT_NAMES, args.force)
    out = staged.path
    sys.stderr.write("formopt paper: certifying, building FLOs and NFs, simulating 4 runs...\n")
    inputs = write_inputs(staged.staging / "inputs")
    scenario = load_scenario(inputs["scenario"])
    repro = reproduce(scenario, methods=METHODS, progress=sys.stderr.isatty())
    figures = write_figures(repro, staged.staging)
    report = staged.staging / "report.md"
    report.write_text(render_report(repro, out, time.perf_counter() - t0), encoding="utf-8")
    staged.commit()
    report = out / "report.md"
    for method in METHODS:
        s = repro.methods[method].run.summary()
        print(f"{method:>5} regions: UR radius {max(repro.methods[method].certificate.radius):.4f}"
              f" m; reached goal {s['reached_goal']}, collisions {s['collisions']}, "
              f"UR violations {s['ur_violations']}, min clearance {s['min_clearance_m']:.3f} m")
    print(f"wrote {report} and {len(figures)} figures in {time.perf_counter() - t0:.1f} s")
    return 0


# --- figures -------------------------------------------------------------------------
def _note(ax: Any, text: str, xy: tuple[float, float], xytext: tuple[float, float]) -> None:
    ax.annotate(text, xy=xy, xytext=xytext, fontsize="small", zorder=8,
                arrowprops={"arrowstyle": "->", "color": "k", "lw": 0.8},
                bbox={"boxstyle": "round", "fc": "white", "ec": "0.5", "alpha": 0.9})


def write_figures(repro: Any, out: Path) -> dict[str, Path]:
    """Draw the paper's figures (both methods where they differ) into ``out``."""
    from formopt import plot
    from formopt.paper import GOAL, SLOT_XY, START, single_slot_y

    sc = repro.scenario
    grid = sc.grid
    m = repro.methods
    paths: dict[str, Path] = {}

    fig = plot.plot_map(grid, start=START, goal=GOAL,
                        title="obstacle set O (after the paper's Fig. 4)")
    ax = fig.axes[0]
    _note(ax, "double passage", (5.45, 5.85), (6.4, 4.9))
    _note(ax, "double passage", (5.45, 4.15), (6.4, 4.9))
    _note(ax, "obstacle at (5, 5)", (5.6, 5.0), (3.0, 5.6))
    paths["obstacles"] = plot.save(fig, out / FIGURES["obstacles"])

    fig, axes = plot.new_figure(1, 2, figsize=(12.0, 5.0))
    for ax, method in zip(axes[0], METHODS, strict=True):
        c = m[method].certificate
        parents = [None if p < 0 else p for p in sc.formation.parent_indices]
        plot.plot_regions(np.asarray(c.offset_from_leader), c.radius, c.body_radius, ax=ax,
                          names=c.names, parents=parents, cell_m=grid.resolution_m,
                          title=f"{LABEL[method]}: UR radius {max(c.radius):.4f} m")
    paths["regions"] = plot.save(fig, out / FIGURES["regions"])

    fig, axes = plot.new_figure(2, 1, figsize=(9.0, 9.5))
    for ax, method in zip(axes[:, 0], METHODS, strict=True):
        plot.plot_flo(grid, m[method].flo.blocked, ax=ax, start=START, goal=GOAL,
                      title=f"FLO with the {LABEL[method]}")
        slot = m[method].slot()
        y = single_slot_y(slot)
        if y is not None:
            width = sum(b - a for a, b in slot)
            _note(ax, f"slot at ({SLOT_XY[0]:g}, {y:g}): {width:.1f} m", (SLOT_XY[0], y),
                  (7.6, 7.3))
    paths["flo"] = plot.save(fig, out / FIGURES["flo"])

    for method, key in (("paper", "trajectories"), ("exact", "trajectories_exact")):
        r = m[method].run
        # Over O alone, as the paper draws it: the FLO is the leader's, not the followers'.
        fig = plot.plot_run(grid, None, r.positions, r.names, r.radius,
                            r.body_radius, offsets=r.offsets_from_leader,
                            leader_index=r.leader_index, goal=GOAL, circles=14,
                            title=f"trajectories and regions, {LABEL[method]}")
        paths[key] = plot.save(fig, out / FIGURES[key])

    for method, key in (("paper", "flo_nf_path"), ("exact", "flo_nf_path_exact")):
        r = m[method].run
        fig = plot.plot_flo_nf_path(grid, m[method].flo.blocked, m[method].nf.values,
                                    r.positions[:, r.leader_index], goal=GOAL, levels=30,
                                    title=f"FLO, NF level curves and leader path "
                                          f"({LABEL[method]})")
        x_mid, y = m[method].ridge()
        if method == "paper" and y is not None:
            _note(fig.axes[0], "NF ridge", (x_mid, y), (8.0, 7.4))
        paths[key] = plot.save(fig, out / FIGURES[key])

    fig, axes = plot.new_figure(2, 1, figsize=(8.0, 7.0))
    for ax, method in zip(axes[:, 0], METHODS, strict=True):
        r = m[method].stress_run
        plot.plot_deviation(r.t, r.deviation, r.radius, r.names, ax=ax,
                            title=f"worst-case disturbance: deviation vs certified radius "
                                  f"({LABEL[method]})")
    paths["deviation"] = plot.save(fig, out / FIGURES["deviation"])

    fig = plot.plot_values({k: m[k].run.control_t for k in METHODS},
                           {k: m[k].run.leader_plan_values for k in METHODS},
                           title="V at rest of the applied plan (decreases: Thm 3.1)")
    paths["values"] = plot.save(fig, out / FIGURES["values"])
    return paths


# --- report --------------------------------------------------------------------------
def _fmt(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}f}"


def _intervals(ivs: tuple[tuple[float, float], ...]) -> str:
    if not ivs:
        return "none (closed)"
    return ", ".join(f"[{a:.1f}, {b:.1f}]" for a, b in ivs)


def render_report(repro: Any, out: Path, wall_s: float) -> str:
    """``report.md``: Section IV's numbers next to formopt's, with what produced them."""
    from formopt import __version__
    from formopt.paper import (
        PASSAGE_X,
        RIDGE_X,
        RIDGE_Y_RANGE,
        SLOT_XY,
        fraction_text,
        free_intervals,
        gains_text,
        passage_claim,
    )

    sc = repro.scenario
    grid = sc.grid
    m = repro.methods
    cp, ce = m["paper"].certificate, m["exact"].certificate
    rp, re_ = max(cp.radius), max(ce.radius)
    lb = max((b for b in ce.lower_bound if b is not None), default=None)
    K = repro.disturbance
    x_mid = 0.5 * (RIDGE_X[0] + RIDGE_X[1])
    lines = [
        "# Ögren & Leonard (ICRA 2003), Section IV, reproduced",
        "",
        f"Written by `formopt paper --out {out}` (formopt {__version__}) in {wall_s:.1f} s. "
        "The inputs are in `inputs/`; rerun the closed loop alone with "
        "`formopt run inputs/paper.toml` (paper regions) or change `[certify] method`.",
        "",
        f"Scenario: {grid.cols} × {grid.rows} cells of {grid.resolution_m:g} m, x ∈ "
        f"[{grid.extent[0]:g}, {grid.extent[1]:g}], y ∈ [{grid.extent[2]:g}, "
        f"{grid.extent[3]:g}] m; leader start {list(sc.start)}, goal {list(sc.goal)}; "
        f"{sc.formation.mode} mode, {gains_text(sc.formation)}, disturbance bound "
        f"{K:.6f} m/s² ({fraction_text(K)}); "
        f"planner {sc.planner.kind}, dt {sc.dt_s:g} s, disturbances in the run: "
        f"{sc.disturbance.model} (as in the paper).",
        "",
        "## Example 2.10: the uncertainty region",
        "",
        "| quantity | paper | formopt | produced by |",
        "|---|---|---|---|",
        f"| ISS gain γ in ‖x‖ ≤ γ‖u_dist‖ | 9 | {_fmt(repro.iss_gain_unrounded)} (√80), "
        f"rounded up: {_fmt(repro.iss_gain_paper, 1)} | `certify(formation, method=\"paper\")` "
        "(`formopt certify inputs/paper_triangle.toml --method paper`) |",
        f"| disturbance bound ‖u_dist‖ | 1/24 | {_fmt(K, 6)} | `inputs/paper_triangle.toml` |",
        f"| UR radius ‖r_i − r_1 − d_1i‖ (paper's bound) | 3/8 = 0.375 | {_fmt(rp)} | "
        f"method `paper`: γ · {fraction_text(K)} |",
        f"| UR radius, exact worst case | — | {_fmt(re_)} (a disturbance reaches "
        f"{_fmt(lb)}) | method `exact` (`formopt certify ... --method exact`) |",
        f"| exact / paper | — | {_fmt(re_ / rp, 3)} | |",
        "",
        f"The FLO uses discs of UR radius + body radius: {_fmt(rp + max(cp.body_radius), 3)} m "
        f"(paper) and {_fmt(re_ + max(ce.body_radius), 3)} m (exact) around each follower's "
        f"perfect-formation position, {_fmt(max(cp.body_radius), 2)} m around the leader.",
        "",
        "## Obstacle set, FLO and navigation function (Figs. 4, 5, 6, 8)",
        "",
        f"| | O (the map) | FLO, {LABEL['paper']} | FLO, {LABEL['exact']} |",
        "|---|---|---|---|",
        f"| blocked cells | {int(grid.occupied.sum())} | {int(m['paper'].flo.blocked.sum())} | "
        f"{int(m['exact'].flo.blocked.sum())} |",
        f"| free y-intervals on x = {PASSAGE_X:g} (the double passage) | "
        f"{_intervals(free_intervals(~grid.occupied, grid, PASSAGE_X))} | "
        f"{_intervals(m['paper'].slot(PASSAGE_X))} | "
        f"{_intervals(m['exact'].slot(PASSAGE_X))} |",
        f"| free y-intervals on x = {SLOT_XY[0]:g} (the slot) | "
        f"{_intervals(free_intervals(~grid.occupied, grid, SLOT_XY[0]))} | "
        f"{_intervals(m['paper'].slot())} | {_intervals(m['exact'].slot())} |",
        f"| NF ridge on x = {x_mid:g} (y of the NF's local maximum in "
        f"[{RIDGE_Y_RANGE[0]:g}, {RIDGE_Y_RANGE[1]:g}]) | — | "
        f"{_fmt(m['paper'].ridge()[1], 2)} | {_fmt(m['exact'].ridge()[1], 2)} |",
        f"| NF at the start, m | — | {_fmt(float(m['paper'].nf.value(np.asarray(sc.start))), 2)}"
        f" | {_fmt(float(m['exact'].nf.value(np.asarray(sc.start))), 2)} |",
        "",
        "Produced by `leader_obstacles(grid, regions_from_certificate(cert))` and "
        "`navigation_function(grid, goal, free=flo.free)` (octile metric); the intervals "
        "are maximal runs of free cells in the grid column containing x.",
        "",
        "## Closed loop (Figs. 7, 8)",
        "",
        f"| | {LABEL['paper']} | {LABEL['exact']} |",
        "|---|---|---|",
    ]
    sums = {k: m[k].run.summary() for k in METHODS}
    rows = [
        ("reached goal", lambda s, k: str(s["reached_goal"])),
        ("time to goal, s", lambda s, k: _fmt(s["time_to_goal_s"], 2)),
        ("leader path length, m", lambda s, k: _fmt(s["path_length_m"], 2)),
        ("collisions (steps × robots)", lambda s, k: str(s["collisions"])),
        ("UR violations (steps × robots)", lambda s, k: str(s["ur_violations"])),
        ("min clearance (body to obstacle), m", lambda s, k: _fmt(s["min_clearance_m"], 3)),
        ("max deviation / certified radius", lambda s, k: _fmt(s["max_deviation_to_radius"], 3)),
        ("leader samples inside the FLO", lambda s, k: str(m[k].leader_in_flo())),
        ("control periods without an admissible candidate",
         lambda s, k: str(int((~np.isfinite(m[k].run.leader_plan_values)).sum()))),
        ("planner solve time median / p95, ms",
         lambda s, k: f"{s['solve_ms']['median']:.1f} / {s['solve_ms']['p95']:.1f}"),
        ("simulated / wall time, s", lambda s, k: f"{s['simulated_s']:.1f} / {s['wall_s']:.1f}"),
    ]
    for name, get in rows:
        lines.append(f"| {name} | {get(sums['paper'], 'paper')} | {get(sums['exact'], 'exact')} |")
    lines += [
        "",
        "Produced by `simulate(scenario)` with `[certify] method` set to each method "
        "(`formopt run inputs/paper.toml --json`); collisions and clearances are checked "
        "against the true map at every step, the leader against this report's FLO grid.",
        "",
        "## Beyond the paper: the worst-case disturbance",
        "",
        "The paper simulates without disturbances, so its robots sit at the centres of their "
        "regions. The same runs under `[disturbance] model = \"worst\"` (bang-bang at the "
        f"bound {fraction_text(K)}, aligned to push each follower outward) test the regions "
        "themselves:",
        "",
        f"| | {LABEL['paper']} | {LABEL['exact']} |",
        "|---|---|---|",
    ]
    worst = {k: m[k].stress_run.summary() for k in METHODS}
    for name, key, digits in (("reached goal", "reached_goal", None),
                              ("collisions", "collisions", None),
                              ("UR violations", "ur_violations", None),
                              ("max deviation / certified radius", "max_deviation_to_radius", 3),
                              ("min clearance, m", "min_clearance_m", 3)):
        cells = [str(worst[k][key]) if digits is None else _fmt(worst[k][key], digits)
                 for k in METHODS]
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        "A ratio near 1 means the region is tight (the disturbance drives the follower to its "
        "edge); a small ratio measures how conservative the bound is.",
        "",
        "## Figures",
        "",
        f"- `{FIGURES['obstacles']}` — the obstacle set O (paper Fig. 4).",
        f"- `{FIGURES['regions']}` — the perfect formation with its uncertainty regions "
        "(Fig. 2) and their discretisation on the map's cells (Fig. 5), paper bound and exact.",
        f"- `{FIGURES['flo']}` — the FLO for both regions (Fig. 6): "
        f"{passage_claim(grid, [m[k].flo.free for k in METHODS])}.",
        f"- `{FIGURES['trajectories']}`, `{FIGURES['trajectories_exact']}` — trajectories of "
        "the three robots with circles of the region sizes (Fig. 7).",
        f"- `{FIGURES['flo_nf_path']}`, `{FIGURES['flo_nf_path_exact']}` — FLO, NF level "
        "curves and leader path (Fig. 8).",
        f"- `{FIGURES['deviation']}` — under the worst-case disturbance, each follower's "
        "deviation against its certified radius.",
        f"- `{FIGURES['values']}` — the control Lyapunov function along both runs.",
        "",
        "## Compute time",
        "",
        "| step | " + " | ".join(METHODS) + " |",
        "|---|---|---|",
    ]
    for step in ("certify", "flo", "navfn", "simulate", "simulate_worst"):
        lines.append(f"| {step}, s | " + " | ".join(
            _fmt(m[k].compute_s.get(step), 3) for k in METHODS) + " |")
    lines.append("")
    return "\n".join(lines)
