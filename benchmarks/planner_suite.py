"""Discrete vs continuous (receding-horizon) planner on >= 20 maps, against the limit T*.

Usage: ``python benchmarks/planner_suite.py [--only NAME ...] [--planners discrete,continuous]
[--json OUT.json]``

Maps: the examples (their own scenarios), the shared ROS maps and Moving AI maps
(``/work/shared/data``; Moving AI maps upsampled to 0.25 m cells so that 1-cell doors
stay open for a 0.1 m body), and procedurally generated U-traps, zig-zag corridors and
clutter. For each map, with ``L`` the length of the shortest leader path outside the
FLO (euclidean NF at the start, minus the goal tolerance, which the run may stop short
by), ``v = speed_max``, ``a_cap = min(a_max, (kp/2)·G)`` (``G`` the NF's slope on the
cell graph), no planner can arrive at rest sooner than

    T* = L/v + v/(2·a_cap) + v/(2·a_max)        if L ≥ v²/(2·a_cap) + v²/(2·a_max),

else ``T* = v_p/a_cap + v_p/a_max`` with the peak speed ``v_p`` reached on ``L``.
Printed per map: both planners' reached flag, time / T*, path length, the continuous
planner's fallback rate and per-step solve time (median / p95 of the whole planner step,
NLP included), collisions and UR violations; at the end, the NLP solves' own time per
control step (all solves of a step; terminal-mode steps have none). Absolute times
depend on the machine's load (2 shared cores here); the ratios to T* do not.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from formopt.grid import OccupancyGrid, load_map
from formopt.navfn import navigation_function
from formopt.planner import nf_lipschitz
from formopt.scenario import load_scenario, scenario_from_mapping
from formopt.simulate import prepare, simulate

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path("/work/shared/data")
EXAMPLES = ("u_trap", "narrow_passage", "paper",
            "turtlebot3_world", "sensing_clutter", "unicycle")
ROS = (("nav2_depot", "depot.yaml"), ("nav2_sandbox_warehouse", "warehouse.yaml"),
       ("nav2_sandbox_warehouse", "tb3_sandbox.yaml"), ("nav2_testmap", "testmap.yaml"),
       ("turtlebot3_world", "map.yaml"))
MOVINGAI = ("arena", "random-64-64-20", "room-64-64-8", "maze512-32-9")


def _base(start, goal, duration_s: float, body: float = 0.1) -> dict:
    return {
        "start": [float(start[0]), float(start[1])], "goal": [float(goal[0]), float(goal[1])],
        "duration_s": duration_s, "dt_s": 0.01, "goal_tolerance_m": 0.1,
        "formation": {"mode": "follow", "leader_accel_max": 0.5,
                      "robots": [{"name": "robot", "body_radius": body}]},
        "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 1.0, "kp": 1.0},
        "disturbance": {"model": "none"},
    }


def _pick(grid: OccupancyGrid, body: float, target_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A goal near the free space's centroid and a start about ``target_m`` of path
    away, both at cell centres with the most clearance (deterministic)."""
    from scipy import ndimage

    from formopt.flo import Disc, leader_obstacles

    flo = leader_obstacles(grid, [Disc((0.0, 0.0), body)], unknown_as_occupied=True)
    free = flo.free
    clear = ndimage.distance_transform_edt(free)
    labels, n = ndimage.label(free)
    big = 1 + int(np.argmax(ndimage.sum(free, labels, range(1, n + 1))))
    comp = (labels == big) & (clear >= 3)
    if not comp.any():  # a map of narrow corridors only
        comp = labels == big
    cells = np.argwhere(comp)
    centre = cells.mean(axis=0)
    gi = cells[np.argmin(((cells - centre) ** 2).sum(axis=1) - 0.01 * clear[comp])]
    goal = grid.cell_center(*gi)
    nf = navigation_function(grid, goal, free=free)
    vals = nf.values[comp]
    score = np.abs(vals - target_m) - 0.05 * clear[comp]
    si = cells[np.argmin(np.where(np.isfinite(vals), score, np.inf))]
    return grid.cell_center(*si), goal


def _grid_scenario(name: str, grid: OccupancyGrid, body: float, target_m: float):
    start, goal = _pick(grid, body, target_m)
    data = _base(start, goal, duration_s=max(40.0, 4 * target_m), body=body)
    return name, scenario_from_mapping(data, ROOT, grid=grid)


def _upsample(grid: OccupancyGrid, factor: int) -> OccupancyGrid:
    occ = np.kron(grid.occupied, np.ones((factor, factor), dtype=bool))
    return OccupancyGrid(occ, grid.resolution_m / factor, grid.origin_xy)


def _u_trap(size: float, h: float = 0.1) -> OccupancyGrid:
    n = int(round((size + 6) / h))
    occ = np.zeros((n, n), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    c0, c1 = int(3 / h), int((3 + size) / h)
    occ[c0:c1, c1] = True
    occ[c0, c0:c1 + 1] = occ[c1 - 1, c0:c1 + 1] = True
    return OccupancyGrid(occ, h)


def _zigzag(turns: int, h: float = 0.1) -> OccupancyGrid:
    w, length = int(1.2 / h), int(8 / h)
    n = turns * 2 * w + w
    occ = np.zeros((n + 2, length + 2 * w), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    for k in range(1, 2 * turns):
        row = k * w
        if k % 2:
            occ[row, : -w - 1] = True
        else:
            occ[row, w + 1 :] = True
    return OccupancyGrid(occ, h)


def _clutter(seed: int, h: float = 0.1) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    n = int(12 / h)
    yy, xx = np.mgrid[0:n, 0:n] * h
    occ = np.zeros((n, n), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    for cx, cy, r in zip(rng.uniform(2, 10, 18), rng.uniform(2, 10, 18),
                         rng.uniform(0.2, 0.6, 18), strict=True):
        occ |= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    return OccupancyGrid(occ, h)


def python_robotics_grid(h: float = 0.1) -> OccupancyGrid:
    """PythonRobotics ``dynamic_window_approach.py``'s default obstacle points, as a map
    of 0.1 m cells over [-3, 17]² (each point one occupied cell)."""
    pts = [(-1, -1), (0, 2), (4, 2), (5, 4), (5, 5), (5, 6), (5, 9), (8, 9), (7, 9),
           (8, 10), (9, 11), (12, 13), (12, 12), (15, 15), (13, 13)]
    n = int(round(20 / h))
    occ = np.zeros((n, n), dtype=bool)
    for x, y in pts:
        occ[int(math.floor((y + 3) / h)), int(math.floor((x + 3) / h))] = True
    return OccupancyGrid(occ, h, (-3.0, -3.0))


def suite(only: set[str] | None = None) -> list[tuple[str, object]]:
    """``(name, scenario)`` of every suite map (>= 20)."""
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ex in EXAMPLES:
            out.append((f"example:{ex}",
                        lambda ex=ex: load_scenario(ROOT / "examples" / f"{ex}.toml")))
        for folder, yaml in ROS:
            out.append((f"ros:{yaml[:-5]}", lambda f=folder, y=yaml: _grid_scenario(
                y, load_map(SHARED / "ros" / f / y), 0.15, 6.0)[1]))
        for mai in MOVINGAI:
            def build(mai=mai):
                g = load_map(SHARED / "movingai" / f"{mai}.map")
                if mai.startswith("maze"):  # 512² cells: one 96² corner is plenty
                    g = OccupancyGrid(g.occupied[:96, :96], 1.0)
                return _grid_scenario(mai, _upsample(g, 4), 0.1, 20.0)[1]
            out.append((f"movingai:{mai}", build))
        for size in (2.0, 3.0, 4.0):
            out.append((f"gen:u_trap_{size:g}m", lambda s=size: _trap_scenario(s)))
        for turns in (2, 3):
            out.append((f"gen:zigzag_{turns}", lambda t=turns: _grid_scenario(
                "zz", _zigzag(t), 0.15, 9.0 * t)[1]))
        for seed in (0, 1, 2):
            out.append((f"gen:clutter_{seed}", lambda s=seed: _clutter_scenario(s)))
        out.append(("gen:python_robotics", _pr_scenario))
    return [(n, b) for n, b in out if only is None or n in only or n.split(":")[1] in only]


def _trap_scenario(size: float):
    g = _u_trap(size)
    mid = 3 + size / 2
    data = _base((3 + 0.4 * size, mid), (3 + size + 1.5, mid), 60.0, body=0.2)
    return scenario_from_mapping(data, ROOT, grid=g)


def _clutter_scenario(seed: int):
    g = _clutter(seed)
    return scenario_from_mapping(_base((1.0, 1.0), (11.0, 11.0), 60.0, body=0.2), ROOT, grid=g)


def _pr_scenario():
    data = _base((0.0, 0.0), (10.0, 10.0), 60.0, body=1.0)
    data["formation"]["leader_accel_max"] = 0.2
    data["planner"]["kp"] = 0.4  # the largest the consistency check allows: 2·a_max/G
    data["goal_tolerance_m"] = 0.1
    return scenario_from_mapping(data, ROOT, grid=python_robotics_grid())


def limit_time(scenario) -> tuple[float, float]:
    """``(L, T*)`` for a scenario (module docstring)."""
    setup = prepare(scenario)
    flo, nf = setup.true_flo, setup.true_nf
    euclid = navigation_function(scenario.grid, scenario.goal, free=flo.free,
                                 metric="euclidean")
    L = float(euclid.value(np.asarray(scenario.start)))
    L = max(0.0, L - scenario.goal_tolerance_m)
    v, a = scenario.planner.speed_max, scenario.formation.leader_accel_max
    valid = np.isfinite(nf.values) & flo.free
    G = nf_lipschitz(nf.values, valid, nf.resolution_m)
    a_cap = min(a, 0.5 * scenario.planner.kp * G)
    if L <= 0:
        raise ValueError("start within the goal tolerance: nothing to measure")
    if L >= v * v / (2 * a_cap) + v * v / (2 * a):
        return L, L / v + v / (2 * a_cap) + v / (2 * a)
    vp = math.sqrt(2 * L / (1 / a_cap + 1 / a))
    return L, vp / a_cap + vp / a


_NLP_S: list[float] = []


def _record_nlp_times() -> None:
    """Record each continuous step's NLP time (``PlanStep.nlp_s``) into ``_NLP_S``."""
    from formopt.planner.continuous import ContinuousPlanner

    step = ContinuousPlanner.step

    def timed(self, position, velocity):
        plan = step(self, position, velocity)
        if np.isfinite(plan.nlp_s):
            _NLP_S.append(plan.nlp_s)
        return plan

    ContinuousPlanner.step = timed


def main(argv: list[str] | None = None) -> int:
    """Run the suite and print one row per map, then the aggregate figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--planners", default="discrete,continuous")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    kinds = args.planners.split(",")
    _record_nlp_times()
    rows = []
    hdr = (f"{'map':30s} {'L m':>6s} {'T* s':>6s} | " + " | ".join(
        f"{k[:4]} reach t/T*  path" for k in kinds) + " | fb %  solve med/p95 ms  coll UR")
    print(hdr)
    for name, build in suite(None if args.only is None else set(args.only)):
        try:
            sc = build()
            L, tstar = limit_time(sc)
        except Exception as exc:  # a map the suite cannot pose: say so, keep going
            print(f"{name:30s} skipped: {type(exc).__name__}: {exc}")
            continue
        row = {"map": name, "L_m": L, "T_star_s": tstar}
        cells = []
        for kind in kinds:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = simulate(sc, planner_kind=kind)
            s = r.summary()
            t = s["time_to_goal_s"]
            row[kind] = {"reached": s["reached_goal"], "time_s": t,
                         "ratio": None if t is None else t / tstar,
                         "path_m": s["path_length_m"], "fallbacks": s["fallbacks"],
                         "steps": s["control_steps"], "solve_ms": s["solve_ms"],
                         "collisions": s["collisions"], "ur": s["ur_violations"],
                         "wall_s": time.perf_counter() - t0}
            ratio = "  -  " if t is None else f"{t / tstar:5.3f}"
            reach = "yes" if s["reached_goal"] else " NO"
            cells.append(f"{reach}  {ratio} {s['path_length_m']:5.1f}")
        c = row.get("continuous")
        tail = ""
        if c is not None:
            tail = (f"{100 * c['fallbacks'] / max(1, c['steps']):4.1f}  "
                    f"{c['solve_ms']['median']:6.2f}/{c['solve_ms']['p95']:6.2f}")
        coll = sum(row[k]["collisions"] for k in kinds)
        ur = sum(row[k]["ur"] for k in kinds)
        print(f"{name:30s} {L:6.2f} {tstar:6.2f} | " + " | ".join(cells)
              + f" | {tail}  {coll} {ur}")
        sys.stdout.flush()
        rows.append(row)
    if "continuous" in kinds and rows:
        c = [r["continuous"] for r in rows]
        d = [r.get("discrete") for r in rows]
        fb = sum(x["fallbacks"] for x in c) / max(1, sum(x["steps"] for x in c))
        ratios = [x["ratio"] for x in c if x["ratio"] is not None]
        print(f"\ncontinuous: reached {sum(x['reached'] for x in c)}/{len(c)}; time/T* max "
              f"{max(ratios):.3f}, median {np.median(ratios):.3f}; maps within 1.10 T*: "
              f"{sum(x <= 1.10 for x in ratios)}/{len(c)}; own solution applied "
              f"{100 * (1 - fb):.1f} % of steps")
        if all(x is not None for x in d):
            slower = [(r["map"], r["continuous"]["time_s"] / r["discrete"]["time_s"])
                      for r in rows if r["continuous"]["time_s"] and r["discrete"]["time_s"]]
            worst = max(slower, key=lambda z: z[1]) if slower else None
            print(f"continuous / discrete time: median {np.median([z[1] for z in slower]):.3f}, "
                  f"worst {worst[1]:.3f} ({worst[0]}); discrete reached "
                  f"{sum(x['reached'] for x in d)}/{len(d)}")
    if _NLP_S:
        ms = np.array(_NLP_S) * 1e3
        print(f"continuous NLP solves per control step (all maps, {ms.size} steps with a "
              f"solve): median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
