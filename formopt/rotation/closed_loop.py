"""Closed loop of a turning/scaling formation: the planner's leader, PD followers.

The leader follows its checked plan exactly (its own disturbance must be 0: the
followers' certificate covers their deviation from the rotated, scaled perfect
position relative to the leader). Followers obey the law of :mod:`formopt.dynamics`
with the time-varying offsets ``d_i = s R(θ) d_i⁰``, integrated by RK4 (the leader's state,
command and the offsets taken from the plan at every stage time) with the
disturbance held per step and the offsets evaluated exactly inside each step.
Every step is checked with independent geometry: each follower's deviation against
its certified radius, and each body against the occupied cells and the map edge.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.formation import Formation
from formopt.grid import OccupancyGrid
from formopt.rotation.planner import Pose, RotatingPlanner

__all__ = ["RotatingRun", "run_rotating"]


@dataclass(frozen=True)
class RotatingRun:
    """Result of :func:`run_rotating` (arrays per step).

    Attributes
    ----------
    t, heading, scale : (steps,)
    positions : (steps, n, 2)
    deviation : (steps, n)
        ``‖r_i - r_1 - s R(θ) D_i⁰‖``.
    clearance : (steps, n)
        Distance from each body to the nearest occupied cell or map edge (negative:
        collision).
    values : (periods,)
        ``V`` at rest of each applied plan.
    reached : bool
    solve_s : (periods,)
        Wall time of each planner step, s.
    """

    t: np.ndarray
    heading: np.ndarray
    scale: np.ndarray
    positions: np.ndarray
    deviation: np.ndarray
    clearance: np.ndarray
    values: np.ndarray
    reached: bool
    solve_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _clearance(grid: OccupancyGrid, pts: np.ndarray, body: np.ndarray) -> np.ndarray:
    occ = np.argwhere(grid.occupied | grid.unknown)
    h = grid.resolution_m
    lo = np.array(grid.origin_xy)
    hi = lo + h * np.array([grid.cols, grid.rows])
    edge = np.minimum(pts - lo, hi - pts).min(axis=1)
    if occ.size:
        blo = lo + h * occ[:, ::-1]
        gap = np.maximum(0, np.maximum(blo[None] - pts[:, None], pts[:, None] - (blo[None] + h)))
        edge = np.minimum(edge, np.hypot(gap[..., 0], gap[..., 1]).min(axis=1))
    return edge - body


def run_rotating(formation: Formation, planner: RotatingPlanner, start: Pose, goal_xy, *,
                 duration_s: float, dt_s: float = 0.01,
                 disturbance=None, goal_tolerance_m: float = 0.3) -> RotatingRun:
    """Plan and simulate until the goal or ``duration_s`` (see module doc).

    Parameters
    ----------
    disturbance : callable ``(k, n) -> (n, 2)`` or None
        Disturbance per robot at step ``k`` (the caller keeps ``‖w_i‖ <= K_i``);
        ``None``: zero. The leader's row is ignored (its disturbance must be 0).
    """
    if formation.robots[formation.leader_index].disturbance != 0:
        raise InfeasibleError("rotating run: the leader's disturbance must be 0 (the leader "
                              "follows its plan exactly in this simulation)")
    n = formation.n
    par = np.array(formation.parent_indices)
    fol = np.nonzero(par >= 0)[0]
    p = par[fol]
    kp = np.array([formation.robots[i].kp for i in fol])[:, None]
    kd = np.array([formation.robots[i].kd for i in fol])[:, None]
    d0 = np.array([formation.robots[i].offset for i in fol])
    D0 = formation.offsets_from_leader()
    lead = formation.leader_index
    bc = formation.mode == "broadcast"
    body = np.array(formation.body_radii())
    grid = planner.nf.lifted.grid
    R0 = start.s * np.array([[math.cos(start.theta), -math.sin(start.theta)],
                             [math.sin(start.theta), math.cos(start.theta)]])
    P = start.p + D0 @ R0.T
    V = np.tile(start.v, (n, 1))
    per_period = round(planner.T / dt_s)
    if not math.isclose(per_period * dt_s, planner.T, rel_tol=1e-9):
        raise InfeasibleError("rotating run: the control period must be a multiple of dt_s")
    T_log, H_log, S_log, P_log, dev_log, clr_log, vals = [], [], [], [], [], [], []
    solve: list[float] = []
    pose, prev, k, t = start, None, 0, 0.0
    reached = False

    def offs(th, sc, base):
        c, si = math.cos(th), math.sin(th)
        return base @ (sc * np.array([[c, -si], [si, c]])).T

    def acc(P, V, st, idx, w):
        # the leader's state and command at the stage time come from the plan itself
        P, V = P.copy(), V.copy()
        P[lead], V[lead] = st["p"][idx], st["v"][idx]
        lead_a = st["a"][idx]
        u = w.copy()
        u[fol] += (-kp * (P[fol] - P[p] - offs(st["theta"][idx], st["s"][idx], d0))
                   - kd * (V[fol] - V[p]))
        if bc:
            u[fol] += lead_a
        u[lead] = lead_a
        return u

    while t < duration_s - 1e-9:
        t_solve = time.perf_counter()
        plan, off = planner.step(pose, prev)
        solve.append(time.perf_counter() - t_solve)
        prev = (plan, off)
        vals.append(plan.value)
        taus = off + dt_s * np.arange(per_period + 1)
        mids = off + dt_s * (np.arange(per_period) + 0.5)
        q, qm = plan.at(taus), plan.at(mids)
        for j in range(per_period):
            w = np.zeros((n, 2)) if disturbance is None else np.array(disturbance(k, n), float)
            w[lead] = 0.0
            th1, s1 = q["theta"][j + 1], q["s"][j + 1]
            k1v = acc(P, V, q, j, w)
            k1p = V
            k2v = acc(P + dt_s / 2 * k1p, V + dt_s / 2 * k1v, qm, j, w)
            k2p = V + dt_s / 2 * k1v
            k3v = acc(P + dt_s / 2 * k2p, V + dt_s / 2 * k2v, qm, j, w)
            k3p = V + dt_s / 2 * k2v
            k4v = acc(P + dt_s * k3p, V + dt_s * k3v, q, j + 1, w)
            k4p = V + dt_s * k3v
            P = P + dt_s / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
            V = V + dt_s / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            P[lead], V[lead] = q["p"][j + 1], q["v"][j + 1]  # the plan, exactly
            k += 1
            t += dt_s
            y = P - P[lead] - offs(th1, s1, D0)
            T_log.append(t)
            H_log.append(th1)
            S_log.append(s1)
            P_log.append(P.copy())
            dev_log.append(np.hypot(y[:, 0], y[:, 1]))
            clr_log.append(_clearance(grid, P, body))
        end = plan.at(np.array([off + planner.T]))
        pose = Pose(end["p"][0], end["v"][0], float(end["theta"][0]), float(end["omega"][0]),
                    float(end["s"][0]), float(end["sdot"][0]))
        if (np.hypot(*(pose.p - np.asarray(goal_xy))) <= goal_tolerance_m
                and np.hypot(*pose.v) < 1e-6):
            reached = True
            break
    return RotatingRun(np.array(T_log), np.array(H_log), np.array(S_log), np.array(P_log),
                       np.array(dev_log), np.array(clr_log), np.array(vals), reached,
                       np.array(solve))
