"""Navigation function over the lifted graph ``(x, y, θ[, s])`` of a :class:`LiftedFLO`.

Nodes are the free (scale level, heading bin, row, col) of the lifted FLO. Edges:

* 8 spatial moves within a bin (straight ``h``, diagonal ``h√2``, no corner cutting:
  both orthogonal neighbours free in the same bin), as :mod:`formopt.navfn`'s octile;
* a heading move to the next or previous bin at the same cell (cyclic), cost
  ``c_θ · Δθ`` (``c_θ`` in metres per radian);
* a scale move to the next or previous level at the same cell, cost ``c_s · Δs``.

Each edge joins two free nodes whose union of poses is safe (a leader that stays in
one cell while the heading crosses a bin edge is in both bins' free sets; a spatial
move stays in the two cells and the bin). The value is the exact shortest-path length
to the goal set (Dijkstra, numba), so every finite non-goal node has a neighbour of
strictly smaller value: no local minima on the graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.rotation.lifted import LiftedFLO

__all__ = ["LiftedNF", "lifted_navigation_function", "neighbours"]


@numba.njit(cache=True)
def _push(hd, hi, n, d, i):
    if n == hd.size:
        nd = np.empty(2 * n)
        ni = np.empty(2 * n, dtype=np.int64)
        nd[:n] = hd
        ni[:n] = hi
        hd, hi = nd, ni
    k = n
    hd[k] = d
    hi[k] = i
    while k > 0:
        p = (k - 1) // 2
        if hd[p] <= hd[k]:
            break
        hd[p], hd[k] = hd[k], hd[p]
        hi[p], hi[k] = hi[k], hi[p]
        k = p
    return hd, hi, n + 1


@numba.njit(cache=True)
def _pop(hd, hi, n):
    d, i = hd[0], hi[0]
    n -= 1
    hd[0], hi[0] = hd[n], hi[n]
    k = 0
    while True:
        a, b, m = 2 * k + 1, 2 * k + 2, k
        if a < n and hd[a] < hd[m]:
            m = a
        if b < n and hd[b] < hd[m]:
            m = b
        if m == k:
            break
        hd[m], hd[k] = hd[k], hd[m]
        hi[m], hi[k] = hi[k], hi[m]
        k = m
    return d, i, n


@numba.njit(cache=True)
def _dijkstra(free, seeds, h, w_theta, w_scale):  # pragma: no cover - compiled
    L, K, R, C = free.shape
    dist = np.full(free.shape, np.inf)
    flat = dist.reshape(-1)
    ff = free.reshape(-1)
    hd = np.empty(1024)
    hi = np.empty(1024, dtype=np.int64)
    n = 0
    for s in seeds:
        if ff[s] and flat[s] > 0.0:
            flat[s] = 0.0
            hd, hi, n = _push(hd, hi, n, 0.0, s)
    diag = h * math.sqrt(2.0)
    while n > 0:
        d, i, n = _pop(hd, hi, n)
        if d > flat[i]:
            continue
        c = i % C
        r = (i // C) % R
        k = (i // (C * R)) % K
        lv = i // (C * R * K)
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                r2, c2 = r + dr, c + dc
                if r2 < 0 or r2 >= R or c2 < 0 or c2 >= C:
                    continue
                j = i + dr * C + dc
                if not ff[j]:
                    continue
                if dr != 0 and dc != 0:
                    if not ff[i + dr * C] or not ff[i + dc]:
                        continue
                    nd = d + diag
                else:
                    nd = d + h
                if nd < flat[j]:
                    flat[j] = nd
                    hd, hi, n = _push(hd, hi, n, nd, j)
        if K > 1:
            for dk in (-1, 1):
                k2 = (k + dk) % K
                j = i + (k2 - k) * C * R
                if ff[j] and d + w_theta < flat[j]:
                    flat[j] = d + w_theta
                    hd, hi, n = _push(hd, hi, n, d + w_theta, j)
        for dl in (-1, 1):
            l2 = lv + dl
            if 0 <= l2 < L:
                j = i + dl * C * R * K
                if ff[j] and d + w_scale < flat[j]:
                    flat[j] = d + w_scale
                    hd, hi, n = _push(hd, hi, n, d + w_scale, j)
    return dist


def neighbours(free: np.ndarray, node: tuple[int, int, int, int]) -> list[tuple[tuple, str]]:
    """The graph neighbours of ``node`` (module doc), with the move kind.

    Parameters
    ----------
    free : bool array, (L, K, rows, cols)
    node : (l, k, r, c)
    """
    L, K, R, C = free.shape
    lv, k, r, c = node
    out = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if (dr or dc) and 0 <= r + dr < R and 0 <= c + dc < C and free[lv, k, r + dr, c + dc]:
                if dr and dc and not (free[lv, k, r + dr, c] and free[lv, k, r, c + dc]):
                    continue
                out.append(((lv, k, r + dr, c + dc), "move"))
    if K > 1:
        for dk in (-1, 1):
            if free[lv, (k + dk) % K, r, c]:
                out.append(((lv, (k + dk) % K, r, c), "turn"))
    for dl in (-1, 1):
        if 0 <= lv + dl < L and free[lv + dl, k, r, c]:
            out.append(((lv + dl, k, r, c), "scale"))
    return out


@dataclass(frozen=True, eq=False)
class LiftedNF:
    """Shortest-path length (m) to the goal over the lifted graph; ``inf``: unreachable.

    Attributes
    ----------
    lifted : LiftedFLO
    value : float array, (L, K, rows, cols)
    rotation_cost, scale_cost : float
        ``c_θ`` (m/rad) and ``c_s`` (m per unit scale).
    """

    lifted: LiftedFLO
    value: np.ndarray
    rotation_cost: float
    scale_cost: float

    def node(self, xy, theta: float, scale: float = 1.0) -> tuple[int, int, int, int] | None:
        """The graph node of a pose (``None`` off the map or outside the scale range)."""
        bins = self.lifted.bins_of(theta, scale)
        g = self.lifted.grid
        r, c = (int(v) for v in g.cell_of(np.asarray(xy, dtype=float)))
        if not bins or not (0 <= r < g.rows and 0 <= c < g.cols):
            return None
        lv, k = bins[0]
        return (lv, k, r, c)

    def at(self, xy, theta: float, scale: float = 1.0) -> float:
        """Value at a pose: the largest over the nodes it may belong to (``inf`` if none)."""
        bins = self.lifted.bins_of(theta, scale)
        g = self.lifted.grid
        r, c = (int(v) for v in g.cell_of(np.asarray(xy, dtype=float)))
        if not bins or not (0 <= r < g.rows and 0 <= c < g.cols):
            return math.inf
        return max(float(self.value[lv, k, r, c]) for lv, k in bins)


def lifted_navigation_function(lifted: LiftedFLO, goal_xy, *, goal_heading: float | None = None,
                               goal_scale: float | None = None, rotation_cost: float = 1.0,
                               scale_cost: float = 1.0,
                               start: tuple | None = None) -> LiftedNF:
    """Navigation function over ``lifted`` to the goal cell (heading/scale free if ``None``).

    Parameters
    ----------
    lifted : LiftedFLO
    goal_xy : (float, float)
    goal_heading, goal_scale : float, optional
        Required heading (rad) / scale at the goal; ``None``: any bin / level.
    rotation_cost, scale_cost : float
        ``c_θ`` (m/rad) and ``c_s`` (m per unit scale), > 0.
    start : (xy, heading, scale), optional
        Checked reachable.

    Raises
    ------
    InfeasibleError
        The goal has no free node, or ``start`` is not connected to it.
    """
    if not (rotation_cost > 0 and scale_cost > 0):
        raise InfeasibleError(f"lifted navfn: rotation_cost and scale_cost must be > 0, got "
                              f"{rotation_cost}, {scale_cost}")
    g = lifted.grid
    r, c = (int(v) for v in g.cell_of(np.asarray(goal_xy, dtype=float)))
    L, K = lifted.scale_levels, lifted.heading_bins
    if not (0 <= r < g.rows and 0 <= c < g.cols):
        raise InfeasibleError(f"lifted navfn: goal {tuple(goal_xy)} is off the map")
    ks = range(K) if goal_heading is None else [k for _, k in lifted.bins_of(goal_heading, 1.0)]
    if goal_scale is None:
        ls = range(L)
    else:
        ls = sorted({lv for lv, _ in lifted.bins_of(0.0, goal_scale)})
    free = np.ascontiguousarray(~lifted.blocked)
    seeds = np.array([((lv * K + k) * g.rows + r) * g.cols + c for lv in ls for k in ks
                      if free[lv, k, r, c]], dtype=np.int64)
    if seeds.size == 0:
        raise InfeasibleError(f"lifted navfn: the goal {tuple(goal_xy)} is blocked at every "
                              "allowed heading and scale (goal not connected)")
    dtheta = 2 * math.pi / K
    dscale = (lifted.scale_edges[-1] - lifted.scale_edges[0]) / L if L > 1 else 0.0
    value = _dijkstra(free, seeds, g.resolution_m, rotation_cost * dtheta, scale_cost * dscale)
    nf = LiftedNF(lifted, value, float(rotation_cost), float(scale_cost))
    if start is not None:
        xy, th, s = start
        if not math.isfinite(nf.at(xy, th, s)):
            raise InfeasibleError(
                f"lifted navfn: goal not connected to the start {tuple(xy)} at heading "
                f"{math.degrees(th):.1f} deg, scale {s} even when turning/scaling")
    return nf
