"""Runs with a disturbed leader: every example and real maps, leader bound raised.

For each scenario the leader's disturbance bound is set to ``FRACTION · a_max`` and the
run is repeated under ``worst`` and ``random``; printed per run: goal reached,
collisions, UR violations, tube violations, the tube radius and the largest tube error.

    .venv/bin/python verification/disturbed_leader.py [--fraction 0.1] [files...]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from formopt.exceptions import InfeasibleError
from formopt.scenario import DisturbanceSettings, Scenario, load_scenario
from formopt.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("u_trap", "paper", "sensing_clutter", "unicycle", "narrow_passage",
            "turtlebot3_world")


def disturbed(sc: Scenario, fraction: float, model: str, seed: int = 0) -> Scenario:
    """``sc`` with the leader's bound ``fraction · a_max`` and the given model."""
    f = sc.formation
    robots = list(f.robots)
    ld = f.leader_index
    robots[ld] = dataclasses.replace(robots[ld], disturbance=fraction * f.leader_accel_max)
    f = dataclasses.replace(f, robots=tuple(robots))
    return dataclasses.replace(sc, formation=f,
                               disturbance=DisturbanceSettings(model=model, seed=seed))


def main(argv: list[str] | None = None) -> int:
    """Run the campaign; exit 1 if any run fails a target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--models", default="worst,random")
    ap.add_argument("--method", default=None, help="override [certify] method")
    args = ap.parse_args(argv)
    files = args.files or [ROOT / "examples" / f"{x}.toml" for x in EXAMPLES]
    bad = 0
    for path in files:
        base = load_scenario(path)
        if args.method:
            base = dataclasses.replace(base, certify_method=args.method)
        for model in args.models.split(","):
            sc = disturbed(base, args.fraction, model)
            t0 = time.perf_counter()
            try:
                res = simulate(sc)
            except InfeasibleError as exc:
                bad += 1
                print(f"{path.name:24s} {model:6s} refused: {exc}", flush=True)
                continue
            s = res.summary()
            lead = s["robots"][res.leader_index]
            ok = (s["reached_goal"] and s["collisions"] == 0 and s["ur_violations"] == 0
                  and s["tube_violations"] == 0)
            bad += not ok
            print(f"{path.name:24s} {model:6s} K1={sc.formation.leader.disturbance:.3f} "
                  f"goal={s['reached_goal']!s:5s} t={s['time_to_goal_s']} coll={s['collisions']} "
                  f"ur={s['ur_violations']} tube={s['tube_violations']} "
                  f"rho={lead['certified_radius_m']:.4f} max_tube={lead['max_deviation_m']:.4f} "
                  f"max_dev/R={s['max_deviation_to_radius']:.3f} act={s['actuator_violations']} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
