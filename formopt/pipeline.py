"""The leader's maps, computed once: certify → regions → FLO → navigation function.

One function, :func:`leader_maps`, turns (grid, formation, method, goal, robot model)
into the certificate, the regions, the FLO and the NF a leader plans on; everything
that needs them (``formopt run``/``compare``/``paper``/``flo``/``navfn``) goes through
it, so a report's FLO is the run's FLO. :func:`prepare` adds the scenario's checks
(start and goal, connectivity, sensor range, planner consistency) and returns the
:class:`Setup` that :func:`formopt.simulate.simulate` runs from; pass it to several runs
of the same scenario (other planners, other disturbances) to compute it once.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.formation import Formation
from formopt.grid import OccupancyGrid
from formopt.robot import UnicycleParams, inflated_body_radii
from formopt.scenario import Scenario
from formopt.sensing import true_obstacles

__all__ = [
    "LeaderMaps",
    "Setup",
    "planning_formation",
    "true_grid",
    "leader_maps",
    "planner_config",
    "required_sensor_range",
    "check_leader_disturbance",
    "check_certified_limits",
    "prepare",
    "check_feasible",
]


def planning_formation(formation: Formation, robot: UnicycleParams | None) -> Formation:
    """The formation certify and the FLO work with: bodies grown by the unicycle offset.

    The certificate governs the controlled points; a unicycle's body lies within
    ``ρ + L`` of its point (:mod:`formopt.robot`). Double integrators: ``formation``.
    """
    if robot is None:
        return formation
    grown = inflated_body_radii(formation.body_radii(), robot)
    robots = tuple(dataclasses.replace(r, body_radius=float(b))
                   for r, b in zip(formation.robots, grown, strict=True))
    return dataclasses.replace(formation, robots=robots)


def true_grid(grid: OccupancyGrid) -> OccupancyGrid:
    """The world as fully known: the map's own unknown cells count as obstacles."""
    return grid.with_cells(occupied=true_obstacles(grid),
                           unknown=np.zeros(grid.shape, dtype=bool))


@dataclass(frozen=True, eq=False)
class LeaderMaps:
    """What :func:`leader_maps` computed, with the seconds each stage took.

    Attributes
    ----------
    certificate : formopt.certify.Certificate
        Of the planning formation (:func:`planning_formation`).
    regions : tuple of formopt.flo.Disc
        One per robot, relative to the leader: UR radius + (grown) body radius.
    flo : formopt.flo.LeaderObstacleMap
    nf : formopt.navfn.NavigationFunction or None
        Over ``flo.free``; ``None`` when no goal was given.
    extent_m : float
        The formation's reach around the leader, ``max(‖D_i‖ + radius_i)``, m.
    compute_s : dict of str to float
        Wall time of ``certify``, ``flo`` and ``navfn``.
    """

    certificate: Any
    regions: tuple[Any, ...]
    flo: Any
    nf: Any | None
    extent_m: float
    compute_s: dict[str, float] = field(default_factory=dict)

    def with_nf(self, grid: OccupancyGrid, goal: Any, *, metric: str = "octile"
                ) -> LeaderMaps:
        """These maps plus the NF to ``goal`` over the FLO's free cells of ``grid``.

        Raises
        ------
        InfeasibleError
            The goal is outside the map or not in a free FLO cell.
        """
        from formopt.navfn import navigation_function

        t0 = time.perf_counter()
        nf = navigation_function(grid, goal, free=self.flo.free, metric=metric)
        times = {**self.compute_s, "navfn": time.perf_counter() - t0}
        return dataclasses.replace(self, nf=nf, compute_s=times)


def leader_maps(grid: OccupancyGrid, formation: Formation, method: str,
                goal: Any | None = None, robot: UnicycleParams | None = None, *,
                metric: str = "octile") -> LeaderMaps:
    """Certify the planning formation, build its FLO on ``grid`` and the NF to ``goal``.

    Parameters
    ----------
    grid : OccupancyGrid
        The map; unknown cells count as occupied in the FLO.
    formation : Formation
        As written by the user; unicycle bodies are grown here.
    method : str
        Certification method (:func:`formopt.certify.certify`).
    goal : (x, y), optional
        Without it no NF is computed.
    robot : UnicycleParams, optional
        The unicycle model, or ``None`` for double integrators.
    metric : {"octile", "euclidean"}
        Of the NF.

    Raises
    ------
    InfeasibleError
        From :func:`formopt.navfn.navigation_function` if the goal is not free.
    """
    from formopt.certify import certify
    from formopt.flo import leader_obstacles, regions_from_certificate

    times: dict[str, float] = {}
    t0 = time.perf_counter()
    cert = certify(planning_formation(formation, robot), method=method)
    times["certify"] = time.perf_counter() - t0
    regions = tuple(regions_from_certificate(cert))
    extent = max(math.hypot(*r.center) + r.radius for r in regions)
    t0 = time.perf_counter()
    flo = leader_obstacles(grid, regions, unknown_as_occupied=True)
    times["flo"] = time.perf_counter() - t0
    maps = LeaderMaps(cert, regions, flo, None, extent, times)
    return maps if goal is None else maps.with_nf(grid, goal, metric=metric)


def planner_config(scenario: Scenario, kind: str | None = None) -> Any:
    """The scenario's ``[planner]`` settings as a :class:`formopt.planner.PlannerConfig`."""
    from formopt.planner import PlannerConfig

    return PlannerConfig.from_settings(scenario.planner, scenario.formation.leader_accel_max,
                                       kind=kind)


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


def check_leader_disturbance(scenario: Scenario) -> None:
    """Refuse a disturbance on the leader itself (not covered by the guarantee).

    The planner brakes the leader open loop: a disturbance on the leader can hold off
    its braking indefinitely (a creep the FLO does not cover), so such a run could not
    be certified. Refuse rather than report an unsafe run as planned.
    """
    leader = scenario.formation.leader
    if leader.disturbance > 0 and scenario.disturbance.model != "none":
        raise InfeasibleError(
            f"robot {leader.name!r}: the leader's disturbance {leader.disturbance:g} m/s² "
            f"with [disturbance] model {scenario.disturbance.model!r} is not covered by the "
            f"closed-loop guarantee (the planner does not reject disturbances on the leader); "
            f"expected disturbance = 0 for the leader, or model 'none'"
        )


@dataclass(frozen=True, eq=False)
class Setup:
    """What a run needs before it starts, computed once by :func:`prepare`.

    Attributes
    ----------
    certificate, regions, extent_m :
        As in :class:`LeaderMaps` (of the planning formation).
    true_flo, true_nf :
        FLO and NF on the true map (the robots' own maps without a sensor).
    planner_config : formopt.planner.PlannerConfig
        The scenario's planner settings (its ``kind``; runs may override it).
    compute_s : dict of str to float
        Wall time of ``certify``, ``flo`` and ``navfn``.
    key : tuple
        What the maps depend on; :meth:`check_matches` compares it with a scenario.
    """

    certificate: Any
    regions: tuple[Any, ...]
    true_flo: Any
    true_nf: Any
    extent_m: float
    planner_config: Any = None
    compute_s: dict[str, float] = field(default_factory=dict)
    key: tuple[Any, ...] = ()

    def check_matches(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` if ``scenario`` needs other maps than this setup's."""
        key = _key(scenario)
        if not self.key or key[0] is not self.key[0] or key[1:] != self.key[1:]:
            raise ValueError("simulate: the setup was prepared for another map, formation, "
                             "method, start, goal, robot model, sensor or planner settings")


def _key(scenario: Scenario) -> tuple[Any, ...]:
    # The grid by identity (its arrays have no cheap equality; holding it keeps the
    # identity from being reused); the rest by value. Disturbance model, duration and dt
    # change neither the maps nor the checks, except the leader-disturbance check,
    # which simulate() runs itself.
    return (scenario.grid, scenario.formation, scenario.certify_method,
            tuple(scenario.start), tuple(scenario.goal), scenario.robot, scenario.sensor,
            scenario.planner)


def check_certified_limits(scenario: Scenario, certificate: Any) -> None:
    """Refuse a run whose certificate cannot exclude robot contact or saturation.

    Robot pairs (:func:`formopt.certify.require_separation`), each robot's optional
    ``accel_max`` and, for unicycles, the force and torque limits
    (:mod:`formopt.certify.limits`), all against ``certificate`` of the planning
    formation, so that the summary's ``robot_collisions`` and ``actuator_violations``
    are 0 by construction.

    Raises
    ------
    InfeasibleError
        Naming the pair or the robot, with the numbers.
    """
    from formopt.certify import require_separation
    from formopt.certify.limits import require_accel_limits, require_unicycle_limits

    formation = planning_formation(scenario.formation, scenario.robot)
    require_separation(certificate)
    require_accel_limits(certificate, formation)
    if scenario.robot is not None:
        require_unicycle_limits(certificate, formation, scenario.robot,
                                scenario.planner.speed_max)


def prepare(scenario: Scenario) -> Setup:
    """Compute the leader's maps once and check the scenario can be run as posed.

    Checks, on the true map: start and goal outside the obstacles and the FLO, also off
    the boundary of its cells (:func:`formopt.planner.check_reachable`); goal connected
    to the start in the FLO's free space; the sensor range against the braking
    argument; the planner's consistency (``a_max >= (kp/2)·G``,
    :func:`formopt.planner.check_consistency`).

    Raises
    ------
    InfeasibleError
        Naming the first check that fails.
    """
    import formopt.planner as planner

    check_leader_disturbance(scenario)
    truth = true_grid(scenario.grid)
    maps = leader_maps(truth, scenario.formation, scenario.certify_method, None,
                       scenario.robot)
    check_certified_limits(scenario, maps.certificate)
    flo = maps.flo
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
    maps = maps.with_nf(truth, scenario.goal)
    nf = maps.nf
    if not bool(nf.reachable(np.asarray(scenario.start))):
        raise InfeasibleError(
            f"goal {list(scenario.goal)} is not connected to start {list(scenario.start)} "
            f"in the free space of the FLO; expected a connected start and goal"
        )
    if scenario.sensor is not None:
        need = required_sensor_range(scenario, maps.extent_m)
        if scenario.sensor.range_m < need:
            raise InfeasibleError(
                f"[sensor] range_m: the braking argument needs a range >= {need:.3f} m "
                f"(braking distance + one control period's travel + formation extent "
                f"{maps.extent_m:.3f} m + 2 cells), got {scenario.sensor.range_m:g} m"
            )
    # The planner's own definitions (closed cells, its valid cells, 4-connectivity), so
    # that what passes here is what the planner can start from and stop at.
    config = planner_config(scenario)
    planner.check_reachable(flo, nf, scenario.start, scenario.goal)
    planner.check_consistency(config, nf, flo)
    return Setup(maps.certificate, maps.regions, flo, nf, maps.extent_m, config,
                 maps.compute_s, _key(scenario))


def check_feasible(scenario: Scenario) -> Setup:
    """:func:`prepare` under the name of what it guarantees; returns the :class:`Setup`.

    Raises
    ------
    InfeasibleError
        If the scenario cannot be run as posed (see :func:`prepare`).
    """
    return prepare(scenario)

