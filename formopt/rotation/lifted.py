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
   lies in one of the cells ``Q = L + (dr, dc)`` whose interior meets the square
   ``L + c``, i.e. ``|dc·h - c_x| < h`` and ``|dr·h - c_y| < h``. The set ``K_i`` of those
   shifts over ``c ∈ C_i`` (sampled densely, with the sampling gap added, then one
   column interval per row — a superset) is a thin arc kernel; the bin's map is
   ``OR_i (O_ρi dilated by K_i)``, again with :func:`_blocked_bits`.

The over-approximation is at most one cell diagonal (``h√2``) plus the sampling gap
(``h/4``) beyond the exact swept region.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formopt._dilate import _blocked_bits
from formopt.exceptions import FormoptError, MapError
from formopt.flo import CellSpans, Disc, boundary_tolerance
from formopt.grid import OccupancyGrid

__all__ = ["LiftedFLO", "lifted_obstacles", "sweep_kernel", "heading_bin_edges"]

_GAP = 0.25  # sampling gap of the centre set, in cells


def heading_bin_edges(bins: int) -> np.ndarray:
    """``(bins, 2)`` heading intervals (rad): bin ``k`` is centred at ``2πk / bins``."""
    d = 2 * math.pi / bins
    c = np.arange(bins) * d
    return np.stack([c - d / 2, c + d / 2], axis=1)


def sweep_kernel(offset: tuple[float, float], headings: tuple[float, float],
                 scales: tuple[float, float], h: float) -> CellSpans:
    """Shifts ``(dr, dc)`` to the cells that may hold ``p + s R(θ) D⁰`` (``p`` in the cell).

    A superset of ``{(dr, dc) : |dc·h - c_x| < h, |dr·h - c_y| < h for some c}`` over
    ``θ ∈ headings``, ``s ∈ scales``: samples ``c_k`` within ``g/2`` of every centre
    (``g = h/4``) and the test ``|dc·h - c_kx| <= h + g/2`` (plus rounding slack).
    """
    dx, dy = float(offset[0]), float(offset[1])
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return CellSpans(np.array([0]), np.array([0]), np.array([0]))
    g = _GAP * h
    (ta, tb), (sa, sb) = headings, scales
    # ‖f(θ,s) - f(θ',s')‖ <= ‖D‖ (|s - s'| + s_max |θ - θ'|): each term below g/4
    nt = max(2, math.ceil((tb - ta) * norm * sb / (g / 2)) + 1)
    ns = max(2, math.ceil((sb - sa) * norm / (g / 2)) + 1) if sb > sa else 1
    th = np.linspace(ta, tb, nt)
    sc = np.linspace(sa, sb, ns)
    S, T = np.meshgrid(sc, th, indexing="ij")
    cx = (S * (np.cos(T) * dx - np.sin(T) * dy)).ravel()
    cy = (S * (np.sin(T) * dx + np.cos(T) * dy)).ravel()
    reach = h + g / 2 + boundary_tolerance(h, (dx, dy), norm * sb)
    r_lo = math.floor((cy.min() - reach) / h)
    r_hi = math.ceil((cy.max() + reach) / h)
    drs, lo, hi = [], [], []
    for dr in range(r_lo, r_hi + 1):
        sel = np.abs(dr * h - cy) <= reach
        if not sel.any():
            continue
        c0 = math.ceil((cx[sel].min() - reach) / h)
        c1 = math.floor((cx[sel].max() + reach) / h)
        if c0 <= c1:  # per row, the hull of the members: a superset
            drs.append(dr)
            lo.append(c0)
            hi.append(c1)
    return CellSpans(np.array(drs), np.array(lo), np.array(hi))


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
    """

    grid: OccupancyGrid
    blocked: np.ndarray
    heading_edges: np.ndarray
    scale_edges: np.ndarray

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
        d = 2 * math.pi / self.heading_bins
        return int(math.floor((theta + d / 2) / d)) % self.heading_bins

    def bins_of(self, theta: float, scale: float = 1.0) -> list[tuple[int, int]]:
        """Every ``(l, k)`` bin whose closed interval may hold ``(theta, scale)``.

        Near a bin edge (within rounding) both neighbours are returned, so a pose is
        only called free if it is free in every bin it may belong to.
        """
        eps = 1e-9 * (1 + abs(theta))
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
    base = {r: _blocked_bits(grid.occupied, unknown, (Disc((0.0, 0.0), r).cell_spans(h),))
            for r in sorted(set(rho.tolist()))}
    edges = heading_bin_edges(heading_bins)
    sedges = np.linspace(s_min, s_max, scale_levels + 1)
    out = np.zeros((scale_levels, heading_bins) + grid.shape, dtype=bool)
    still = np.hypot(D[:, 0], D[:, 1]) == 0  # the leader: heading-independent
    for lv in range(scale_levels):
        srange = (float(sedges[lv]), float(sedges[lv + 1]))
        for k in range(heading_bins):
            acc = out[lv, k]
            for r, o in base.items():
                sel = (rho == r) & ~still
                if np.any(still & (rho == r)):
                    acc |= o
                if sel.any():
                    ks = tuple(sweep_kernel(tuple(D[i]), tuple(edges[k]), srange, h)
                               for i in np.nonzero(sel)[0])
                    acc |= _blocked_bits(o, None, ks)
    out.setflags(write=False)
    return LiftedFLO(grid, out, edges, sedges)
