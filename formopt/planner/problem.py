"""The convergent dynamic window problem shared by every planner kind (paper Sec. III).

A candidate applies a constant acceleration ``u`` for ``τ`` (the control period), then
brakes at ``a_max`` along a straight line to rest. This module gives, vectorised over
candidates: the exact (sound) path check against the FLO, the speed bound, a sound
``V̇ ≤ 0`` check of the accelerating arc, and the objective ``V`` at rest.

The navigation function used for ``V`` is the *cell-wise bilinear* interpolant of the
NF's cell values (:class:`formopt.navfn.CellInterpolant`, on the FLO's free cells); its
gradient over a cell is an axis-aligned rectangle spanned by four corner gradients,
which makes the ``V̇`` bound exact. The consistency check uses instead the NF's own slope
between neighbouring cells
(:func:`nf_lipschitz`). See ``docs/theory/cdwa.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from formopt.exceptions import InfeasibleError
from formopt.navfn import CellInterpolant
from formopt.planner.config import PlannerConfig
from formopt.planner.interface import FreeMap, NavField

__all__ = [
    "Evaluation",
    "Problem",
    "braking_command",
    "cell_interpolant",
    "check_consistency",
    "check_reachable",
    "nf_lipschitz",
]

# Boxes are grown by this fraction of a cell so that a point computed with rounding
# error on a cell boundary is still counted in both cells (closed cells), and so that a
# state within half of it (times the braking time) of the predicted one keeps the
# previous plan's braking path inside the checked boxes (Window.trusted; 1e-9 was too
# small for a unicycle's ~1e-11 m tracking error over a 2 s braking).
BOX_EPS_CELLS = 1e-7
# V̇ ≤ 0 is tested against this multiple of a_max·v_max: rounding of the exact zero
# of "brake while exactly consistent" must not reject the always-safe command.
_VDOT_EPS = 1e-9
# The NF's values are sums of many steps of h and h√2, so a slope that is exactly 1
# (a straight step) comes out 1 ± ~1e-13: a_max = (kp/2)·1 must not be rejected for it.
_SLOPE_ROUND = 1e-9


def cell_interpolant(nf: NavField, flo: FreeMap | None = None) -> CellInterpolant:
    """The NF's bilinear interpolant on the cells free in the FLO (``V``'s NF part)."""
    return nf.restricted(None if flo is None else flo.free)


def braking_periods(speed: np.ndarray, accel_max: float, period_s: float) -> np.ndarray:
    """Whole control periods ``k`` of braking to rest: the fewest with ``s/(kΔt) ≤ a_max``.

    The relative slack 1e-12 keeps ``s/(kΔt)`` within 1e-12 of ``a_max`` when ``s/(a Δt)``
    is an integer up to rounding, and makes ``k`` drop by exactly one per period along a
    braking (so a plan's continuation is the plan itself).
    """
    speed = np.asarray(speed, dtype=float)
    k = np.ceil(speed / (accel_max * period_s * (1 + 1e-12)))
    return np.where(speed > 0, np.maximum(k, 1.0), 0.0)


def braking_command(velocity: np.ndarray, accel_max: float, period_s: float):
    """The always-admissible continuation: keep braking, uniformly, to rest at a period end.

    The deceleration is ``b = s/(kΔt) ≤ a_max`` with ``k`` from :func:`braking_periods`,
    so every control period applies one constant acceleration. Returns
    ``(accel (2,), duration_s)`` with ``duration_s = period_s``.
    """
    v = np.asarray(velocity, dtype=float)
    speed = float(np.hypot(v[0], v[1]))
    if speed == 0.0:
        return np.zeros(2), period_s
    k = float(braking_periods(np.array(speed), accel_max, period_s))
    return -(speed / (k * period_s)) * v / speed, period_s


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Per-candidate results of :meth:`Problem.evaluate` (arrays over candidates)."""

    accel: np.ndarray  # (M, 2)
    duration_s: np.ndarray  # (M,)
    admissible: np.ndarray  # (M,) bool: path free, speed ok, V̇ ≤ 0
    safe: np.ndarray  # (M,) bool: path free and speed ok (no V̇ condition)
    value: np.ndarray  # (M,) V at rest; inf where not safe
    stop: np.ndarray  # (M, 2) rest position
    velocity_end: np.ndarray  # (M, 2) velocity after the accelerating arc
    nodes: np.ndarray  # (M, K, 2) path samples: arc nodes then braking nodes


class Problem:
    """The shared CDWA problem on fixed maps (build once, evaluate each step).

    Parameters
    ----------
    config : PlannerConfig
    flo : LeaderObstacleMap
        Its ``blocked`` mask is what the path must avoid (closed cells).
    nf : NavigationFunction
        Cell values in metres on the FLO's grid.
    """

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField) -> None:
        self.config = config
        self.flo = flo
        self.nf = nf
        self.cells = cell_interpolant(nf, flo)
        check_consistency(config, nf, flo, cells=self.cells)
        h = self.cells.resolution_m
        self.resolution_m = h
        self.origin_xy = self.cells.origin_xy
        blocked = ~self.cells.valid
        padded = np.pad(blocked, 1, constant_values=True).astype(np.int32)
        sat = np.zeros((padded.shape[0] + 1, padded.shape[1] + 1), dtype=np.int32)
        sat[1:, 1:] = padded.cumsum(0).cumsum(1)
        self._sat = sat
        self._sat_flat = sat.ravel()
        self._rows, self._cols = blocked.shape
        a, v, dt = config.accel_max, config.speed_max, config.control_period_s
        self.arc_pieces = config.arc_pieces
        # Braking chords shorter than 0.9 cell at the longest stop: uniform braking from
        # v over k = ceil(v/(aΔt)) periods covers v·kΔt/2 ≤ v(v + aΔt)/(2a).
        self.brake_pieces = max(1, int(np.ceil(v * (v + a * dt) / (2 * a) / (0.9 * h))))
        self._vdot_tol = _VDOT_EPS * a * v
        self._box_eps = BOX_EPS_CELLS * h
        self._dt = dt
        self._clearance: np.ndarray | None = None

    # --- geometry -----------------------------------------------------------------
    def boxes_free(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Whether every closed cell meeting the box ``[lo, hi]`` (..., 2), m, is valid."""
        h = self.resolution_m
        origin = np.asarray(self.origin_xy)
        return self._boxes_free_cells((lo - origin) / h, (hi - origin) / h)

    def _boxes_free_cells(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """:meth:`boxes_free` for boxes in cell units (x = column, y = row)."""
        w = self._cols + 2
        limit = np.array([self._cols + 1, self._rows + 1], dtype=float)
        # Padded index = cell + 1; anything beyond the map lands on the blocked ring,
        # and NaN corners are sent to the ring too (lo to 0, hi to the far side).
        ilo = np.clip(np.floor(lo) + 1, 0, limit)
        ihi = np.clip(np.floor(hi) + 1, 0, limit)
        np.nan_to_num(ilo, copy=False, nan=0.0)
        np.nan_to_num(ihi, copy=False, nan=float(max(self._rows, self._cols) + 1))
        ihi = np.minimum(ihi, limit)
        ilo = ilo.astype(np.intp)
        ihi = ihi.astype(np.intp) + 1
        s = self._sat_flat
        w1 = w + 1
        c0, r0 = ilo[..., 0], ilo[..., 1] * w1
        c1, r1 = ihi[..., 0], ihi[..., 1] * w1
        count = s[r1 + c1] - s[r0 + c1] - s[r1 + c0] + s[r0 + c0]
        return count == 0

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` of points ``xy`` (..., 2), clipped into the grid."""
        xy = np.asarray(xy, dtype=float)
        h = self.resolution_m
        col = np.floor((xy[..., 0] - self.origin_xy[0]) / h)
        row = np.floor((xy[..., 1] - self.origin_xy[1]) / h)
        col = np.clip(np.nan_to_num(col), 0, self._cols - 1).astype(np.int64)
        row = np.clip(np.nan_to_num(row), 0, self._rows - 1).astype(np.int64)
        return row, col

    def point_free(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie in valid cells only (closed cells)."""
        xy = np.asarray(xy, dtype=float)
        return self.boxes_free(xy - self._box_eps, xy + self._box_eps)

    def gradient_boxes(self, r0: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``∇NF`` over the box ``r0 ± reach``, one rectangle per valid cell.

        On a cell ``∂NF/∂x`` is affine in y only and ``∂NF/∂y`` in x only, so over the
        part of the cell inside the box the gradient spans exactly the rectangle of
        their values at the part's edges: (C, 2) lower and upper corners.
        """
        h = self.resolution_m
        fx0 = (r0[0] - reach - self.origin_xy[0]) / h
        fx1 = (r0[0] + reach - self.origin_xy[0]) / h
        fy0 = (r0[1] - reach - self.origin_xy[1]) / h
        fy1 = (r0[1] + reach - self.origin_xy[1]) / h
        c0 = int(np.clip(np.floor(fx0), 0, self._cols - 1))
        c1 = int(np.clip(np.floor(fx1), 0, self._cols - 1))
        q0 = int(np.clip(np.floor(fy0), 0, self._rows - 1))
        q1 = int(np.clip(np.floor(fy1), 0, self._rows - 1))
        rr, cc = np.nonzero(self.cells.valid[q0 : q1 + 1, c0 : c1 + 1])
        rr, cc = rr + q0, cc + c0
        f00, f10, f01, f11 = (self.cells.corners[k, rr, cc] for k in range(4))
        s0, s1 = np.clip(fx0 - cc, 0, 1), np.clip(fx1 - cc, 0, 1)
        t0, t1 = np.clip(fy0 - rr, 0, 1), np.clip(fy1 - rr, 0, 1)
        dxb, dxt = (f10 - f00) / h, (f11 - f01) / h
        dyl, dyr = (f01 - f00) / h, (f11 - f10) / h
        gx_a, gx_b = dxb + (dxt - dxb) * t0, dxb + (dxt - dxb) * t1
        gy_a, gy_b = dyl + (dyr - dyl) * s0, dyl + (dyr - dyl) * s1
        lo = np.stack([np.minimum(gx_a, gx_b), np.minimum(gy_a, gy_b)], axis=-1)
        hi = np.stack([np.maximum(gx_a, gx_b), np.maximum(gy_a, gy_b)], axis=-1)
        return lo, hi

    @staticmethod
    def _support(w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """``max_g g·w`` over the union of rectangles ``[lo, hi]``, for w (M, 2)."""
        if len(lo) == 0:
            return np.zeros(w.shape[0])
        wx, wy = w[:, 0:1], w[:, 1:2]
        sx = np.maximum(wx * lo[None, :, 0], wx * hi[None, :, 0])
        sy = np.maximum(wy * lo[None, :, 1], wy * hi[None, :, 1])
        return (sx + sy).max(axis=1)

    # --- candidates -------------------------------------------------------------
    def evaluate(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        accel: np.ndarray,
        duration_s: np.ndarray | None = None,
        *,
        best_only: bool = False,
        trusted: np.ndarray | None = None,
    ) -> Evaluation:
        """Check and score candidates ``accel`` (M, 2) from state ``(position, velocity)``.

        ``duration_s`` (M,) defaults to the control period. With ``best_only`` the
        exact path check runs in order of increasing value and stops at the first
        candidate that passes: the least-value admissible candidate is the same as with
        the full check, but ``safe``/``admissible`` are True only for checked ones.
        ``trusted`` (M,) marks candidates whose path is part of an already checked path
        (the previous plan's braking, docs/theory/cdwa.md): their path check is skipped
        because re-boxing a sub-segment need not reproduce the earlier (sound) boxes.
        """
        cfg = self.config
        a = cfg.accel_max
        r0 = np.asarray(position, dtype=float).reshape(2)
        v0 = np.asarray(velocity, dtype=float).reshape(2)
        U = np.asarray(accel, dtype=float).reshape(-1, 2)
        m = U.shape[0]
        tau = np.full(m, self._dt) if duration_s is None else np.asarray(duration_s, float)
        tcol = tau[:, None]
        v1 = v0 + U * tcol
        r1 = r0 + v0 * tcol + 0.5 * U * tcol**2
        s1 = np.hypot(v1[:, 0], v1[:, 1])
        unorm = np.hypot(U[:, 0], U[:, 1])
        speed_ok = s1 <= cfg.speed_max * (1 + 1e-12)
        direction = v1 / np.where(s1 > 0, s1, 1.0)[:, None]
        # Brake uniformly at b = s1/(kΔt) ≤ a_max, to rest at the end of a period.
        periods = braking_periods(s1, a, self._dt)
        decel = np.where(periods > 0, s1 / np.maximum(periods, 1.0) / self._dt, 0.0)
        stop_len = 0.5 * s1 * periods * self._dt
        stop = r1 + direction * stop_len[:, None]

        # V̇ on the arc ≤ ṙ·u + (kp/2)·max_g g·ṙ: convex in t, so check both ends.
        reach = float(np.hypot(*v0) * tau.max() + 0.5 * unorm.max() * tau.max() ** 2)
        glo, ghi = self.gradient_boxes(r0, reach + 2 * self._box_eps)
        half_kp = 0.5 * cfg.kp
        vdot0 = U @ v0 + half_kp * self._support(v0[None, :], glo, ghi)[0]
        vdot1 = np.einsum("ij,ij->i", U, v1) + half_kp * self._support(v1, glo, ghi)
        vdot_ok = (vdot0 <= self._vdot_tol) & (vdot1 <= self._vdot_tol)
        if trusted is not None:
            vdot_ok = vdot_ok | trusted

        # The stop must be in a valid cell (the path check confirms it); inf elsewhere.
        value = half_kp * self.cells.value(stop)
        nodes = np.full((m, self.arc_pieces + self.brake_pieces + 1, 2), np.nan)
        path_ok = np.zeros(m, dtype=bool)
        if best_only:
            pending = np.flatnonzero(speed_ok & vdot_ok & np.isfinite(value))
            pending = pending[np.argsort(value[pending], kind="stable")]
            chunk = 32
            while pending.size:
                idx, pending = pending[:chunk], pending[chunk:]
                ok, nodes[idx] = self._path(r0, v0, U[idx], tau[idx], direction[idx],
                                            stop_len[idx], unorm[idx], decel[idx])
                if trusted is not None:
                    ok |= trusted[idx]
                path_ok[idx] = ok
                if ok.any():
                    break
                chunk *= 4
        else:
            path_ok, nodes = self._path(r0, v0, U, tau, direction, stop_len, unorm, decel)
            if trusted is not None:
                path_ok |= trusted
        safe = speed_ok & path_ok
        value = np.where(safe, value, np.inf)
        return Evaluation(
            accel=U,
            duration_s=tau,
            admissible=safe & vdot_ok,
            safe=safe,
            value=value,
            stop=stop,
            velocity_end=v1,
            nodes=nodes,
        )

    def _path(self, r0, v0, U, tau, direction, stop_len, unorm, decel):
        """Exact path check and braking ``V̇`` check: (ok (M,), path nodes (M, K, 2), m)."""
        ka, kb = self.arc_pieces, self.brake_pieces
        h = self.resolution_m
        origin = np.asarray(self.origin_xy)
        p0 = (r0 - origin) / h
        t = tau[:, None] * (np.arange(ka + 1) / ka)[None, :]
        arc = p0 + (v0 / h) * t[..., None] + (0.5 / h) * U[:, None, :] * t[..., None] ** 2
        frac = (np.arange(1, kb + 1) / kb)[None, :, None]
        brake = arc[:, -1:, :] + ((direction * stop_len[:, None]) / h)[:, None, :] * frac
        cells = np.concatenate([arc, brake], axis=1)
        lo = np.minimum(cells[:, :-1], cells[:, 1:])
        hi = np.maximum(cells[:, :-1], cells[:, 1:])
        # A parabola leaves its chord by exactly ‖u‖·(τ/K)²/8 at most; braking is straight.
        grow = np.full((U.shape[0], ka + kb, 1), BOX_EPS_CELLS)
        grow[:, :ka, 0] += (unorm * (tau / ka) ** 2 / (8 * h))[:, None]
        lo -= grow
        hi += grow
        ok = self._boxes_free_cells(lo, hi).all(axis=1)
        # Braking at b along d: V̇ = s·(−b + (kp/2)∇NF·d) ≤ 0 needs (kp/2)·max g·d ≤ b over
        # the cells of the segment. Braking chords are shorter than a cell, so their
        # boxes meet at most 2×2 cells: the four corner cells are all of them.
        blo = np.floor(lo[:, ka:]).astype(np.int64)
        bhi = np.floor(hi[:, ka:]).astype(np.int64)
        rows, cols = self._rows, self._cols
        worst = np.full(blo.shape[:2], -np.inf)
        d = direction[:, None, :]
        for cx in (blo[..., 0], bhi[..., 0]):
            for cy in (blo[..., 1], bhi[..., 1]):
                cc, rr = np.clip(cx, 0, cols - 1), np.clip(cy, 0, rows - 1)
                glo = self.cells.grad_lo[:, rr, cc]
                ghi = self.cells.grad_hi[:, rr, cc]
                sup = (np.maximum(d[..., 0] * glo[0], d[..., 0] * ghi[0])
                       + np.maximum(d[..., 1] * glo[1], d[..., 1] * ghi[1]))
                worst = np.fmax(worst, np.nan_to_num(sup, nan=np.inf))
        slack = _VDOT_EPS * self.config.accel_max
        brake_ok = 0.5 * self.config.kp * worst.max(axis=1) <= decel + slack
        return ok & brake_ok, cells * h + origin

    # --- values -----------------------------------------------------------------
    def clf(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """``V(x) = ½‖ṙ‖² + (kp/2)·NF(r)`` (vectorised over leading axes)."""
        v = np.asarray(velocity, dtype=float)
        return 0.5 * (v**2).sum(-1) + 0.5 * self.config.kp * self.cells.value(position)

    def clearance(self) -> np.ndarray:
        """Distance (m) from each cell centre to the nearest invalid cell's centre."""
        if self._clearance is None:
            self._clearance = ndimage.distance_transform_edt(
                np.pad(self.cells.valid, 1, constant_values=False)
            )[1:-1, 1:-1] * self.resolution_m
        return self._clearance


def nf_lipschitz(values: np.ndarray, valid: np.ndarray, resolution_m: float) -> float:
    """Largest slope ``|v_j − v_k| / ‖c_j − c_k‖`` of the NF over legal 8-neighbour moves.

    A move joins two valid cells (free in the FLO, finite NF); a diagonal one also needs
    both cells it passes between to be valid (no corner cutting). An octile NF satisfies
    Bellman's equation on a superset of these moves, so this is ≤ 1 for it.
    """
    v = np.where(valid, np.asarray(values, dtype=float), np.nan)
    h = float(resolution_m)
    best = 0.0
    ok = np.asarray(valid, dtype=bool)
    straight = ((np.abs(v[:, 1:] - v[:, :-1]), ok[:, 1:] & ok[:, :-1]),
                (np.abs(v[1:, :] - v[:-1, :]), ok[1:, :] & ok[:-1, :]))
    for diff, legal in straight:
        if legal.any():
            best = max(best, float(diff[legal].max()) / h)
    # Both diagonals of a 2×2 block need all four cells valid.
    block = ok[1:, 1:] & ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:]
    if block.any():
        d = np.maximum(np.abs(v[1:, 1:] - v[:-1, :-1]), np.abs(v[1:, :-1] - v[:-1, 1:]))
        best = max(best, float(d[block].max()) / (h * np.sqrt(2.0)))
    return best


def check_consistency(
    config: PlannerConfig, nf: NavField, flo: FreeMap | None = None, *,
    cells: CellInterpolant | None = None
) -> None:
    """Raise InfeasibleError unless ``a_max ≥ (kp/2)·G``.

    ``G`` is the NF's own slope on the cell graph (:func:`nf_lipschitz`, ≈ 1 for a
    path-length NF): the classical condition under which braking at ``a_max`` decreases
    ``V``. Safety, ``V``'s monotonicity and the always-admissible command do not rest on
    it (every candidate's ``V̇ ≤ 0`` is checked with the interpolant's exact gradient).
    """
    valid = cell_interpolant(nf, flo).valid if cells is None else cells.valid
    g = nf_lipschitz(np.asarray(nf.values, dtype=float), valid, float(nf.resolution_m))
    need = 0.5 * config.kp * g
    if not config.accel_max >= need * (1 - _SLOPE_ROUND):
        kp_max = 2.0 * config.accel_max / g
        raise InfeasibleError(
            f"planner: expected accel_max >= (kp/2)·G = {need:.6g} m/s² "
            f"(kp = {config.kp:g}, G = {g:.6g} is the NF's largest slope between "
            f"neighbouring free cells; the largest admissible kp is {kp_max:.6g}), "
            f"got accel_max = {config.accel_max:g} m/s²"
        )


def check_reachable(flo: FreeMap, nf: NavField, start: Any, goal: Any) -> None:
    """Raise InfeasibleError naming the reason if the leader cannot go from start to goal.

    Reasons: start or goal outside the map or touching a FLO cell (closed cells), a NF
    undefined at the start, or no 4-connected chain of free cells joining them (paths
    through a shared corner touch the blocked cells there).
    """
    cells = cell_interpolant(nf, flo)
    valid = cells.valid
    h = cells.resolution_m
    x0, y0 = cells.origin_xy
    eps = BOX_EPS_CELLS * h
    pts = {}
    for name, p in (("start", start), ("goal", goal)):
        xy = np.asarray(p, dtype=float).reshape(-1)
        if xy.shape != (2,) or not np.isfinite(xy).all():
            raise InfeasibleError(f"planner: expected {name} as finite (x, y), got {p!r}")
        c0, c1 = (int(np.floor((xy[0] + s - x0) / h)) for s in (-eps, eps))
        r0, r1 = (int(np.floor((xy[1] + s - y0) / h)) for s in (-eps, eps))
        rows, cols = valid.shape
        if min(r0, c0) < 0 or r1 >= rows or c1 >= cols:
            raise InfeasibleError(f"planner: {name} {tuple(xy)} lies outside the map")
        free = np.asarray(flo.free, dtype=bool)
        if not free[r0 : r1 + 1, c0 : c1 + 1].all():
            raise InfeasibleError(
                f"planner: {name} {tuple(xy)} lies in the FLO or on the boundary of a FLO "
                f"cell (cells are closed); expected a {name} inside free cells"
            )
        if not valid[r0 : r1 + 1, c0 : c1 + 1].all():
            raise InfeasibleError(
                f"planner: {name} {tuple(xy)} has no finite navigation function "
                f"(not connected to the goal)"
            )
        pts[name] = (r0, c0)
    labels, _ = ndimage.label(valid)  # default structure: 4-connectivity
    if labels[pts["start"]] != labels[pts["goal"]]:
        raise InfeasibleError(
            f"planner: goal {tuple(np.asarray(goal, float))} is not connected to start "
            f"{tuple(np.asarray(start, float))} in the FLO's free space"
        )
