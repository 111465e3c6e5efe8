"""The bit-packed dilation behind :func:`formopt.flo.leader_obstacles` (private).

The FLO is the union over robots of the occupancy dilated by each robot's cell kernel
(:class:`formopt.flo.CellSpans`, one column interval per row shift). It is computed 8
leader cells per byte: rows packed with a stride so that vertical moves are slices, a
sparse table along the columns so that a span is the OR of two blocks, and runs of
kernel rows OR-reduced through one strided view each. :func:`_blocked_bits` does the
whole grid, :func:`_blocked_window` a box of leader cells (incremental updates).

Kernels are duck-typed (``dr``, ``lo``, ``hi``, ``extent``, ``_lookups``) so that this
module does not import :mod:`formopt.flo`, which imports it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

CellSpans = Any  # formopt.flo.CellSpans; not imported (flo imports this module)


def _group_lookups(
    dr: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[tuple[int, int, int, int, int], ...]:
    """Sparse-table lookups of a kernel, grouped into runs one strided view can OR at once.

    Span ``[lo, hi]`` of width ``w`` is the OR of table ``T_j`` (``2^j <= w < 2^(j+1)``)
    at columns ``lo`` and ``hi - 2^j + 1``. Consecutive rows whose lookup uses the same
    ``j`` and whose column moves by a constant step form one group
    ``(j, dr_first, col_first, step, length)``; a disc's boundary splits into few such
    straight runs, so a kernel of ~2R rows costs far fewer than 4R array operations.
    """
    entries = []
    for d, a, b in zip(dr.tolist(), lo.tolist(), hi.tolist(), strict=True):
        j = (b - a + 1).bit_length() - 1
        entries.append((j, d, a))
        entries.append((j, d, b - 2**j + 1))
    groups: list[list[int]] = []
    for seq in (entries[0::2], entries[1::2]):
        cur: list[int] | None = None
        for j, d, c in seq:
            if cur is not None and cur[0] == j and d == cur[1] + cur[4]:
                step = c - (cur[2] + cur[3] * (cur[4] - 1))
                if cur[4] == 1 or step == cur[3]:
                    cur[3], cur[4] = step, cur[4] + 1
                    continue
            cur = [j, d, c, 0, 1]
            groups.append(cur)
    return tuple(tuple(g) for g in groups)  # type: ignore[misc]


def _extent(kernels: Sequence[CellSpans]) -> tuple[int, int, int, int]:
    """``(dr_min, dr_max, dc_min, dc_max)`` over all kernels."""
    e = [k.extent for k in kernels]
    return min(x[0] for x in e), max(x[1] for x in e), min(x[2] for x in e), max(x[3] for x in e)


def _pack_rows_strided(buf: np.ndarray, words: int) -> np.ndarray:
    """Pack ``8·words`` 0/1 rows into bytes: bit ``k`` of ``out[w, c]`` is row ``k·words + w``.

    With this stride a shift by ``dr`` rows is a shift by ``dr`` byte rows, plus one bit
    for the rows that wrap around, so vertical moves cost no per-byte bit shifting.
    Bytes rather than 64-bit words: the table of shifted rows has ``words + span`` rows
    for a kernel span of ``span`` rows, and more rows per word make ``words`` small
    against ``span``; the number of bits moved is the same.
    """
    # Bytes hold 0 or 1, so shifting 8 of them at once as a 64-bit lane never carries a
    # bit into the next byte (``words·cols`` is a multiple of 8 by construction).
    u = buf.reshape(8, -1)
    out = u[0].copy()
    o64 = out.view(np.uint64)
    tmp = np.empty_like(o64)
    for j in range(1, 8):
        np.left_shift(u[j].view(np.uint64), np.uint64(j), out=tmp)
        o64 |= tmp
    return out.reshape(words, buf.shape[1])


_BYTE_LANES = np.uint64(0x0101010101010101)
_BIT_SHIFTS = np.arange(8, dtype=np.uint64)[:, None]


def _unpack_rows_strided(packed: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Inverse of :func:`_pack_rows_strided`: a bool array of ``8·words`` rows.

    ``out``: an optional C-contiguous uint8 buffer of ``8·words × cols`` to fill.
    """
    s, n = packed.shape
    p64 = packed.reshape(-1).view(np.uint64)
    out = np.empty((8, s * n), dtype=np.uint8) if out is None else out.reshape(8, s * n)
    for j in range(8):
        o64 = out[j].view(np.uint64)
        np.right_shift(p64, np.uint64(j), out=o64)
        o64 &= _BYTE_LANES
    return out.reshape(8 * s, n).view(bool)


def _shift_bytes(x: np.ndarray, q: int, out: np.ndarray) -> None:
    """``out = x >> q`` (``q > 0``) or ``x << -q`` per byte, 8 bytes per 64-bit operation."""
    x64, o64 = x.reshape(-1).view(np.uint64), out.reshape(-1).view(np.uint64)
    if q > 0:
        np.right_shift(x64, np.uint64(q), out=o64)
        o64 &= np.uint64((0xFF >> q) * 0x0101010101010101)
    else:
        np.left_shift(x64, np.uint64(-q), out=o64)
        o64 &= np.uint64(((0xFF << -q) & 0xFF) * 0x0101010101010101)


@functools.lru_cache(maxsize=64)
def _sorted_lookups(kernels: tuple[CellSpans, ...]) -> tuple[tuple[int, int, int, int, int], ...]:
    """All kernels' lookup runs, level by level, so the one table being read stays in cache."""
    return tuple(sorted(g for k in kernels for g in k._lookups))


@functools.lru_cache(maxsize=64)
def _planes_by_level(
    kernels: tuple[CellSpans, ...],
) -> tuple[tuple[int, np.ndarray, np.ndarray], ...]:
    """Every lookup of every kernel as ``(level, dr, col)`` arrays, one entry per level."""
    j, d, c = [], [], []
    for k in kernels:
        w = k.hi - k.lo + 1
        lev = np.array([int(v).bit_length() - 1 for v in w], dtype=np.int64)
        j += [lev, lev]
        d += [k.dr, k.dr]
        c += [k.lo, k.hi - (1 << lev) + 1]
    planes = np.unique(np.stack([np.concatenate(j), np.concatenate(d), np.concatenate(c)]), axis=1)
    out = []
    for level in np.unique(planes[0]).tolist():
        sel = planes[0] == level
        out.append((level, planes[1][sel], planes[2][sel]))
    return tuple(out)


# Below this many bytes per plane, gathering all planes of a level in one indexing call
# beats one call per run: small windows (incremental updates) are call-bound.
_GATHER_PLANE_BYTES = 16384


def _blocked_bits(
    occupied: np.ndarray, unknown: np.ndarray | None, kernels: Sequence[CellSpans]
) -> np.ndarray:
    """Blocked flags of the whole grid, 8 leader cells per byte.

    Rows are packed with a stride (:func:`_pack_rows_strided`), so a kernel row ``dr``
    is a slice of a table of pre-shifted byte rows; a span ``[lo, hi]`` is the OR of two
    blocks of a sparse table ``T_j[c] = OR(src[c : c + 2^j])`` along the columns; runs
    of kernel rows are OR-reduced through one strided view each.
    """
    return _blocked_bits_many(occupied, unknown, (tuple(kernels),))[0]


def _blocked_bits_many(
    occupied: np.ndarray, unknown: np.ndarray | None,
    kernel_sets: Sequence[Sequence[CellSpans]],
) -> np.ndarray:
    """:func:`_blocked_bits` for several kernel sets on one source: packed once.

    The packing and the sparse table depend only on the source and the sets' union
    extent, so many small kernel sets (the heading bins of a lifted FLO) share them.
    Returns a ``(sets, rows, cols)`` bool array.
    """
    src = occupied if unknown is None else np.logical_or(occupied, unknown)
    return _blocked_bits_sources([src], [(tuple(ks),) for ks in kernel_sets])


def _tables(source: np.ndarray, words: int, kernels: Sequence[CellSpans]):
    """Packed, row-shifted sparse tables of one source for ``kernels``: (tables, base_row)."""
    rows, cols = source.shape
    dr_min, dr_max, _, _ = _extent(kernels)
    buf = np.empty((8 * words, cols), dtype=np.uint8)
    buf[rows:] = 0
    buf[:rows] = source
    x = _pack_rows_strided(buf, words)
    # Byte row w + dr of the source, for w in [0, words) and every kernel dr: row
    # k·words + w + dr is bit k + q of byte row (w + dr) mod words, q = (w + dr) // words.
    # Whole groups of ``words`` byte rows share q, so each group is x shifted by q bits;
    # groups 8 or more bits away lie outside the map and stay 0.
    g0, g1 = dr_min // words, (words - 1 + dr_max) // words
    y3 = np.zeros((g1 - g0 + 1, words, cols), dtype=np.uint8)
    for i, qv in enumerate(range(g0, g1 + 1)):
        if qv == 0:
            y3[i] = x
        elif -8 < qv < 8:
            _shift_bytes(x, qv, y3[i])
    y = y3.reshape(-1, cols)
    widths = [int((k.hi - k.lo).max()) + 1 for k in kernels]
    tables = [y]
    while 2 ** len(tables) <= max(widths):
        step, prev = 2 ** (len(tables) - 1), tables[-1]
        t = np.empty_like(prev)
        np.bitwise_or(prev[:, :-step], prev[:, step:], out=t[:, :-step])
        t[:, -step:] = prev[:, -step:]
        tables.append(t)
    return tables, g0 * words


def _blocked_bits_sources(
    sources: Sequence[np.ndarray], kernel_sets: Sequence[Sequence[Sequence[CellSpans]]],
) -> np.ndarray:
    """Several sources, several kernel sets: set ``q`` blocks a leader cell if source
    ``j`` dilated by ``kernel_sets[q][j]`` does (OR over ``j``). Each source is packed
    once; each set has one accumulator. Returns a ``(sets, rows, cols)`` bool array.
    """
    rows, cols = sources[0].shape
    words = -(-rows // 8)
    while (words * cols) % 8:  # whole 64-bit lanes for packing and shifting
        words += 1
    built = []
    for j, src in enumerate(sources):
        ks = [k for per in kernel_sets for k in per[j]]
        built.append(_tables(src, words, ks) if ks else None)
    row = np.arange(8 * words).reshape(8, words)  # row[k, w] = leader row of bit k, byte w
    res = np.empty((len(kernel_sets), 8 * words, cols), dtype=np.uint8)
    for q, per in enumerate(kernel_sets):
        parts = [(built[j], tuple(ks)) for j, ks in enumerate(per) if ks]
        _accumulate(parts, words, rows, cols, row, res[q])
    return res[:, :rows].view(bool)


def _accumulate(parts, words: int, rows: int, cols: int, row: np.ndarray,
                out: np.ndarray) -> None:
    """OR every lookup of each ``((tables, base_row), kernels)`` part; unpack into ``out``."""
    dr_min, dr_max, lo_min, hi_max = _extent([k for _, ks in parts for k in ks])
    va0, va1 = max(0, -dr_min), min(rows, rows - dr_max)
    vb0, vb1 = max(0, -lo_min), min(cols, cols - hi_max)
    if va1 <= va0 or vb1 <= vb0:
        out[...] = 1
        return
    # Leader cells whose kernel leaves the map see outside space: all their bits set.
    acc = np.zeros((words, cols), dtype=np.uint8)
    acc[:, :vb0] = 255
    acc[:, vb1:] = 255
    bad = (row < va0) | (row >= va1)
    acc |= (bad * (1 << np.arange(8))[:, None]).sum(axis=0).astype(np.uint8)[:, None]
    win = acc[:, vb0:vb1]
    n = vb1 - vb0
    tmp = np.empty((words, n), dtype=np.uint8)  # reused: big fresh arrays page-fault
    for (tables, base_row), kernels in parts:
        if words * n <= _GATHER_PLANE_BYTES:
            for level, dd, cc in _planes_by_level(tuple(kernels)):
                t = tables[level]
                s0, s1 = t.strides
                # view[r, c] is the plane t[r : r + words, c : c + n] (a sliding window).
                view = np.ndarray(
                    (t.shape[0] - words + 1, t.shape[1] - n + 1, words, n),
                    dtype=t.dtype,
                    buffer=t,
                    strides=(s0, s1, s0, s1),
                )
                win |= np.bitwise_or.reduce(view[dd - base_row, cc + vb0], axis=0)
            continue
        for j, d, c, step, length in _sorted_lookups(tuple(kernels)):
            t = tables[j]
            r0, c0 = d - base_row, vb0 + c
            if length == 1:
                win |= t[r0 : r0 + words, c0 : c0 + n]
                continue
            # Row i of the run reads t[r0 + i + w, c0 + i·step + b]: one strided view.
            s0, s1 = t.strides
            run = np.ndarray(
                (length, words, n),
                dtype=t.dtype,
                buffer=t,
                offset=r0 * s0 + c0 * s1,
                strides=(s0 + step * s1, s0, s1),
            )
            np.bitwise_or.reduce(run, axis=0, out=tmp)
            win |= tmp
    _unpack_rows_strided(acc, out)


@functools.lru_cache(maxsize=64)
def _window_plan(
    kernels: tuple[CellSpans, ...],
) -> tuple[tuple[int, int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Extent and every lookup ``(level, row, col)``, rows and columns from the extent's corner."""
    dr_min, dr_max, lo_min, hi_max = _extent(kernels)
    per = _planes_by_level(kernels)
    lev = np.concatenate([np.full(dd.size, j) for j, dd, _ in per])
    dd = np.concatenate([dd for _, dd, _ in per]) - dr_min
    cc = np.concatenate([cc for _, _, cc in per]) - lo_min
    return (dr_min, dr_max, lo_min, hi_max), (lev, dd, cc)


def _blocked_window(
    occupied: np.ndarray,
    unknown: np.ndarray | None,
    kernels: tuple[CellSpans, ...],
    a0: int,
    a1: int,
    b0: int,
    b1: int,
) -> np.ndarray:
    """:func:`_blocked_bits` restricted to leader cells ``a0:a1, b0:b1``, all of whose
    kernels stay on the map (the caller clips the box; cells outside are always blocked).

    Packs only the leader rows, not the source rows they read: leader row
    ``a0 + k·W + w`` is bit ``k`` of byte row ``w``, and byte row ``j`` of the table holds
    source rows ``a0 + dr_min + k·W + j``, so kernel row ``dr`` is table rows
    ``dr - dr_min + w``. A few calls per table level, independent of the kernels' rows:
    small windows are bound by NumPy call overhead, not by work.
    """
    (dr_min, dr_max, lo_min, hi_max), (lev_all, dd_all, cc_all) = _window_plan(kernels)
    na, nb = a1 - a0, b1 - b0
    w = -(-na // 8)
    nz = w + dr_max - dr_min
    ncol = nb + hi_max - lo_min
    s0, cs = a0 + dr_min, b0 + lo_min
    nsrc = min(7 * w + nz, occupied.shape[0] - s0)  # rows past the map stay 0
    # Whole 64-bit lanes per row, so 8 bytes shift at once (each byte holds 0 or 1).
    src = np.zeros((7 * w + nz, -(-ncol // 8) * 8), dtype=np.uint8)
    sv = src[:nsrc, :ncol].view(bool)
    box = np.s_[s0 : s0 + nsrc, cs : cs + ncol]
    if unknown is None:
        sv[...] = occupied[box]
    else:
        np.logical_or(occupied[box], unknown[box], out=sv)
    # planes[k] = source rows k·w .. k·w + nz - 1 (overlapping views of one buffer), so
    # the packing is one shift and one OR-reduction however many rows there are.
    s64 = src.reshape(-1).view(np.uint64)
    planes = np.ndarray(
        (8, nz * src.shape[1] // 8),
        dtype=np.uint64,
        buffer=s64,
        strides=(w * src.shape[1], 8),
    )
    # Sparse table level by level on the flat rows: a lookup of level j at column c reads
    # only columns c .. c + 2^j - 1 of its own row, so the row tails a flat shift spoils
    # (and leaves unset) are never read.
    n_lev = int(lev_all.max()) + 1
    size = planes.shape[1] * 8
    tab = np.empty((n_lev, size), dtype=np.uint8)
    np.bitwise_or.reduce(planes << _BIT_SHIFTS, axis=0, out=tab[0].view(np.uint64))
    for j in range(1, n_lev):
        s = 1 << (j - 1)
        np.bitwise_or(tab[j - 1, :-s], tab[j - 1, s:], out=tab[j, :-s])
    c8 = src.shape[1]
    # view[j, r, c] is the plane T_j[r : r + w, c : c + nb] (a sliding window): all
    # lookups of all levels in one gather and one OR-reduction.
    view = np.ndarray(
        (n_lev, nz - w + 1, c8 - nb + 1, w, nb),
        dtype=np.uint8,
        buffer=tab,
        strides=(size, c8, 1, c8, 1),
    )
    acc = np.bitwise_or.reduce(view[lev_all, dd_all, cc_all], axis=0)
    out = np.unpackbits(acc[None], axis=0, count=8, bitorder="little").reshape(8 * w, nb)
    return out[:na].view(bool)
