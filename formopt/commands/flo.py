"""``formopt flo MAP --formation F.toml`` or ``formopt flo SCENARIO.toml``: a FLO.

With a scenario, the FLO is the one ``formopt run`` plans on (true map, the scenario's
certification method, unicycle bodies grown), computed by the same code.
"""

from __future__ import annotations

import argparse

import numpy as np

from formopt.commands._io import atomic_output, output_path, print_json
from formopt.commands._maps import load_inputs
from formopt.exceptions import ScenarioError

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Certify the formation, compute its FLO on the map, report and optionally write it.

    ``compute_s`` times :func:`formopt.flo.leader_obstacles` alone: no file reading,
    no certification, no imports.
    """
    from formopt.pipeline import leader_maps

    if getattr(args, "heading", None) is not None or getattr(args, "all_headings", False):
        from formopt.rotation.scenario_run import flo_cli

        inputs = load_inputs(args, "flo")
        if inputs.scenario is None:
            raise ScenarioError("flo: --heading/--all-headings need a SCENARIO.toml with "
                                "[formation_motion]")
        return flo_cli(args, inputs.scenario)
    out = output_path(args.out, (".npz", ".png", ".yaml"), args.force) if args.out else None
    if out is not None and out.suffix.lower() == ".yaml":  # ROS map_server YAML + PGM
        from formopt.ros_export import image_path_for

        output_path(image_path_for(out), (".pgm",), args.force)
    inputs = load_inputs(args, "flo")
    grid = inputs.grid
    maps = leader_maps(grid, inputs.formation, inputs.method, None, inputs.robot)
    flo = maps.flo
    compute_s = maps.compute_s["flo"]

    if out is not None and out.suffix.lower() == ".yaml":
        # ROS map_server YAML + the PGM it names, each staged and renamed like below.
        from formopt.ros_export import image_path_for, write_flo_map

        pgm = image_path_for(out)
        with atomic_output(out, args.force) as tmp, atomic_output(pgm, args.force) as tmp_pgm:
            write_flo_map(tmp, grid, flo.blocked, image_to=tmp_pgm, image_name=pgm.name)
    elif out is not None:
        # Written under a temporary name and renamed: never half written, never replacing
        # a file that appeared meanwhile (without --force).
        with atomic_output(out, args.force) as tmp:
            if out.suffix.lower() == ".npz":
                np.savez_compressed(
                    tmp,
                    flo=flo.blocked,
                    occupied=grid.occupied,
                    resolution=np.float64(grid.resolution_m),
                    origin=np.asarray(grid.origin_xy, dtype=float),
                )
            else:
                from formopt.plot import plot_flo, save

                save(plot_flo(grid, flo.blocked), tmp)

    flo_cells = int(flo.blocked.sum())
    if args.json:
        print_json(
            {"rows": grid.rows, "cols": grid.cols, "flo_cells": flo_cells, "compute_s": compute_s}
        )
    else:
        share = 100.0 * flo_cells / flo.blocked.size
        print(
            f"FLO: {flo_cells} of {flo.blocked.size} cells blocked ({share:.1f} %), "
            f"{grid.rows} x {grid.cols} at {grid.resolution_m:g} m, {compute_s:.3f} s"
            + (f"; wrote {out}" if out is not None else "")
        )
    return 0
