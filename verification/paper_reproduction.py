"""Independent checks that the reproduction of Section IV holds.

``python -m verification.paper_reproduction [--out REPORT.md]`` runs
:func:`formopt.paper.reproduce` on the paper scenario and re-checks its numbers with
means that do not go through the code under test:

- Example 2.10: the ISS gain from the paper's Lyapunov function, recomputed from its
  matrices (√80 ≤ 9), and 9 · 1/24 = 3/8 in exact rational arithmetic;
- the exact radius against the closed form ``K ∫|h| = K coth(π / (2√3))`` of the PD
  edge's impulse response (kp = kd = 1), and exact < paper;
- start and goal outside both FLOs and connected; FLO ⊇ O; the FLO's soundness at
  sampled free leader positions (brute-force disc versus obstacle squares); the double
  passage, the single slot and the NF ridge;
- the runs: the leader never in the FLO, every body clear of every obstacle square and
  of the map's outside (brute-force geometry), every follower inside its region.

Exit code 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Check", "run_checks", "clearance_brute_force", "exact_radius_closed_form",
           "paper_gain_from_lyapunov", "main"]

# Tolerances, each with its reason.
# certify's exact method proves its radius within 0.1 % above the true worst case.
EXACT_REL_TOL = 1e-3
# Floating round-off of clearances computed two ways (KD-tree in formopt, brute force here).
CLEARANCE_TOL_M = 1e-9
# Deviations are integrated exactly or by RK4: formopt's monitors allow one micrometre.
UR_TOL_M = 1e-6
# The ridge lies where the routes above and below the obstacle (y 4.9-5.1) are equally
# long; the FLO's corners that decide it sit on 0.1 m cells: allow three cells.
RIDGE_TOL_M = 0.3


@dataclass(frozen=True)
class Check:
    """One verified claim: what, whether it held, the numbers behind it."""

    name: str
    passed: bool
    detail: str


def paper_gain_from_lyapunov() -> float:
    """The ISS gain of Example 2.10 recomputed from the paper's V, per axis.

    ``V = ½(r+ṙ)² + r² + ṙ²`` is ``xᵀPx`` with ``P = [[3/2, 1/2], [1/2, 3/2]]``; with
    ``A = [[0, 1], [-1, -1]]`` the paper bounds ``V̇ ≤ -½‖x‖² + ‖2Pb‖‖x‖‖u‖``, so
    ``V̇ < 0`` outside ``‖x‖ = 2‖2Pb‖‖u‖`` and the invariant level
    ``λmax (2‖2Pb‖)² ‖u‖²`` bounds ``‖x‖² ≤ level / λmin``.
    """
    P = np.array([[1.5, 0.5], [0.5, 1.5]])
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    b = np.array([0.0, 1.0])
    Q = -(A.T @ P + P @ A)
    # The paper's step "≤ -½‖x‖²" needs Q ⪰ ½ I; check it rather than assume it.
    if np.linalg.eigvalsh(Q).min() < 0.5 - 1e-12:
        return math.nan
    lam = np.linalg.eigvalsh(P)
    radius = 2.0 * np.linalg.norm(2.0 * P @ b) / 1.0    # where -½‖x‖² + c‖x‖‖u‖ = 0
    return float(math.sqrt(lam.max() * radius**2 / lam.min()))


def exact_radius_closed_form(kp: float, kd: float, bound: float) -> float:
    """``K ∫₀^∞ |h(t)| dt`` for ``h`` the impulse response of ``1 / (s² + kd s + kp)``.

    Underdamped (``kd² < 4 kp``): ``h = e^{-at} sin(ωt) / ω``, ``a = kd/2``,
    ``ω = √(kp - a²)``; summing the half-periods gives
    ``∫|h| = coth(aπ / (2ω)) / (a² + ω²)``. An isotropic 2-D disturbance of norm ``K``
    aligned with ``sign h`` attains it, so it is the true worst-case deviation.
    """
    a = kd / 2.0
    w2 = kp - a * a
    if w2 <= 0:
        raise ValueError("closed form written for the underdamped case only")
    w = math.sqrt(w2)
    return bound / math.tanh(a * math.pi / (2.0 * w)) / (a * a + w2)


def clearance_brute_force(occupied: np.ndarray, resolution_m: float,
                          origin_xy: tuple[float, float], points: np.ndarray) -> np.ndarray:
    """Distance from each point (m, 2) to the union of occupied squares and the outside."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    h = resolution_m
    x0, y0 = origin_xy
    rows, cols = np.nonzero(occupied)
    lo = np.stack([x0 + cols * h, y0 + rows * h], axis=-1)
    x1, y1 = x0 + occupied.shape[1] * h, y0 + occupied.shape[0] * h
    out = np.minimum.reduce([pts[:, 0] - x0, x1 - pts[:, 0], pts[:, 1] - y0, y1 - pts[:, 1]])
    best = np.maximum(out, 0.0)
    for start in range(0, lo.shape[0], 512):
        sq = lo[start:start + 512]
        dx = np.maximum(np.maximum(sq[None, :, 0] - pts[:, None, 0], 0.0),
                        pts[:, None, 0] - (sq[None, :, 0] + h))
        dy = np.maximum(np.maximum(sq[None, :, 1] - pts[:, None, 1], 0.0),
                        pts[:, None, 1] - (sq[None, :, 1] + h))
        best = np.minimum(best, np.hypot(dx, dy).min(axis=1))
    return best


def _flo_sound_at_samples(method: Any, rng: np.random.Generator, samples: int) -> tuple[int, int]:
    """Leader positions drawn in free FLO cells whose robots' discs touch O (should be 0)."""
    grid = method.flo.grid
    free_rc = np.argwhere(method.flo.free)
    pick = free_rc[rng.integers(0, free_rc.shape[0], samples)]
    leader = grid.origin_xy + (pick[:, ::-1] + rng.uniform(0, 1, (samples, 2))) * grid.resolution_m
    bad = 0
    for disc in method.regions:
        centres = leader + np.asarray(disc.center)
        gap = clearance_brute_force(grid.occupied, grid.resolution_m, grid.origin_xy, centres)
        bad += int((gap < disc.radius).sum())
    return bad, samples


def _run_checks_for(method: Any, run: Any, label: str) -> list[Check]:
    grid = method.flo.grid
    leader = run.positions[:, run.leader_index]
    inside = int((~method.flo.is_free(leader)).sum())
    out = [Check(f"{label}: leader never in the FLO", inside == 0,
                 f"{inside} of {leader.shape[0]} samples in blocked cells")]
    bodies = run.body_positions.reshape(-1, 2)
    gap = clearance_brute_force(grid.occupied, grid.resolution_m, grid.origin_xy, bodies)
    gap = gap.reshape(run.body_positions.shape[:2]) - run.body_radius[None, :]
    out.append(Check(f"{label}: every body clear of O and of the outside", bool(gap.min() >= 0),
                     f"min clearance {gap.min():.6f} m (brute force)"))
    ours = run.summary()["min_clearance_m"]
    out.append(Check(f"{label}: simulate's clearance agrees with brute force",
                     abs(ours - gap.min()) <= CLEARANCE_TOL_M,
                     f"{ours:.9f} vs {gap.min():.9f} m"))
    dev = run.deviation - run.radius[None, :]
    out.append(Check(f"{label}: every robot inside its certified region",
                     bool(dev.max() <= UR_TOL_M), f"max excess {dev.max():.3e} m"))
    out.append(Check(f"{label}: reached the goal", bool(run.reached_goal),
                     f"time to goal {run.time_to_goal_s} s"))
    return out


def run_checks(repro: Any, *, samples: int = 2000, seed: int = 0) -> list[Check]:
    """Re-check a :class:`formopt.paper.PaperReproduction` (methods ``paper`` and ``exact``)."""
    from formopt.paper import SLOT_XY, free_intervals, ridge_y

    checks: list[Check] = []
    mp, me = repro.methods["paper"], repro.methods["exact"]
    grid = repro.scenario.grid
    gain = paper_gain_from_lyapunov()
    checks.append(Check("Ex. 2.10: ISS gain √80 from the paper's V, rounded up to 9",
                        abs(gain - math.sqrt(80)) < 1e-12 and math.ceil(gain) == 9
                        and abs(repro.iss_gain_unrounded - gain) < 1e-9
                        and repro.iss_gain_paper == 9.0,
                        f"recomputed {gain:.12f}, certify {repro.iss_gain_unrounded:.12f}, "
                        f"paper's {repro.iss_gain_paper}"))
    k = Fraction(1, 24)
    exact_frac = 9 * k
    followers = [r for r, rob in zip(mp.certificate.radius, repro.scenario.formation.robots,
                                     strict=True) if not rob.is_leader]
    checks.append(Check("Ex. 2.10: paper radius 9 · 1/24 = 3/8",
                        exact_frac == Fraction(3, 8)
                        and all(abs(r - 0.375) < 1e-12 for r in followers),
                        f"{exact_frac} = {float(exact_frac)}; certify {followers}"))
    ref = exact_radius_closed_form(1.0, 1.0, repro.disturbance)
    ex = [r for r, rob in zip(me.certificate.radius, repro.scenario.formation.robots,
                              strict=True) if not rob.is_leader]
    lows = [b for b, rob in zip(me.certificate.lower_bound, repro.scenario.formation.robots,
                                strict=True) if not rob.is_leader]
    checks.append(Check("exact radius = K·coth(π/(2√3)) (closed form), within 0.1 %",
                        all(ref <= r <= ref * (1 + EXACT_REL_TOL) for r in ex)
                        and all(b is not None and b <= ref + 1e-12 for b in lows),
                        f"closed form {ref:.9f}; certify {ex}; witness {lows}"))
    checks.append(Check("exact < paper", max(ex) < min(followers),
                        f"{max(ex):.4f} < {min(followers):.4f} "
                        f"(ratio {max(ex) / min(followers):.3f})"))
    for m in (mp, me):
        ends = np.array([repro.scenario.start, repro.scenario.goal])
        free = m.flo.is_free(ends)
        checks.append(Check(f"{m.method}: start and goal outside the FLO, connected",
                            bool(free.all() and m.nf.reachable(ends).all()),
                            f"free {free.tolist()}, NF(start) = "
                            f"{float(m.nf.value(ends[0])):.3f} m"))
        missing = int((grid.occupied & ~m.flo.blocked).sum())
        checks.append(Check(f"{m.method}: FLO ⊇ O", missing == 0,
                            f"{missing} occupied cells not in the FLO"))
        bad, n = _flo_sound_at_samples(m, np.random.default_rng(seed), samples)
        checks.append(Check(f"{m.method}: FLO sound at {n} random free leader positions", bad == 0,
                            f"{bad} robot discs touching O (brute force)"))
    passage = free_intervals(~grid.occupied, grid, 5.4)
    wall = [iv for iv in passage if iv[0] > grid.extent[2] and iv[1] < grid.extent[3]]
    checks.append(Check("O: a double passage through the wall at x = 5.4", len(wall) == 2,
                        f"openings {wall}"))
    sp, se = mp.slot(SLOT_XY[0]), me.slot(SLOT_XY[0])
    wp = sum(b - a for a, b in sp)
    we = sum(b - a for a, b in se)
    checks.append(Check("paper FLO: a single slot at (7, 5)",
                        len(sp) == 1 and sp[0][0] <= SLOT_XY[1] <= sp[0][1],
                        f"free intervals on x = 7: {sp}"))
    checks.append(Check("exact FLO: the slot at (7, 5) is wider", we > wp,
                        f"{we:.2f} m vs {wp:.2f} m"))
    ridges = [ridge_y(mp.nf.values, grid, x, (4.0, 6.0)) for x in (8.0, 8.5, 9.0)]
    checks.append(Check("paper NF: a ridge at (8–9, 5)",
                        all(y is not None and abs(y - 5.0) <= RIDGE_TOL_M for y in ridges),
                        f"NF maxima on x = 8, 8.5, 9 at y = {ridges}"))
    for m in (mp, me):
        if m.run is not None:
            checks += _run_checks_for(m, m.run, f"{m.method} run")
        if m.stress_run is not None:
            checks += _run_checks_for(m, m.stress_run, f"{m.method} run, worst disturbance")
    if me.stress_run is not None:
        ratio = me.stress_run.summary()["max_deviation_to_radius"]
        checks.append(Check("exact regions are tight: worst case reaches > 90 % of the radius",
                            ratio is not None and 0.9 < ratio <= 1.0 + UR_TOL_M,
                            f"max deviation / radius {ratio:.4f}"))
    return checks


def _table(checks: list[Check]) -> str:
    rows = ["| check | result | numbers |", "|---|---|---|"]
    rows += [f"| {c.name} | {'PASS' if c.passed else 'FAIL'} | {c.detail} |" for c in checks]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Reproduce Section IV in a temporary directory and re-check it."""
    from formopt.paper import reproduce, write_inputs
    from formopt.scenario import load_scenario

    parser = argparse.ArgumentParser(prog="python -m verification.paper_reproduction")
    parser.add_argument("--out", help="also write the table as Markdown to this file")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        scenario = load_scenario(write_inputs(tmp)["scenario"])
        repro = reproduce(scenario)
    checks = run_checks(repro)
    table = _table(checks)
    print(table)
    failed = [c for c in checks if not c.passed]
    print(f"\n{len(checks) - len(failed)} of {len(checks)} checks passed")
    if args.out:
        Path(args.out).write_text("# Paper reproduction: independent checks\n\n" + table + "\n",
                                  encoding="utf-8")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
