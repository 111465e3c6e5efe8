"""Runs with a disturbed leader: every example and real maps, leader bound raised.

For each scenario the leader's disturbance bound is set to ``FRACTION · a_max`` and the
run is repeated under ``worst`` and ``random``; printed per run: goal reached,
collisions, UR violations, tube violations, the tube radius and the largest tube error.

    .venv/bin/python verification/disturbed_leader.py [--fraction 0.1] [files...]
    .venv/bin/python verification/disturbed_leader.py --movingai arena.map arena.map.scen

``--movingai MAP SCEN`` (names under ../shared/data/movingai) runs ``--count`` tasks of
the ``.scen`` file (lengths 10-60 cells, spread over the file; seeded random pairs of
open cells when too few tasks are feasible) with a two-robot formation (1 m cells),
alternating follow and broadcast mode.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.grid import load_map
from formopt.scenario import DisturbanceSettings, Scenario, load_scenario, scenario_from_mapping
from formopt.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
MOVINGAI = ROOT.parent / "shared" / "data" / "movingai"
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


def movingai_scenarios(map_name: str, scen_name: str, count: int) -> list[tuple[str, Scenario]]:
    """``count`` tasks of a Moving AI ``.scen`` file as two-robot scenarios.

    Tasks whose undisturbed run is already infeasible (start or goal cell next to a wall:
    with 1 m cells the FLO blocks it) are skipped, so that any refusal printed is due to
    the disturbed leader.
    """
    from formopt.simulate import check_feasible

    grid = load_map(MOVINGAI / map_name)
    top = grid.rows - 1
    lines = [ln.split() for ln in (MOVINGAI / scen_name).read_text().splitlines()[1:]
             if ln.strip()]
    tasks = [f for f in lines if 10 <= float(f[8]) <= 60]
    blocked = grid.blocked

    def open_cell(r: int, c: int) -> bool:  # the cell and its 8 neighbours are free
        r0, c0 = max(r - 1, 0), max(c - 1, 0)
        return r > 0 and c > 0 and not blocked[r0:r + 2, c0:c + 2].any()

    tasks = [f for f in tasks if open_cell(top - int(f[5]), int(f[4]))
             and open_cell(top - int(f[7]), int(f[6]))]
    # The .scen tasks mostly start next to a wall (infeasible for any formation at 1 m
    # cells); fill up with seeded random pairs of open cells 10-60 cells apart.
    rng = np.random.default_rng(0)
    rr, cc = np.nonzero(~blocked)
    for _ in range(2000):
        a, b = rng.integers(rr.size, size=2)
        d = float(np.hypot(rr[a] - rr[b], cc[a] - cc[b]))
        if 10 <= d <= 60 and open_cell(rr[a], cc[a]) and open_cell(rr[b], cc[b]):
            tasks.append(["-", "-", "-", "-", str(cc[a]), str(top - rr[a]), str(cc[b]),
                          str(top - rr[b]), str(d)])
    step = max(1, len(tasks) // max(count, 1))
    out: list[tuple[str, Scenario]] = []
    for f in tasks[::step] + tasks:
        if len(out) >= count:
            break
        k = len(out)
        sx, sy, gx, gy = (int(v) for v in f[4:8])
        start = grid.cell_center(top - sy, sx).tolist()
        goal = grid.cell_center(top - gy, gx).tolist()
        mode = "follow" if k % 2 else "broadcast"
        spacing = -0.8 if k % 2 else -0.5  # follow: the a_max channel widens the regions
        data = {
            "start": start, "goal": goal, "duration_s": 200.0, "dt_s": 0.01,
            "formation": {"mode": mode, "leader_accel_max": 1.0, "robots": [
                {"name": "lead", "body_radius": 0.15},
                {"name": "f", "parent": "lead", "offset": [spacing, 0.0], "kp": 4.0,
                 "kd": 4.0, "disturbance": 0.05, "body_radius": 0.1}]},
            "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 1.0,
                        "kp": 1.0},
        }
        sc = scenario_from_mapping(data, MOVINGAI, grid=grid)
        try:
            check_feasible(sc)
        except InfeasibleError:
            continue
        out.append((f"{map_name}#{k}:{mode}", sc))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the campaign; exit 1 if any run fails a target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--models", default="worst,random")
    ap.add_argument("--method", default=None, help="override [certify] method")
    ap.add_argument("--movingai", nargs=2, metavar=("MAP", "SCEN"))
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--period", type=float, default=None, help="[controller] period_s")
    args = ap.parse_args(argv)
    if args.movingai:
        runs = movingai_scenarios(*args.movingai, args.count)
    else:
        files = args.files or [ROOT / "examples" / f"{x}.toml" for x in EXAMPLES]
        runs = [(p.name, load_scenario(p)) for p in files]
    bad = 0
    for label, base in runs:
        if args.method:
            base = dataclasses.replace(base, certify_method=args.method)
        if args.period:
            base = dataclasses.replace(base, controller_period_s=args.period)
        for model in args.models.split(","):
            sc = disturbed(base, args.fraction, model)
            t0 = time.perf_counter()
            try:
                res = simulate(sc)
            except InfeasibleError as exc:
                bad += 1
                print(f"{label:24s} {model:6s} refused: {exc}", flush=True)
                continue
            s = res.summary()
            lead = s["robots"][res.leader_index]
            ok = (s["reached_goal"] and s["collisions"] == 0 and s["ur_violations"] == 0
                  and s["tube_violations"] == 0)
            bad += not ok
            print(f"{label:24s} {model:6s} K1={sc.formation.leader.disturbance:.3f} "
                  f"goal={s['reached_goal']!s:5s} t={s['time_to_goal_s']} coll={s['collisions']} "
                  f"ur={s['ur_violations']} tube={s['tube_violations']} "
                  f"rho={lead['certified_radius_m']:.4f} max_tube={lead['max_deviation_m']:.4f} "
                  f"max_dev/R={s['max_deviation_to_radius']:.3f} act={s['actuator_violations']} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
