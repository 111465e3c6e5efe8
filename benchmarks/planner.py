"""Planner step times on a real map, with ratios against baselines run in this process.

Usage: ``python benchmarks/planner.py [--steps N] [--baseline-states K]``

* discrete: median ``step`` time (vectorised, pruned exact check), the full-check
  ``evaluate`` time, and a straightforward per-candidate Python loop doing the same
  checks (it must find the same best value: checked here);
* continuous: per-solve (NLP alone, wall) median / p95 / max and whole-step wall and CPU
  times for IPOPT and SQP+OSQP, fallbacks, and the
  fraction of steps whose NLP value is <= the discrete best.

Absolute times depend on the machine's load; the ratios are the portable figures.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from formopt.flo import Disc, leader_obstacles
from formopt.grid import load_map
from formopt.navfn import navigation_function
from formopt.planner import PlannerConfig, cell_interpolant, make_planner, rollout

MAP = Path("/work/shared/data/ros/turtlebot3_world/map.yaml")


def setup():
    grid = load_map(MAP)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.15)])
    start, goal = (-1.975, 0.025), (2.0, 0.0)
    nf = navigation_function(grid, goal, free=flo.free)
    g = cell_interpolant(nf, flo).max_gradient_norm()
    # The largest kp the consistency check allows, with 1 % to spare.
    kp = 0.99 * 2 * 0.5 / g
    return flo, nf, start, goal, dict(accel_max=0.5, speed_max=0.5, kp=kp)


def loop_best(planner, position, velocity) -> float:
    """Baseline: the same problem, one candidate at a time in plain Python."""
    prob = planner.problem
    cfg = planner.config
    cells = prob.cells
    h = prob.resolution_m
    x0, y0 = prob.origin_xy
    rows, cols = cells.valid.shape
    a, dt, hk = cfg.accel_max, cfg.control_period_s, 0.5 * cfg.kp
    accel, durations = planner.window.candidates(velocity)
    trusted = planner.window.trusted(position, velocity, len(accel))
    vx0, vy0 = float(velocity[0]), float(velocity[1])
    reach = math.hypot(vx0, vy0) * dt + 0.5 * a * dt * dt
    glo, ghi = prob.gradient_boxes(position, reach + 2e-9 * h)

    def support(wx, wy):
        best = -math.inf if len(glo) else 0.0
        for (lx, ly), (ux, uy) in zip(glo.tolist(), ghi.tolist(), strict=True):
            best = max(best, max(wx * lx, wx * ux) + max(wy * ly, wy * uy))
        return best

    def box_cells(xa, ya, xb, yb):
        for r in range(math.floor((ya - y0) / h), math.floor((yb - y0) / h) + 1):
            for c in range(math.floor((xa - x0) / h), math.floor((xb - x0) / h) + 1):
                yield r, c

    def free_box(xa, ya, xb, yb):
        for r, c in box_cells(xa, ya, xb, yb):
            if not (0 <= r < rows and 0 <= c < cols and cells.valid[r, c]):
                return False
        return True

    def climb(xa, ya, xb, yb, dx, dy):
        """max g·d over the gradient rectangles of the box's (valid) cells."""
        best = -math.inf
        for r, c in box_cells(xa, ya, xb, yb):
            lx, ly = cells.grad_lo[0, r, c], cells.grad_lo[1, r, c]
            ux, uy = cells.grad_hi[0, r, c], cells.grad_hi[1, r, c]
            best = max(best, max(dx * lx, dx * ux) + max(dy * ly, dy * uy))
        return best

    best = math.inf
    ka, kb = prob.arc_pieces, prob.brake_pieces
    eps = 1e-9 * h
    for i, ((ux, uy), tau) in enumerate(zip(accel.tolist(), durations.tolist(), strict=True)):
        v1x, v1y = vx0 + ux * tau, vy0 + uy * tau
        s1 = math.hypot(v1x, v1y)
        if s1 > cfg.speed_max * (1 + 1e-12):
            continue
        tol = 1e-9 * a * cfg.speed_max
        if ux * vx0 + uy * vy0 + hk * support(vx0, vy0) > tol:
            continue
        if ux * v1x + uy * v1y + hk * support(v1x, v1y) > tol:
            continue
        pts = []
        for j in range(ka + 1):
            t = tau * j / ka
            pts.append((position[0] + vx0 * t + 0.5 * ux * t * t,
                        position[1] + vy0 * t + 0.5 * uy * t * t))
        dx, dy = (v1x / s1, v1y / s1) if s1 > 0 else (0.0, 0.0)
        k = max(1, math.ceil(s1 / (a * dt * (1 + 1e-12)))) if s1 > 0 else 0
        decel = s1 / (k * dt) if k else 0.0
        stop = 0.5 * s1 * k * dt
        for j in range(1, kb + 1):
            pts.append((pts[ka][0] + dx * stop * j / kb, pts[ka][1] + dy * stop * j / kb))
        grow_arc = math.hypot(ux, uy) * (tau / ka) ** 2 / 8 + eps
        ok = trusted is not None and trusted[i]
        if not ok:
            ok = True
            for j in range(ka + kb):
                g = grow_arc if j < ka else eps
                (xa, ya), (xb, yb) = pts[j], pts[j + 1]
                box = (min(xa, xb) - g, min(ya, yb) - g, max(xa, xb) + g, max(ya, yb) + g)
                if not free_box(*box):
                    ok = False
                    break
                if j >= ka and hk * climb(*box, dx, dy) > decel + 1e-9 * a:
                    ok = False  # braking would climb V
                    break
        if ok:
            best = min(best, hk * float(cells.value(np.array(pts[-1]))))
    return best


def replay(planner, states):
    """Step the planner through recorded states; return plans and CPU time per step."""
    plans, cpu = [], []
    for r, v in states:
        t0 = time.process_time()
        plans.append(planner.step(r, v))
        cpu.append(time.process_time() - t0)
    return plans, np.array(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--baseline-states", type=int, default=8)
    args = ap.parse_args()
    flo, nf, start, goal, kw = setup()
    cfg = PlannerConfig(**kw)
    planner = make_planner(cfg, flo, nf)
    ro = rollout(planner, start, goal, args.steps, goal_tolerance_m=0.1)
    states = list(zip(ro.positions[:-1], ro.velocities[:-1], strict=True))
    print(f"map {MAP.name} {flo.blocked.shape}, kp = {kw['kp']:.4f}, "
          f"{len(states)} steps, reached = {ro.reached}, candidates = {ro.plans[0].candidates}")

    fresh = make_planner(cfg, flo, nf)
    t_step, c_step = [], []
    for r, v in states:
        t0, c0 = time.perf_counter(), time.process_time()
        fresh.step(r, v)
        t_step.append(time.perf_counter() - t0)
        c_step.append(time.process_time() - c0)
    t_full, c_full = [], []
    for r, v in states:
        t0, c0 = time.perf_counter(), time.process_time()
        fresh.evaluate(r, v, best_only=False)
        t_full.append(time.perf_counter() - t0)
        c_full.append(time.process_time() - c0)

    base = make_planner(cfg, flo, nf)
    t_loop, t_vec = [], []
    pick = np.linspace(0, len(states) - 1, args.baseline_states).astype(int)
    for k in range(len(states)):
        r, v = states[k]
        if k in pick:
            t0 = time.perf_counter()
            ref = loop_best(base, r, v)
            t_loop.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            plan = base.step(r, v)
            t_vec.append(time.perf_counter() - t0)
            assert abs(ref - plan.value) <= 1e-12 * max(1.0, abs(ref)), (k, ref, plan.value)
        else:
            base.step(r, v)
    med = np.median
    print(f"discrete step (pruned exact check): median {1e3 * med(t_step):.3f} ms wall, "
          f"{1e3 * med(c_step):.3f} ms CPU; p95 {1e3 * np.percentile(t_step, 95):.3f} ms wall, "
          f"{1e3 * np.percentile(c_step, 95):.3f} ms CPU")
    print(f"discrete evaluate (full exact check of all candidates): median "
          f"{1e3 * med(t_full):.3f} ms wall, {1e3 * med(c_full):.3f} ms CPU")
    print(f"python loop baseline: median {1e3 * med(t_loop):.1f} ms over {len(t_loop)} states; "
          f"ratio loop / step = {med(t_loop) / med(t_vec):.0f}x, loop / full-check evaluate = "
          f"{med(t_loop) / med(t_full):.0f}x (same best value: checked)")

    for solver in ("ipopt", "sqpmethod"):
        cont = make_planner(PlannerConfig(kind="continuous", solver=solver, **kw), flo, nf)
        plans, cpu = replay(cont, states)
        solve = np.array([p.solve_s for p in plans])
        # Replayed on the discrete run's states, the horizon planner cannot shift its own
        # plan (the states are not its own): every step starts from the discrete seed.
        nlp = np.array([p.nlp_s for p in plans])
        nlp = nlp[np.isfinite(nlp)]
        le = np.mean([p.continuous_value <= p.discrete_value for p in plans])
        reasons = {}
        for p in plans:
            if p.fallback:
                reasons[p.fallback_reason] = reasons.get(p.fallback_reason, 0) + 1
        print(f"continuous {solver}: NLP solve median {1e3 * med(nlp):.2f} ms, "
              f"p95 {1e3 * np.percentile(nlp, 95):.2f} ms, max {1e3 * nlp.max():.2f} ms; "
              f"whole step median {1e3 * med(solve):.2f} ms wall, {1e3 * med(cpu):.2f} ms CPU, "
              f"p95 {1e3 * np.percentile(solve, 95):.2f} ms wall; "
              f"ratio to discrete step {med(solve) / med(t_step):.1f}x; "
              f"fallbacks {sum(reasons.values())}/{len(plans)} {reasons}; "
              f"NLP value <= discrete in {le:.2f} of steps")


if __name__ == "__main__":
    main()
