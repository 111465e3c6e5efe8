"""The whole formation in closed loop, with sensing, disturbances and monitors.

Every control period the leader's planner (CDWA in the FLO, :mod:`formopt.planner`)
chooses ``a_1``; the followers run the PD formation control (:mod:`formopt.dynamics`,
one :class:`~formopt.dynamics.Plant` for double integrators and unicycles);
disturbances follow the scenario's model. The world is the **true** map; with a sensor
the robots' FLO treats unknown cells as occupied and their navigation function treats
them as free, both updated incrementally as cells are revealed.

The maps and the feasibility checks come from :func:`formopt.pipeline.prepare`, computed
once: pass its :class:`~formopt.pipeline.Setup` to several runs of one scenario.

Monitors, at every simulation step: each robot's deviation from its perfect-formation
place against its certified radius (:data:`formopt.monitors.UR_TOLERANCE_M`), every body
against the true obstacles (exact disc-vs-square clearance), and actuator limits.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from formopt.dynamics import Disturbance, FormationLaw, make_plant
from formopt.exceptions import InfeasibleError, ScenarioError
from formopt.monitors import ACCEL_TOLERANCE, ObstacleDistance, deviations
from formopt.pipeline import (
    Setup,
    check_feasible,
    check_leader_disturbance,
    planner_config,
    prepare,
    required_sensor_range,
)
from formopt.result import SimulationResult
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

# Kept for callers of the old private name; the pipeline owns the function.
_planner_config = planner_config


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


class _Scanner:
    """The sensor's memory: scan from the bodies unless none moved half a cell since."""

    def __init__(self, scenario: Scenario) -> None:
        assert scenario.sensor is not None
        self.known = KnownMap(scenario.grid)
        self.sensor = RangeSensor(scenario.sensor.range_m, scenario.grid.resolution_m)
        self.scans = 0
        self._last: np.ndarray | None = None
        self._move = scenario.grid.resolution_m / 2

    def __call__(self, bodies: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the cells newly revealed from ``bodies`` (n, 2)."""
        if self._last is not None and np.all(np.linalg.norm(bodies - self._last, axis=1)
                                             < self._move):
            e = np.zeros(0, dtype=np.int64)
            return e, e
        self.scans += 1
        self._last = bodies.copy()
        return self.known.sense(self.sensor, bodies)


class _Trace:
    """Per simulation step: points, velocities, bodies, headings, accelerations, limits."""

    def __init__(self, law: FormationLaw, plant: Any, accel_bound: np.ndarray) -> None:
        self.law, self.plant, self.bound = law, plant, accel_bound
        self.pos: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.body: list[np.ndarray] = []
        self.head: list[np.ndarray] = []
        self.acc: list[np.ndarray] = []
        self.act: list[np.ndarray] = []

    def record(self, P: np.ndarray, V: np.ndarray, a: np.ndarray, w: np.ndarray) -> None:
        """Record the state at the start of a step, with its commanded accelerations."""
        self.pos.append(P.copy())
        self.vel.append(V.copy())
        u = self.law.accel(P, V, a, w)
        self.acc.append(u)
        self.act.append(np.linalg.norm(u, axis=1) > self.bound * (1 + ACCEL_TOLERANCE) + 1e-12)
        self.body.append(self.plant.bodies().copy())
        h = self.plant.headings()
        if h is not None:
            self.head.append(h.copy())

    def flag_last(self, leader: int, leader_over: bool, saturated: np.ndarray) -> None:
        """Add the leader's command limit and the step's actuator saturation to the last."""
        self.act[-1][leader] |= leader_over
        self.act[-1] = self.act[-1] | saturated

    def arrays(self) -> dict[str, Any]:
        """The per-step arrays of :class:`SimulationResult`."""
        return dict(
            positions=np.array(self.pos),
            velocities=np.array(self.vel),
            body_positions=np.array(self.body),
            headings=np.array(self.head) if self.head else None,
            accel=np.array(self.acc),
            actuator_violation=np.array(self.act),
        )


def _goal_test(scenario: Scenario) -> Any:
    """``at_goal(p, v)``: the leader at rest (speed <= tolerance) at the goal."""
    goal = np.asarray(scenario.goal)
    tol = scenario.goal_tolerance_m
    goal_cell = tuple(int(v) for v in scenario.grid.cell_of(goal))

    def at_goal(p: np.ndarray, v: np.ndarray) -> bool:
        # The NF is flat over the goal's cell (its minimum on the grid), so the CDWA may
        # come to rest anywhere in that cell: it counts as the goal, as does the ball.
        if float(np.linalg.norm(p - goal)) > tol and (
                tuple(int(c) for c in scenario.grid.cell_of(p)) != goal_cell):
            return False
        return bool(np.linalg.norm(v) <= tol)

    return at_goal


def _control_arrays(steps: list[Any]) -> dict[str, Any]:
    """The per-control-period arrays of :class:`SimulationResult`, from the PlanSteps."""
    return dict(
        leader_accel=np.array([np.asarray(s.accel, dtype=float).reshape(2) for s in steps]
                              ).reshape(-1, 2),
        leader_plan_values=np.array([float(s.value) for s in steps]),
        discrete_values=np.array([float(s.discrete_value) for s in steps]),
        continuous_values=np.array([float(getattr(s, "continuous_value", float("nan")))
                                    for s in steps]),
        solve_s=np.array([float(s.solve_s) for s in steps]),
        fallbacks=np.array([bool(s.fallback) for s in steps], dtype=bool),
        candidates=np.array([int(s.candidates) for s in steps]),
        admissible=np.array([int(s.admissible) for s in steps]),
        plan_positions=tuple(np.asarray(s.plan_positions, dtype=float) for s in steps),
    )


def simulate(scenario: Scenario, setup: Setup | None = None, *,
             planner_kind: str | None = None, progress: bool = False) -> SimulationResult:
    """Run the scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    setup : Setup, optional
        From :func:`prepare` on this scenario (or one differing only in its disturbance
        model, duration or time step); computed here when not given.
    planner_kind : {"discrete", "continuous", "classic"}, optional
        Overrides the scenario's ``[planner] kind``.
    progress : bool
        Show a tqdm progress bar on stderr (after two seconds of wall time).

    Raises
    ------
    InfeasibleError
        From :func:`check_feasible`, before anything is simulated, or when the first
        scan does not reveal enough to certify the start.
    ValueError
        ``setup`` was prepared for another scenario.
    """
    from formopt.planner import KINDS, make_planner

    kind = scenario.planner.kind if planner_kind is None else planner_kind
    if kind not in KINDS:
        raise ScenarioError(f"planner: expected one of {', '.join(KINDS)}, got {kind!r}")
    wall0 = time.perf_counter()
    if setup is None:
        setup = prepare(scenario)
    else:
        setup.check_matches(scenario)
        check_leader_disturbance(scenario)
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
    P0 = np.asarray(scenario.start)[None, :] + D
    plant = make_plant(law, scenario.robot, dt, P0)

    scan = _Scanner(scenario) if scenario.sensor is not None else None
    if scan is not None:
        scan(plant.bodies())
    maps = _Maps(scenario, setup, None if scan is None else scan.known)
    if scan is not None and not bool(maps.flo.is_free(np.asarray(scenario.start))):
        raise InfeasibleError(
            f"start {list(scenario.start)}: the first scan (range "
            f"{scenario.sensor.range_m:g} m) does not reveal the formation's footprint, so "
            f"the start lies in the robots' FLO; expected a start the sensor can certify"
        )
    planner = make_planner(dataclasses.replace(setup.planner_config, kind=kind),
                           maps.flo, maps.nf)

    trace = _Trace(law, plant, np.asarray(cert.accel_bound, dtype=float))
    # Per control period: the planner's steps and its CLF at the state it planned from.
    steps: list[Any] = []
    ctl_t: list[float] = []
    vnow: list[float] = []
    at_goal = _goal_test(scenario)
    reached, t_goal = False, None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_control, desc=f"formopt run ({kind})", unit="ctl", delay=2.0,
                   mininterval=0.5, leave=False)
    k = 0
    w = np.zeros((n, 2))
    a = np.zeros(2)
    P, V = plant.points()
    for c in range(n_control):
        P, V = plant.points()
        if c > 0 and scan is not None and maps.update(*scan(plant.bodies())):
            planner = planner.with_maps(maps.flo, maps.nf)
        step = planner.step(P[ld].copy(), V[ld].copy())
        a = np.asarray(step.accel, dtype=float).reshape(2)
        a_over = float(np.linalg.norm(a)) > a_max * (1 + ACCEL_TOLERANCE)
        steps.append(step)
        ctl_t.append(k * dt)
        # The planner's own CLF on its current maps: what its V̇ ≤ 0 check guarantees.
        vnow.append(float(planner.problem.clf(P[ld], V[ld])))
        for _ in range(m):
            w = dist(k, P, V)
            trace.record(P, V, a, w)
            trace.flag_last(ld, a_over, plant.step(a, w))
            P, V = plant.points()
            k += 1
            if at_goal(P[ld], V[ld]):
                reached, t_goal = True, round(k * dt, 9)
                break
        if bar is not None:
            bar.update(1)
        if reached:
            break
    trace.record(P, V, a, w)
    if bar is not None:
        bar.close()

    steps_arrays = trace.arrays()
    positions, bodies = steps_arrays["positions"], steps_arrays["body_positions"]
    truth = true_obstacles(scenario.grid)
    clearance = ObstacleDistance(scenario.grid, truth).clearance(bodies)
    return SimulationResult(
        t=np.arange(positions.shape[0]) * dt,
        **steps_arrays,
        names=f.names,
        body_radius=f.body_radii(),
        planning_body_radius=np.asarray(cert.body_radius, dtype=float),
        radius=np.asarray(cert.radius, dtype=float),
        offsets_from_leader=D,
        deviation=deviations(positions, ld, D),
        clearance=clearance,
        control_t=np.array(ctl_t),
        leader_values=np.array(vnow, dtype=float),
        **_control_arrays(steps),
        reached_goal=reached,
        time_to_goal_s=t_goal,
        planner=kind,
        wall_s=time.perf_counter() - wall0,
        scenario=scenario,
        certificate=cert,
        flo=maps.flo,
        nf=maps.nf,
        known=None if scan is None else scan.known.known,
        scans=0 if scan is None else scan.scans,
        plan_steps=tuple(steps),
    )
