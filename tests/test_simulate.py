"""Closed-loop tests (formopt.simulate, formopt.monitors) with independent geometry."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formopt.exceptions import InfeasibleError
from formopt.grid import OccupancyGrid, load_map
from formopt.monitors import ObstacleDistance
from formopt.scenario import scenario_from_mapping
from formopt.sensing import true_obstacles
from formopt.simulate import check_feasible, prepare, required_sensor_range, simulate

DATA = Path(__file__).resolve().parent / "data"
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
DESIGN_KEYS = {"reached_goal", "collisions", "min_clearance_m", "time_to_goal_s",
               "ur_violations", "planner", "solve_ms"}


# --- independent geometry ------------------------------------------------------------
def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (m, 2) to segments a-b (k, 2) -> (m, k)."""
    ab = b - a
    ap = p[:, None, :] - a[None]
    s = np.clip((ap * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0.0, 1.0)
    closest = a[None] + s[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=-1)


def brute_clearance(grid: OccupancyGrid, obstacles: np.ndarray, pts: np.ndarray,
                    cutoff: float = np.inf) -> np.ndarray:
    """``min(cutoff, distance)`` to the nearest obstacle square, as the min over its four
    edges (0 inside), and to the map's outside; written without the monitor's clamp
    formula. Squares farther than ``cutoff`` from a chunk's bounding box are skipped."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    h = grid.resolution_m
    x0, y0 = grid.origin_xy
    rows, cols = np.nonzero(obstacles)
    lo_all = np.stack([x0 + cols * h, y0 + rows * h], axis=1).astype(float)
    out = np.full(len(pts), np.inf)
    for start in range(0, len(pts), 256):
        p = pts[start : start + 256]
        pmin, pmax = p.min(axis=0) - cutoff, p.max(axis=0) + cutoff
        keep = np.all((lo_all + h >= pmin) & (lo_all <= pmax), axis=1)
        lo = lo_all[keep]
        if not len(lo):
            continue
        corners = [lo, lo + [h, 0.0], lo + [h, h], lo + [0.0, h]]
        d = np.min([_segment_distance(p, corners[k], corners[(k + 1) % 4])
                    for k in range(4)], axis=0)
        inside = ((p[:, None, 0] >= lo[None, :, 0]) & (p[:, None, 0] <= lo[None, :, 0] + h)
                  & (p[:, None, 1] >= lo[None, :, 1]) & (p[:, None, 1] <= lo[None, :, 1] + h))
        out[start : start + 256] = np.where(inside, 0.0, d).min(axis=1)
    X0, X1, Y0, Y1 = grid.extent
    inside_map = (pts[:, 0] >= X0) & (pts[:, 0] <= X1) & (pts[:, 1] >= Y0) & (pts[:, 1] <= Y1)
    border = np.min([pts[:, 0] - X0, X1 - pts[:, 0], pts[:, 1] - Y0, Y1 - pts[:, 1]], axis=0)
    return np.minimum(np.where(inside_map, np.minimum(out, border), 0.0), cutoff)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.0, 0.3),
       h=st.sampled_from([0.05, 0.1, 0.25]))
def test_clearance_monitor_matches_brute_force(seed, density, h):
    rng = np.random.default_rng(seed)
    occ = rng.random((12, 15)) < density
    grid = OccupancyGrid(occ, h, (-0.3, 0.7))
    x0, x1, y0, y1 = grid.extent
    pts = np.column_stack([rng.uniform(x0 - 0.2, x1 + 0.2, 80),
                           rng.uniform(y0 - 0.2, y1 + 0.2, 80)])
    got = ObstacleDistance(grid, occ).clearance(pts)
    np.testing.assert_allclose(got, brute_clearance(grid, occ, pts), atol=1e-12)


# --- shared scenarios ----------------------------------------------------------------
def _tb3_crop() -> OccupancyGrid:
    """The TurtleBot3 world (shared ROS map), cropped to its hexagonal arena."""
    g = load_map(DATA / "ros" / "turtlebot3_world" / "map.yaml")
    r0, r1, c0, c1 = 140, 260, 135, 260
    h = g.resolution_m
    return OccupancyGrid(g.occupied[r0:r1, c0:c1], h,
                         (g.origin_xy[0] + c0 * h, g.origin_xy[1] + r0 * h),
                         g.unknown[r0:r1, c0:c1])


_TB3 = None


def tb3() -> OccupancyGrid:
    global _TB3
    if _TB3 is None:
        _TB3 = _tb3_crop()
    return _TB3


def pair_scenario(mode="broadcast", model="worst", **over):
    grid = over.pop("grid", None) or tb3()
    data = {
        "start": [-1.5, -0.55], "goal": [1.6, 0.55], "duration_s": 25.0, "dt_s": 0.01,
        "formation": {"mode": mode, "leader_accel_max": 0.5, "robots": [
            {"name": "a", "body_radius": 0.1},
            {"name": "b", "parent": "a", "offset": [-0.4, 0.0], "kp": 3.0, "kd": 3.0,
             "disturbance": 0.05, "body_radius": 0.1}]},
        "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 0.5, "kp": 0.5},
        "disturbance": {"model": model, "seed": 1},
    }
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    return scenario_from_mapping(data, Path("."), grid=grid)


def check_monitors_independently(result, accel_tol=1e-9):
    """Zero collisions and UR violations, recomputed without the simulator's monitors."""
    sc = result.scenario
    grid = sc.grid
    truth = true_obstacles(grid)
    n = result.positions.shape[1]
    bodies = result.body_positions.reshape(-1, 2)
    cut = 0.5  # m; beyond any body radius here, so collisions are decided exactly
    clear = brute_clearance(grid, truth, bodies, cutoff=cut).reshape(-1, n)
    np.testing.assert_allclose(clear, np.minimum(result.clearance, cut), atol=1e-9)
    assert np.all(clear >= result.body_radius[None, :]), "a body overlaps a true obstacle"
    D = sc.formation.offsets_from_leader()
    ld = sc.formation.leader_index
    dev = np.linalg.norm(result.positions - result.positions[:, ld : ld + 1] - D, axis=-1)
    # 1e-6 m: UR_TOLERANCE_M (rounding / RK4), far below any cell.
    assert np.all(dev <= np.asarray(result.certificate.radius)[None] + 1e-6)
    # Finite-difference accelerations stay within the certified acceleration bounds.
    acc = np.diff(result.velocities, axis=0) / sc.dt_s
    bound = np.asarray(result.certificate.accel_bound)
    assert np.all(np.linalg.norm(acc, axis=-1) <= bound[None] * (1 + 1e-6) + accel_tol)
    s = result.summary()
    assert s["collisions"] == 0 and s["ur_violations"] == 0 and s["actuator_violations"] == 0
    assert DESIGN_KEYS <= set(s)


def _planner_clf(r):
    """``½‖ṙ‖² + (kp/2)·NF`` of the leader at the control instants, on the run's maps,
    from the recorded states and a fresh cell-wise interpolant (not the run's planner)."""
    from formopt.planner import cell_interpolant

    idx = np.rint(r.control_t / r.scenario.dt_s).astype(int)
    p = r.positions[idx, r.leader_index]
    v = r.velocities[idx, r.leader_index]
    cells = cell_interpolant(r.nf, r.flo)
    return 0.5 * (v**2).sum(-1) + 0.5 * r.scenario.planner.kp * cells.value(p)


@pytest.mark.parametrize("mode", ["follow", "broadcast"])
@pytest.mark.parametrize("model", ["none", "random", "worst"])
def test_certified_runs_are_safe_on_a_shared_map(mode, model):
    r = simulate(pair_scenario(mode, model))
    check_monitors_independently(r)
    assert r.reached_goal and r.time_to_goal_s is not None
    # V never increases between control steps (braking continuation, Thm 3.1 argument)
    assert np.all(np.diff(r.leader_plan_values) <= 1e-9)
    # The monitored V is the planner's CLF, recomputed here from the states.
    expected = _planner_clf(r)
    np.testing.assert_allclose(r.leader_values, expected, rtol=1e-12, atol=1e-12)
    assert np.all(np.diff(r.leader_values) <= 1e-9 * np.abs(r.leader_values[:-1]) + 1e-12)
    leader_free = r.flo.is_free(r.positions[:, r.leader_index])
    assert leader_free.all(), "the leader entered the FLO"


def test_worst_case_disturbance_approaches_the_certified_radius():
    """The bang-bang adversary is not a straw man: it reaches most of the exact radius."""
    r = simulate(pair_scenario("broadcast", "worst"))
    follower = r.deviation[:, 1].max() / r.radius[1]
    assert 0.9 < follower <= 1.0 + 1e-6
    rnd = simulate(pair_scenario("broadcast", "random"))
    assert rnd.deviation[:, 1].max() < r.deviation[:, 1].max()


def test_unicycle_bodies_stay_clear_with_the_offset_margin():
    sc = pair_scenario("broadcast", "worst",
                       robot={"model": "unicycle", "offset_m": 0.05, "mass": 1.0,
                              "inertia": 0.05})
    r = simulate(sc)
    check_monitors_independently(r, accel_tol=1e-4)
    np.testing.assert_allclose(r.planning_body_radius, r.body_radius + 0.05)
    gap = np.linalg.norm(r.positions - r.body_positions, axis=-1)
    np.testing.assert_allclose(gap, 0.05, rtol=1e-9)
    assert r.reached_goal and r.headings is not None


def test_unicycle_that_could_saturate_is_refused_at_load():
    # Actuator limits are certified, not only monitored: a force limit below what the
    # linearisation may ask for (certified accel and speed bounds) is refused up front.
    sc = pair_scenario("broadcast", "none",
                       robot={"model": "unicycle", "offset_m": 0.05, "force_max": 0.01})
    with pytest.raises(InfeasibleError, match=r"may ask for force .* above force_max 0\.01"):
        simulate(dataclasses.replace(sc, duration_s=2.0))


def test_double_integrator_accel_max_below_certified_bound_is_refused():
    sc = pair_scenario("broadcast", "none")
    robots = tuple(dataclasses.replace(r, accel_max=1e-3) if r.parent else r
                   for r in sc.formation.robots)
    sc = dataclasses.replace(sc, formation=dataclasses.replace(sc.formation, robots=robots))
    with pytest.raises(InfeasibleError, match=r"above its accel_max 0\.001"):
        simulate(sc)


def test_sensing_run_reveals_cells_and_keeps_maps_consistent():
    from formopt.flo import leader_obstacles
    from formopt.navfn import navigation_function

    sc = pair_scenario("broadcast", "random", sensor={"range_m": 2.0})
    r = simulate(sc)
    check_monitors_independently(r)
    assert r.reached_goal and r.scans > 1
    known = r.known
    assert 0.05 < known.mean() < 1.0
    # Incremental FLO/NF updates equal a recomputation on the final known map.
    kg = sc.grid.with_cells(occupied=true_obstacles(sc.grid) & known, unknown=~known)
    regions = r.flo.regions
    safe = leader_obstacles(kg, regions, unknown_as_occupied=True)
    opt = leader_obstacles(kg, regions, unknown_as_occupied=False)
    np.testing.assert_array_equal(r.flo.blocked, safe.blocked)
    nf = navigation_function(kg, sc.goal, free=opt.free)
    np.testing.assert_allclose(r.nf.values, nf.values, rtol=1e-12)


# --- infeasible scenarios --------------------------------------------------------------
@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"start": [0.0, 0.0]}, "start .* lies in an obstacle cell"),
        ({"start": [-1.1, 0.25]}, "start .* lies in the formation-leader obstacle map"),
        ({"goal": [1.1, 1.35]}, "goal .* lies in the formation-leader obstacle map"),
        ({"goal": [1.1, 1.1]}, "goal .* lies in an obstacle cell"),
        ({"sensor": {"range_m": 0.5}}, "range_m: the braking argument needs a range"),
        ({"planner": {"kp": 5.0}}, "accel_max"),
    ],
)
def test_infeasible_scenarios_are_rejected_before_simulating(over, match):
    with pytest.raises(InfeasibleError, match=match) as info:
        check_feasible(pair_scenario(**over))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("name", ["start", "goal"])
def test_start_or_goal_on_a_flo_cell_boundary_is_rejected(name, monkeypatch):
    """A point on the left edge of a free cell whose left neighbour is in the FLO: its own
    cell is free, but the closed FLO cell contains it, so no plan can start or end there."""
    import formopt.planner

    sc = pair_scenario("broadcast", "none")
    setup = prepare(sc)
    blocked = setup.true_flo.blocked
    reach = np.isfinite(setup.true_nf.values) & ~blocked
    rows, cols = np.nonzero(blocked[:, :-1] & reach[:, 1:])
    r, c = rows[len(rows) // 2], cols[len(cols) // 2] + 1  # the free cell
    h = sc.grid.resolution_m
    x0, y0 = sc.grid.origin_xy
    x = x0 + c * h
    while np.floor((x - x0) / h) < c:  # rounding: step onto the free cell's side
        x = np.nextafter(x, np.inf)
    edge = [float(x), y0 + (r + 0.5) * h]
    assert tuple(sc.grid.cell_of(np.asarray(edge))) == (r, c) and reach[r, c]
    bad = pair_scenario("broadcast", "none", **{name: edge})
    with pytest.raises(InfeasibleError, match=f"{name} .* formation-leader obstacle map"):
        check_feasible(bad)
    # The planner's own closed-cell test rejects it too, and prepare() runs it on the
    # true maps with the scenario's start and goal.
    with pytest.raises(InfeasibleError, match=f"{name} .* on the boundary of a FLO cell"):
        formopt.planner.check_reachable(setup.true_flo, setup.true_nf,
                                        *((edge, sc.goal) if name == "start" else
                                          (sc.start, edge)))
    seen = []
    real = formopt.planner.check_reachable
    monkeypatch.setattr(formopt.planner, "check_reachable",
                        lambda *a: seen.append(a) or real(*a))
    prepare(sc)
    assert len(seen) == 1 and seen[0][2] == sc.start and seen[0][3] == sc.goal


def test_disconnected_goal_is_rejected():
    occ = np.zeros((40, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 30:33] = True      # a wall across the room
    room = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    sc = pair_scenario(grid=room, start=[1.5, 2.0], goal=[5.0, 2.0])
    with pytest.raises(InfeasibleError, match="not connected"):
        check_feasible(sc)


def test_sensor_range_covers_every_applied_plan():
    """The braking argument's range minus the formation's extent and 2 cells bounds how
    far any applied plan (arc, then braking to rest) takes the leader from where it was
    planned: a formula that underestimated the plans' reach would fail here."""
    occ = np.zeros((60, 140), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    room = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    sc = pair_scenario("broadcast", "none", grid=room, start=[1.5, 3.0], goal=[12.5, 3.0],
                       duration_s=20.0, planner={"speed_max": 1.0})
    r = simulate(sc)
    extent = prepare(sc).extent_m
    reach = required_sensor_range(sc, extent) - extent - 2 * sc.grid.resolution_m
    ld = r.leader_index
    far = 0.0
    for t, plan in zip(r.control_t, r.plan_positions, strict=True):
        here = r.positions[int(round(t / sc.dt_s)), ld]
        far = max(far, float(np.linalg.norm(plan - here, axis=1).max()))
    assert far <= reach + 1e-9
    # And the bound is not vacuous: at full speed a plan reaches it (to rounding).
    assert far > 0.99 * reach


def test_u_trap_discrete_reaches_the_goal_classic_does_not():
    from formopt.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "u_trap.toml")
    sc = dataclasses.replace(sc, duration_s=30.0)
    d = simulate(sc, planner_kind="discrete")
    c = simulate(sc, planner_kind="classic")
    assert d.reached_goal and not c.reached_goal
    for r in (d, c):
        assert r.summary()["collisions"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["u_trap", "narrow_passage", "turtlebot3_world",
                                  "sensing_clutter", "unicycle"])
def test_examples_run_certified(name):
    from formopt.scenario import load_scenario

    r = simulate(load_scenario(EXAMPLES / f"{name}.toml"))
    s = r.summary()
    assert s["reached_goal"], name
    assert s["collisions"] == 0 and s["ur_violations"] == 0 and s["actuator_violations"] == 0


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 100_000), mode=st.sampled_from(["follow", "broadcast"]),
       model=st.sampled_from(["random", "worst"]))
def test_random_worlds_feasible_runs_are_safe(seed, mode, model):
    """Random pillar worlds: whenever a scenario passes the checks, the run is certified."""
    from hypothesis import assume

    rng = np.random.default_rng(seed)
    occ = np.zeros((50, 70), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(8):
        r, c = rng.integers(3, 47), rng.integers(15, 55)
        occ[r : r + rng.integers(2, 8), c : c + rng.integers(2, 8)] = True
    room = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    start = [1.3, float(rng.uniform(1.0, 4.0))]
    goal = [float(rng.uniform(5.8, 6.5)), float(rng.uniform(1.0, 4.0))]
    sc = pair_scenario(mode, model, grid=room, start=start, goal=goal, duration_s=12.0,
                       disturbance={"model": model, "seed": seed})
    try:
        check_feasible(sc)
    except InfeasibleError:
        assume(False)
    r = simulate(sc)
    check_monitors_independently(r)
    assert r.flo.is_free(r.positions[:, r.leader_index]).all()


def test_braking_argument_range_never_slows_the_formation(monkeypatch):
    """With the required range, sensing changes nothing in open space: the run equals the
    fully known one step for step. With much less (check bypassed) the formation must
    slow down at the edge of its knowledge."""
    import formopt.pipeline as pipeline
    from formopt.scenario import SensorSettings

    occ = np.zeros((60, 140), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    room = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    sc = pair_scenario("broadcast", "worst", grid=room, start=[1.5, 3.0], goal=[12.5, 3.0],
                       duration_s=40.0, planner={"speed_max": 1.0})
    known = simulate(sc)
    need = required_sensor_range(sc, pipeline.prepare(sc).extent_m)
    sensed = simulate(dataclasses.replace(sc, sensor=SensorSettings(need)))
    assert sensed.scans > 10 and sensed.known.mean() < 0.9
    np.testing.assert_array_equal(sensed.positions, known.positions)
    monkeypatch.setattr(pipeline, "required_sensor_range", lambda *args: 0.0)
    short = simulate(dataclasses.replace(sc, sensor=SensorSettings(0.4 * need)))
    check_monitors_independently(short)
    assert short.reached_goal and short.time_to_goal_s > known.time_to_goal_s + 1.0


@pytest.mark.parametrize("model", ["random", "worst"])
def test_disturbed_leader_is_refused_before_simulating(model):
    # Open-loop braking cannot reject a disturbance on the leader itself (it creeps into
    # the FLO under `worst`), so such a run is refused instead of reported as certified.
    robots = [
        {"name": "a", "body_radius": 0.1, "disturbance": 0.05},
        {"name": "b", "parent": "a", "offset": [-0.4, 0.0], "kp": 3.0, "kd": 3.0,
         "disturbance": 0.05, "body_radius": 0.1},
    ]
    formation = {"mode": "broadcast", "leader_accel_max": 0.5, "robots": robots}
    with pytest.raises(InfeasibleError, match="robot 'a': the leader's disturbance 0.05"):
        check_feasible(pair_scenario(model=model, formation=formation))
    check_feasible(pair_scenario(model="none", formation=formation))
