"""The result of one closed-loop run: trajectories, plans, monitors and its summary.

:class:`SimulationResult` holds what :func:`formopt.simulate.simulate` recorded;
:meth:`SimulationResult.summary` is the ``summary.json`` object of DESIGN.md (what
``formopt run --json`` prints).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formopt.monitors import UR_TOLERANCE_M, robot_contacts
from formopt.scenario import Scenario

__all__ = ["SimulationResult"]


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
    plan_steps: tuple[Any, ...] = ()  # the planner's PlanStep of every control period
    extras: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        # The arrays would print for pages (also as Jupyter's text/plain); say what it is.
        return (f"SimulationResult(planner={self.planner!r}, robots={list(self.names)}, "
                f"steps={self.t.size}, simulated_s={float(self.t[-1]):g}, "
                f"reached_goal={bool(self.reached_goal)})")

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
        from formopt import __version__
        from formopt.scenario_io import scenario_sha256

        # True bodies at their true centres (unicycles: the wheel-axis centre).
        robot_hits, robot_gap = robot_contacts(self.body_positions, self.body_radius)
        return {
            "reached_goal": bool(self.reached_goal),
            "collisions": int(self.collision_mask.sum()),
            "robot_collisions": robot_hits,
            "min_robot_gap_m": robot_gap,
            "min_clearance_m": float(clear.min()),
            "time_to_goal_s": self.time_to_goal_s,
            "ur_violations": int(self.ur_violation_mask.sum()),
            # a tracking leader's steps outside its tube around the reference (its UR row)
            "tube_violations": int(self.ur_violation_mask[:, self.leader_index].sum()),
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
            # What reproduces the run: the version, the disturbance seed and the SHA-256
            # of the resolved scenario.toml (formopt.scenario_io).
            "formopt_version": __version__,
            "seed": self.scenario.disturbance.seed,
            "scenario_sha256": scenario_sha256(self.scenario),
            "robots": robots,
        }

    def unicycle_state(self) -> dict[str, np.ndarray] | None:
        """Unicycle heading, speeds and inputs per step and robot, ``None`` without unicycles.

        Reconstructed exactly from the recorded step-start state: the body centre and
        heading ``θ`` give the wheel axis, the point velocity gives ``v`` (along ``θ``)
        and ``ω`` (across it, over the offset ``L``, :func:`formopt.robot.point_state`),
        and force and torque are the feedback-linearising inputs for the recorded
        commanded acceleration, saturated at the limits
        (:func:`formopt.robot.linearizing_inputs`) — the inputs the integrator applies at
        the start of each step.

        Returns
        -------
        dict of str to (steps, n) float arrays, or None
            ``heading`` (rad), ``speed`` (``v``, m/s), ``turn_rate`` (``ω``, rad/s),
            ``force`` (N), ``torque`` (N·m).
        """
        robot = self.scenario.robot
        if self.headings is None or robot is None:
            return None
        from formopt.robot import linearizing_inputs

        th = np.asarray(self.headings, dtype=float)
        c, s = np.cos(th), np.sin(th)
        vx, vy = self.velocities[..., 0], self.velocities[..., 1]
        v = vx * c + vy * s
        w = (-vx * s + vy * c) / robot.offset_m
        state = np.stack([self.body_positions[..., 0], self.body_positions[..., 1], th, v, w],
                         axis=-1)
        force, torque, _ = linearizing_inputs(state.reshape(-1, 5),
                                              self.accel.reshape(-1, 2), robot)
        return {"heading": th, "speed": v, "turn_rate": w,
                "force": force.reshape(th.shape), "torque": torque.reshape(th.shape)}

    def trajectory_table(self) -> dict[str, np.ndarray]:
        """The trajectories as columns, one row per step and robot (step-major).

        Columns: ``t`` (s), ``robot`` (name), ``x``, ``y`` (controlled point, m),
        ``vx``, ``vy`` (m/s), ``deviation`` (``‖y_i‖``, m), ``clearance`` (body centre
        to the nearest true obstacle, m); for unicycles also ``body_x``, ``body_y`` (wheel
        axis, m) and the columns of :meth:`unicycle_state`. The rows of step ``k`` are
        ``k·n … k·n + n − 1`` in formation order.
        """
        steps, n = self.deviation.shape
        cols: dict[str, np.ndarray] = {
            "t": np.repeat(self.t, n),
            "robot": np.tile(np.array(self.names, dtype=object), steps),
            "x": self.positions[..., 0].ravel(),
            "y": self.positions[..., 1].ravel(),
            "vx": self.velocities[..., 0].ravel(),
            "vy": self.velocities[..., 1].ravel(),
            "deviation": self.deviation.ravel(),
            "clearance": self.clearance.ravel(),
        }
        uni = self.unicycle_state()
        if uni is not None:
            cols["body_x"] = self.body_positions[..., 0].ravel()
            cols["body_y"] = self.body_positions[..., 1].ravel()
            cols.update({k: a.ravel() for k, a in uni.items()})
        return cols

    def to_pandas(self) -> Any:
        """The trajectories as a :class:`pandas.DataFrame` (:meth:`trajectory_table`)."""
        import pandas as pd

        return pd.DataFrame(self.trajectory_table())

    def plot(self) -> dict[str, Any]:
        """The run's figures (those ``formopt run --out`` writes) as matplotlib figures.

        Returns
        -------
        dict of str to matplotlib.figure.Figure
            ``run`` (trajectories with certified regions over map and FLO, paper
            Fig. 7), ``flo_nf_path`` (Fig. 8), ``deviation`` and ``values``.
        """
        from formopt import plot

        sc = self.scenario
        flo = self.flo.blocked
        li = self.leader_index
        return {
            "run": plot.plot_run(sc.grid, flo, self.positions, self.names, self.radius,
                                 self.planning_body_radius, t=self.t, known=self.known,
                                 offsets=self.offsets_from_leader, leader_index=li,
                                 goal=sc.goal),
            "flo_nf_path": plot.plot_flo_nf_path(sc.grid, flo, self.nf.values,
                                                 self.positions[:, li], goal=sc.goal,
                                                 known=self.known),
            "deviation": plot.plot_deviation(self.t, self.deviation, self.radius, self.names),
            "values": plot.plot_values(
                self.control_t,
                {"V(x(t))": self.leader_values, "V(x(T)) of the plan": self.leader_plan_values},
                mark_rises=self.known is not None,
            ),
        }

    def _repr_png_(self) -> bytes:
        """PNG of the run figure (paper Fig. 7), for Jupyter's rich display."""
        import io

        from formopt import plot

        sc = self.scenario
        # plot.py draws on the Agg canvas without pyplot: no figure manager to close.
        fig = plot.plot_run(sc.grid, self.flo.blocked, self.positions, self.names, self.radius,
                            self.planning_body_radius, t=self.t, known=self.known,
                            offsets=self.offsets_from_leader, leader_index=self.leader_index,
                            goal=sc.goal)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return buf.getvalue()
