"""Speed of the lifted FLO (formopt.rotation.lifted) against 36 fixed-heading FLOs.

Usage: ``python benchmarks/rotation.py [--repeat N] [--wall] [--planner]``

``--planner`` also runs ``examples/corridor_turn.toml`` and ``examples/shrink_gap.toml``
in closed loop and prints the rotating discrete planner's step times (wall).

Map: 500 x 500 random map at 0.05 m (benchmarks/flo.py's generator, 1/4 of the
boxes); formation: benchmarks/flo.py's 4 discs (offsets up to 3 m, radii 0.2-0.5 m);
36 heading bins. Baseline: :func:`formopt.flo.leader_obstacles` at each bin's centre
heading (36 exact fixed-heading FLOs, which cover only the 36 headings, not the bins).
Both are timed cold (kernel caches cleared: the first map of a run) and warm (kernels
memoised: a map update under sensing); medians of interleaved runs, CPU time.
Before timing, every fixed-heading FLO is checked to be inside its lifted bin.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from flo import FORMATION  # noqa: E402

from formopt.flo import Disc, _disc_spans, leader_obstacles  # noqa: E402
from formopt.grid import OccupancyGrid  # noqa: E402
from formopt.rotation import lifted  # noqa: E402

BINS = 36


def random_map(rng: np.random.Generator, n: int = 500, h: float = 0.05) -> OccupancyGrid:
    occ = rng.random((n, n)) < 0.002
    for _ in range(38):  # boxes and walls: flo.py's density
        r, c = rng.integers(0, n, 2)
        hr, wc = rng.integers(2, 40, 2)
        occ[r : r + hr, c : c + wc] = True
    return OccupancyGrid(occ, h, (0.0, 0.0))


def fixed_flos(grid: OccupancyGrid) -> list[np.ndarray]:
    out = []
    for k in range(BINS):
        th = 2 * math.pi * k / BINS
        c, s = math.cos(th), math.sin(th)
        discs = [Disc((c * d.center[0] - s * d.center[1], s * d.center[0] + c * d.center[1]),
                      d.radius) for d in FORMATION]
        out.append(leader_obstacles(grid, discs).blocked)
    return out


def lifted_flo(grid: OccupancyGrid) -> np.ndarray:
    return lifted.lifted_obstacles(grid, [d.center for d in FORMATION],
                                   [d.radius for d in FORMATION], heading_bins=BINS).blocked


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--wall", action="store_true", help="wall-clock instead of CPU time")
    ap.add_argument("--planner", action="store_true", help="also time the planner steps")
    args = ap.parse_args()
    clock = time.perf_counter if args.wall else time.process_time
    grid = random_map(np.random.default_rng(0))
    got = lifted_flo(grid)
    for k, b in enumerate(fixed_flos(grid)):
        if (b & ~got[0, k]).any():
            raise SystemExit(f"bin {k}: the fixed-heading FLO is not inside the lifted bin")
    cases = {
        "lifted cold": (lambda: lifted._cached_kernels.cache_clear(), lifted_flo),
        "36 fixed cold": (lambda: _disc_spans.cache_clear(), fixed_flos),
        "lifted warm": (lambda: None, lifted_flo),
        "36 fixed warm": (lambda: None, fixed_flos),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeat):
        for name, (reset, fn) in cases.items():
            reset()
            t = clock()
            fn(grid)
            times[name].append(clock() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"500x500 map, 4 robots, {BINS} heading bins, {args.repeat} interleaved runs, "
          f"{'wall' if args.wall else 'CPU'} time (median)")
    for k, v in med.items():
        print(f"  {k:14s} {v * 1e3:8.1f} ms")
    print(f"  ratio cold     {med['lifted cold'] / med['36 fixed cold']:.2f}x   (target <= 0.5x)")
    print(f"  ratio warm     {med['lifted warm'] / med['36 fixed warm']:.2f}x   (target <= 0.5x)")
    print(f"  lifted blocked {got.mean():.1%} of (heading, cell); one fixed FLO "
          f"{np.mean(fixed_flos(grid)):.1%}")
    if args.planner:
        from formopt.rotation.scenario_run import rotating_setup, run_scenario
        from formopt.scenario import load_scenario

        examples = Path(__file__).resolve().parent.parent / "examples"
        for name in ("corridor_turn.toml", "shrink_gap.toml"):
            setup = rotating_setup(load_scenario(examples / name))
            run, summary = run_scenario(setup)
            ms = summary["solve_ms"]
            print(f"  {name}: {len(run.solve_s)} planner steps, median {ms['median']:.2f} ms, "
                  f"p95 {ms['p95']:.2f} ms, max {ms['max']:.2f} ms (target median <= 5 ms); "
                  f"reached {summary['reached_goal']}, collisions {summary['collisions']}, "
                  f"UR violations {summary['ur_violations']}")


if __name__ == "__main__":
    main()
