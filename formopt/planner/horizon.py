"""Receding-horizon plans: ``N`` periods of constant leader acceleration, then braking.

A plan from the state ``x_0 = (r_0, v_0)`` is the accelerations ``u_0 … u_{N-1}`` (one
per control period ``Δt``, exact double-integrator steps) followed by the braking tail:
uniform deceleration ``b = s_N/(kΔt) ≤ a_max`` along ``v_N`` over ``k`` whole periods
(:func:`~formopt.planner.problem.braking_periods`), to rest. :func:`check_plan` is the
exact (sound) admissibility test of ``docs/theory/receding-horizon.md``:

1. ``‖u_j‖ ≤ a_max``, ``‖v_j‖ ≤ v_max`` at every control instant of the horizon (speed
   is convex in time under a constant acceleration, so instants bound the periods);
2. the whole path, horizon arcs and braking segment, lies in valid cells (the chord
   boxes of :class:`~formopt.planner.problem.Problem`, grown by the parabola's sag);
3. ``V`` does not increase from one control instant to the next, over the horizon and
   the tail (``V`` evaluated exactly with the planner's bilinear NF).

:func:`shift` gives the previous plan's continuation: drop ``u_0``, append the tail's
first braking period. It is admissible from the state the plan predicted (recursive
feasibility): its path and instants are a subset of the checked ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formopt.planner.problem import Problem, braking_periods

__all__ = ["HorizonPlan", "check_plan", "plan_states", "shift", "from_command"]

# V may rise by this much (absolute) between instants: rounding of two evaluations of
# one value (a recomputed tail instant differs from the predicted one by a few ulps).
V_ROUND = 1e-12
_BOX_EPS_CELLS = 1e-9
_CHORD_CELLS = 0.25  # longest chord of the exact path check, in cells


@dataclass(frozen=True, eq=False)
class HorizonPlan:
    """A checked receding-horizon plan.

    Attributes
    ----------
    accel : float (N, 2)
        Acceleration of each horizon period, m/s².
    periods : int
        ``k``: whole control periods of the braking tail.
    positions, velocities : float (N + k + 1, 2)
        The state at every control instant, start included, rest at the end.
    values : float (N + k + 1,)
        ``V`` at those instants.
    nodes : float (M, 2)
        Samples of the whole continuous path (the checked chords' end points).
    ok : bool
        Admissible (all three conditions of the module docstring).
    reason : str
        ``""`` if admissible, else the first failed condition: ``"bounds"``,
        ``"path"`` or ``"value"``.
    """

    accel: np.ndarray
    periods: int
    positions: np.ndarray
    velocities: np.ndarray
    values: np.ndarray
    nodes: np.ndarray
    ok: bool
    reason: str

    @property
    def stop(self) -> np.ndarray:
        """Where the plan comes to rest."""
        return self.positions[-1]


def plan_states(r0: np.ndarray, v0: np.ndarray, accel: np.ndarray, period_s: float,
                accel_max: float) -> tuple[np.ndarray, np.ndarray, int]:
    """States at every control instant of the plan ``accel`` (N, 2) from ``(r0, v0)``.

    Horizon steps are computed one after the other with the same expression as
    :func:`~formopt.planner.rollout.advance`, so a shifted plan reproduces the predicted
    instants bit for bit. Returns ``(positions, velocities, k)``.
    """
    tau = period_s
    n = accel.shape[0]
    r, v = [np.asarray(r0, float)], [np.asarray(v0, float)]
    for j in range(n):
        u = accel[j]
        r.append(r[-1] + v[-1] * tau + 0.5 * u * tau**2)
        v.append(v[-1] + u * tau)
    s = float(np.hypot(*v[-1]))
    k = int(braking_periods(np.array(s), accel_max, tau))
    rn, vn = r[-1], v[-1]
    for j in range(1, k + 1):
        # Uniform braking b = s/(kΔt): r = r_N + v_N·Δt·(j − j²/(2k)), v = v_N·(1 − j/k).
        r.append(rn + vn * (tau * (j - j * j / (2.0 * k))))
        v.append(vn * (1.0 - j / k) if j < k else np.zeros(2))
    return np.array(r), np.array(v), k


def check_plan(problem: Problem, r0: np.ndarray, v0: np.ndarray,
               accel: np.ndarray) -> HorizonPlan:
    """Exact admissibility of the plan ``accel`` (N, 2) from ``(r0, v0)`` (module docstring)."""
    cfg = problem.config
    tau, a, h = cfg.control_period_s, cfg.accel_max, problem.resolution_m
    accel = np.asarray(accel, dtype=float).reshape(-1, 2)
    pos, vel, k = plan_states(r0, v0, accel, tau, a)
    n = accel.shape[0]
    values = problem.clf(pos, vel)
    # Horizon arcs: K chords per period, boxes grown by the sag ‖u‖·(Δt/K)²/8. Chords of
    # at most a quarter cell keep the boxes tight (a box spans its chord's bounding box).
    reach = float(np.hypot(vel[:n + 1, 0], vel[:n + 1, 1]).max()) * tau + a * tau**2
    ka = max(problem.arc_pieces, int(np.ceil(reach / (_CHORD_CELLS * h))))
    t = tau * (np.arange(ka + 1) / ka)
    arcs = (pos[:n, None, :] + vel[:n, None, :] * t[None, :, None]
            + 0.5 * accel[:, None, :] * t[None, :, None] ** 2)  # (N, K+1, 2)
    sag = np.hypot(accel[:, 0], accel[:, 1]) * (tau / ka) ** 2 / 8
    lo = np.minimum(arcs[:, :-1], arcs[:, 1:]) - sag[:, None, None]
    hi = np.maximum(arcs[:, :-1], arcs[:, 1:]) + sag[:, None, None]
    # Braking tail: a straight segment in chords shorter than a cell.
    kb = max(1, int(np.ceil(float(np.hypot(*(pos[-1] - pos[n]))) / (_CHORD_CELLS * h))))
    tail = pos[n] + (pos[-1] - pos[n]) * (np.arange(kb + 1) / kb)[:, None]
    tlo = np.minimum(tail[:-1], tail[1:])
    thi = np.maximum(tail[:-1], tail[1:])
    eps = _BOX_EPS_CELLS * h
    lo_all = np.concatenate([lo.reshape(-1, 2), tlo]) - eps
    hi_all = np.concatenate([hi.reshape(-1, 2), thi]) + eps
    nodes = np.concatenate([arcs[:, :-1].reshape(-1, 2), tail])
    unorm = np.hypot(accel[:, 0], accel[:, 1])
    speed = np.hypot(vel[1 : n + 1, 0], vel[1 : n + 1, 1])
    if not (np.all(unorm <= a * (1 + 1e-12)) and np.all(speed <= cfg.speed_max * (1 + 1e-12))):
        reason = "bounds"
    elif not bool(problem.boxes_free(lo_all, hi_all).all()):
        reason = "path"
    elif not (np.isfinite(values).all() and np.all(np.diff(values) <= V_ROUND)):
        reason = "value"
    else:
        reason = ""
    return HorizonPlan(accel, k, pos, vel, values, nodes, reason == "", reason)


def shift(plan: HorizonPlan, period_s: float) -> np.ndarray:
    """The accelerations of ``plan``'s continuation one period later, (N, 2).

    ``u_1 … u_{N-1}``, then the first period of the tail (``−v_N/(kΔt)``, or 0 at rest).
    """
    n = plan.accel.shape[0]
    brake = np.zeros(2)
    if plan.periods > 0:
        brake = -plan.velocities[n] / (plan.periods * period_s)
    return np.concatenate([plan.accel[1:], brake[None, :]], axis=0)


def from_command(accel0: np.ndarray, v0: np.ndarray, horizon: int, period_s: float,
                 accel_max: float) -> np.ndarray:
    """A one-period command followed by uniform braking, as ``horizon`` accelerations."""
    tau = period_s
    v1 = np.asarray(v0, float) + np.asarray(accel0, float) * tau
    s1 = float(np.hypot(*v1))
    k = int(braking_periods(np.array(s1), accel_max, tau))
    out = np.zeros((horizon, 2))
    out[0] = accel0
    if k > 0:
        b = -v1 / (k * tau)
        out[1 : min(horizon, k + 1)] = b
    return out
