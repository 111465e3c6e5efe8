"""``formopt navfn MAP --goal X Y`` or ``formopt navfn SCENARIO.toml``: a navigation function.

With ``--formation`` (or a scenario) the NF is over the FLO's free cells; with a
scenario it is the NF ``formopt run`` plans on, computed by the same code.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formopt.commands._io import atomic_output, output_path, print_json
from formopt.commands._maps import load_inputs
from formopt.exceptions import InfeasibleError

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Compute the NF (over the FLO's free cells with a formation), report, write it.

    ``compute_s`` times :func:`formopt.navfn.navigation_function` alone: no file
    reading, no certification or FLO, no imports or JIT compilation.
    """
    from formopt.navfn import navigation_function, warm_up

    out = output_path(args.out, (".npz", ".png", ".yaml"), args.force) if args.out else None
    if out is not None and out.suffix.lower() == ".yaml":  # ROS map_server YAML + PGM
        from formopt.ros_export import image_path_for

        output_path(image_path_for(out), (".pgm",), args.force)
    inputs = load_inputs(args, "navfn")
    grid, goal = inputs.grid, inputs.goal
    maps = flo_blocked = None
    if inputs.formation is not None:
        from formopt.pipeline import leader_maps

        maps = leader_maps(grid, inputs.formation, inputs.method, None, inputs.robot)
        flo_blocked = maps.flo.blocked
        if grid.contains(goal):
            r, c = grid.cell_of(goal)
            if not grid.occupied[r, c] and flo_blocked[r, c]:
                raise InfeasibleError(
                    f"navfn: expected the goal outside the formation's FLO, got "
                    f"({goal[0]:g}, {goal[1]:g}) in a cell where some robot would touch an "
                    f"obstacle or leave the map"
                )
    if args.metric == "euclidean":
        import skfmm  # noqa: F401 -- imported here so compute_s excludes it
    else:
        warm_up()  # loads (or compiles, once) the optional numba kernel: not computation
    from scipy import ndimage  # noqa: F401 -- likewise

    if maps is not None:
        maps = maps.with_nf(grid, goal, metric=args.metric)
        nf, compute_s = maps.nf, maps.compute_s["navfn"]
    else:
        t0 = time.perf_counter()
        nf = navigation_function(grid, goal, metric=args.metric)
        compute_s = time.perf_counter() - t0

    if out is not None and out.suffix.lower() == ".yaml":
        # ROS map_server YAML + the PGM it names, each staged and renamed like below.
        from formopt.ros_export import image_path_for, write_nf_map

        pgm = image_path_for(out)
        with atomic_output(out, args.force) as tmp, atomic_output(pgm, args.force) as tmp_pgm:
            write_nf_map(tmp, grid, nf.values, image_to=tmp_pgm, image_name=pgm.name)
    elif out is not None:
        # Written under a temporary name and renamed: never half written, never replacing
        # a file that appeared meanwhile (without --force).
        with atomic_output(out, args.force) as tmp:
            if out.suffix.lower() == ".npz":
                np.savez_compressed(
                    tmp,
                    nf=nf.values,
                    resolution=np.float64(grid.resolution_m),
                    origin=np.asarray(grid.origin_xy, dtype=float),
                )
            else:
                from formopt.plot import plot_navfn, save

                save(plot_navfn(grid, nf.values, flo_blocked=flo_blocked, goal=nf.goal_xy,
                                title=f"navigation function ({nf.metric}) level curves, m"),
                     tmp)

    reachable = int(np.isfinite(nf.values).sum())
    if args.json:
        print_json(
            {"rows": grid.rows, "cols": grid.cols, "reachable_cells": reachable,
             "compute_s": compute_s}
        )
    else:
        finite = nf.values[np.isfinite(nf.values)]
        print(
            f"NF ({nf.metric}): {reachable} of {nf.values.size} cells reach the goal "
            f"({goal[0]:g}, {goal[1]:g}); farthest {finite.max():.3f} m; "
            f"{grid.rows} x {grid.cols} at {grid.resolution_m:g} m, {compute_s:.3f} s"
            + (f"; wrote {out}" if out is not None else "")
        )
    return 0
