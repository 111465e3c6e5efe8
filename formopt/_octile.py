"""The octile grid distance: fixed-point lengths, bucket Dijkstra, incremental repair.

Internals of :mod:`formopt.navfn` (``docs/theory/navfn.md``). Lengths are integers, one
straight step ``_SCALE = 2**36`` units, so sums are exact and associative: the result
does not depend on the order of the work, and a repaired field equals a recompute bit
for bit. Grids are padded with a blocked ring and flattened; ``allow`` holds one byte
of move bits per cell.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

__all__: list[str] = []  # private module: formopt.navfn is the public face

# Fixed-point lengths: one straight step is 2**36 units. Integer sums are exact and
# associative; the √2 constant errs by < 2**-37 cells per diagonal step.
_SCALE = 1 << 36
_DIAG = round(math.sqrt(2.0) * _SCALE)
_INF = np.iinfo(np.int64).max
# _MOVE_OK[bits] = which of the 8 moves a cell's allow bits permit
_MOVE_OK = ((np.arange(256)[:, None] >> np.arange(8)) & 1).astype(bool)


def _offsets(width: int) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Flat offsets, integer weights and (drow, dcol) of the 8 moves in a padded grid."""
    moves = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    off = np.array([dr * width + dc for dr, dc in moves], dtype=np.int64)
    wts = np.array([_SCALE if dr == 0 or dc == 0 else _DIAG for dr, dc in moves], np.int64)
    return off, wts, moves


def _allow_bits(padded_free: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """Bit k set where move k from a cell in padded rows r0:r1, cols c0:c1 is allowed.

    A move needs both end cells free; a diagonal also needs both cells it passes
    between (no corner cutting). The padding ring is never free.
    """
    f = padded_free
    here = f[r0:r1, c0:c1]
    bits = np.zeros(here.shape, dtype=np.uint8)
    _, _, moves = _offsets(f.shape[1])
    for k, (dr, dc) in enumerate(moves):
        ok = here & f[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            ok = ok & f[r0 + dr : r1 + dr, c0:c1] & f[r0:r1, c0 + dc : c1 + dc]
        bits |= ok.astype(np.uint8) << np.uint8(k)
    return bits


# None: use the compiled kernel when numba imports; False: always the numpy loop.
_USE_NUMBA: bool | None = None


@cache
def _compiled():
    """The numba kernel, or None when numba is not installed."""
    try:
        from formopt._octile_numba import SHIFT, dial
    except Exception:  # noqa: BLE001 -- absent or broken numba: the numpy loop is exact too
        return None
    if 1 << SHIFT != _SCALE:  # pragma: no cover - a guard on the shared constant
        raise RuntimeError("navfn: kernel step differs from _SCALE")
    return dial


def _bucket_dijkstra(dist: np.ndarray, allow: np.ndarray, front: np.ndarray, width: int) -> None:
    """Shortest paths in place from the tentative values ``dist[front]``.

    Every entry below ``min + one straight step`` is final (no edge is shorter), so a
    whole bucket is settled and relaxed at once: by the compiled kernel of
    :mod:`formopt._octile_numba` when numba is installed, else here with numpy over the
    bucket's 8 moves. Both compute the same integers.
    """
    off, wts, _ = _offsets(width)
    front = np.unique(front)
    kernel = _compiled() if _USE_NUMBA is not False else None
    if kernel is not None:
        seeds = front[np.argsort(dist[front], kind="stable")]
        kernel(dist, allow, seeds.astype(np.int64), off, wts)
        return
    fval = dist[front]
    stamp = np.empty(dist.shape, dtype=np.int64)
    count = np.arange(1024)
    while front.size:
        sel = fval < fval.min() + _SCALE
        nodes, vals = front[sel], fval[sel]
        rest = ~sel
        front, fval = front[rest], fval[rest]
        ok = _MOVE_OK[allow[nodes]]
        nb = (nodes[:, None] + off)[ok]
        cand = (vals[:, None] + wts)[ok]
        better = cand < dist[nb]
        nb, cand = nb[better], cand[better]
        if nb.size == 0:
            continue
        np.minimum.at(dist, nb, cand)
        won = dist[nb] == cand
        nb, cand = nb[won], cand[won]
        # one entry per node (ties reach a node twice with the same value)
        if nb.size > count.size:
            count = np.arange(2 * nb.size)
        n = count[: nb.size]
        stamp[nb] = n
        first = stamp[nb] == n
        nb, cand = nb[first], cand[first]
        if front.size:  # entries superseded by a smaller value are dropped
            live = dist[front] == fval
            front = np.concatenate((front[live], nb))
            fval = np.concatenate((fval[live], cand))
        else:
            front, fval = nb, cand


def _padded(free: np.ndarray) -> np.ndarray:
    out = np.zeros((free.shape[0] + 2, free.shape[1] + 2), dtype=bool)
    out[1:-1, 1:-1] = free
    return out


def _octile_state(free: np.ndarray, goal_rc: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Integer distances and move bits on the padded grid, from a full computation."""
    pf = _padded(free)
    rows, cols = pf.shape
    allow = np.zeros(pf.shape, dtype=np.uint8)
    allow[1:-1, 1:-1] = _allow_bits(pf, 1, rows - 1, 1, cols - 1)
    allow = allow.ravel()
    dist = np.full(rows * cols, _INF, dtype=np.int64)
    g = (goal_rc[0] + 1) * cols + goal_rc[1] + 1
    dist[g] = 0
    _bucket_dijkstra(dist, allow, np.array([g]), cols)
    return dist, allow


def _to_metres(dist: np.ndarray, shape: tuple[int, int], h: float) -> np.ndarray:
    d = dist.reshape(shape[0] + 2, shape[1] + 2)[1:-1, 1:-1]
    out = d * (h / _SCALE)
    np.putmask(out, d == _INF, np.inf)
    return out


def _changed_cells(old: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero(old != new)`` for bool grids, comparing 8 cells per machine word."""
    a, b = np.ascontiguousarray(old).ravel(), np.ascontiguousarray(new).ravel()
    n = a.size - a.size % 8
    words = np.flatnonzero(a[:n].view(np.uint64) != b[:n].view(np.uint64))
    idx = (words[:, None] * 8 + np.arange(8)).ravel()
    idx = np.concatenate((idx, np.arange(n, a.size)))
    idx = idx[a[idx] != b[idx]]
    return np.unravel_index(idx, old.shape)


def _octile_update(
    state: tuple[np.ndarray, np.ndarray],
    free_old: np.ndarray,
    free_new: np.ndarray,
    cr: np.ndarray,
    cc: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Repair the integer distances after the listed cells changed (see ``update``)."""
    dist_old, allow_old = state
    rows, cols = free_new.shape[0] + 2, free_new.shape[1] + 2
    pf = _padded(free_new)
    allow = allow_old.copy()
    a2 = allow.reshape(rows, cols)
    r0, r1 = max(int(cr.min()), 0) + 0, min(int(cr.max()) + 3, rows - 1)
    c0, c1 = max(int(cc.min()), 0) + 0, min(int(cc.max()) + 3, cols - 1)
    r0, c0 = max(r0, 1), max(c0, 1)
    a2[r0:r1, c0:c1] = _allow_bits(pf, r0, r1, c0, c1)
    dist = dist_old.copy()
    off, wts, _ = _offsets(cols)
    changed = (cr + 1) * cols + cc + 1
    # Edges removed: a cell whose every shortest-path parent is gone loses its value.
    # Parents lie a bucket (one straight step) below their children, so deciding the
    # candidates bucket by bucket, in increasing order, sees every parent decided.
    # Index lists, not full-grid masks, keep the cost local to the change.
    lost = np.zeros(dist.size, dtype=bool)
    seen = np.zeros(dist.size, dtype=bool)
    first_lost = changed[~free_new[cr, cc]]
    first_lost = first_lost[dist[first_lost] != _INF]
    lost[first_lost] = True
    seen[first_lost] = True
    lost_list = [first_lost]

    def children(cells: np.ndarray) -> np.ndarray:
        kids = np.unique((cells[:, None] + off).ravel())
        kids = kids[(dist[kids] != _INF) & ~seen[kids]]
        seen[kids] = True
        return kids

    win = np.add.outer(np.arange(r0, r1) * cols, np.arange(c0, c1)).ravel()
    ends = win[(allow_old[win] & ~allow[win]) != 0]
    ends = ends[(dist[ends] != _INF) & ~seen[ends]]
    seen[ends] = True
    cand = np.concatenate((children(first_lost), ends))
    while cand.size:
        dc = dist[cand]
        sel = dc < dc.min() + _SCALE
        nodes, cand = cand[sel], cand[~sel]
        ok = _MOVE_OK[allow[nodes]]
        nb = nodes[:, None] + off
        dn = dist[nb]
        support = ok & ~lost[nb] & (dn != _INF)
        support &= np.where(support, dn, 0) + wts == dist[nodes][:, None]
        dead = nodes[~support.any(axis=1) & (dist[nodes] != 0)]  # 0: the goal, a root
        if dead.size:
            lost[dead] = True
            lost_list.append(dead)
            cand = np.concatenate((cand, children(dead)))
    gone = np.concatenate(lost_list)
    dist[gone] = _INF
    # Re-grow from the cells bordering what was lost or changed.
    touch = np.concatenate((gone, changed))
    border = np.unique((touch[:, None] + np.append(off, 0)).ravel())
    border = border[(dist[border] != _INF) & (allow[border] != 0)]
    _bucket_dijkstra(dist, allow, border, cols)
    return dist, allow
