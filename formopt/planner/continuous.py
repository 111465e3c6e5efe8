"""Continuous convergent dynamic window: the same problem as a CasADi NLP.

The NLP (built once) has the acceleration ``u`` in the disc ``‖u‖ ≤ a_max`` as its
variable and the state ``(r0, v0)`` plus the step's gradient hull as parameters:

* objective ``(kp/2)·NF(r_stop)`` with NF a cubic B-spline on the vertex values of the
  planner's cell-wise bilinear NF (:class:`~formopt.planner.problem.CellNavigation`);
* ``‖v1‖ ≤ v_max`` after the period;
* ``V̇ ≤ 0`` at both ends of the arc against every vertex of the convex hull of the
  NF gradients near ``r0`` (the same bound the exact check uses);
* clearance: a B-spline of the Euclidean distance from free-cell centres to blocked
  ones must exceed ``0.75·h`` at samples of the arc and of the braking segment.

Each step solves from the discrete best (warm start), then re-checks the solution with
the exact check of :class:`~formopt.planner.problem.Problem`; the discrete best is
applied instead whenever the solver fails, the check fails, or the value is worse.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import casadi as ca
import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from formopt.exceptions import SolverError
from formopt.planner.config import PlannerConfig
from formopt.planner.interface import FreeMap, NavField, PlanStep, leader_state
from formopt.planner.problem import Problem, braking_periods
from formopt.planner.window import Window, least_value

__all__ = ["ContinuousPlanner", "solver_options"]

_HULL_POINTS = 12  # fixed parameter slots for the gradient hull's vertices
_ARC_SAMPLES = 2
_BRAKE_SAMPLES = 8
_CLEARANCE_CELLS = 0.75  # > 0.5: a centre-distance above h/2 keeps off blocked cells
_VDOT_MARGIN = 1e-5
_INSIDE = 1e-6  # m/s; makes ‖v1‖ differentiable at rest


def solver_options(config: PlannerConfig) -> dict[str, Any]:
    """The ``nlpsol`` options for ``config`` (defaults, then ``config.solver_options``)."""
    if config.solver == "ipopt":
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": config.solver_max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.warm_start_init_point": "yes",
        }
    else:
        opts = {
            "qpsol": "osqp",
            "qpsol_options": {"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6},
                              "error_on_fail": False},
            "max_iter": config.solver_max_iter,
            "tol_du": 1e-4,
            "tol_pr": 1e-7,
            "convexify_strategy": "regularize",
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }
    opts.update(dict(config.solver_options))
    return opts


def _spline(name: str, x0: float, y0: float, h: float, values: np.ndarray) -> ca.Function:
    """Cubic B-spline whose control points are the samples ``values[ix, iy]``.

    Samples at ``(x0 + ix·h, y0 + iy·h)``. A quasi-interpolant: it reproduces affine
    functions exactly and smooths the rest at O(h²), and it is built in microseconds
    (``casadi.interpolant(..., "bspline")`` solves for coefficients: ~14 s on a 384²
    map, on every map update). Edge-padded by two so it covers the whole map.
    """
    v = np.pad(np.asarray(values, dtype=float), 2, mode="edge")
    nx, ny = v.shape
    kx = (x0 + (np.arange(nx + 4) - 4) * h).tolist()
    ky = (y0 + (np.arange(ny + 4) - 4) * h).tolist()
    return ca.Function.bspline(name, [kx, ky], v.ravel(order="F").tolist(), [3, 3], 1, {})


class ContinuousPlanner:
    """Solve the CDWA step as an NLP warm-started from the discrete best.

    Attributes
    ----------
    last_stats : dict
        CasADi solver statistics of the latest solve (``iter_count``, ``success``...).
    fallbacks : int
        Steps where the discrete best was applied instead of the NLP's solution.
    """

    kind = "continuous"

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField, *,
                 problem: Problem | None = None, previous: PlanStep | None = None) -> None:
        self.config = config
        self.window = Window(config, flo, nf, problem=problem)
        self.problem = self.window.problem
        self.previous = previous
        self.options = solver_options(config)
        self.solver = self._build(nf)
        self.last_stats: dict[str, Any] = {}
        self.fallbacks = 0

    def _build(self, nf: Any) -> ca.Function:
        cfg = self.config
        prob = self.problem
        a, dt, half_kp = cfg.accel_max, cfg.control_period_s, 0.5 * cfg.kp
        x0, y0 = prob.origin_xy
        # The objective is a B-spline of the planner's own NF (vertex values of the
        # cell-wise bilinear function the exact check scores), not of nf's cell values,
        # so that the NLP optimises (a smooth version of) the value it is judged by.
        h = prob.resolution_m
        nf_fun = _spline("nf", x0, y0, h, prob.cells.vertex_values.T)
        clear = ndimage.distance_transform_edt(np.pad(prob.cells.valid, 1))[1:-1, 1:-1] * h
        clear_fun = _spline("clear", x0 + h / 2, y0 + h / 2, h, clear.T)

        u = ca.MX.sym("u", 2)
        p = ca.MX.sym("p", 5 + 2 * _HULL_POINTS)
        r0, v0, periods = p[0:2], p[2:4], p[4]
        hull = ca.reshape(p[5:], 2, _HULL_POINTS)
        v1 = v0 + u * dt
        r1 = r0 + v0 * dt + 0.5 * u * dt**2
        # Uniform braking over k periods stops after s·kΔt/2. The NLP keeps the warm
        # start's k (a parameter) and the speed band that gives it, so this is exact.
        stop_vec = v1 * (periods * dt / 2)
        stop = r1 + stop_vec
        g = [ca.dot(u, u), ca.dot(v1, v1)]
        # Aim a little inside the disc and the speed bound: solvers meet constraints
        # only to a tolerance, and the exact re-check allows rounding only.
        lbg, ubg = [-np.inf, -np.inf], [a * a, (cfg.speed_max * (1 - _INSIDE)) ** 2]
        for k in range(_HULL_POINTS):
            gk = hull[:, k]
            g += [
                ca.dot(v0, u) + half_kp * ca.dot(gk, v0),
                ca.dot(v1, u) + half_kp * ca.dot(gk, v1),
            ]
            lbg += [-np.inf, -np.inf]
            ubg += [0.0, 0.0]
        margin = _CLEARANCE_CELLS * h
        for j in range(1, _ARC_SAMPLES + 1):
            t = dt * j / _ARC_SAMPLES
            g.append(clear_fun(r0 + v0 * t + 0.5 * u * t**2))
            lbg.append(margin)
            ubg.append(np.inf)
        for j in range(1, _BRAKE_SAMPLES + 1):
            g.append(clear_fun(r1 + stop_vec * (j / _BRAKE_SAMPLES)))
            lbg.append(margin)
            ubg.append(np.inf)
        nlp = {"x": u, "p": p, "f": half_kp * nf_fun(stop), "g": ca.vertcat(*g)}
        self._lbg = np.array(lbg)
        self._ubg = np.array(ubg)
        try:
            return ca.nlpsol("cdwa", cfg.solver, nlp, self.options)
        except RuntimeError as exc:
            raise SolverError(f"planner: cannot build the {cfg.solver} NLP ({exc})") from None

    def with_maps(self, flo: FreeMap, nf: NavField) -> ContinuousPlanner:
        """The same planner on changed maps (the NLP is rebuilt), keeping the previous plan."""
        window = self.window.rebased(flo, nf)
        out = ContinuousPlanner(self.config, flo, nf, problem=window.problem,
                                previous=self.previous)
        out.window.expected = window.expected
        out.fallbacks = self.fallbacks
        return out

    def hull_parameters(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Vertices of the hull of NF gradients reachable this period, (2, _HULL_POINTS).

        When the hull has more vertices than slots its bounding box's corners are used
        (an outer approximation, so the NLP's constraint stays conservative).
        """
        cfg = self.config
        reach = float(np.hypot(*velocity) * cfg.control_period_s
                      + 0.5 * cfg.accel_max * cfg.control_period_s**2)
        lo, hi = self.problem.gradient_boxes(position, reach + 1e-9 * self.problem.resolution_m)
        if len(lo) == 0:
            return np.zeros((2, _HULL_POINTS))
        pts = np.concatenate([lo, hi, np.stack([lo[:, 0], hi[:, 1]], -1),
                              np.stack([hi[:, 0], lo[:, 1]], -1)])
        pts = np.unique(pts, axis=0)
        if len(pts) > _HULL_POINTS:
            try:
                pts = pts[ConvexHull(pts).vertices]
            except QhullError:  # collinear points: the box is exact enough
                pts = pts[:0]
            if not 0 < len(pts) <= _HULL_POINTS:
                mn, mx = lo.min(0), hi.max(0)
                pts = np.array([mn, mx, [mn[0], mx[1]], [mx[0], mn[1]]])
        pad = np.repeat(pts[-1:], _HULL_POINTS - len(pts), axis=0)
        return np.concatenate([pts, pad]).T

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Discrete best, then the NLP from it; apply the NLP's solution only if checked."""
        start = time.perf_counter()
        position, velocity = leader_state(position, velocity)
        ev = self.window.evaluate(position, velocity)
        best = least_value(ev)
        discrete_value = float(np.where(ev.admissible, ev.value, np.inf).min())
        a, dt = self.config.accel_max, self.config.control_period_s
        s1 = float(np.hypot(*ev.velocity_end[best]))
        k0 = max(1.0, float(braking_periods(np.array(s1), a, dt)))
        params = np.concatenate([position, velocity, [k0],
                                 self.hull_parameters(position, velocity).ravel(order="F")])
        reason = ""
        nlp_s = float("nan")
        continuous_value = float("nan")
        plan = None
        try:
            ubg = self._ubg.copy()
            # Solvers meet inequalities only to a tolerance; aim slightly inside so the
            # exact re-check (tolerance ~1e-9) accepts. At rest the v0 rows are 0 ≤ 0.
            scale = _VDOT_MARGIN * self.config.accel_max
            ubg[2:2 + 2 * _HULL_POINTS:2] = -10 * scale * float(np.hypot(*velocity))
            ubg[3:3 + 2 * _HULL_POINTS:2] = -scale * self.config.speed_max
            lbg = self._lbg.copy()
            # The speed band (k0 - 1, k0]·aΔt keeps the braking periods at k0.
            ubg[1] = min(ubg[1], (k0 * a * dt * (1 - _INSIDE)) ** 2)
            if k0 >= 2:
                lbg[1] = ((k0 - 1) * a * dt * (1 + _INSIDE)) ** 2
            t0 = time.perf_counter()
            try:
                sol = self.solver(x0=ev.accel[best], p=params, lbx=-self.config.accel_max,
                                  ubx=self.config.accel_max, lbg=lbg, ubg=ubg)
            finally:
                nlp_s = time.perf_counter() - t0
            self.last_stats = dict(self.solver.stats())
            u = np.asarray(sol["x"], dtype=float).reshape(2)
            ok = bool(self.last_stats.get("success", False)) and np.isfinite(u).all()
        except RuntimeError:
            self.last_stats = {"success": False}
            ok = False
        if not ok:
            reason = "solver"
        else:
            norm = float(np.hypot(*u))
            if norm > self.config.accel_max:  # solver tolerance; the disc is a hard bound
                u = u * (self.config.accel_max / norm)
            cev = self.problem.evaluate(position, velocity, u[None, :])
            if not cev.admissible[0]:
                reason = "check"
            else:
                continuous_value = float(cev.value[0])
                if continuous_value > discrete_value:
                    reason = "worse"
                else:
                    plan = dataclasses.replace(
                        Window.plan_step(cev, 0, 0.0, continuous_value=continuous_value,
                                   discrete_value=discrete_value),
                        candidates=int(ev.accel.shape[0]) + 1,
                        admissible=int(ev.admissible.sum()) + 1,
                    )
        if plan is None:
            self.fallbacks += 1
            plan = Window.plan_step(ev, best, 0.0, continuous_value=continuous_value,
                              fallback=True, discrete_value=discrete_value)
        plan = dataclasses.replace(
            plan, solve_s=time.perf_counter() - start, fallback_reason=reason, nlp_s=nlp_s
        )
        self.previous = plan
        self.window.remember(plan, position, velocity)
        return plan
