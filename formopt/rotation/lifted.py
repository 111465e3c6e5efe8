"""The lifted FLO over ``(x, y, θ[, s])``: one blocked map per heading (and scale) bin.

Bin ``(l, k)`` covers headings ``θ ∈ [θ_k - Δ/2, θ_k + Δ/2]`` (``θ_k = kΔ``,
``Δ = 2π / n_θ``) and scales ``s ∈ [s_l, s_{l+1}]``. A leader cell is blocked in a
bin iff it may be unsafe at SOME pose of the bin, so a leader free in the bin is safe
at every heading and scale the bin holds. Robot ``i``'s centre ranges over the arc
(annulus sector) ``C_i = {s R(θ) D_i⁰}``; its region is the disc of radius ``ρ_i``
(UR radius + body) around it.

Two stages, both sound (``docs/theory/rotation.md``, "Lifted FLO"):

1. ``O_ρ`` = the FLO of a single disc of radius ``ρ`` at offset 0 (exact,
   :func:`formopt._dilate._blocked_bits`): cell ``Q`` is in ``O_ρ`` iff a disc of radius
   ``ρ`` centred somewhere in the closed cell ``Q`` touches an obstacle or leaves the
   map. Computed once per distinct radius, for all bins.
2. For leader cell ``L``, point ``p ∈ L`` and centre ``c ∈ C_i``, the point ``p + c``
   lies in a cell ``Q = L + (dr, dc)`` whose difference box ``[dc·h ± h] × [dr·h ± h]``
   contains ``c``. The set ``K_i`` of those shifts over ``c ∈ C_i`` (sampled densely,
   with the sampling gap added, then one column interval per row — a superset) is a
   thin arc kernel; the bin's map is ``OR_i (O_ρi dilated by K_i)``, every bin and base
   in one call of :func:`formopt._dilate._blocked_bits_sources`.

The over-approximation is at most one cell diagonal (``h√2``) plus the sampling gap
(``h/8``) and the row hull's sagitta beyond the exact swept region.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formopt._dilate import _blocked_bits, _blocked_bits_sources
from formopt.exceptions import FormoptError, MapError
from formopt.flo import CellSpans, Disc, boundary_tolerance
from formopt.grid import OccupancyGrid

__all__ = ["LiftedFLO", "lifted_obstacles", "sweep_kernels", "heading_bin_edges"]

_GAP = 0.25  # sampling gap of the centre set, in cells


def heading_bin_edges(bins: int) -> np.ndarray:
    """``(bins, 2)`` heading intervals (rad): bin ``k`` is centred at ``2πk / bins``."""
    d = 2 * math.pi / bins
    c = np.arange(bins) * d
    return np.stack([c - d / 2, c + d / 2], axis=1)


@functools.lru_cache(maxsize=64)
def _cached_kernels(offset: tuple[float, float], extra: float, bins: int,
                    scales: tuple[float, float], h: float) -> tuple[CellSpans, ...]:
    """Memoised :func:`sweep_kernels` over all bins: sensing updates reuse the kernels."""
    return tuple(sweep_kernels(offset, extra, heading_bin_edges(bins), scales, h))


def sweep_kernels(offset: tuple[float, float], extra: float, heading_bins: np.ndarray,
                  scales: tuple[float, float], h: float) -> list[CellSpans]:
    """Per heading bin, shifts ``(dr, dc)`` to the cells that may hold ``p + c + u``.

    ``p`` in the leader cell, ``c = s R(θ) D⁰`` with ``θ`` in the bin and ``s`` in
    ``scales``, ``‖u‖ <= extra``: a superset of the shifts whose closed box
    ``[dc·h ± h] × [dr·h ± h]`` (the differences of two cells) lies within ``extra``
    of some ``c``. Centres are sampled within ``g/2`` of every ``c`` (``g = h/4``) and the
    test is ``dist(box, c_k) <= extra + g/2`` (plus rounding slack); each row keeps the
    hull of its members.
    """
    dx, dy = float(offset[0]), float(offset[1])
    norm = math.hypot(dx, dy)
    nb = heading_bins.shape[0]
    if norm == 0.0:
        k = (CellSpans(np.array([0]), np.array([0]), np.array([0])) if extra == 0
             else Disc((0.0, 0.0), extra).cell_spans(h))
        return [k] * nb
    g = _GAP * h
    sa, sb = scales
    widths = heading_bins[:, 1] - heading_bins[:, 0]
    # ‖f(θ,s) - f(θ',s')‖ <= ‖D‖ (|s - s'| + s_max |θ - θ'|): each term below g/4
    nt = max(2, math.ceil(float(widths.max()) * norm * sb / (g / 2)) + 1)
    ns = max(2, math.ceil((sb - sa) * norm / (g / 2)) + 1) if sb > sa else 1
    u = np.linspace(0.0, 1.0, nt)
    th = heading_bins[:, :1] + widths[:, None] * u[None, :]           # (nb, nt)
    sc = np.linspace(sa, sb, ns)
    T = np.repeat(th[:, None, :], ns, axis=1).reshape(nb, -1)         # (nb, ns·nt)
    S = np.repeat(sc[None, :, None], nt, axis=2).reshape(1, -1)
    cx = S * (np.cos(T) * dx - np.sin(T) * dy)
    cy = S * (np.sin(T) * dx + np.cos(T) * dy)
    tol = boundary_tolerance(h, (dx, dy), norm * sb + extra)
    reach = extra + g / 2 + tol
    r_lo = np.floor((cy.min(axis=1) - h - reach) / h).astype(np.int64)
    r_hi = np.ceil((cy.max(axis=1) + h + reach) / h).astype(np.int64)
    nr = int((r_hi - r_lo).max()) + 1
    drs = r_lo[:, None] + np.arange(nr)[None, :]                      # (nb, nr)
    gy = np.maximum(0.0, np.abs(drs[:, :, None] * h - cy[:, None, :]) - h)
    # the row's column interval of each sample: |dc·h - cx| <= h + sqrt(reach² - gy²)
    member = gy <= reach
    half = np.sqrt(np.maximum(reach * reach - gy * gy, 0.0))
    lo_x = np.where(member, cx[:, None, :] - h - half, np.inf).min(axis=2)
    hi_x = np.where(member, cx[:, None, :] + h + half, -np.inf).max(axis=2)
    out = []
    for b in range(nb):
        ok = np.isfinite(lo_x[b])
        lo = np.ceil(lo_x[b][ok] / h).astype(np.int64)
        hi = np.floor(hi_x[b][ok] / h).astype(np.int64)
        good = lo <= hi
        out.append(CellSpans(drs[b][ok][good], lo[good], hi[good]))
    return out


@dataclass(frozen=True, eq=False)
class LiftedFLO:
    """Blocked leader cells per heading and scale bin (build with :func:`lifted_obstacles`).

    Attributes
    ----------
    grid : OccupancyGrid
    blocked : bool array, (scale_levels, heading_bins, rows, cols)
    heading_edges : ndarray, (heading_bins, 2)
        Each bin's closed heading interval, rad.
    scale_edges : ndarray, (scale_levels + 1,)
    fixed_heading : float or None
        Set when the formation does not rotate: one bin, this heading only.
    """

    grid: OccupancyGrid
    blocked: np.ndarray
    heading_edges: np.ndarray
    scale_edges: np.ndarray
    fixed_heading: float | None = None

    @property
    def heading_bins(self) -> int:
        """Number of heading bins."""
        return self.heading_edges.shape[0]

    @property
    def scale_levels(self) -> int:
        """Number of scale bins."""
        return self.scale_edges.size - 1

    def heading_bin(self, theta: float) -> int:
        """The bin whose interval holds ``theta`` (rad, any turn)."""
        if self.fixed_heading is not None:
            return 0
        d = 2 * math.pi / self.heading_bins
        return int(math.floor((theta + d / 2) / d)) % self.heading_bins

    def bins_of(self, theta: float, scale: float = 1.0) -> list[tuple[int, int]]:
        """Every ``(l, k)`` bin whose closed interval may hold ``(theta, scale)``.

        Near a bin edge (within rounding) both neighbours are returned, so a pose is
        only called free if it is free in every bin it may belong to.
        """
        eps = 1e-9 * (1 + abs(theta))
        if self.fixed_heading is not None and abs(theta - self.fixed_heading) > eps:
            return []
        ks = {self.heading_bin(theta - eps), self.heading_bin(theta + eps)}
        se = self.scale_edges
        if not se[0] - 1e-12 <= scale <= se[-1] + 1e-12:
            return []
        ls = {int(np.clip(np.searchsorted(se, scale + e, side="right") - 1, 0,
                          self.scale_levels - 1)) for e in (-1e-12, 1e-12)}
        return [(lv, k) for lv in sorted(ls) for k in sorted(ks)]

    def is_free(self, xy: np.ndarray, theta: float, scale: float = 1.0) -> bool:
        """Whether leader position ``xy`` at ``(theta, scale)`` is certified safe."""
        bins = self.bins_of(theta, scale)
        if not bins:
            return False
        g = self.grid
        r, c = g.cell_of(np.asarray(xy, dtype=float))
        r, c = int(r), int(c)
        if not (0 <= r < g.rows and 0 <= c < g.cols):
            return False
        return all(not self.blocked[lv, k, r, c] for lv, k in bins)


def lifted_obstacles(grid: OccupancyGrid, offsets: Sequence[tuple[float, float]],
                     radii: Sequence[float], *, heading_bins: int = 36,
                     scale: tuple[float, float] = (1.0, 1.0), scale_levels: int = 1,
                     fixed_heading: float | None = None,
                     unknown_as_occupied: bool = True) -> LiftedFLO:
    """The lifted FLO of robots with offsets ``D_i⁰`` and region radii ``ρ_i``.

    Parameters
    ----------
    grid : OccupancyGrid
        Space outside it counts as occupied.
    offsets : sequence of (float, float)
        ``D_i⁰`` relative to the leader at heading 0, scale 1 (the leader's ``(0, 0)``).
    radii : sequence of float
        UR radius + body radius per robot (e.g. from a rotating certificate).
    heading_bins, scale, scale_levels :
        ``heading_bins`` bins over a full turn; ``scale_levels`` bins over ``scale``.
    fixed_heading : float, optional
        A formation that does not rotate: one bin holding only this heading (rad);
        ``heading_bins`` is then ignored.
    unknown_as_occupied : bool

    Returns
    -------
    LiftedFLO
    """
    if not isinstance(grid, OccupancyGrid):
        raise MapError(f"lifted flo: expected an OccupancyGrid, got {type(grid).__name__}")
    D = np.asarray(offsets, dtype=float).reshape(-1, 2)
    rho = np.asarray(radii, dtype=float).ravel()
    if D.shape[0] != rho.size or rho.size == 0 or np.any(~np.isfinite(rho)) or np.any(rho < 0):
        raise FormoptError(f"lifted flo: expected one finite radius >= 0 per offset, got "
                           f"{rho.size} radii for {D.shape[0]} offsets")
    if not (isinstance(heading_bins, int) and heading_bins >= 1):
        raise FormoptError(f"lifted flo: heading_bins must be an integer >= 1, got "
                           f"{heading_bins!r}")
    s_min, s_max = float(scale[0]), float(scale[1])
    if not (0 < s_min <= s_max) or scale_levels < 1 or (s_min == s_max and scale_levels != 1):
        raise FormoptError(f"lifted flo: bad scale range {scale} / levels {scale_levels}")
    h = grid.resolution_m
    unknown = grid.unknown if unknown_as_occupied else None
    # stage 1: one exact single-disc FLO per distinct radius
    radii_set = sorted(set(rho.tolist()))
    bases = [_blocked_bits(grid.occupied, unknown, (Disc((0.0, 0.0), r).cell_spans(h),))
             for r in radii_set]
    if fixed_heading is not None:
        heading_bins = 1
        edges = np.array([[float(fixed_heading)] * 2])
    else:
        edges = heading_bin_edges(heading_bins)
    sedges = np.linspace(s_min, s_max, scale_levels + 1)
    levels = []
    for lv in range(scale_levels):
        srange = (float(sedges[lv]), float(sedges[lv + 1]))
        per = []
        for i in range(rho.size):  # thin kernels: the extra radius is in the base map
            off = (float(D[i, 0]), float(D[i, 1]))
            per.append(_cached_kernels(off, 0.0, heading_bins, srange, h)
                       if fixed_heading is None else
                       tuple(sweep_kernels(off, 0.0, edges, srange, h)))
        sets = [tuple(tuple(per[i][k] for i in range(rho.size) if rho[i] == r)
                      for r in radii_set) for k in range(heading_bins)]
        # stage 2: each base packed once, one accumulator per bin
        levels.append(_blocked_bits_sources(bases, sets))
    out = levels[0][None] if scale_levels == 1 else np.stack(levels)
    out.setflags(write=False)
    return LiftedFLO(grid, out, edges, sedges,
                     None if fixed_heading is None else float(fixed_heading))
