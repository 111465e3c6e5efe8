"""Continuous convergent dynamic window: a receding-horizon CLF-constrained NLP.

Every control period the planner solves, from the leader state ``x_0 = (r_0, v_0)``, for
``N`` accelerations ``u_0 … u_{N-1}`` (one per period; exact double-integrator steps),
followed by the braking tail of :mod:`~formopt.planner.horizon` (``docs/theory/
receding-horizon.md``)::

    min  (kp/2)·[ w_run·Σ_{j=1..N} NF(r_j)/N + NF(r_stop) ] + w_smooth·Σ_j ‖u_j − u_{j−1}‖²
    s.t. ‖u_j‖ ≤ a_max,  ‖v_j‖ ≤ v_max,  s_N ∈ ((k−1)·a_max·Δt, k·a_max·Δt]   (k fixed)
         clearance(r(t)) ≥ margin at samples of every period and of the tail
         V(x_{j+1}) ≤ V(x_j) at every control instant (horizon and tail)

The NLP is built ONCE per planner (per scenario); the map enters only as parameters:
a fixed-size patch of the NF's vertex values and of the clearance around ``r_0``, so a
map update changes numbers, never the graph. The NF is a cubic B-spline in the cost
(smooth progress) and the exact bilinear interpolant in the ``V`` constraints (the
function the exact check evaluates). Each step warm-starts from the shifted previous
plan, or from the discrete best when there is none; the solution is applied only if
:func:`~formopt.planner.horizon.check_plan` accepts it. Otherwise the shifted previous
plan is applied (it stays admissible: recursive feasibility), and failing that the
discrete best; every such step counts as a fallback.
"""

from __future__ import annotations

import math
import time
from typing import Any

import casadi as ca
import numpy as np

from formopt.exceptions import SolverError
from formopt.planner.config import PlannerConfig
from formopt.planner.horizon import HorizonPlan, check_plan, from_command, plan_states, shift
from formopt.planner.interface import FreeMap, NavField, PlanStep, leader_state
from formopt.planner.problem import Problem, braking_periods
from formopt.planner.window import Window, least_value

__all__ = ["ContinuousPlanner", "HorizonNLP", "solver_options"]

_ARC_SAMPLES = 4  # clearance samples per horizon period
_TAIL_SAMPLES = 12  # clearance samples along the braking segment
_CLEARANCE_CELLS = 0.3  # half-planes keep samples this many cells off the nearest blocked cell
_INSIDE = 1e-6  # relative: aim inside the bounds the exact check tests to rounding
_V_MARGIN = 1e-5  # the V rows aim this far below V_j (solver tolerance ~1e-8)
_OUTER = 2  # successful re-linearisations of the map models per control period
_MAX_SOLVES = 4  # solves per control period at most (a rejected one re-linearises)
_TRUST = 0.5  # box trust region of each solve, as a fraction of a_max
_SAME = 1e-6  # relative cost difference below which the NLP's plan counts as no worse
_K_STEP = 1  # tail periods added when the plan presses on its speed band
_SEARCH = 3  # cells searched around a clearance sample for its nearest blocked cell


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
            "expand": True,
        }
    else:
        opts = {
            # DAQP (dual active set) solves these small dense QPs in ~0.1 ms; OSQP
            # (ADMM) needed its 200-iteration cap and 1-3 ms per QP here (see docs).
            "qpsol": "daqp",
            "qpsol_options": {"error_on_fail": False},
            "max_iter": config.solver_max_iter,
            "tol_du": 1e-4,
            "tol_pr": 1e-8,
            "convexify_strategy": "regularize",
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "expand": True,
        }
    opts.update(dict(config.solver_options))
    return opts


class _Layout:
    """Named slices of one flat parameter vector."""

    def __init__(self) -> None:
        self.size = 0
        self.slices: dict[str, slice] = {}

    def add(self, name: str, n: int) -> slice:
        self.slices[name] = slice(self.size, self.size + n)
        self.size += n
        return self.slices[name]


class HorizonNLP:
    """The receding-horizon NLP on local map models, built once for a config.

    The map enters as parameters only: at each instant ``j`` an affine model of the NF
    ``f_j + g_j·(r − c_j)`` (value and gradient of the bilinear NF at the linearisation
    point ``c_j``), and at each clearance sample a half-plane ``n_i·x ≥ d_i`` separating
    it from the nearest blocked cell. The graph is pure SX (expanded), so a solve costs
    what the small NLP costs, whatever the map; the planner re-linearises and re-solves.
    """

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        n, dt, a = config.horizon, config.control_period_s, config.accel_max
        half_kp = 0.5 * config.kp
        self.tail_max = int(math.ceil(config.speed_max / (a * dt))) + 1
        self.samples = _ARC_SAMPLES * n + _TAIL_SAMPLES
        lay = self.layout = _Layout()
        for name, size in (("r0", 2), ("v0", 2), ("u_prev", 2), ("k", 1), ("V0", 1)):
            lay.add(name, size)
        m = n + self.tail_max + 1  # models: horizon instants, tail instants, the stop
        lay.add("f", m)
        lay.add("g", 2 * m)
        lay.add("c", 2 * m)
        lay.add("n", 2 * self.samples)
        lay.add("d", self.samples)
        U = ca.SX.sym("u", 2, n)
        p = ca.SX.sym("p", lay.size)
        P = {k: p[v] for k, v in lay.slices.items()}
        r0, v0, u_prev, k = P["r0"], P["v0"], P["u_prev"], P["k"]
        G = ca.reshape(P["g"], 2, m)
        C = ca.reshape(P["c"], 2, m)
        Nn = ca.reshape(P["n"], 2, self.samples)

        def nf(i: int, r: ca.SX) -> ca.SX:
            return P["f"][i] + ca.dot(G[:, i], r - C[:, i])

        g, lbg, ubg = [], [], []
        self._rows: dict[str, slice] = {}

        def rows(name: str, exprs: list, lo: float, hi: float) -> None:
            start = len(g)
            g.extend(exprs)
            lbg.extend([lo] * len(exprs))
            ubg.extend([hi] * len(exprs))
            self._rows[name] = slice(start, len(g))

        r, v = r0, v0
        rs, vs, pts = [], [], []
        for j in range(n):
            u = U[:, j]
            for i in range(1, _ARC_SAMPLES + 1):
                t = dt * i / _ARC_SAMPLES
                pts.append(r + v * t + 0.5 * u * t**2)
            r, v = r + v * dt + 0.5 * u * dt**2, v + u * dt
            rs.append(r)
            vs.append(v)
        rn, vn = rs[-1], vs[-1]
        stop_vec = vn * (k * dt / 2)  # uniform braking over k periods stops after s·kΔt/2
        stop = rn + stop_vec
        pts += [rn + stop_vec * (i / _TAIL_SAMPLES) for i in range(1, _TAIL_SAMPLES + 1)]
        rows("accel", [ca.dot(U[:, j], U[:, j]) for j in range(n)], -np.inf, a * a)
        rows("speed", [ca.dot(vj, vj) for vj in vs[:-1]], -np.inf, config.speed_max**2)
        rows("band", [ca.dot(vn, vn)], 0.0, config.speed_max**2)
        rows("clear", [ca.dot(Nn[:, i], x) - P["d"][i] for i, x in enumerate(pts)],
             0.0, np.inf)
        values = [P["V0"]] + [0.5 * ca.dot(vj, vj) + half_kp * nf(j, rj)
                              for j, (rj, vj) in enumerate(zip(rs, vs, strict=True))]
        for j in range(1, self.tail_max + 1):
            jj = ca.fmin(j, k)  # instants beyond the tail's k repeat the rest state
            vt = vn * (1 - jj / k)
            values.append(0.5 * ca.dot(vt, vt)
                          + half_kp * nf(n + j - 1, rn + vn * (dt * (jj - jj * jj / (2 * k)))))
        rows("value", [values[i + 1] - values[i] for i in range(len(values) - 1)],
             -np.inf, -_V_MARGIN)
        du = [U[:, 0] - u_prev] + [U[:, j] - U[:, j - 1] for j in range(1, n)]
        # Running cost: progress along the NF at every instant, plus a small kinetic term
        # so that where the NF is flat (the goal's cell) the plan comes to rest.
        run = sum(half_kp * nf(j, rj) + config.kinetic_weight * 0.5 * ca.dot(vj, vj)
                  for j, (rj, vj) in enumerate(zip(rs, vs, strict=True))) / n
        f = config.running_weight * run + half_kp * nf(m - 1, stop)
        f = f + config.smooth_weight * sum(ca.dot(d, d) for d in du)
        x, gg = ca.vec(U), ca.vertcat(*g)
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.options = solver_options(config)
        self._fg = ca.Function("horizon_fg", [x, p], [f, gg])
        try:
            self.solver = ca.nlpsol("horizon", config.solver,
                                    {"x": x, "p": p, "f": f, "g": gg}, self.options)
        except RuntimeError as exc:
            raise SolverError(f"planner: cannot build the {config.solver} NLP ({exc})") from None

    def bounds(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Constraint bounds for a tail of ``k`` braking periods (the speed band)."""
        cfg = self.config
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        aim = 1 - _INSIDE
        ubg[self._rows["accel"]] = (cfg.accel_max * aim) ** 2
        ubg[self._rows["speed"]] = (cfg.speed_max * aim) ** 2
        step = cfg.accel_max * cfg.control_period_s
        band = self._rows["band"].start
        ubg[band] = min(cfg.speed_max * aim, k * step * aim) ** 2
        lbg[band] = ((k - 1) * step * (1 + _INSIDE)) ** 2 if k >= 2 else 0.0
        # Tail instants beyond k repeat the rest state: their rows are exactly 0.
        rows = self._rows["value"]
        ubg[rows.start + cfg.horizon + k : rows.stop] = 0.0
        return lbg, ubg

    def solve(self, x0: np.ndarray, params: np.ndarray, k: int,
              trust: float) -> tuple[np.ndarray, dict]:
        """Solve from ``x0`` (N, 2), each ``u`` within ``trust`` of it (box); ``(u, stats)``.

        """
        lbg, ubg = self.bounds(k)
        a = self.config.accel_max
        x0 = np.asarray(x0, float).ravel()
        lbx, ubx = np.maximum(-a, x0 - trust), np.minimum(a, x0 + trust)
        sol = self.solver(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        u = np.asarray(sol["x"], dtype=float).reshape(-1, 2)
        return u, dict(self.solver.stats())


class ContinuousPlanner:
    """The receding-horizon CLF planner (module docstring).

    Attributes
    ----------
    nlp : HorizonNLP
        Built once; shared by the planners :meth:`with_maps` returns.
    last_stats : dict
        CasADi solver statistics of the latest solve (``iter_count``, ``success``...).
    fallbacks : int
        Steps where no NLP solution was applied.
    reasons : dict
        Count of each fallback reason.
    last_plan : HorizonPlan or None
        The checked horizon plan applied at the latest step.
    terminal_steps : int
        Steps in terminal mode: the shifted plan already rests in the goal's cell, so
        it is applied without a solve (``fallback_reason == "terminal"``, not a fallback).
    """

    kind = "continuous"

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField, *,
                 problem: Problem | None = None, previous: PlanStep | None = None,
                 nlp: HorizonNLP | None = None) -> None:
        self.config = config
        self.window = Window(config, flo, nf, problem=problem)
        self.problem = self.window.problem
        self.previous = previous
        self.nlp = nlp if nlp is not None and nlp.config == config else HorizonNLP(config)
        self.last_stats: dict[str, Any] = {}
        self.fallbacks = 0
        self.reasons: dict[str, int] = {}
        self.last_plan: HorizonPlan | None = None
        self.terminal_steps = 0

    @property
    def solver(self) -> ca.Function:
        """The CasADi NLP solver (built once)."""
        return self.nlp.solver

    def with_maps(self, flo: FreeMap, nf: NavField) -> ContinuousPlanner:
        """The same planner on changed maps: same NLP (new parameters), same memory."""
        window = self.window.rebased(flo, nf)
        out = ContinuousPlanner(self.config, flo, nf, problem=window.problem,
                                previous=self.previous, nlp=self.nlp)
        out.window.expected = window.expected
        out.fallbacks, out.reasons, out.last_plan = self.fallbacks, self.reasons, self.last_plan
        out.terminal_steps = self.terminal_steps
        return out

    def _discrete(self, position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, float]:
        """The discrete best as a horizon plan's accelerations, and its value."""
        ev = self.window.evaluate(position, velocity)
        i = least_value(ev)
        cfg = self.config
        return (from_command(ev.accel[i], velocity, cfg.horizon, cfg.control_period_s,
                             cfg.accel_max),
                float(np.where(ev.admissible, ev.value, np.inf).min()))

    def cost(self, plan: HorizonPlan) -> float:
        """The NLP's objective evaluated exactly (bilinear NF) on a checked plan."""
        cfg = self.config
        n = cfg.horizon
        nf = self.problem.cells.value(np.concatenate([plan.positions[1 : n + 1],
                                                      plan.positions[-1:]]))
        du = np.diff(np.concatenate([self._u_prev[None, :], plan.accel]), axis=0)
        kinetic = 0.5 * (plan.velocities[1 : n + 1] ** 2).sum(axis=1)
        run = (0.5 * cfg.kp * nf[:n] + cfg.kinetic_weight * kinetic).mean()
        return float(cfg.running_weight * run + 0.5 * cfg.kp * nf[-1]
                     + cfg.smooth_weight * (du**2).sum())

    def parameters(self, r0: np.ndarray, v0: np.ndarray, accel: np.ndarray,
                   k: int) -> np.ndarray:
        """The NLP's parameters linearised along the plan ``accel`` (N, 2), tail ``k``."""
        cfg, nlp = self.config, self.nlp
        n, dt = cfg.horizon, cfg.control_period_s
        pos, vel, _ = plan_states(r0, v0, accel, dt, cfg.accel_max)
        rn, vn = pos[n], vel[n]
        jj = np.minimum(np.arange(1, nlp.tail_max + 1), k).astype(float)
        tail = rn + vn * (dt * (jj - jj * jj / (2 * k)))[:, None]
        stop = rn + vn * (k * dt / 2)
        at = np.concatenate([pos[1 : n + 1], tail, stop[None, :]])
        f, g = self.problem.cells.filled_value_and_gradient(at)
        t = dt * np.arange(1, _ARC_SAMPLES + 1) / _ARC_SAMPLES
        arcs = (pos[:n, None, :] + vel[:n, None, :] * t[None, :, None]
                + 0.5 * accel[:, None, :] * t[None, :, None] ** 2).reshape(-1, 2)
        frac = np.arange(1, _TAIL_SAMPLES + 1) / _TAIL_SAMPLES
        samples = np.concatenate([arcs, rn + (stop - rn) * frac[:, None]])
        normal, offset = self._half_planes(samples)
        lay = nlp.layout.slices
        out = np.zeros(nlp.layout.size)
        out[lay["r0"]], out[lay["v0"]], out[lay["u_prev"]] = r0, v0, self._u_prev
        out[lay["k"]] = k
        out[lay["V0"]] = float(self.problem.clf(r0, v0))
        out[lay["f"]], out[lay["g"]], out[lay["c"]] = f, g.ravel(), at.ravel()
        out[lay["n"]], out[lay["d"]] = normal.ravel(), offset
        return out

    def _half_planes(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point, ``n, d`` with ``n·x ≥ d`` keeping it off its nearest blocked
        cell within ``_SEARCH`` cells (``n = 0, d = −1`` when there is none)."""
        prob = self.problem
        h = prob.resolution_m
        ox, oy = prob.origin_xy
        valid = prob.cells.valid
        rows, cols = valid.shape
        off = np.arange(-_SEARCH, _SEARCH + 1)
        col = np.floor((xy[:, 0] - ox) / h).astype(np.int64)[:, None, None] + off[None, None, :]
        row = np.floor((xy[:, 1] - oy) / h).astype(np.int64)[:, None, None] + off[None, :, None]
        col, row = np.broadcast_arrays(col, row)
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        blocked = ~inside | ~valid[np.clip(row, 0, rows - 1), np.clip(col, 0, cols - 1)]
        lo = np.stack([ox + col * h, oy + row * h], axis=-1)
        near = np.clip(xy[:, None, None, :], lo, lo + h)
        diff = xy[:, None, None, :] - near
        dist = np.where(blocked, np.hypot(diff[..., 0], diff[..., 1]), np.inf)
        flat = dist.reshape(len(xy), -1)
        best = flat.argmin(axis=1)
        has = np.isfinite(flat[np.arange(len(xy)), best])
        d_best = diff.reshape(len(xy), -1, 2)[np.arange(len(xy)), best]
        p_best = near.reshape(len(xy), -1, 2)[np.arange(len(xy)), best]
        norm = np.hypot(d_best[:, 0], d_best[:, 1])
        normal = np.where((has & (norm > 0))[:, None], d_best / np.maximum(norm, 1e-300)[:, None],
                          0.0)
        offset = np.where(has & (norm > 0),
                          (normal * p_best).sum(axis=1) + _CLEARANCE_CELLS * h, -1.0)
        return normal, offset

    def _in_goal_cell(self, xy: np.ndarray) -> bool:
        h = self.problem.resolution_m
        ox, oy = self.problem.origin_xy
        gx, gy = self.problem.nf.goal_xy
        return (math.floor((xy[0] - ox) / h) == math.floor((gx - ox) / h)
                and math.floor((xy[1] - oy) / h) == math.floor((gy - oy) / h))

    def _step_of(self, plan: HorizonPlan, *, reason: str, own: HorizonPlan | None,
                 discrete_value: float) -> PlanStep:
        return PlanStep(
            accel=plan.accel[0].copy(), accel_duration_s=self.config.control_period_s,
            plan_positions=plan.nodes, stop_position=plan.stop.copy(),
            value=float(plan.values[-1]), discrete_value=discrete_value,
            continuous_value=float("nan") if own is None else float(own.values[-1]),
            solve_s=0.0, fallback=own is None, candidates=1, admissible=1,
            fallback_reason=reason if own is None else "")

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Solve the horizon NLP; apply its solution if checked, else a fallback plan."""
        start = time.perf_counter()
        r0, v0 = leader_state(position, velocity)
        cfg = self.config
        tau, a = cfg.control_period_s, cfg.accel_max
        self._u_prev = np.zeros(2) if self.previous is None else np.asarray(self.previous.accel)
        base = None
        if self.last_plan is not None:
            base = check_plan(self.problem, r0, v0, shift(self.last_plan, tau))
        discrete_value = float("nan")
        if base is not None and base.ok and self._in_goal_cell(base.stop):
            # Terminal mode (dual-mode MPC): the plan already comes to rest in the goal's
            # cell, where the NF is flat; keep braking along it instead of re-solving.
            self.terminal_steps += 1
            step = self._step_of(base, reason="terminal", own=None,
                                 discrete_value=discrete_value)
            step = _replace(step, fallback=False, solve_s=time.perf_counter() - start)
            self.last_plan = base
            self.previous = step
            self.window.remember(step, r0, v0)
            return step
        if base is None or not base.ok:
            guess, discrete_value = self._discrete(r0, v0)
            base = check_plan(self.problem, r0, v0, guess)
        best, best_cost = (base, self.cost(base)) if base.ok else (None, np.inf)
        own, reason, nlp_s = None, "", 0.0
        current = base.accel
        k = max(1, base.periods)
        successes = 0
        for _ in range(_MAX_SOLVES):
            if successes >= _OUTER:
                break
            params = self.parameters(r0, v0, current, k)
            t0 = time.perf_counter()
            try:
                u, self.last_stats = self.nlp.solve(current, params, k, _TRUST * a)
                solved = bool(np.isfinite(u).all())
            except RuntimeError:
                self.last_stats, solved = {"success": False}, False
            nlp_s += time.perf_counter() - t0
            if not solved:
                reason = reason or "solver"
                break
            norm = np.hypot(u[:, 0], u[:, 1])
            u = u * np.minimum(1.0, a / np.maximum(norm, 1e-300))[:, None]
            # Backtrack towards the best admissible plan: the QP's linear models err at
            # second order, so a shorter step passes where the full one may not.
            anchor = None if best is None else best.accel
            trials = [u] if anchor is None else [anchor + t * (u - anchor)
                                                 for t in (1.0, 0.5, 0.25)]
            for trial in trials:
                plan = check_plan(self.problem, r0, v0, trial)
                if plan.ok:
                    break
            if not plan.ok:
                reason = f"check:{plan.reason}"
                # Re-linearise at the rejected point: the next QP corrects its model.
                current = u
                s_n = float(np.hypot(*(v0 + u.sum(axis=0) * tau)))
                k = max(1, int(braking_periods(np.array(s_n), a, tau)))
                continue
            successes += 1
            c = self.cost(plan)
            # The NLP optimises local models of the map: a converged solution may score
            # a hair above its warm start under the exact NF; that is still its own (but a
            # solver that merely returns its warm start is not).
            converged = bool(self.last_stats.get("success", False))
            if c < best_cost - 1e-12 or (own is None and converged
                                         and c <= best_cost + _SAME * (1 + abs(c))):
                best, best_cost, own, reason = plan, c, plan, ""
            elif own is not None:
                break  # no further progress
            else:
                reason = "worse"
            current = plan.accel
            s_n = float(np.hypot(*plan.velocities[cfg.horizon]))
            band = a * tau
            # At the band's edge the optimum wants another tail length: move k by one.
            if s_n >= k * band * (1 - 1e-3) and s_n < cfg.speed_max * (1 - 1e-3):
                k += _K_STEP
            elif k >= 2 and s_n <= (k - 1) * band * (1 + 1e-3):
                k -= 1
        if own is None:
            reason = reason or "worse"
            self.fallbacks += 1
            self.reasons[reason] = self.reasons.get(reason, 0) + 1
        if best is None:
            # Neither the shifted plan nor the discrete best passes the horizon check
            # (the leader left its plan, e.g. disturbed): apply the discrete window's
            # own one-period choice (its V̇ ≤ 0 check is continuous-time) or braking.
            ev = self.window.evaluate(r0, v0)
            step = Window.plan_step(ev, least_value(ev), 0.0, fallback=True,
                                    discrete_value=discrete_value)
            step = _replace(step, fallback_reason=reason)
            self.last_plan = None
        else:
            step = self._step_of(best, reason=reason, own=own, discrete_value=discrete_value)
            self.last_plan = best
        step = _replace(step, solve_s=time.perf_counter() - start, nlp_s=nlp_s)
        self.previous = step
        self.window.remember(step, r0, v0)
        return step


def _replace(step: PlanStep, **changes: Any) -> PlanStep:
    import dataclasses

    return dataclasses.replace(step, **changes)
