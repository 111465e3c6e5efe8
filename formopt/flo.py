"""Formation-leader obstacle map (FLO): Theorem 2.4 made exact on a grid.

A leader cell is **blocked** iff some leader position in the closed cell puts some
robot's region (a closed disc of radius ``rho_i`` centred at ``leader + D_i``) on an
occupied closed cell or outside the mapped rectangle. For robot ``i`` that happens iff
an occupied cell sits at an integer cell shift ``(dr, dc)`` of the kernel

``K_i = {(dr, dc) : gx(dc)² + gy(dr)² <= rho_i²}``,
``gx = max(0, |dc·h - Dx| - h)``, ``gy = max(0, |dr·h - Dy| - h)``,

i.e. the distance between the leader cell shifted by ``D_i`` and the obstacle cell is
at most ``rho_i`` (closed sets: touching is a collision). The FLO is the union over
robots of the occupancy dilated by ``K_i`` (``docs/theory/flo.md`` has the argument).

Each ``K_i`` is a union of row spans (one column interval per row shift). The union
of dilations is computed 8 leader cells per byte by the private :mod:`formopt._dilate`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from formopt._dilate import _blocked_bits, _blocked_window, _extent, _group_lookups
from formopt.exceptions import FormoptError, InfeasibleError, MapError
from formopt.grid import OccupancyGrid

__all__ = [
    "Region",
    "Disc",
    "CellSpans",
    "regions_from_certificate",
    "leader_obstacles",
    "LeaderObstacleMap",
    "boundary_tolerance",
]


def boundary_tolerance(resolution_m: float, center: tuple[float, float], radius: float) -> float:
    """Slack (m) added to a region's radius so that rounding never frees a touching cell.

    Floating-point error in ``dc·h - Dx`` is a few ulps of the numbers involved; a slack
    of ``1e-9`` times their scale dominates it by seven orders of magnitude, so a
    geometric tie (touching) is always counted as a collision.
    """
    scale = resolution_m + abs(center[0]) + abs(center[1]) + radius
    return 1e-9 * scale


@dataclass(frozen=True, eq=False)
class CellSpans:
    """An exact cell kernel as row spans: shift rows ``dr[k]`` cover columns ``lo[k]..hi[k]``.

    Parameters
    ----------
    dr, lo, hi : int arrays, (k,)
        Row shift and closed column-shift interval of each non-empty kernel row.
    """

    dr: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    _lookups: tuple[tuple[int, int, int, int, int], ...] = field(
        init=False, repr=False, compare=False, default=()
    )
    extent: tuple[int, int, int, int] = field(
        init=False, repr=False, compare=False, default=(0,) * 4
    )

    def __post_init__(self) -> None:
        arrays = [
            np.array(a, dtype=np.int64, copy=True).ravel() for a in (self.dr, self.lo, self.hi)
        ]
        if not (arrays[0].size == arrays[1].size == arrays[2].size) or arrays[0].size == 0:
            raise FormoptError("cell spans: expected equal-length, non-empty dr, lo, hi arrays")
        if np.any(arrays[1] > arrays[2]):
            raise FormoptError("cell spans: expected lo <= hi on every row")
        for name, a in zip(("dr", "lo", "hi"), arrays, strict=True):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_lookups", _group_lookups(*arrays))
        object.__setattr__(
            self,
            "extent",
            (
                int(arrays[0].min()),
                int(arrays[0].max()),
                int(arrays[1].min()),
                int(arrays[2].max()),
            ),
        )

    def mask(self) -> tuple[np.ndarray, int, int]:
        """Dense kernel ``(mask, dr_min, dc_min)``: ``mask[dr - dr_min, dc - dc_min]``."""
        r0, c0 = int(self.dr.min()), int(self.lo.min())
        m = np.zeros((int(self.dr.max()) - r0 + 1, int(self.hi.max()) - c0 + 1), dtype=bool)
        for d, lo, hi in zip(self.dr, self.lo, self.hi, strict=True):
            m[d - r0, lo - c0 : hi - c0 + 1] = True
        return m, r0, c0


@runtime_checkable
class Region(Protocol):
    """What :func:`leader_obstacles` needs from a robot's region (relative to the leader).

    ``cell_spans(h)`` returns every integer cell shift ``(dr, dc)`` such that some point
    of a closed ``h × h`` cell, moved by the region, meets the closed cell shifted by
    ``(dr, dc)`` — exactly, or over-approximated (which stays sound). Any convex region
    has one column interval per row.
    """

    def cell_spans(self, resolution_m: float) -> CellSpans:  # pragma: no cover - protocol
        """The region's cell kernel on cells of side ``resolution_m`` (class doc)."""
        ...


@dataclass(frozen=True)
class Disc:
    """Closed disc of robot ``i`` relative to the leader.

    Parameters
    ----------
    center : tuple of float
        ``D_i``, the robot's offset from the leader in perfect formation, m.
    radius : float
        Certified uncertainty radius plus body radius, m (>= 0).
    """

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = self.center
        if isinstance(c, str) or not hasattr(c, "__len__") or len(c) != 2:
            raise FormoptError(f"disc: center must be (x, y), got {c!r}")
        try:
            cx, cy = float(c[0]), float(c[1])
            r = float(self.radius)
        except (TypeError, ValueError):
            raise FormoptError(
                f"disc: expected numeric center and radius, got {c!r}, {self.radius!r}"
            ) from None
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise FormoptError(f"disc: center must be finite, got {c!r}")
        if not (math.isfinite(r) and r >= 0):
            raise FormoptError(f"disc: radius must be finite and >= 0, got {self.radius!r}")
        object.__setattr__(self, "center", (cx, cy))
        object.__setattr__(self, "radius", r)

    def cell_spans(self, resolution_m: float) -> CellSpans:
        """Exact cell kernel of this disc on cells of side ``resolution_m`` (module doc)."""
        return _disc_spans(self.center[0], self.center[1], self.radius, float(resolution_m))


@functools.lru_cache(maxsize=256)
def _disc_spans(dx: float, dy: float, radius: float, h: float) -> CellSpans:
    """Kernel of a disc, memoised: planners recompute the FLO with the same discs."""
    rho = radius + boundary_tolerance(h, (dx, dy), radius)
    reach = rho + h
    r_lo = math.floor((dy - reach) / h) - 1
    r_hi = math.ceil((dy + reach) / h) + 1
    c_lo = math.floor((dx - reach) / h) - 1
    c_hi = math.ceil((dx + reach) / h) + 1
    drs = np.arange(r_lo, r_hi + 1)
    dcs = np.arange(c_lo, c_hi + 1)
    gy = np.maximum(0.0, np.abs(drs * h - dy) - h)
    gx = np.maximum(0.0, np.abs(dcs * h - dx) - h)
    inside = gy[:, None] ** 2 + gx[None, :] ** 2 <= rho * rho
    nonempty = inside.any(axis=1)
    inside = inside[nonempty]
    # gx is convex in dc, so each row's members are contiguous: first and last suffice.
    lo = dcs[np.argmax(inside, axis=1)]
    hi = dcs[dcs.size - 1 - np.argmax(inside[:, ::-1], axis=1)]
    return CellSpans(drs[nonempty], lo, hi)


def regions_from_certificate(cert: object) -> tuple[Disc, ...]:
    """Discs of a certificate: centre ``offset_from_leader``, radius UR radius + body radius.

    Parameters
    ----------
    cert : formopt.certify.Certificate
        Needs ``radius``, ``offset_from_leader`` and ``body_radius`` per robot.
    """
    try:
        radius = tuple(cert.radius)  # type: ignore[attr-defined]
        offset = tuple(cert.offset_from_leader)  # type: ignore[attr-defined]
        body = tuple(cert.body_radius)  # type: ignore[attr-defined]
    except (AttributeError, TypeError):
        raise FormoptError(
            f"regions: expected a Certificate with radius, offset_from_leader and "
            f"body_radius, got {type(cert).__name__}"
        ) from None
    if not (len(radius) == len(offset) == len(body)) or not radius:
        raise FormoptError(
            f"regions: certificate has {len(radius)} radii, {len(offset)} offsets and "
            f"{len(body)} body radii; expected the same non-zero number"
        )
    return tuple(
        Disc((float(o[0]), float(o[1])), float(r) + float(b))
        for r, o, b in zip(radius, offset, body, strict=True)
    )


def _check_regions(regions: Sequence[Region]) -> tuple[Region, ...]:
    regs = tuple(regions)
    if not regs:
        raise FormoptError("flo: expected at least one region (the leader's), got none")
    for r in regs:
        if not isinstance(r, Region):
            raise FormoptError(
                f"flo: regions must provide cell_spans(h) (e.g. Disc), got {type(r).__name__}"
            )
    return regs


@dataclass(frozen=True, eq=False)
class LeaderObstacleMap:
    """The FLO of a grid and a formation's regions (build with :func:`leader_obstacles`).

    Attributes
    ----------
    grid : OccupancyGrid
        The map it was computed on.
    regions : tuple of Region
        Robot regions relative to the leader, the leader's own included.
    blocked : bool array, (rows, cols)
        True where some leader position in the closed cell is unsafe.
    unknown_as_occupied : bool
        Whether unknown cells counted as occupied.
    """

    grid: OccupancyGrid
    regions: tuple[Region, ...]
    blocked: np.ndarray
    unknown_as_occupied: bool = True
    kernels: tuple[CellSpans, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, OccupancyGrid):
            raise MapError(f"flo: expected an OccupancyGrid, got {type(self.grid).__name__}")
        object.__setattr__(self, "regions", _check_regions(self.regions))
        b = np.array(self.blocked, dtype=bool, copy=True)
        if b.shape != self.grid.shape:
            raise MapError(f"flo: blocked shape {b.shape} differs from the grid {self.grid.shape}")
        b.setflags(write=False)
        object.__setattr__(self, "blocked", b)
        if not self.kernels:
            h = self.grid.resolution_m
            object.__setattr__(self, "kernels", tuple(r.cell_spans(h) for r in self.regions))

    @property
    def free(self) -> np.ndarray:
        """``~blocked``: every leader position in these closed cells is safe."""
        return ~self.blocked

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """Whether leader positions ``xy`` (..., 2) are certified safe.

        A point within rounding distance of a cell boundary must be free in every cell it
        may belong to, so floating-point cell lookup never frees a point of a blocked cell.
        """
        xy = np.asarray(xy, dtype=float)
        g = self.grid
        rows, cols = g.shape
        x0, y0 = g.origin_xy
        eps = 1e-9 * (g.resolution_m + np.abs(xy) + abs(x0) + abs(y0))
        ok = np.ones(xy.shape[:-1], dtype=bool)
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                p = xy + np.stack([sx * eps[..., 0], sy * eps[..., 1]], axis=-1)
                r, c = g.cell_of(p)
                inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
                free = np.zeros_like(inside)
                free[inside] = ~self.blocked[r[inside], c[inside]]
                ok &= free
        return ok

    def update(
        self,
        new_grid: OccupancyGrid,
        changed_rows: np.ndarray,
        changed_cols: np.ndarray,
        *,
        verify: bool = False,
    ) -> LeaderObstacleMap:
        """FLO of ``new_grid``, which differs from :attr:`grid` only at the listed cells.

        Only leader cells whose kernel reaches a changed cell are recomputed; the result
        equals :func:`leader_obstacles` on ``new_grid`` provided every changed cell is
        listed. ``verify=True`` checks that over the whole grid (one comparison per
        cell, about the cost of the update itself) and raises :class:`MapError` if not.
        """
        g = self.grid
        if (
            new_grid.shape != g.shape
            or new_grid.resolution_m != g.resolution_m
            or new_grid.origin_xy != g.origin_xy
        ):
            raise MapError(
                f"flo update: expected a grid of shape {g.shape}, resolution {g.resolution_m}, "
                f"origin {g.origin_xy}; got {new_grid.shape}, {new_grid.resolution_m}, "
                f"{new_grid.origin_xy}"
            )
        try:
            r = np.asarray(changed_rows, dtype=np.int64).ravel()
            c = np.asarray(changed_cols, dtype=np.int64).ravel()
        except (TypeError, ValueError):
            raise MapError(
                f"flo update: expected integer cell indices, got {changed_rows!r}, {changed_cols!r}"
            ) from None
        if r.shape != c.shape:
            raise MapError(
                f"flo update: expected as many changed rows as cols, got {r.size} and {c.size}"
            )
        rows, cols = g.shape
        if r.size and (r.min() < 0 or r.max() >= rows or c.min() < 0 or c.max() >= cols):
            raise MapError(f"flo update: changed cells must lie in the {rows} x {cols} grid")
        if verify:
            listed = np.zeros(g.shape, dtype=bool)
            listed[r, c] = True
            diff = g.occupied != new_grid.occupied
            if self.unknown_as_occupied:
                diff |= g.unknown != new_grid.unknown
            missed = int(np.count_nonzero(diff & ~listed))
            if missed:
                raise MapError(
                    f"flo update: expected every changed cell to be listed, "
                    f"got {missed} changed cells not in the list"
                )
        # Listed cells whose obstacle state did not change need no work (a sensor often
        # re-reads known cells); with none left the blocked array is shared, read-only.
        flat = r * cols + c  # one flat take per array: cheaper than 2-D fancy indexing
        old_src, new_src = g.occupied.take(flat), new_grid.occupied.take(flat)
        if self.unknown_as_occupied:
            old_src |= g.unknown.take(flat)
            new_src |= new_grid.unknown.take(flat)
        moved = old_src != new_src
        r, c = r[moved], c[moved]
        if r.size == 0:
            return _trusted(
                new_grid, self.regions, self.blocked, self.unknown_as_occupied, self.kernels
            )
        ks = self.kernels
        dr_min, dr_max, lo_min, hi_max = _extent(ks)
        # Leader cell (a, b) reads source cells (a + dr, b + dc): it sees a change at
        # (r, c) iff a is in r - [dr_min, dr_max] and b in c - [lo_min, hi_max].
        a0, a1 = max(0, int(r.min()) - dr_max), min(rows, int(r.max()) - dr_min + 1)
        b0, b1 = max(0, int(c.min()) - hi_max), min(cols, int(c.max()) - lo_min + 1)
        # Leader cells whose kernel leaves the map are blocked on every map: keep them.
        a0, a1 = max(a0, -dr_min), min(a1, rows - dr_max)
        b0, b1 = max(b0, -lo_min), min(b1, cols - hi_max)
        blocked = self.blocked.copy()
        if a1 > a0 and b1 > b0:
            unknown = new_grid.unknown if self.unknown_as_occupied else None
            blocked[a0:a1, b0:b1] = _blocked_window(new_grid.occupied, unknown, ks, a0, a1, b0, b1)
        return _trusted(new_grid, self.regions, blocked, self.unknown_as_occupied, self.kernels)


def leader_obstacles(
    grid: OccupancyGrid,
    regions: Sequence[Region],
    *,
    unknown_as_occupied: bool = True,
) -> LeaderObstacleMap:
    """Formation-leader obstacle map, exact on the grid (paper Thm 2.4).

    Parameters
    ----------
    grid : OccupancyGrid
        The map; space outside it counts as occupied.
    regions : sequence of Region
        One per robot, the leader's own included (e.g. from
        :func:`regions_from_certificate`).
    unknown_as_occupied : bool
        Count unknown cells as occupied (the safe default).

    Returns
    -------
    LeaderObstacleMap
        ``blocked[a, b]`` is True iff some leader position in the closed cell ``(a, b)``
        brings some robot's closed region onto a closed occupied cell or off the map
        (ties within :func:`boundary_tolerance` count as contact).
    """
    if not isinstance(grid, OccupancyGrid):
        raise MapError(f"flo: expected an OccupancyGrid, got {type(grid).__name__}")
    regs = _check_regions(regions)
    from formopt.limits import MAX_KERNEL_CELLS  # refuse before allocating a kernel

    for i, r in enumerate(regs):
        side = 2.0 * float(getattr(r, "radius", 0.0)) / grid.resolution_m + 3.0
        if side * side > MAX_KERNEL_CELLS:
            raise InfeasibleError(
                f"flo: expected each robot's region (certified radius + body) to cover at "
                f"most {MAX_KERNEL_CELLS} cells (docs/limits.md), got robot {i}'s disc of "
                f"radius {r.radius:g} m on {grid.resolution_m:g} m cells (~{side * side:.3g})"
            )
    kernels = tuple(r.cell_spans(grid.resolution_m) for r in regs)
    for r, k in zip(regs, kernels, strict=True):
        if not isinstance(k, CellSpans):
            raise FormoptError(
                f"flo: {type(r).__name__}.cell_spans must return CellSpans, got {type(k).__name__}"
            )
    unknown = grid.unknown if unknown_as_occupied else None
    blocked = _blocked_bits(grid.occupied, unknown, kernels)
    return _trusted(grid, regs, blocked, bool(unknown_as_occupied), kernels)


def _trusted(
    grid: OccupancyGrid,
    regions: tuple[Region, ...],
    blocked: np.ndarray,
    unknown_as_occupied: bool,
    kernels: tuple[CellSpans, ...],
) -> LeaderObstacleMap:
    """Build a map from a freshly computed array this module owns: no validation copy."""
    blocked.setflags(write=False)
    out = object.__new__(LeaderObstacleMap)
    for name, value in (
        ("grid", grid),
        ("regions", regions),
        ("blocked", blocked),
        ("unknown_as_occupied", unknown_as_occupied),
        ("kernels", kernels),
    ):
        object.__setattr__(out, name, value)
    return out
