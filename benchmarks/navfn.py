"""Speed of formopt.navfn against scipy's Dijkstra, run in the same process.

Usage: ``python benchmarks/navfn.py [--quick]``

Maps: Moving AI ``AcrosstheCape`` (768 x 768) and the ROS ``warehouse`` (1674 x 1006,
1.7 M cells, read from ../shared/data), plus ``maze512-32-9`` for information (long
corridors: many buckets of few cells, the hardest case for a bucket method).

Baseline: ``scipy.sparse.csgraph.dijkstra`` from the goal on the 8-connected,
no-corner-cutting grid graph, *including* building that graph with numpy (vectorised
edge lists, CSR). Two builds are timed, undirected (4 edge directions, ``directed=False``)
and directed (8 directions); the faster one is the baseline. The octile NF must equal
the baseline's distances (checked), and we time ``navigation_function`` as a user
calls it (validation, the computation, conversion to metres).

Timing is process CPU time (``time.process_time``), best of the repeats: the machine is
shared, and wall time there mostly measures the neighbours. The octile NF is timed with
the optional numba kernel (when numba is installed; loaded and, the first time, compiled
before timing — that one-off cost is printed) and with the numpy loop alone.

Incremental: on the warehouse, a 1 m x 1 m patch (34 x 34 cells) becomes occupied, then
free again, at several places; ``NavigationFunction.update`` against a full recompute,
results compared bit for bit.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

import formopt._octile as octile_module
from formopt.grid import load_map
from formopt.navfn import navigation_function, warm_up

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
MAPS = {
    "AcrosstheCape": SHARED / "movingai/gppc/AcrosstheCape.map",
    "warehouse": SHARED / "ros/nav2_sandbox_warehouse/warehouse.yaml",
    "maze512-32-9": SHARED / "movingai/maze512-32-9.map",
}


def _best(fn, repeat: int):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def scipy_octile(free: np.ndarray, goal: int, directed: bool) -> np.ndarray:
    """Baseline: build the grid graph on the free cells and run scipy's Dijkstra."""
    rows, cols = free.shape
    ids = np.full(free.shape, -1, dtype=np.int32)
    ids[free] = np.arange(int(free.sum()), dtype=np.int32)
    moves = [(0, 1), (1, 0), (1, 1), (1, -1)]
    if directed:
        moves += [(-dr, -dc) for dr, dc in moves]
    src, dst, wts = [], [], []
    for dr, dc in moves:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        ok = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
        src.append(ids[r0:r1, c0:c1][ok])
        dst.append(ids[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
        wts.append(np.full(src[-1].size, math.sqrt(2.0) if dr and dc else 1.0))
    n = int(free.sum())
    graph = sp.csr_matrix(
        (np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
    )
    d = dijkstra(graph, directed=directed, indices=int(ids.ravel()[goal]))
    out = np.full(free.shape, np.inf)
    out[free] = d
    return out


def _goals(free: np.ndarray, k: int, seed: int = 0) -> list[int]:
    from scipy import ndimage

    labels, _ = ndimage.label(free)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.flatnonzero(labels.ravel() == big)
    rng = np.random.default_rng(seed)
    return [int(c) for c in rng.choice(cells, k, replace=False)]


def _numpy_only(fn):
    saved = octile_module._USE_NUMBA
    octile_module._USE_NUMBA = False
    try:
        return fn()
    finally:
        octile_module._USE_NUMBA = saved


def bench_full(name: str, path: Path, goals: int, repeat: int) -> None:
    grid = load_map(path)
    free = ~grid.occupied
    h = grid.resolution_m
    compiled = octile_module._compiled() is not None
    ratios, np_ratios, eratios = [], [], []
    for g in _goals(free, goals):
        r, c = divmod(g, grid.cols)
        goal_xy = grid.cell_center(r, c)
        t_und, ref = _best(lambda g=g: scipy_octile(free, g, False), repeat)
        t_dir, _ = _best(lambda g=g: scipy_octile(free, g, True), repeat)
        t_base = min(t_und, t_dir)
        t_ours, nf = _best(lambda xy=goal_xy: navigation_function(grid, xy), repeat)
        t_np, nf_np = _best(
            lambda xy=goal_xy: _numpy_only(lambda: navigation_function(grid, xy)), repeat
        )
        t_fmm, _ = _best(
            lambda xy=goal_xy: navigation_function(grid, xy, metric="euclidean"), repeat
        )
        fin = np.isfinite(ref)
        assert np.array_equal(fin, np.isfinite(nf.values))
        assert np.array_equal(nf.values, nf_np.values)
        err = float(np.max(np.abs(nf.values[fin] / h - ref[fin])))
        ratios.append(t_ours / t_base)
        np_ratios.append(t_np / t_base)
        eratios.append(t_fmm / t_base)
        print(f"{name:14s} goal {r:4d},{c:4d}  scipy {t_base:6.3f} s (undirected "
              f"{t_und:.3f}, directed {t_dir:.3f})  octile {t_ours:6.3f} s "
              f"({'numba' if compiled else 'numpy'}) ratio {t_ours / t_base:5.2f}, numpy "
              f"loop {t_np:6.3f} s ratio {t_np / t_base:5.2f}  | euclidean {t_fmm:6.3f} s "
              f"({t_fmm / t_base:4.2f}x)  max |octile - scipy| {err:.1e} cells")
    print(f"{name:14s} octile / scipy: median {np.median(ratios):.2f}, worst "
          f"{max(ratios):.2f}; numpy loop alone: median {np.median(np_ratios):.2f}, worst "
          f"{max(np_ratios):.2f} (target <= 1.0); euclidean / scipy median "
          f"{np.median(eratios):.2f}")


def bench_update(path: Path, places: int, repeat: int) -> None:
    grid = load_map(path)
    free = ~grid.occupied
    side = int(round(1.0 / grid.resolution_m)) + 1  # cells covering 1 m
    goal = _goals(free, 1, seed=1)[0]
    goal_xy = grid.cell_center(*divmod(goal, grid.cols))
    nf = navigation_function(grid, goal_xy)
    rng = np.random.default_rng(2)
    ratios, np_ratios = [], []
    for _ in range(places):
        while True:
            r0 = int(rng.integers(0, grid.rows - side))
            c0 = int(rng.integers(0, grid.cols - side))
            gr, gc = divmod(goal, grid.cols)
            patch = np.isfinite(nf.values[r0 : r0 + side, c0 : c0 + side])
            if patch.mean() > 0.5 and not (r0 <= gr < r0 + side and c0 <= gc < c0 + side):
                break
        rr, cc = np.meshgrid(np.arange(r0, r0 + side), np.arange(c0, c0 + side), indexing="ij")
        rr, cc = rr.ravel(), cc.ravel()
        for label, value in (("blocked", False), ("freed", True)):
            new_free = nf.free.copy()
            new_free[rr, cc] = value & free[rr, cc]
            t_up, up = _best(lambda f=new_free, n=nf, r=rr, c=cc: n.update(f, r, c), repeat)
            t_up_np, up_np = _best(
                lambda f=new_free, n=nf, r=rr, c=cc: _numpy_only(lambda: n.update(f, r, c)),
                repeat,
            )
            assert np.array_equal(up.values, up_np.values)
            t_full, full = _best(
                lambda f=new_free: navigation_function(grid, goal_xy, free=f), repeat
            )
            same = np.array_equal(up.values, full.values)
            assert same
            ratios.append(t_full / t_up)
            np_ratios.append(t_full / t_up_np)
            print(f"warehouse update: 1 m² at rows {r0}-{r0 + side - 1}, cols {c0}-"
                  f"{c0 + side - 1} {label:7s}  update {t_up:6.3f} s (numpy loop "
                  f"{t_up_np:6.3f} s)  recompute {t_full:6.3f} s  speed-up "
                  f"{t_full / t_up:6.1f}x ({t_full / t_up_np:5.1f}x)  equal: {same}")
            nf = up
    print(f"warehouse update speed-up over recompute: median {np.median(ratios):.1f}x, "
          f"worst {min(ratios):.1f}x; numpy loop update: median {np.median(np_ratios):.1f}x, "
          f"worst {min(np_ratios):.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one goal, one repeat")
    args = parser.parse_args()
    goals, repeat = (1, 1) if args.quick else (3, 3)
    t0 = time.perf_counter()
    warm_up()
    kernel = "numba kernel" if octile_module._compiled() is not None else "numpy loop only"
    print(f"octile NF: {kernel}; load/compile before timing {time.perf_counter() - t0:.2f} s"
          " wall (once)")
    for name, path in MAPS.items():
        bench_full(name, path, goals, repeat)
    bench_update(MAPS["warehouse"], 2 if args.quick else 5, repeat)


if __name__ == "__main__":
    main()
