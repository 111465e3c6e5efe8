"""Tests of formopt.flo against brute-force continuous geometry and hand-made cases."""

from __future__ import annotations

from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest

from formopt.exceptions import FormoptError, MapError
from formopt.flo import (
    CellSpans,
    Disc,
    boundary_tolerance,
    leader_obstacles,
    regions_from_certificate,
)
from formopt.grid import OccupancyGrid

# --- byte-wise reference of the dilation (independent of the packed code) ------------


def _extent(kernels):
    return (
        min(int(k.dr.min()) for k in kernels),
        max(int(k.dr.max()) for k in kernels),
        min(int(k.lo.min()) for k in kernels),
        max(int(k.hi.max()) for k in kernels),
    )


def _right_distance(src: np.ndarray, cap: int) -> np.ndarray:
    """Columns from each cell to the next True at or right of it in its row, capped."""
    rows, cols = src.shape
    col = np.arange(cols, dtype=np.int32)
    nxt = np.where(src, col, np.int32(cols + cap))
    nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]
    dist = nxt - col
    np.minimum(dist, cap, out=dist)
    dtype = np.uint8 if cap <= np.iinfo(np.uint8).max else np.uint16 if cap <= 65535 else np.int32
    return dist.astype(dtype)


def _blocked_box(
    occupied: np.ndarray,
    unknown: np.ndarray | None,
    kernels,
    a0: int,
    a1: int,
    b0: int,
    b1: int,
) -> np.ndarray:
    """Byte-wise reference for leader cells ``a0:a1, b0:b1`` (outside the map = occupied).

    One comparison per cell and kernel row against a right-distance table: a span
    ``[lo, hi]`` holds an obstacle iff the next obstacle at or right of ``b + lo`` is at
    most ``hi - lo`` columns away. Shares nothing with the packed code but the kernels.
    """
    rows, cols = occupied.shape
    out = np.ones((a1 - a0, b1 - b0), dtype=bool)
    if a1 <= a0 or b1 <= b0:
        return out
    dr_min, dr_max, lo_min, hi_max = _extent(kernels)
    # Leader cells whose kernel stays on the map; the others see outside space: blocked.
    va0, va1 = max(a0, -dr_min), min(a1, rows - dr_max)
    vb0, vb1 = max(b0, -lo_min), min(b1, cols - hi_max)
    if va1 <= va0 or vb1 <= vb0:
        return out
    s_r0, s_r1 = va0 + dr_min, va1 + dr_max
    s_c0, s_c1 = vb0 + lo_min, vb1 + hi_max
    w_max = max(int((k.hi - k.lo).max()) for k in kernels)
    src = occupied[s_r0:s_r1, s_c0:s_c1]
    if unknown is not None:
        src = src | unknown[s_r0:s_r1, s_c0:s_c1]
    dist = _right_distance(src, w_max + 1)
    acc = np.zeros((va1 - va0, vb1 - vb0), dtype=bool)
    tmp = np.empty_like(acc)
    n_r, n_c = acc.shape
    for k in kernels:
        for d, lo, hi in zip(k.dr.tolist(), k.lo.tolist(), k.hi.tolist(), strict=True):
            r = va0 + d - s_r0
            c = vb0 + lo - s_c0
            np.less_equal(dist[r : r + n_r, c : c + n_c], hi - lo, out=tmp)
            np.logical_or(acc, tmp, out=acc)
    out[va0 - a0 : va1 - a0, vb0 - b0 : vb1 - b0] = acc
    return out


# --- brute-force geometry (independent of the kernel formula) ------------------------


def _unsafe_points(grid: OccupancyGrid, discs, pts: np.ndarray) -> np.ndarray:
    """Whether leader points ``pts`` (m, 2) put some disc on an occupied square or off the map.

    Exact point-to-square distances; closed sets, touching = unsafe.
    """
    h = grid.resolution_m
    x0, x1, y0, y1 = grid.extent
    occ_r, occ_c = np.nonzero(grid.occupied | grid.unknown)
    sq_x0 = grid.origin_xy[0] + occ_c * h
    sq_y0 = grid.origin_xy[1] + occ_r * h
    bad = np.zeros(len(pts), dtype=bool)
    for d in discs:
        q = pts + np.asarray(d.center)
        rho = d.radius
        margin = np.minimum.reduce([q[:, 0] - x0, x1 - q[:, 0], q[:, 1] - y0, y1 - q[:, 1]])
        bad |= margin <= rho
        if sq_x0.size:
            gx = np.maximum(0.0, np.maximum(sq_x0[None] - q[:, :1], q[:, :1] - (sq_x0[None] + h)))
            gy = np.maximum(0.0, np.maximum(sq_y0[None] - q[:, 1:], q[:, 1:] - (sq_y0[None] + h)))
            bad |= (gx**2 + gy**2 <= rho**2).any(axis=1)
    return bad


def _exact_witness(grid: OccupancyGrid, discs, a: int, b: int) -> bool:
    """Whether some leader point of closed cell ``(a, b)`` is unsafe, by exact geometry.

    For each robot and each obstacle square (and each map side) the candidate is the point
    of the cell closest to it; it is checked in exact rational arithmetic, allowing the
    documented boundary tolerance.
    """
    h = Fraction(grid.resolution_m)
    ox, oy = (Fraction(v) for v in grid.origin_xy)
    lx0, ly0 = ox + b * h, oy + a * h
    x_min, y_min = ox, oy
    x_max, y_max = ox + grid.cols * h, oy + grid.rows * h
    occ_r, occ_c = np.nonzero(grid.occupied | grid.unknown)

    def clip(v, lo, hi):
        return min(max(v, lo), hi)

    for d in discs:
        dx, dy = (Fraction(v) for v in d.center)
        rho = Fraction(d.radius) + Fraction(
            boundary_tolerance(grid.resolution_m, d.center, d.radius)
        )
        # Map sides: the leader point pushing the robot furthest out.
        if (
            min(lx0 + dx - x_min, x_max - (lx0 + h + dx), ly0 + dy - y_min, y_max - (ly0 + h + dy))
            <= rho
        ):
            return True
        for r, c in zip(occ_r.tolist(), occ_c.tolist(), strict=True):
            qx0, qy0 = ox + c * h, oy + r * h
            # Closest point of the cell (moved by D) to the square, per axis.
            px = (
                clip(qx0 - dx, lx0, lx0 + h) if qx0 - dx > lx0 else clip(qx0 + h - dx, lx0, lx0 + h)
            )
            py = (
                clip(qy0 - dy, ly0, ly0 + h) if qy0 - dy > ly0 else clip(qy0 + h - dy, ly0, ly0 + h)
            )
            x, y = px + dx, py + dy
            gx = max(Fraction(0), qx0 - x, x - (qx0 + h))
            gy = max(Fraction(0), qy0 - y, y - (qy0 + h))
            if gx * gx + gy * gy <= rho * rho:
                return True
    return False


def _random_case(rng: np.random.Generator):
    rows, cols = int(rng.integers(6, 13)), int(rng.integers(6, 13))
    h = float(rng.choice([1.0, 0.25, 0.137, 0.1]))
    occ = rng.random((rows, cols)) < rng.uniform(0.03, 0.2)
    unk = (rng.random((rows, cols)) < 0.03) & ~occ
    origin = (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)))
    grid = OccupancyGrid(occ, h, origin, unk)
    n = int(rng.integers(1, 4))
    discs = [Disc((0.0, 0.0), float(rng.uniform(0, 0.6 * h)))]
    for _ in range(n - 1):
        discs.append(
            Disc(
                (float(rng.uniform(-3, 3) * h), float(rng.uniform(-3, 3) * h)),
                float(rng.uniform(0, 1.5 * h)),
            )
        )
    return grid, discs


# --- hand cases ------------------------------------------------------------------------


def test_kernel_by_hand_touching_counts():
    # h = 1, D = (3, 0), rho = 1: |dc - 3| <= 1 + sqrt(1 - gy^2); rows +-2 touch (gy = 1).
    k = Disc((3.0, 0.0), 1.0).cell_spans(1.0)
    assert k.dr.tolist() == [-2, -1, 0, 1, 2]
    assert k.lo.tolist() == [2, 1, 1, 1, 2]
    assert k.hi.tolist() == [4, 5, 5, 5, 4]


def test_point_leader_kernel_is_3x3():
    # A point leader anywhere in its closed cell touches the 8 neighbours' closed squares.
    k = Disc((0.0, 0.0), 0.0).cell_spans(0.5)
    mask, r0, c0 = k.mask()
    assert (r0, c0) == (-1, -1) and mask.shape == (3, 3) and mask.all()


def test_fractional_offset_point_robot_kernel():
    # D = (0.5 h, 0): the moved cell spans x in [0.5h, 1.5h]; column shift dc covers
    # [dc h, (dc + 1) h], so only dc = 0, 1 meet it; rows -1..1 touch along y.
    k = Disc((0.5, 0.0), 0.0).cell_spans(1.0)
    assert k.dr.tolist() == [-1, 0, 1]
    assert k.lo.tolist() == [0, 0, 0] and k.hi.tolist() == [1, 1, 1]


def test_decimal_touching_is_conservative():
    # 0.3 - 0.1 - 0.1 in binary floats misses exact contact by ~3e-17 m; the slack counts
    # it as the contact it was meant to be.
    k = Disc((0.3, 0.0), 0.1).cell_spans(0.1)
    assert k.hi.tolist()[k.dr.tolist().index(0)] == 5
    assert k.dr.min() == -2 and k.dr.max() == 2


def test_hand_map_single_obstacle():
    occ = np.zeros((9, 12), dtype=bool)
    occ[4, 8] = True
    grid = OccupancyGrid(occ, 1.0, (0.0, 0.0))
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0), Disc((-3.0, 0.0), 0.0)])
    expected = np.zeros_like(occ)
    expected[[0, -1], :] = True
    expected[:, [0, -1]] = True
    expected[3:6, 7:10] = True  # the leader itself
    expected[:, :4] = True  # the follower 3 m behind leaves the map
    expected[3:6, 10:] = True  # the follower at leader - 3 m hits (4, 8): leader cols 10..12
    assert np.array_equal(flo.blocked, expected)
    assert np.array_equal(flo.free, ~expected)


# --- brute force, both directions ---------------------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_sound_against_sampled_points(seed):
    rng = np.random.default_rng(seed)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    rr, cc = np.nonzero(flo.free)
    if rr.size == 0:
        return
    h = grid.resolution_m
    # Random interior points, plus the corners and edge midpoints of every free cell.
    u = np.concatenate(
        [
            rng.random((40, 2)),
            [[0, 0], [0, 1], [1, 0], [1, 1], [0.5, 0], [0, 0.5], [1, 0.5], [0.5, 1]],
        ]
    )
    base = np.stack([grid.origin_xy[0] + cc * h, grid.origin_xy[1] + rr * h], axis=-1)
    pts = (base[:, None, :] + u[None] * h).reshape(-1, 2)
    assert not _unsafe_points(grid, discs, pts).any()


@pytest.mark.parametrize("seed", range(8))
def test_every_blocked_cell_has_an_unsafe_point(seed):
    rng = np.random.default_rng(100 + seed)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    for a, b in zip(*np.nonzero(flo.blocked), strict=True):
        assert _exact_witness(grid, discs, int(a), int(b)), (a, b)


def test_sampling_agrees_on_a_fine_case():
    # With enough samples the empirical unsafe set matches blocked except where the unsafe
    # part of a cell is thin; check the sampled unsafe cells are all blocked.
    rng = np.random.default_rng(7)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    h = grid.resolution_m
    r, c = np.mgrid[0 : grid.rows, 0 : grid.cols]
    u = rng.random((60, 2))
    base = np.stack([grid.origin_xy[0] + c.ravel() * h, grid.origin_xy[1] + r.ravel() * h], -1)
    pts = (base[:, None, :] + u[None] * h).reshape(-1, 2)
    unsafe_cell = _unsafe_points(grid, discs, pts).reshape(-1, len(u)).any(axis=1)
    assert np.all(flo.blocked.ravel()[unsafe_cell])


# --- the span machinery vs a dense dilation --------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_equals_dense_shift_or_of_padded_map(seed):
    rng = np.random.default_rng(200 + seed)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    src = grid.occupied | grid.unknown
    pad = 30
    padded = np.pad(src, pad, constant_values=True)
    ref = np.zeros_like(src)
    rows, cols = src.shape
    for d in discs:
        mask, r0, c0 = d.cell_spans(grid.resolution_m).mask()
        for i, j in zip(*np.nonzero(mask), strict=True):
            dr, dc = int(i) + r0, int(j) + c0
            ref |= padded[pad + dr : pad + dr + rows, pad + dc : pad + dc + cols]
    assert np.array_equal(flo.blocked, ref)


# --- incremental update --------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_update_equals_recompute(seed):
    rng = np.random.default_rng(300 + seed)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    for _ in range(4):
        occ = np.array(grid.occupied)
        unk = np.array(grid.unknown)
        r0, c0 = int(rng.integers(0, grid.rows)), int(rng.integers(0, grid.cols))
        r1 = min(grid.rows, r0 + int(rng.integers(1, 4)))
        c1 = min(grid.cols, c0 + int(rng.integers(1, 4)))
        occ[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) < 0.5
        unk[r0:r1, c0:c1] = False
        new = grid.with_cells(occ, unk)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        flo = flo.update(new, rr.ravel(), cc.ravel())
        grid = new
        assert np.array_equal(flo.blocked, leader_obstacles(grid, discs).blocked)


def test_update_without_changes_keeps_blocked():
    rng = np.random.default_rng(5)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    same = flo.update(grid, [], [])
    assert np.array_equal(same.blocked, flo.blocked)


def test_update_ignores_listed_cells_that_did_not_change():
    rng = np.random.default_rng(6)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs)
    rr, cc = np.mgrid[0 : grid.rows, 0 : grid.cols]
    same = flo.update(grid.with_cells(), rr.ravel(), cc.ravel())
    assert same.blocked is flo.blocked and not same.blocked.flags.writeable


def test_update_verify_catches_unlisted_changes():
    grid = OccupancyGrid(np.zeros((8, 8), dtype=bool), 1.0)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0)])
    occ = np.zeros((8, 8), dtype=bool)
    occ[2, 2] = occ[5, 5] = True
    new = grid.with_cells(occ)
    with pytest.raises(MapError):
        flo.update(new, [2], [2], verify=True)
    ok = flo.update(new, [2, 5], [2, 5], verify=True)
    assert np.array_equal(ok.blocked, leader_obstacles(new, [Disc((0.0, 0.0), 0.0)]).blocked)


def test_update_rejects_other_geometry():
    grid = OccupancyGrid(np.zeros((5, 5), dtype=bool), 1.0)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.1)])
    with pytest.raises(MapError):
        flo.update(OccupancyGrid(np.zeros((5, 6), dtype=bool), 1.0), [0], [0])
    with pytest.raises(MapError):
        flo.update(grid, [0, 1], [0])
    with pytest.raises(MapError):
        flo.update(grid, [7], [0])
    with pytest.raises(MapError):
        flo.update(grid, ["a"], [0])


# --- lookups, unknown cells, inputs ---------------------------------------------------


def test_is_free_matches_cells_and_outside():
    occ = np.zeros((6, 6), dtype=bool)
    occ[3, 3] = True
    grid = OccupancyGrid(occ, 0.5, (-1.0, 2.0))
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0)])
    centers = grid.cell_center(*np.mgrid[0:6, 0:6])
    assert np.array_equal(flo.is_free(centers), flo.free)
    assert not flo.is_free(np.array([-5.0, 0.0]))
    # A point on the boundary between a free cell and a blocked cell is not certified.
    assert flo.free[1, 1] and flo.blocked[2, 2]
    corner = np.array(grid.origin_xy) + 2 * 0.5
    assert not flo.is_free(corner)


def test_unknown_cells_follow_the_flag():
    occ = np.zeros((7, 7), dtype=bool)
    unk = np.zeros_like(occ)
    unk[3, 3] = True
    grid = OccupancyGrid(occ, 1.0, (0.0, 0.0), unk)
    disc = [Disc((0.0, 0.0), 0.0)]
    assert leader_obstacles(grid, disc).blocked[3, 3]
    assert not leader_obstacles(grid, disc, unknown_as_occupied=False).blocked[3, 3]


def test_regions_from_certificate():
    cert = SimpleNamespace(
        radius=(0.0, 0.4, 0.5),
        offset_from_leader=((0.0, 0.0), (-1.5, 0.75), (-1.5, -0.75)),
        body_radius=(0.1, 0.1, 0.2),
    )
    regs = regions_from_certificate(cert)
    assert [r.center for r in regs] == [(0.0, 0.0), (-1.5, 0.75), (-1.5, -0.75)]
    assert [r.radius for r in regs] == pytest.approx([0.1, 0.5, 0.7])
    with pytest.raises(FormoptError):
        regions_from_certificate(object())


def test_bad_inputs_raise_formopt_errors():
    grid = OccupancyGrid(np.zeros((5, 5), dtype=bool), 1.0)
    with pytest.raises(FormoptError):
        Disc((0.0, 0.0), -1.0)
    with pytest.raises(FormoptError):
        Disc((0.0,), 1.0)
    with pytest.raises(FormoptError):
        Disc((float("nan"), 0.0), 1.0)
    with pytest.raises(FormoptError):
        leader_obstacles(grid, [])
    with pytest.raises(FormoptError):
        leader_obstacles(grid, [object()])
    with pytest.raises(MapError):
        leader_obstacles(np.zeros((5, 5)), [Disc((0.0, 0.0), 1.0)])
    with pytest.raises(FormoptError):
        CellSpans([0], [2], [1])


def test_outputs_are_frozen():
    grid = OccupancyGrid(np.zeros((5, 5), dtype=bool), 1.0)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.2)])
    with pytest.raises(ValueError):
        flo.blocked[0, 0] = False


# --- the packed path against the byte-wise one on larger maps --------------------------


@pytest.mark.parametrize("gather", [True, False], ids=["gathered", "strided-runs"])
@pytest.mark.parametrize("seed", range(4))
def test_packed_path_equals_bytewise_on_multiword_maps(seed, gather, monkeypatch):
    import formopt._dilate as flo_module
    from formopt._dilate import _blocked_bits

    # Both ways of OR-ing the lookups: one gather per level (small planes) and one
    # strided view per run (large planes).
    monkeypatch.setattr(flo_module, "_GATHER_PLANE_BYTES", 1 << 30 if gather else 0)
    rng = np.random.default_rng(400 + seed)
    rows, cols = int(rng.integers(65, 300)), int(rng.integers(30, 200))
    occ = rng.random((rows, cols)) < 0.01
    unk = (rng.random((rows, cols)) < 0.01) & ~occ
    h = 0.05
    # Offsets up to 150 rows: several times the 64-row word stride, both signs.
    discs = [Disc((0.0, 0.0), 0.07)] + [
        Disc((float(rng.uniform(-4, 4)), float(rng.uniform(-7.5, 7.5))), float(rng.uniform(0, 0.6)))
        for _ in range(3)
    ]
    ks = tuple(d.cell_spans(h) for d in discs)
    packed = _blocked_bits(occ, unk, ks)
    bytewise = _blocked_box(occ, unk, ks, 0, rows, 0, cols)
    assert np.array_equal(packed, bytewise)
    grid = OccupancyGrid(occ, h, (0.0, 0.0), unk)
    flo = leader_obstacles(grid, discs)
    occ2 = occ.copy()
    r0, c0 = int(rng.integers(0, rows - 10)), int(rng.integers(0, cols - 10))
    occ2[r0 : r0 + 10, c0 : c0 + 10] = ~occ2[r0 : r0 + 10, c0 : c0 + 10]
    new = grid.with_cells(occ2)
    rr, cc = np.mgrid[r0 : r0 + 10, c0 : c0 + 10]
    assert np.array_equal(
        flo.update(new, rr.ravel(), cc.ravel()).blocked, leader_obstacles(new, discs).blocked
    )


def test_regions_all_ahead_of_the_leader():
    # No region at the leader: every kernel row shift is positive (exercises shifts that
    # never include the unshifted word rows).
    rng = np.random.default_rng(9)
    occ = rng.random((150, 70)) < 0.02
    grid = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    discs = [Disc((0.5, 3.0), 0.2), Disc((-0.4, 7.0), 0.3)]
    ks = tuple(d.cell_spans(0.1) for d in discs)
    assert np.array_equal(
        leader_obstacles(grid, discs).blocked, _blocked_box(occ, None, ks, 0, 150, 0, 70)
    )


# --- command line ------------------------------------------------------------------------

_ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
_MAP = _ROOT / "tests" / "data" / "ros" / "turtlebot3_world" / "map.yaml"
_FORMATION = _ROOT / "examples" / "paper_triangle.toml"


def test_cli_json_and_npz_match_the_library(tmp_path, capsys):
    import json

    from formopt.certify import certify
    from formopt.cli import main
    from formopt.formation import load_formation
    from formopt.grid import load_map

    out = tmp_path / "flo.npz"
    code = main(["flo", str(_MAP), "--formation", str(_FORMATION), "--out", str(out), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"rows", "cols", "flo_cells", "compute_s"}
    grid = load_map(_MAP)
    regions = regions_from_certificate(certify(load_formation(_FORMATION), method="exact"))
    expected = leader_obstacles(grid, regions).blocked
    with np.load(out) as data:
        assert set(data.files) == {"flo", "occupied", "resolution", "origin"}
        assert data["flo"].dtype == bool and np.array_equal(data["flo"], expected)
        assert np.array_equal(data["occupied"], grid.occupied)
        assert float(data["resolution"]) == grid.resolution_m
        assert tuple(data["origin"]) == grid.origin_xy
    assert (report["rows"], report["cols"]) == grid.shape
    assert report["flo_cells"] == int(expected.sum())
    assert 0 < report["compute_s"] < 10


def test_cli_png_and_bad_inputs(tmp_path, capsys):
    from formopt.cli import main

    png = tmp_path / "flo.png"
    assert main(["flo", str(_MAP), "--formation", str(_FORMATION), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    # Existing output without --force, a wrong suffix, a missing map: one line, exit 2.
    for argv in (
        ["flo", str(_MAP), "--formation", str(_FORMATION), "--out", str(png)],
        ["flo", str(_MAP), "--formation", str(_FORMATION), "--out", str(tmp_path / "x.txt")],
        ["flo", str(tmp_path / "missing.yaml"), "--formation", str(_FORMATION)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0]


def test_paper_fig6_double_passage_becomes_a_single_slot():
    # Paper Sec. IV: with the paper's (Lyapunov) regions "the double passage is turned
    # into a single slot at (7, 5)", and the leader's FLO contains a copy of O.
    from formopt.certify import certify
    from formopt.formation import load_formation
    from formopt.grid import load_map

    paper_map = _ROOT / "examples" / "maps" / "paper.yaml"
    if not paper_map.exists():
        pytest.skip("paper map not built")
    grid = load_map(paper_map)
    regions = regions_from_certificate(certify(load_formation(_FORMATION), method="paper"))
    flo = leader_obstacles(grid, regions)
    assert flo.is_free(np.array([7.0, 5.0]))
    assert not flo.is_free(np.array([[7.0, 4.3], [7.0, 5.7]])).any()
    assert np.all(flo.blocked[grid.occupied])


def test_direct_construction_validates():
    from formopt.flo import LeaderObstacleMap

    grid = OccupancyGrid(np.zeros((4, 5), dtype=bool), 1.0)
    flo = LeaderObstacleMap(grid, (Disc((0.0, 0.0), 0.0),), np.zeros((4, 5), dtype=bool))
    assert flo.kernels and not flo.blocked.flags.writeable
    with pytest.raises(MapError):
        LeaderObstacleMap(grid, (Disc((0.0, 0.0), 0.0),), np.zeros((5, 4), dtype=bool))
    with pytest.raises(FormoptError):
        LeaderObstacleMap(grid, (), np.zeros((4, 5), dtype=bool))


class _SquareRegion:
    """An axis-aligned square region (half side ``s`` around ``center``): the Region
    protocol with a non-disc shape. Kernel: per axis |shift·h − D| <= h + s."""

    def __init__(self, center, s):
        self.center, self.s = center, s

    def cell_spans(self, h):
        dx, dy = self.center
        reach = h + self.s
        drs = np.arange(int(np.ceil((dy - reach) / h)), int(np.floor((dy + reach) / h)) + 1)
        lo = int(np.ceil((dx - reach) / h))
        hi = int(np.floor((dx + reach) / h))
        return CellSpans(drs, np.full(drs.size, lo), np.full(drs.size, hi))


def test_custom_region_protocol_square_is_sound_and_exact():
    rng = np.random.default_rng(11)
    occ = rng.random((14, 16)) < 0.08
    h = 0.25
    grid = OccupancyGrid(occ, h, (0.3, -0.2))
    sq = _SquareRegion((0.61, -0.37), 0.18)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0), sq])
    x0, x1, y0, y1 = grid.extent
    occ_r, occ_c = np.nonzero(occ)
    qx, qy = grid.origin_xy[0] + occ_c * h, grid.origin_xy[1] + occ_r * h

    def unsafe_square(p):
        # Closed square robot [p + D - s, p + D + s]^2 against closed obstacle squares.
        cx, cy = p[:, :1] + sq.center[0], p[:, 1:] + sq.center[1]
        hit = (cx - sq.s <= qx + h) & (cx + sq.s >= qx) & (cy - sq.s <= qy + h) & (cy + sq.s >= qy)
        out = (cx[:, 0] - sq.s <= x0) | (cx[:, 0] + sq.s >= x1)
        out |= (cy[:, 0] - sq.s <= y0) | (cy[:, 0] + sq.s >= y1)
        return hit.any(axis=1) | out

    disc_only = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0)]).blocked
    u = np.concatenate([rng.random((60, 2)), [[0, 0], [0, 1], [1, 0], [1, 1]]])
    for a in range(grid.rows):
        for b in range(grid.cols):
            pts = np.array(grid.origin_xy) + (np.array([b, a]) + u) * h
            bad = unsafe_square(pts).any() | disc_only[a, b]
            if not flo.blocked[a, b]:
                assert not bad, (a, b)
            elif not disc_only[a, b]:
                # Blocked by the square: the cell corner nearest the offending side is a
                # witness; sampling the corners and interior finds it for a box robot.
                assert bad, (a, b)


def test_offsets_larger_than_the_map_block_everything():
    grid = OccupancyGrid(np.zeros((6, 6), dtype=bool), 1.0)
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.0), Disc((7.0, 0.0), 0.1)])
    assert flo.blocked.all() and not flo.is_free(grid.cell_center(3, 3))


@pytest.mark.parametrize("seed", range(6))
def test_update_window_equals_bytewise_on_random_boxes(seed):
    """The update's window code on boxes anywhere (edges, corners, 1-cell, whole map)."""
    from formopt._dilate import _blocked_window

    rng = np.random.default_rng(700 + seed)
    rows, cols = int(rng.integers(40, 160)), int(rng.integers(40, 160))
    occ = rng.random((rows, cols)) < 0.02
    unk = (rng.random((rows, cols)) < 0.01) & ~occ
    h = 0.05
    discs = [Disc((0.0, 0.0), float(rng.uniform(0, 0.2)))] + [
        Disc((float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-1.5, 1.5))), rng.uniform(0, 0.4))
        for _ in range(int(rng.integers(1, 4)))
    ]
    ks = tuple(d.cell_spans(h) for d in discs)
    dr_min, dr_max, lo_min, hi_max = _extent(ks)
    va0, va1, vb0, vb1 = -dr_min, rows - dr_max, -lo_min, cols - hi_max
    if va1 <= va0 or vb1 <= vb0:
        pytest.skip("formation wider than the map")
    # The caller clips the box to leader cells whose kernels stay on the map.
    corner = (max(va0, va1 - 9), va1, vb0, min(vb1, vb0 + 17))
    boxes = [(va0, va1, vb0, vb1), (va0, va0 + 1, vb1 - 1, vb1), corner]
    for _ in range(12):
        a0, b0 = int(rng.integers(va0, va1)), int(rng.integers(vb0, vb1))
        a1, b1 = int(rng.integers(a0 + 1, va1 + 1)), int(rng.integers(b0 + 1, vb1 + 1))
        boxes.append((a0, a1, b0, b1))
    for a0, a1, b0, b1 in boxes:
        for u in (unk, None):
            got = _blocked_window(occ, u, ks, a0, a1, b0, b1)
            assert np.array_equal(got, _blocked_box(occ, u, ks, a0, a1, b0, b1))


def test_update_with_changes_at_every_edge_equals_recompute():
    """Changes in the corners and along the edges, where the update box is clipped."""
    rng = np.random.default_rng(11)
    occ = rng.random((90, 130)) < 0.03
    grid = OccupancyGrid(occ, 0.05, (0.0, 0.0))
    discs = [Disc((0.0, 0.0), 0.1), Disc((-1.0, 0.6), 0.25), Disc((0.4, -1.2), 0.15)]
    flo = leader_obstacles(grid, discs)
    for r0, c0 in [(0, 0), (0, 125), (85, 0), (85, 125), (40, 0), (0, 60), (85, 60), (40, 125)]:
        occ = np.array(grid.occupied)
        occ[r0 : r0 + 5, c0 : c0 + 5] = ~occ[r0 : r0 + 5, c0 : c0 + 5]
        new = grid.with_cells(occ)
        rr, cc = np.mgrid[r0 : r0 + 5, c0 : c0 + 5]
        flo = flo.update(new, rr.ravel(), cc.ravel())
        grid = new
        assert np.array_equal(flo.blocked, leader_obstacles(grid, discs).blocked)


@pytest.mark.parametrize("unknown_as_occupied", [True, False])
@pytest.mark.parametrize("seed", range(6))
def test_update_adding_obstacles_only_equals_recompute(seed, unknown_as_occupied):
    """Changes that only add obstacles (occupied, or unknown when it counts as occupied)."""
    rng = np.random.default_rng(800 + seed)
    grid, discs = _random_case(rng)
    flo = leader_obstacles(grid, discs, unknown_as_occupied=unknown_as_occupied)
    for step in range(5):
        occ, unk = np.array(grid.occupied), np.array(grid.unknown)
        r0, c0 = int(rng.integers(0, grid.rows)), int(rng.integers(0, grid.cols))
        r1 = min(grid.rows, r0 + int(rng.integers(1, 6)))
        c1 = min(grid.cols, c0 + int(rng.integers(1, 6)))
        patch = rng.random((r1 - r0, c1 - c0)) < 0.5
        if step % 2:  # free cells become unknown (an obstacle iff unknown_as_occupied)
            unk[r0:r1, c0:c1] |= patch & ~occ[r0:r1, c0:c1]
        else:
            occ[r0:r1, c0:c1] |= patch
            unk[r0:r1, c0:c1] &= ~patch
        new = grid.with_cells(occ, unk)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        flo = flo.update(new, rr.ravel(), cc.ravel(), verify=True)
        grid = new
        full = leader_obstacles(grid, discs, unknown_as_occupied=unknown_as_occupied)
        assert np.array_equal(flo.blocked, full.blocked)
