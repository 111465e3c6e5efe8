"""Compiled kernel of the octile navigation function (optional: used when numba imports).

Dial's algorithm on the same fixed-point integer lengths as the numpy loop in
:mod:`formopt._octile`, so both give identical distances: a bucket is one straight step
wide, every entry of the lowest bucket is final, and an entry of bucket ``b`` relaxes
into buckets ``b + 1`` or ``b + 2`` only (a diagonal is < 2 straight steps), so three
rotating stacks hold the whole queue. Seeds (the front of an incremental update) may
span many buckets; they enter the queue, sorted, when their bucket comes up.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["dial", "SHIFT"]

# One straight step is 2**SHIFT units (formopt._octile._SCALE): bucket = value >> SHIFT.
SHIFT = 36


@njit(cache=True, nogil=True)
def dial(dist, allow, seeds, off, wts):  # pragma: no cover - compiled
    """Shortest paths in place: ``dist`` int64 flat, ``allow`` uint8 move bits, ``seeds``
    node indices sorted by ``dist``, ``off``/``wts`` the 8 moves' offsets and lengths.

    Values are non-negative, so ``>> SHIFT`` is the floor division by the step."""
    n = dist.size
    settled = np.zeros(n, dtype=np.bool_)
    cap = 1024
    ring = np.empty((3, cap), dtype=np.int64)
    cnt = np.zeros(3, dtype=np.int64)
    ns = seeds.size
    if ns == 0:
        return
    si = 0
    b = dist[seeds[0]] >> SHIFT
    while True:
        while si < ns and dist[seeds[si]] >> SHIFT <= b:
            s = b % 3
            if cnt[s] == cap:
                grown = np.empty((3, 2 * cap), dtype=np.int64)
                grown[:, :cap] = ring
                ring = grown
                cap *= 2
            ring[s, cnt[s]] = seeds[si]
            cnt[s] += 1
            si += 1
        slot = b % 3
        if cnt[slot] == 0:
            if cnt[(b + 1) % 3] == 0 and cnt[(b + 2) % 3] == 0:
                if si >= ns:
                    return
                nxt = dist[seeds[si]] >> SHIFT
                b = nxt if nxt > b else b + 1
                continue
            b += 1
            continue
        i = 0
        while i < cnt[slot]:
            u = ring[slot, i]
            i += 1
            if settled[u] or dist[u] >> SHIFT != b:
                continue
            settled[u] = True
            du = dist[u]
            bits = allow[u]
            for k in range(8):
                if (bits >> k) & 1:
                    v = u + off[k]
                    nd = du + wts[k]
                    if nd < dist[v]:
                        dist[v] = nd
                        s = (nd >> SHIFT) % 3
                        if cnt[s] == cap:
                            grown = np.empty((3, 2 * cap), dtype=np.int64)
                            grown[:, :cap] = ring
                            ring = grown
                            cap *= 2
                        ring[s, cnt[s]] = v
                        cnt[s] += 1
        cnt[slot] = 0
        b += 1
