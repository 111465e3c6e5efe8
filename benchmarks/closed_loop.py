"""Closed-loop speed: the paper scenario with the discrete planner, against real time.

    python benchmarks/closed_loop.py [--repeat 3] [--scenario examples/paper.toml]

Prints, per run and as the median over ``--repeat`` runs in this process, the ratio
simulated time / wall time (target: >= 10), and where the wall time goes: certification,
FLO and NF before the loop (``setup``), the planner's steps (``planner``), and the
rest of the loop (integration, disturbances, sensing, monitors: ``loop``). The setup is
timed separately in the same process (the baseline every ratio is taken against).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from formopt.scenario import load_scenario
from formopt.simulate import prepare, simulate

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "examples" / "paper.toml"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--planner", default="discrete")
    args = ap.parse_args()

    scenario = load_scenario(args.scenario)
    simulate(scenario, planner_kind=args.planner)  # warm-up: imports, caches
    ratios = []
    for k in range(args.repeat):
        t0 = time.perf_counter()
        setup = prepare(scenario)
        setup_s = time.perf_counter() - t0
        # The run starts from the setup (as `formopt run` does): its wall time is the loop.
        r = simulate(scenario, setup, planner_kind=args.planner)
        s = r.summary()
        planner_s = float(r.solve_s.sum())
        loop_s = r.wall_s - planner_s
        ratio = s["simulated_s"] / (setup_s + r.wall_s)
        ratios.append(ratio)
        print(
            f"run {k}: simulated {s['simulated_s']:.2f} s in {setup_s + r.wall_s:.3f} s wall -> "
            f"{ratio:.1f}x real time (setup {setup_s:.3f} s, planner {planner_s:.3f} s over "
            f"{s['control_steps']} steps, loop {loop_s:.3f} s over {s['steps']} steps = "
            f"{1e6 * loop_s / s['steps']:.1f} us/step); reached_goal={s['reached_goal']}, "
            f"collisions={s['collisions']}, ur_violations={s['ur_violations']}"
        )
    med = statistics.median(ratios)
    print(f"median simulated/wall ratio over {len(ratios)} runs: {med:.1f}x "
          f"({'meets' if med >= 10 else 'MISSES'} the 10x target)")


if __name__ == "__main__":
    main()
