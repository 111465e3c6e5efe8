"""``formopt flo MAP --formation F.toml``: the formation-leader obstacle map of a map."""

from __future__ import annotations

import argparse
import time

import numpy as np

from formopt.commands._io import output_path, print_json

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Certify the formation, compute its FLO on the map, report and optionally write it.

    ``compute_s`` times :func:`formopt.flo.leader_obstacles` alone: no file reading,
    no certification, no imports.
    """
    from formopt.certify import certify
    from formopt.flo import leader_obstacles, regions_from_certificate
    from formopt.formation import load_formation
    from formopt.grid import load_map

    out = output_path(args.out, (".npz", ".png", ".yaml"), args.force) if args.out else None
    if out is not None and out.suffix.lower() == ".yaml":  # ROS map_server YAML + PGM
        from formopt.ros_export import image_path_for

        output_path(image_path_for(out), (".pgm",), args.force)
    grid = load_map(args.map, args.resolution)
    formation = load_formation(args.formation)
    regions = regions_from_certificate(certify(formation, method=args.method))

    t0 = time.perf_counter()
    flo = leader_obstacles(grid, regions)
    compute_s = time.perf_counter() - t0

    if out is not None:
        if out.suffix.lower() == ".yaml":
            from formopt.ros_export import write_flo_map

            write_flo_map(out, grid, flo.blocked)
        elif out.suffix.lower() == ".npz":
            np.savez_compressed(
                out,
                flo=flo.blocked,
                occupied=grid.occupied,
                resolution=np.float64(grid.resolution_m),
                origin=np.asarray(grid.origin_xy, dtype=float),
            )
        else:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            from formopt.plot import plot_flo, save

            fig = plot_flo(grid, flo.blocked)
            save(fig, out)
            plt.close(fig)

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
