"""The whole formation in closed loop, with sensing, disturbances and monitors.

Every control period the leader's planner (CDWA in the FLO, :mod:`formopt.planner`)
chooses ``a_1``; the followers run the PD formation control (:mod:`formopt.dynamics`);
disturbances follow the scenario's model. The world is the **true** map; with a sensor
the robots' FLO treats unknown cells as occupied and their navigation function treats
them as free, both updated incrementally as cells are revealed.

Monitors, at every simulation step: each robot's deviation from its perfect-formation
place against its certified radius (:data:`formopt.monitors.UR_TOLERANCE_M`), every body
against the true obstacles (exact disc-vs-square clearance), and actuator limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formopt.dynamics import Disturbance, FormationLaw, LinearFormation, UnicycleFormation
from formopt.exceptions import InfeasibleError, ScenarioError
from formopt.formation import Formation, Robot
from formopt.monitors import ACCEL_TOLERANCE, UR_TOLERANCE_M, ObstacleDistance, deviations
from formopt.robot import inflated_body_radii, point_state
from formopt.scenario import Scenario
from formopt.sensing import KnownMap, RangeSensor, true_obstacles

__all__ = [
    "SimulationResult",
    "Setup",
    "prepare",
    "check_feasible",
    "required_sensor_range",
    "simulate",
]


def _planning_formation(scenario: Scenario) -> Formation:
    """The formation with bodies grown by the unicycle offset (see :mod:`formopt.robot`)."""
    f = scenario.formation
    if scenario.robot is None:
        return f
    grown = inflated_body_radii(f.body_radii(), scenario.robot)
    robots = tuple(
        Robot(name=r.name, parent=r.parent, offset=r.offset, kp=r.kp, kd=r.kd,
              disturbance=r.disturbance, body_radius=float(b))
        for r, b in zip(f.robots, grown, strict=True)
    )
    return Formation(robots=robots, mode=f.mode, leader_accel_max=f.leader_accel_max)


def _planner_config(scenario: Scenario, kind: str) -> Any:
    from formopt.planner import PlannerConfig

    return PlannerConfig.from_settings(scenario.planner, scenario.formation.leader_accel_max,
                                       kind=kind)


@dataclass(frozen=True, eq=False)
class Setup:
    """What a run needs before it starts: certificate, regions, true FLO and NF."""

    certificate: Any
    regions: tuple[Any, ...]
    true_flo: Any
    true_nf: Any
    extent_m: float


def required_sensor_range(scenario: Scenario, extent_m: float) -> float:
    """The braking argument's sensor range (``docs/theory/sensing.md``).

    ``v²/(2 a) + v T + extent + 2 h``: the farthest a candidate plan can take the leader
    (one control period at up to ``v`` and the full braking distance), plus the
    formation's extent around that point (regions grown by the bodies), plus two cells
    for the grid discretisation of the FLO and of the scan.
    """
    v = scenario.planner.speed_max
    a = scenario.formation.leader_accel_max
    T = scenario.planner.control_period_s
    return v * v / (2 * a) + v * T + extent_m + 2 * scenario.grid.resolution_m


def prepare(scenario: Scenario) -> Setup:
    """Certify, build the true FLO and NF, and check feasibility (see :func:`check_feasible`)."""
    from formopt.certify import certify
    from formopt.flo import leader_obstacles, regions_from_certificate
    from formopt.navfn import navigation_function
    from formopt.planner import check_consistency, check_reachable

    leader = scenario.formation.leader
    if leader.disturbance > 0 and scenario.disturbance.model != "none":
        # The planner brakes the leader open loop: a disturbance on the leader itself can
        # hold off its braking indefinitely (a creep the FLO does not cover), so such a
        # run could not be certified. Refuse rather than report an unsafe run as planned.
        raise InfeasibleError(
            f"robot {leader.name!r}: the leader's disturbance {leader.disturbance:g} m/s² "
            f"with [disturbance] model {scenario.disturbance.model!r} is not covered by the "
            f"closed-loop guarantee (the planner does not reject disturbances on the leader); "
            f"expected disturbance = 0 for the leader, or model 'none'"
        )
    cert = certify(_planning_formation(scenario), method=scenario.certify_method)
    regions = tuple(regions_from_certificate(cert))
    extent = max(math.hypot(*r.center) + r.radius for r in regions)
    truth = scenario.grid.with_cells(occupied=true_obstacles(scenario.grid),
                                     unknown=np.zeros(scenario.grid.shape, dtype=bool))
    flo = leader_obstacles(truth, regions, unknown_as_occupied=True)
    for name, xy in (("start", scenario.start), ("goal", scenario.goal)):
        r, c = scenario.grid.cell_of(np.asarray(xy))
        if bool(truth.occupied[r, c]):
            raise InfeasibleError(
                f"{name} {list(xy)} lies in an obstacle cell of the map; expected a free {name}"
            )
        if not bool(flo.is_free(np.asarray(xy))):
            raise InfeasibleError(
                f"{name} {list(xy)} lies in the formation-leader obstacle map (FLO): some "
                f"robot's certified region (grown by its body) would touch an obstacle; "
                f"expected a {name} outside the FLO"
            )
    nf = navigation_function(truth, scenario.goal, free=flo.free)
    if not bool(nf.reachable(np.asarray(scenario.start))):
        raise InfeasibleError(
            f"goal {list(scenario.goal)} is not connected to start {list(scenario.start)} "
            f"in the free space of the FLO; expected a connected start and goal"
        )
    if scenario.sensor is not None:
        need = required_sensor_range(scenario, extent)
        if scenario.sensor.range_m < need:
            raise InfeasibleError(
                f"[sensor] range_m: the braking argument needs a range >= {need:.3f} m "
                f"(braking distance + one control period's travel + formation extent "
                f"{extent:.3f} m + 2 cells), got {scenario.sensor.range_m:g} m"
            )
    # The planner's own definitions (closed cells, its valid cells, 4-connectivity), so
    # that what passes here is what the planner can start from and stop at.
    check_reachable(flo, nf, scenario.start, scenario.goal)
    check_consistency(_planner_config(scenario, scenario.planner.kind), nf, flo)
    return Setup(cert, regions, flo, nf, extent)


def check_feasible(scenario: Scenario) -> None:
    """Raise :class:`InfeasibleError` if the scenario cannot be run as posed.

    Checks, on the true map: start and goal outside the FLO, also off the boundary of
    its cells (:func:`formopt.planner.check_reachable`); goal connected to the start in
    the FLO's free space; the sensor range against the braking argument; the planner's
    consistency (``a_max >= (kp/2)·G``, :func:`formopt.planner.check_consistency`).
    """
    prepare(scenario)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Trajectories, plans and monitors of one closed-loop run.

    Arrays over simulation steps have length ``steps`` (``t[0] = 0`` is the initial
    state); arrays over control periods have length ``control_steps``.
    """

    t: np.ndarray
    positions: np.ndarray            # controlled points (steps, n, 2)
    velocities: np.ndarray           # (steps, n, 2)
    body_positions: np.ndarray       # body centres (steps, n, 2); = positions w/o unicycle
    headings: np.ndarray | None      # (steps, n) for unicycles
    names: tuple[str, ...]
    body_radius: np.ndarray          # true bodies (n,)
    planning_body_radius: np.ndarray # bodies used by certify/FLO (n,): + offset for unicycles
    radius: np.ndarray               # certified UR radii (n,)
    offsets_from_leader: np.ndarray  # D_i (n, 2)
    deviation: np.ndarray            # ‖y_i‖ (steps, n)
    clearance: np.ndarray            # body centre to nearest true obstacle (steps, n)
    accel: np.ndarray                # commanded accelerations of the points (steps, n, 2)
    actuator_violation: np.ndarray   # (steps, n) bool
    control_t: np.ndarray            # (control_steps,)
    leader_accel: np.ndarray         # (control_steps, 2)
    leader_values: np.ndarray        # planner's CLF V(x) at each control instant (control_steps,)
    leader_plan_values: np.ndarray   # V at rest of the applied plan (control_steps,)
    discrete_values: np.ndarray      # best discrete candidate's V (control_steps,)
    continuous_values: np.ndarray    # the NLP's own checked solution's V, NaN if none
    solve_s: np.ndarray              # (control_steps,)
    fallbacks: np.ndarray            # (control_steps,) bool
    candidates: np.ndarray           # (control_steps,)
    admissible: np.ndarray           # (control_steps,)
    plan_positions: tuple[np.ndarray, ...]
    reached_goal: bool
    time_to_goal_s: float | None
    planner: str
    wall_s: float
    scenario: Scenario
    certificate: Any
    flo: Any                         # the robots' final (safe) FLO
    nf: Any                          # the robots' final navigation function
    known: np.ndarray | None         # final revealed-cell mask with a sensor
    scans: int = 0
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def leader_index(self) -> int:
        """Index of the leader."""
        return self.scenario.formation.leader_index

    @property
    def collision_mask(self) -> np.ndarray:
        """(steps, n): a body overlaps a true obstacle (clearance < body radius)."""
        return self.clearance < self.body_radius[None, :]

    @property
    def ur_violation_mask(self) -> np.ndarray:
        """(steps, n): a robot is outside its certified region."""
        return self.deviation > self.radius[None, :] + UR_TOLERANCE_M

    def path_length_m(self, robot: int | None = None) -> float:
        """Length of a robot's path (the leader's by default), m."""
        i = self.leader_index if robot is None else robot
        return float(np.linalg.norm(np.diff(self.positions[:, i], axis=0), axis=1).sum())

    def summary(self) -> dict[str, Any]:
        """The ``summary.json`` object of DESIGN.md (JSON-ready)."""
        ms = self.solve_s * 1e3
        dev_ratio = [float(self.deviation[:, i].max() / r) if r > 0 else None
                     for i, r in enumerate(self.radius)]
        clear = self.clearance - self.body_radius[None, :]
        sim_s = float(self.t[-1])
        robots = [
            {
                "name": name,
                "certified_radius_m": float(self.radius[i]),
                "max_deviation_m": float(self.deviation[:, i].max()),
                "deviation_to_radius": dev_ratio[i],
                "min_clearance_m": float(clear[:, i].min()),
                "collisions": int(self.collision_mask[:, i].sum()),
                "ur_violations": int(self.ur_violation_mask[:, i].sum()),
                "actuator_violations": int(self.actuator_violation[:, i].sum()),
            }
            for i, name in enumerate(self.names)
        ]
        goal = np.asarray(self.scenario.goal)
        ratios = [r for r in dev_ratio if r is not None]
        return {
            "reached_goal": bool(self.reached_goal),
            "collisions": int(self.collision_mask.sum()),
            "min_clearance_m": float(clear.min()),
            "time_to_goal_s": self.time_to_goal_s,
            "ur_violations": int(self.ur_violation_mask.sum()),
            "planner": self.planner,
            "solve_ms": {
                "median": float(np.median(ms)) if ms.size else 0.0,
                "p95": float(np.percentile(ms, 95)) if ms.size else 0.0,
                "max": float(ms.max()) if ms.size else 0.0,
            },
            "fallbacks": int(self.fallbacks.sum()),
            "path_length_m": self.path_length_m(),
            "actuator_violations": int(self.actuator_violation.sum()),
            "max_deviation_to_radius": max(ratios) if ratios else None,
            "final_distance_to_goal_m": float(
                np.linalg.norm(self.positions[-1, self.leader_index] - goal)),
            "final_value": float(self.leader_plan_values[-1]) if self.leader_plan_values.size
            else None,
            "steps": int(self.t.size),
            "control_steps": int(self.control_t.size),
            "simulated_s": sim_s,
            "wall_s": float(self.wall_s),
            "realtime_factor": sim_s / self.wall_s if self.wall_s > 0 else None,
            "mode": self.scenario.formation.mode,
            "disturbance": self.scenario.disturbance.model,
            "robot_model": "double_integrator" if self.scenario.robot is None else "unicycle",
            "certify_method": self.scenario.certify_method,
            "sensor": None if self.scenario.sensor is None else {
                "range_m": self.scenario.sensor.range_m,
                "scans": int(self.scans),
                "known_fraction": float(self.known.mean()) if self.known is not None else 1.0,
            },
            "ur_tolerance_m": UR_TOLERANCE_M,
            "robots": robots,
        }


class _Maps:
    """The robots' maps: safe FLO (unknown occupied), optimistic FLO and NF (unknown free)."""

    def __init__(self, scenario: Scenario, setup: Setup, known: KnownMap | None) -> None:
        from formopt.flo import leader_obstacles
        from formopt.navfn import navigation_function

        self.known = known
        if known is None:
            self.flo, self.nf = setup.true_flo, setup.true_nf
            self.opt = None
            return
        grid = known.grid()
        self.flo = leader_obstacles(grid, setup.regions, unknown_as_occupied=True)
        self.opt = leader_obstacles(grid, setup.regions, unknown_as_occupied=False)
        self.nf = navigation_function(grid, scenario.goal, free=self.opt.free)

    def update(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        """Bring the maps up to date after cells were revealed; True if anything changed."""
        if self.known is None or rows.size == 0:
            return False
        grid = self.known.grid()
        self.flo = self.flo.update(grid, rows, cols)
        old = self.opt.free
        self.opt = self.opt.update(grid, rows, cols)
        fr, fc = np.nonzero(old != self.opt.free)
        if fr.size:
            self.nf = self.nf.update(self.opt.free, fr, fc)
        return True


def simulate(scenario: Scenario, *, planner_kind: str | None = None,
             progress: bool = False) -> SimulationResult:
    """Run the scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    planner_kind : {"discrete", "continuous", "classic"}, optional
        Overrides the scenario's ``[planner] kind``.
    progress : bool
        Show a tqdm progress bar on stderr (after two seconds of wall time).

    Raises
    ------
    InfeasibleError
        From :func:`check_feasible`, before anything is simulated, or when the first
        scan does not reveal enough to certify the start.
    """
    from formopt.planner import KINDS, make_planner

    kind = scenario.planner.kind if planner_kind is None else planner_kind
    if kind not in KINDS:
        raise ScenarioError(f"planner: expected one of {', '.join(KINDS)}, got {kind!r}")
    wall0 = time.perf_counter()
    setup = prepare(scenario)
    cert = setup.certificate
    f = scenario.formation
    n, ld = f.n, f.leader_index
    D = f.offsets_from_leader()
    law = FormationLaw(f)
    m = scenario.steps_per_control
    dt = scenario.dt_s
    n_control = int(math.ceil(scenario.duration_s / scenario.planner.control_period_s - 1e-9))
    a_max = f.leader_accel_max
    dist = Disturbance(scenario.disturbance.model, law, D, scenario.disturbance.seed, hold=m)

    uni = scenario.robot
    P0 = np.asarray(scenario.start)[None, :] + D
    if uni is None:
        lin = LinearFormation(law, dt)
        z = np.concatenate([P0.ravel(), np.zeros(2 * n)])
    else:
        rk = UnicycleFormation(law, uni, dt)
        S = rk.initial(P0)

    known = sensor = None
    if scenario.sensor is not None:
        known = KnownMap(scenario.grid)
        sensor = RangeSensor(scenario.sensor.range_m, scenario.grid.resolution_m)

    pos: list[np.ndarray] = []
    vel: list[np.ndarray] = []
    body: list[np.ndarray] = []
    head: list[np.ndarray] = []
    acc: list[np.ndarray] = []
    act: list[np.ndarray] = []

    def record(P: np.ndarray, V: np.ndarray, a: np.ndarray, w: np.ndarray) -> None:
        pos.append(P.copy())
        vel.append(V.copy())
        u = law.accel(P, V, a, w)
        acc.append(u)
        act.append(np.linalg.norm(u, axis=1) > bound * (1 + ACCEL_TOLERANCE) + 1e-12)
        if uni is None:
            body.append(P.copy())
        else:
            body.append(S[:, :2].copy())
            head.append(S[:, 2].copy())

    bound = np.asarray(cert.accel_bound, dtype=float)
    scans = 0
    last_scan = None
    scan_move = scenario.grid.resolution_m / 2

    def scan(bodies: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nonlocal scans, last_scan
        if last_scan is not None and np.all(np.linalg.norm(bodies - last_scan, axis=1)
                                            < scan_move):
            e = np.zeros(0, dtype=np.int64)
            return e, e
        scans += 1
        last_scan = bodies.copy()
        return known.sense(sensor, bodies)

    if known is not None:
        scan(P0 if uni is None else S[:, :2])
    maps = _Maps(scenario, setup, known)
    if known is not None and not bool(maps.flo.is_free(np.asarray(scenario.start))):
        raise InfeasibleError(
            f"start {list(scenario.start)}: the first scan (range "
            f"{scenario.sensor.range_m:g} m) does not reveal the formation's footprint, so "
            f"the start lies in the robots' FLO; expected a start the sensor can certify"
        )
    planner = make_planner(_planner_config(scenario, kind), maps.flo, maps.nf)

    ctl_t, ctl_a, vals, dvals, solve, fb, cand, adm, plans, vnow = ([] for _ in range(10))
    cvals: list[float] = []
    goal = np.asarray(scenario.goal)
    tol = scenario.goal_tolerance_m
    goal_cell = tuple(int(v) for v in scenario.grid.cell_of(goal))

    def at_goal(p: np.ndarray) -> bool:
        # The NF is flat over the goal's cell (its minimum on the grid), so the CDWA may
        # come to rest anywhere in that cell: it counts as the goal, as does the ball.
        if float(np.linalg.norm(p - goal)) <= tol:
            return True
        return tuple(int(v) for v in scenario.grid.cell_of(p)) == goal_cell

    reached, t_goal = False, None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_control, desc=f"formopt run ({kind})", unit="ctl", delay=2.0,
                   mininterval=0.5, leave=False)
    k = 0
    w = np.zeros((n, 2))
    a = np.zeros(2)
    for c in range(n_control):
        if uni is None:
            P, V = z[: 2 * n].reshape(n, 2), z[2 * n :].reshape(n, 2)
        else:
            P, V = point_state(S, uni.offset_m)
        if c > 0 and known is not None:
            rows, cols = scan(P if uni is None else S[:, :2])
            if maps.update(rows, cols):
                planner = planner.with_maps(maps.flo, maps.nf)
        step = planner.step(P[ld].copy(), V[ld].copy())
        a = np.asarray(step.accel, dtype=float).reshape(2)
        a_over = float(np.linalg.norm(a)) > a_max * (1 + ACCEL_TOLERANCE)
        ctl_t.append(k * dt)
        # The planner's own CLF on its current maps: what its V̇ ≤ 0 check guarantees.
        vnow.append(float(planner.problem.clf(P[ld], V[ld])))
        ctl_a.append(a)
        vals.append(float(step.value))
        dvals.append(float(step.discrete_value))
        cvals.append(float(getattr(step, "continuous_value", float("nan"))))
        solve.append(float(step.solve_s))
        fb.append(bool(step.fallback))
        cand.append(int(step.candidates))
        adm.append(int(step.admissible))
        plans.append(np.asarray(step.plan_positions, dtype=float))
        for _ in range(m):
            w = dist(k, P, V)
            record(P, V, a, w)
            act[-1][ld] |= a_over
            if uni is None:
                z = lin.step(z, lin.inputs(a, w))
                P, V = z[: 2 * n].reshape(n, 2), z[2 * n :].reshape(n, 2)
            else:
                S, sat, _, _ = rk.step(S, a, w)
                act[-1] = act[-1] | sat
                P, V = point_state(S, uni.offset_m)
            k += 1
            if at_goal(P[ld]) and np.linalg.norm(V[ld]) <= tol:
                reached, t_goal = True, round(k * dt, 9)
                break
        if bar is not None:
            bar.update(1)
        if reached:
            break
    record(P, V, a, w)
    if bar is not None:
        bar.close()

    positions = np.array(pos)
    bodies = np.array(body)
    truth = true_obstacles(scenario.grid)
    clearance = ObstacleDistance(scenario.grid, truth).clearance(bodies)
    return SimulationResult(
        t=np.arange(len(pos)) * dt,
        positions=positions,
        velocities=np.array(vel),
        body_positions=bodies,
        headings=np.array(head) if uni is not None else None,
        names=f.names,
        body_radius=f.body_radii(),
        planning_body_radius=np.asarray(cert.body_radius, dtype=float),
        radius=np.asarray(cert.radius, dtype=float),
        offsets_from_leader=D,
        deviation=deviations(positions, ld, D),
        clearance=clearance,
        accel=np.array(acc),
        actuator_violation=np.array(act),
        control_t=np.array(ctl_t),
        leader_accel=np.array(ctl_a).reshape(-1, 2),
        leader_values=np.array(vnow, dtype=float),
        leader_plan_values=np.array(vals),
        discrete_values=np.array(dvals),
        continuous_values=np.array(cvals),
        solve_s=np.array(solve),
        fallbacks=np.array(fb, dtype=bool),
        candidates=np.array(cand),
        admissible=np.array(adm),
        plan_positions=tuple(plans),
        reached_goal=reached,
        time_to_goal_s=t_goal,
        planner=kind,
        wall_s=time.perf_counter() - wall0,
        scenario=scenario,
        certificate=cert,
        flo=maps.flo,
        nf=maps.nf,
        known=None if known is None else known.known,
        scans=scans,
    )
