"""Tests of the navigation function (formopt.navfn) and the navfn command."""

from __future__ import annotations

import heapq
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from test_planner_cases import shared_map_and_goal

import formopt._octile as octile_module
from formopt.cli import main
from formopt.exceptions import InfeasibleError, MapError
from formopt.grid import OccupancyGrid, load_map
from formopt.navfn import NavigationFunction as navfn_cls
from formopt.navfn import navigation_function, octile_distance

DATA = Path(__file__).resolve().parent / "data"
MAI = DATA / "movingai"
ALL_MAPS = sorted(DATA.rglob("*.yaml")) + sorted(DATA.rglob("*.map"))
SQ2 = math.sqrt(2.0)


def _reference_octile(free: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Independent heap Dijkstra in pure Python (8-connected, no corner cutting)."""
    rows, cols = free.shape
    dist = np.full(free.shape, np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr == dc == 0) or not (0 <= rr < rows and 0 <= cc < cols):
                    continue
                if not free[rr, cc] or (dr and dc and not (free[r, cc] and free[rr, c])):
                    continue
                nd = d + (SQ2 if dr and dc else 1.0)
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    heapq.heappush(heap, (nd, (rr, cc)))
    return dist


def _goal_xy(grid: OccupancyGrid, rc) -> np.ndarray:
    return grid.cell_center(*rc)


# --- hand-computed cases ------------------------------------------------------------
def test_open_3x3_in_metres():
    grid = OccupancyGrid(np.zeros((3, 3), bool), 0.5, (-1.0, 2.0))
    nf = navigation_function(grid, _goal_xy(grid, (1, 1)))
    expected = 0.5 * np.array([[SQ2, 1, SQ2], [1, 0, 1], [SQ2, 1, SQ2]])
    # fixed-point √2 errs by < 2**-37 ≈ 7e-12 cells per diagonal step
    np.testing.assert_allclose(nf.values, expected, rtol=0, atol=2.0**-37)


def test_kernels_agree_on_a_real_map(monkeypatch):
    if octile_module._compiled() is None:
        pytest.skip("numba not installed")
    grid = load_map(MAI / "gppc/AcrosstheCape.map")
    free = ~grid.occupied
    fast = octile_distance(free, (373, 271))
    monkeypatch.setattr(octile_module, "_USE_NUMBA", False)
    np.testing.assert_array_equal(fast, octile_distance(free, (373, 271)))
    assert np.isfinite(fast).sum() > 100_000


def test_no_corner_cutting():
    occ = np.array([[0, 1], [1, 0]], bool)  # free cells touch only at a corner
    d = octile_distance(~occ, (0, 0))
    assert d[0, 0] == 0 and np.isinf(d[1, 1])
    occ = np.array([[0, 0], [1, 0]], bool)  # one blocked corner forbids the diagonal too
    d = octile_distance(~occ, (0, 0))
    assert d[1, 1] == pytest.approx(2.0, abs=1e-12)


def test_wall_detour_by_hand():
    # 3 x 5, wall in column 2 except the top row: from (0,0) to (0,4)
    occ = np.zeros((3, 5), bool)
    occ[0:2, 2] = True
    d = octile_distance(~occ, (0, 0))
    # to reach (2,2) the diagonal (1,1)->(2,2) would cut the wall's corner (1,2), so
    # (0,0)->(2,2) costs √2 + 1 + 1, and (2,2)->(0,4) the same by symmetry
    assert d[2, 2] == pytest.approx(2 + SQ2, abs=1e-9)
    assert d[0, 4] == pytest.approx(4 + 2 * SQ2, abs=1e-9)
    np.testing.assert_allclose(d, _reference_octile(~occ, (0, 0)), rtol=0, atol=1e-9)


def test_unreachable_is_inf_and_unknown_counts_as_free():
    occ = np.zeros((3, 6), bool)
    occ[:, 3] = True
    unk = np.zeros_like(occ)
    unk[1, 1] = True
    grid = OccupancyGrid(occ, 1.0, (0.0, 0.0), unk)
    nf = navigation_function(grid, (0.5, 0.5))
    assert np.isinf(nf.values[:, 3:]).all()
    assert nf.values[1, 1] == pytest.approx(SQ2)
    assert not nf.reachable(np.array([[4.5, 1.5]]))[0] and nf.reachable(np.array([1.5, 1.5]))


@pytest.fixture(params=["numpy", "compiled"])
def kernel(request, monkeypatch):
    """Run with the numpy loop, and with the optional numba kernel when installed."""
    if request.param == "numpy":
        monkeypatch.setattr(octile_module, "_USE_NUMBA", False)
    elif octile_module._compiled() is None:
        pytest.skip("numba not installed")
    return request.param


@pytest.mark.parametrize("seed", range(40))
def test_matches_independent_dijkstra(seed, kernel):
    rng = np.random.default_rng(seed)
    rows, cols = rng.integers(1, 18, 2)
    free = rng.random((rows, cols)) > rng.random() * 0.5
    # The goal's cell is free by construction, so no seed is skipped.
    goal = (int(rng.integers(rows)), int(rng.integers(cols)))
    free[goal] = True
    ref = _reference_octile(free, goal)
    got = octile_distance(free, goal)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    # fixed-point √2 errs by < 2**-37 per diagonal step
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-9)


# --- Moving AI .scen -------------------------------------------------------------------
def _scen(path: Path):
    for line in path.read_text().splitlines()[1:]:
        if line.strip():
            f = line.split()
            yield int(f[4]), int(f[5]), int(f[6]), int(f[7]), f[8]


def _tolerance(text: str, value: float, single_precision: bool) -> float:
    """Half a unit of the printed precision (README of the shared data)."""
    if len(text.split(".")[-1]) == 8 and "." in text:
        # 8 decimals, written with √2 ≈ 1.414213562: ≤ 3.8e-10 per unit of length
        return 5e-9 + 3.8e-10 * value
    tol = 0.5 * 10 ** (math.floor(math.log10(value)) - 5)  # 6 significant digits
    return tol + (1e-5 if single_precision else 0.0)  # ~6e-6 float32 drift


SCENS = [
    ("arena.map", "arena.map.scen", 1),
    ("gppc/rmtst01.map", "gppc/rmtst01.map.scen", 1),
    ("room-64-64-8.map", "room-64-64-8-random-1.scen", 1),
    ("random-64-64-20.map", "random-64-64-20-random-1.scen", 1),
    ("maze512-32-9.map", "maze512-32-9.map.scen", 400),
    ("gppc/AcrosstheCape.map", "gppc/AcrosstheCape.map.scen", 60),
]


def _check_scen(map_name: str, scen_name: str, step: int) -> int:
    grid = load_map(MAI / map_name)
    free = ~grid.occupied
    top = grid.rows - 1
    checked = 0
    cache: dict = {}
    for sx, sy, gx, gy, text in list(_scen(MAI / scen_name))[::step]:
        key = (top - gy, gx)
        if key not in cache:
            cache = {key: octile_distance(free, key)}
        got = cache[key][top - sy, sx]
        want = float(text)
        if want == 0 and (sx, sy) != (gx, gy):
            assert np.isinf(got), (sx, sy, gx, gy)  # the file's "no path"
        else:
            tol = _tolerance(text, want, "AcrosstheCape" in map_name)
            assert abs(got - want) <= tol, (sx, sy, gx, gy, got, want)
        checked += 1
    return checked


@pytest.mark.parametrize("map_name,scen_name,step", SCENS, ids=[s[0] for s in SCENS])
def test_scen_sample(map_name, scen_name, step):
    assert _check_scen(map_name, scen_name, step * 25) > 0


@pytest.mark.slow
@pytest.mark.parametrize("map_name,scen_name,step", SCENS, ids=[s[0] for s in SCENS])
def test_scen_every_line_small_sample_large(map_name, scen_name, step):
    assert _check_scen(map_name, scen_name, step) >= 20


def test_rmtst01_no_path_lines_are_inf():
    lines = [s for s in _scen(MAI / "gppc/rmtst01.map.scen") if float(s[4]) == 0
             and s[:2] != s[2:4]]
    assert len(lines) == 2
    grid = load_map(MAI / "gppc/rmtst01.map")
    for sx, sy, gx, gy, _ in lines:
        d = octile_distance(~grid.occupied, (grid.rows - 1 - gy, gx))
        assert np.isinf(d[grid.rows - 1 - sy, sx])


# --- no local minima -------------------------------------------------------------------
def _local_minima(nf, eight: bool) -> int:
    v = nf.values
    rows, cols = v.shape
    p = np.pad(v, 1, constant_values=np.inf)
    moves = [(0, 1), (0, -1), (1, 0), (-1, 0)]
    if eight:
        moves += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    low = np.minimum.reduce([p[1 + a : 1 + a + rows, 1 + b : 1 + b + cols] for a, b in moves])
    bad = np.isfinite(v) & (low >= v)
    bad[nf.goal_rc] = False
    return int(bad.sum())


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.name)
@pytest.mark.parametrize("metric", ["octile", "euclidean"])
def test_no_local_minima_on_every_map(path, metric):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = load_map(path)
    cells = np.argwhere(~grid.occupied)
    goal = grid.cell_center(*cells[len(cells) // 3]) + 0.21 * grid.resolution_m
    nf = navigation_function(grid, goal, metric=metric)
    assert _local_minima(nf, eight=metric == "octile") == 0
    assert nf.values[nf.goal_rc] == np.min(nf.values)
    assert np.isfinite(nf.values).sum() > 0.3 * nf.values.size


def _interpolant_minima(nf) -> int:
    """Grid vertices, outside the goal cell, that are a lowest corner of every reachable
    cell around them: where a local minimum of the piecewise bilinear interpolant would
    sit (a bilinear cell has its minimum at a corner, an edge at an end)."""
    corners = nf.corners
    ok = np.isfinite(nf.values)
    rows, cols = ok.shape
    lowest = np.stack([np.all([corners[k] <= corners[j] for j in range(4) if j != k], axis=0)
                       for k in range(4)])
    pad_ok = np.pad(ok, 1)
    is_min = np.ones((rows + 1, cols + 1), bool)
    touched = np.zeros((rows + 1, cols + 1), bool)
    # vertex (i, j) is corner NE (3) of cell (i-1, j-1), NW (2) of (i-1, j), SE (1) of
    # (i, j-1), SW (0) of (i, j)
    for dr, dc, k in ((-1, -1, 3), (-1, 0, 2), (0, -1, 1), (0, 0, 0)):
        cell_ok = pad_ok[1 + dr : 2 + dr + rows, 1 + dc : 2 + dc + cols]
        cell_low = np.pad(lowest[k], 1, constant_values=True)[1 + dr : 2 + dr + rows,
                                                               1 + dc : 2 + dc + cols]
        is_min &= ~cell_ok | cell_low
        touched |= cell_ok
    is_min &= touched
    r, c = nf.goal_rc
    is_min[r : r + 2, c : c + 2] = False
    return int(is_min.sum())


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.name)
def test_interpolant_has_no_local_minimum_outside_the_goal_cell(path):
    grid, goal = shared_map_and_goal(path)
    for metric in ("octile", "euclidean"):
        assert _interpolant_minima(navigation_function(grid, goal, metric=metric)) == 0


def test_interpolant_minimum_detector_finds_a_planted_minimum():
    grid = OccupancyGrid(np.zeros((5, 5), bool), 1.0)
    nf = navigation_function(grid, (0.5, 0.5))
    values = nf.values.copy()
    values[2:4, 2:4] = -1.0  # a pit far from the goal (one cell would be averaged away)
    planted = navfn_cls(values, nf.goal_xy, nf.metric, 1.0, (0.0, 0.0), nf.free)
    assert _interpolant_minima(planted) >= 1


# --- euclidean accuracy on a polygon with a known answer ---------------------------------
def _true_length(goal: np.ndarray, pts: np.ndarray, box) -> np.ndarray:
    """Shortest path around one axis-aligned rectangle (visibility through its corners)."""
    x0, x1, y0, y1 = box

    def visible(a, b):
        t = np.linspace(0.0, 1.0, 300)[:, None]
        q = a + (b - a) * t
        return not np.any((q[:, 0] > x0 + 1e-9) & (q[:, 0] < x1 - 1e-9)
                          & (q[:, 1] > y0 + 1e-9) & (q[:, 1] < y1 - 1e-9))

    corners = {"bl": np.array([x0, y0]), "br": np.array([x1, y0]),
               "tl": np.array([x0, y1]), "tr": np.array([x1, y1])}
    chains = [[], ["bl"], ["br"], ["tl"], ["tr"], ["bl", "br"], ["tl", "tr"]]
    out = []
    for p in pts:
        best = np.inf
        for chain in chains:
            seq = [goal] + [corners[c] for c in chain] + [p]
            if all(visible(seq[i], seq[i + 1]) for i in range(len(seq) - 1)):
                best = min(best, sum(np.linalg.norm(seq[i + 1] - seq[i])
                                     for i in range(len(seq) - 1)))
        out.append(best)
    return np.array(out)


def test_euclidean_closer_to_true_length_than_octile():
    h = 0.1
    occ = np.zeros((100, 100), bool)
    occ[30:70, 45:55] = True  # wall [4.5, 5.5] x [3, 7]
    grid = OccupancyGrid(occ, h)
    goal = np.array([2.0, 5.0])
    rng = np.random.default_rng(1)
    cells = np.argwhere(~occ)[rng.choice(int((~occ).sum()), 600, replace=False)]
    truth = _true_length(goal, grid.cell_center(cells[:, 0], cells[:, 1]), (4.5, 5.5, 3, 7))
    err = {}
    for metric in ("octile", "euclidean"):
        v = navigation_function(grid, goal, metric=metric).values[cells[:, 0], cells[:, 1]]
        err[metric] = np.abs(v - truth)
    # octile overestimates by up to 1/cos(22.5°) - 1 ≈ 8 %; fast marching is O(h)
    # (measured: mean 0.023 m vs 0.225 m at h = 0.1 m)
    assert err["euclidean"].mean() < 0.2 * err["octile"].mean()
    assert err["euclidean"].max() < 2.0 * h
    assert err["octile"].mean() > 0.1


# --- interpolant -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def room_nf():
    grid = load_map(MAI / "room-64-64-8.map")
    return navigation_function(grid, (10.5, 10.5))


def _vertex_reference(values: np.ndarray, r: int, c: int, corner: tuple[int, int]) -> float:
    """Corner value of cell (r, c) by the rule, written out cell by cell."""
    dr, dc = corner  # (0, 0) = SW vertex, (1, 1) = NE vertex of the cell
    vr, vc = r + dr, c + dc  # the vertex; it touches cells (vr-1|vr, vc-1|vc)
    around = {}
    for rr in (vr - 1, vr):
        for cc in (vc - 1, vc):
            if 0 <= rr < values.shape[0] and 0 <= cc < values.shape[1]:
                if np.isfinite(values[rr, cc]):
                    around[(rr, cc)] = values[rr, cc]
    opposite = (2 * vr - 1 - r, 2 * vc - 1 - c)
    if len(around) == 2 and opposite in around:
        return values[r, c]  # a diagonal pinch: no mixing
    return float(np.mean(list(around.values())))


def test_corner_values_follow_the_rule_and_interpolant_is_continuous():
    rng = np.random.default_rng(7)
    grid = OccupancyGrid(rng.random((12, 15)) < 0.3, 0.5, (1.0, 2.0))
    cells = np.argwhere(~grid.occupied)
    nf = navigation_function(grid, grid.cell_center(*cells[0]))
    reach = np.argwhere(np.isfinite(nf.values))
    for r, c in reach:
        for k, corner in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            assert nf.corners[k, r, c] == pytest.approx(_vertex_reference(nf.values, r, c, corner))
    # continuity across every edge shared by two reachable cells
    x0, y0 = grid.origin_xy
    for r, c in reach:
        if c + 1 < grid.cols and np.isfinite(nf.values[r, c + 1]):
            t = rng.random()
            x = x0 + (c + 1) * 0.5
            y = y0 + (r + t) * 0.5
            left = nf.value(np.array([x - 1e-9, y]))
            right = nf.value(np.array([x + 1e-9, y]))
            assert left == pytest.approx(right, abs=1e-7)
    assert np.isfinite(nf.filled).all()
    fin = np.isfinite(nf.values)
    np.testing.assert_array_equal(nf.filled[fin], nf.values[fin])
    # at a centre the interpolant is the mean of the corners, each a mean of the cell
    # itself and cells whose path lengths differ from its by at most h, h and 2h: <= h
    xy = grid.cell_center(reach[:, 0], reach[:, 1])
    assert np.max(np.abs(nf.value(xy) - nf.values[fin])) <= 0.5 + 1e-12


def test_gradient_matches_finite_differences(room_nf):
    nf = room_nf
    rng = np.random.default_rng(3)
    xy = rng.uniform(1.0, 63.0, (400, 2))
    eps = 1e-6
    g = nf.gradient(xy)
    fd = np.stack([(nf.value(xy + eps * e) - nf.value(xy - eps * e)) / (2 * eps)
                   for e in np.eye(2)], axis=-1)
    # away from the cell-centre lines where the bilinear gradient jumps
    frac = np.abs(((xy - 0.5) % 1.0) - 0.5)
    smooth = (np.abs(frac - 0.5) > 1e-3).all(axis=1)
    np.testing.assert_allclose(g[smooth], fd[smooth], rtol=0, atol=1e-5)


def test_max_gradient_norm_is_a_true_max(room_nf):
    nf = room_nf
    rng = np.random.default_rng(4)
    fin = np.argwhere(np.isfinite(nf.values))
    cells = fin[rng.integers(len(fin), size=20000)]
    xy = nf._grid().cell_center(cells[:, 0], cells[:, 1]) + rng.uniform(-0.5, 0.5, (20000, 2))
    sampled = np.linalg.norm(nf.gradient(xy), axis=-1)
    m = nf.max_gradient_norm()
    assert sampled.max() <= m + 1e-9
    # attained at a corner of some reachable cell: probe just inside every corner
    centres = nf._grid().cell_center(fin[:, 0], fin[:, 1])
    probes = np.concatenate([centres + (0.5 - 1e-7) * np.array(d)
                             for d in ((1, 1), (1, -1), (-1, 1), (-1, -1))])
    assert np.linalg.norm(nf.gradient(probes), axis=-1).max() == pytest.approx(m, rel=1e-5)


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.name)
def test_gradient_bounded_on_every_map(path):
    # thin walls separate values hundreds of metres apart; corner values never mix
    # across them, so the slope stays that of a distance function near obstacles
    # (measured max 2.24 = √5 on these maps, 1.21 in open space)
    grid, goal = shared_map_and_goal(path)
    for metric in ("octile", "euclidean"):
        assert navigation_function(grid, goal, metric=metric).max_gradient_norm() <= 2.25


def test_gradient_norm_about_one_in_open_space():
    grid = OccupancyGrid(np.zeros((60, 60), bool), 0.1)
    # octile's own slope is 1 to 1/cos(22.5°) ≈ 1.08; corner averaging bends it a little
    bounds = {"octile": (0.75, 1.25), "euclidean": (0.85, 1.1)}
    for metric, (lo, hi) in bounds.items():
        nf = navigation_function(grid, (3.0, 3.0), metric=metric)
        rng = np.random.default_rng(0)
        xy = rng.uniform(0.2, 5.8, (2000, 2))
        far = np.linalg.norm(xy - 3.0, axis=1) > 0.5
        norms = np.linalg.norm(nf.gradient(xy[far]), axis=-1)
        assert lo < norms.min() and norms.max() < hi
        assert nf.max_gradient_norm() <= 1.25


def test_casadi_bspline_from_interpolant_data(room_nf):
    casadi = pytest.importorskip("casadi")
    x, y, v = room_nf.interpolant_data()
    assert v.shape == (x.size, y.size) and np.isfinite(v).all()
    f = casadi.interpolant("nf", "bspline", [x, y], v.ravel(order="F"))
    pts = np.array([[10.5, 20.5], [40.5, 3.5], [60.5, 60.5]])
    got = np.array([float(f(p)) for p in pts])
    x_i = np.searchsorted(x, pts[:, 0])
    y_i = np.searchsorted(y, pts[:, 1])
    np.testing.assert_allclose(got, room_nf.filled[y_i, x_i], rtol=0, atol=1e-6)


# --- incremental update ------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(25))
def test_update_equals_recompute_random(seed, kernel):
    rng = np.random.default_rng(100 + seed)
    rows, cols = rng.integers(2, 16, 2)
    occ = rng.random((rows, cols)) < 0.25
    # The goal's cell is free by construction, so every seed tests an update.
    goal_rc = (int(rng.integers(rows)), int(rng.integers(cols)))
    occ[goal_rc] = False
    grid = OccupancyGrid(occ, 1.0)
    nf = navigation_function(grid, grid.cell_center(*goal_rc))
    for _ in range(6):
        cr, cc = rng.integers(0, rows, 3), rng.integers(0, cols, 3)
        free = nf.free.copy()
        free[cr, cc] = rng.random(3) < 0.5
        free[goal_rc] = True
        nf = nf.update(free, cr, cc)
        full = navigation_function(grid, grid.cell_center(*goal_rc), free=free)
        np.testing.assert_array_equal(nf.values, full.values)  # bit for bit


def test_update_on_a_real_map_equals_recompute(kernel):
    grid = load_map(MAI / "maze512-32-9.map")
    nf = navigation_function(grid, (100.5, 100.5))
    free = nf.free.copy()
    rr, cc = np.meshgrid(np.arange(300, 306), np.arange(200, 240), indexing="ij")
    free[rr, cc] = ~free[rr, cc]
    up = nf.update(free, rr.ravel(), cc.ravel())
    full = navigation_function(grid, (100.5, 100.5), free=free)
    np.testing.assert_array_equal(up.values, full.values)


def test_update_uses_the_listed_cells_and_verify_catches_unlisted(room_nf):
    """One contract with LeaderObstacleMap.update: validate the list, then use it."""
    free = room_nf.free.copy()
    free[5, 5] = ~free[5, 5]
    free[40, 33] = ~free[40, 33]
    full = navigation_function(room_nf._grid(), room_nf.goal_xy, free=free)
    # The right list, with duplicates and an unchanged cell: equal to a recompute.
    up = room_nf.update(free, [5, 6, 40, 5], [5, 6, 33, 5], verify=True)
    np.testing.assert_array_equal(up.values, full.values)
    # A wrong list is refused under verify, and is not silently repaired without it.
    with pytest.raises(MapError, match="2 changed cells not in the list"):
        room_nf.update(free, [6], [6], verify=True)
    assert room_nf.update(free, [6], [6]) is room_nf
    assert room_nf.update(room_nf.free, [], []) is room_nf
    with pytest.raises(MapError):
        room_nf.update(free, [70], [3])
    with pytest.raises(MapError):
        room_nf.update(free[:-1], [1], [1])
    with pytest.raises(MapError):
        room_nf.update(free, [1, 2], [1])
    with pytest.raises(MapError):
        room_nf.update(free, ["a"], [1])


def test_flo_and_nf_updates_follow_one_contract(room_nf):
    """The same calls on both maps: the same acceptance, refusals and laziness."""
    from formopt.flo import Disc, leader_obstacles

    grid = room_nf._grid()
    flo = leader_obstacles(grid, [Disc((0.0, 0.0), 0.3)])
    occ = grid.occupied.copy()
    occ[40, 33] = ~occ[40, 33]
    new = grid.with_cells(occupied=occ)
    free = room_nf.free.copy()
    free[40, 33] = ~free[40, 33]
    for upd, target in ((flo.update, new), (room_nf.update, free)):
        upd(target, [40], [33], verify=True)                       # listed: accepted
        with pytest.raises(MapError, match="not in the list"):
            upd(target, [1], [1], verify=True)                     # unlisted: caught
        with pytest.raises(MapError):
            upd(target, [10_000], [0])                             # outside: refused
    assert flo.update(grid, [40], [33]).blocked is flo.blocked     # nothing changed
    assert room_nf.update(room_nf.free, [40], [33]) is room_nf


# --- bad input -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "goal,kwargs",
    [((-1.0, 0.5), {}), ((0.5, 99.0), {}), ((2.5, 0.5), {}), ((np.nan, 0.5), {}),
     ((0.5, 0.5), {"free": np.zeros((2, 4), bool)}), ((1, 2, 3), {})],
    ids=["left of map", "above map", "in obstacle", "nan", "not free (FLO)", "three numbers"],
)
def test_bad_goal_is_infeasible(goal, kwargs):
    occ = np.zeros((2, 4), bool)
    occ[:, 2] = True
    grid = OccupancyGrid(occ, 1.0)
    with pytest.raises(InfeasibleError) as info:
        navigation_function(grid, goal, **kwargs)
    assert "\n" not in str(info.value) and "expected" in str(info.value)


def test_octile_distance_rejects_a_bad_goal_cell():
    free = np.ones((3, 3), bool)
    free[1, 1] = False
    for rc in ((1, 1), (3, 0), (-1, 2)):
        with pytest.raises(InfeasibleError):
            octile_distance(free, rc)


def test_bad_metric_and_free_shape():
    grid = OccupancyGrid(np.zeros((2, 2), bool), 1.0)
    with pytest.raises(MapError):
        navigation_function(grid, (0.5, 0.5), metric="manhattan")
    with pytest.raises(MapError):
        navigation_function(grid, (0.5, 0.5), free=np.ones((3, 3), bool))


# --- command line ----------------------------------------------------------------------
def test_cli_json_and_npz(tmp_path, capsys):
    m = str(MAI / "arena.map")
    out = tmp_path / "nf.npz"
    assert main(["navfn", m, "--goal", "5.5", "37.5", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"rows", "cols", "reachable_cells", "compute_s"}
    with np.load(out) as z:
        assert set(z.files) == {"nf", "resolution", "origin"}
        nf = z["nf"]
        assert nf.shape == (data["rows"], data["cols"]) == (49, 49)
        assert int(np.isfinite(nf).sum()) == data["reachable_cells"]
    grid = load_map(m)
    np.testing.assert_array_equal(nf, navigation_function(grid, (5.5, 37.5)).values)
    assert data["compute_s"] > 0


def test_cli_png_and_refuses_overwrite(tmp_path, capsys):
    m = str(DATA / "ros" / "turtlebot3_world" / "map.yaml")
    out = tmp_path / "nf.png"
    assert main(["navfn", m, "--goal", "-2", "-0.5", "--metric", "euclidean",
                 "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"
    assert main(["navfn", m, "--goal", "-2", "-0.5", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("argv_goal", [["0.5", "0.5"], ["-5", "3"]], ids=["obstacle", "outside"])
def test_cli_bad_goal_exits_2(argv_goal, capsys):
    code = main(["navfn", str(MAI / "arena.map"), "--goal", *argv_goal])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "goal" in err


def test_cli_bad_map_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text("image: x.pgm\n")
    assert main(["navfn", str(p), "--goal", "0", "0"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


# --- over a formation's FLO ------------------------------------------------------------
def _paper_flo(grid):
    from formopt.flo import Disc, leader_obstacles

    regions = (Disc((0.0, 0.0), 0.2), Disc((-1.5, 0.75), 0.35), Disc((-1.5, -0.75), 0.35))
    return leader_obstacles(grid, regions)


@pytest.mark.parametrize("name", ["turtlebot3_world/map.yaml", "nav2_depot/depot.yaml"])
@pytest.mark.parametrize("metric", ["octile", "euclidean"])
def test_no_local_minima_over_a_flo(name, metric):
    grid = load_map(DATA / "ros" / name)
    flo = _paper_flo(grid)
    cells = np.argwhere(flo.free & ~grid.unknown)
    goal = grid.cell_center(*cells[len(cells) // 2])
    nf = navigation_function(grid, goal, free=flo.free, metric=metric)
    assert _local_minima(nf, eight=metric == "octile") == 0
    assert not np.isfinite(nf.values[flo.blocked]).any()  # never inside the FLO


def test_cli_with_formation_and_goal_in_flo(tmp_path, capsys):
    examples = Path(__file__).resolve().parent.parent / "examples"
    formation = examples / "paper_triangle.toml"
    m = str(examples / "maps" / "paper.yaml")
    if not formation.exists() or not Path(m).exists():
        pytest.skip("paper example not in this checkout")
    out = tmp_path / "nf.npz"
    argv = ["navfn", m, "--goal", "13", "5", "--formation", str(formation)]
    assert main([*argv, "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    with np.load(out) as z:
        nf_flo = z["nf"]
    plain = navigation_function(load_map(m), (13, 5)).values
    # the FLO removes cells, so fewer reach the goal and none gets shorter
    assert 0 < data["reachable_cells"] < int(np.isfinite(plain).sum())
    fin = np.isfinite(nf_flo)
    assert (nf_flo[fin] >= plain[fin] - 1e-12).all()
    # a free map cell next to a wall lies in the FLO: exit 2, one line naming the FLO
    grid = load_map(m)
    r, c = np.argwhere(grid.occupied & ~np.roll(grid.occupied, -1, axis=1))[5]
    assert not grid.occupied[r, c + 1]
    x, y = grid.cell_center(r, c + 1)
    assert main(["navfn", m, "--goal", str(x), str(y), "--formation", str(formation)]) == 2
    err = capsys.readouterr().err
    assert "FLO" in err and err.count("\n") == 1


@pytest.mark.slow
@pytest.mark.parametrize("metric", ["octile", "euclidean"])
def test_no_local_minima_on_the_warehouse_when_present(metric):
    path = Path(__file__).resolve().parents[2] / "shared/data/ros/nav2_sandbox_warehouse"
    if not (path / "warehouse.yaml").exists():
        pytest.skip("../shared/data not beside the repository")
    grid = load_map(path / "warehouse.yaml")
    nf = navigation_function(grid, (0.0, 0.0), metric=metric)
    assert _local_minima(nf, eight=metric == "octile") == 0
    assert np.isfinite(nf.values).sum() > 1_000_000


def test_cli_plain_png_needs_resolution(tmp_path, capsys):
    from PIL import Image

    img = np.full((20, 30), 255, dtype=np.uint8)
    img[5:15, 10] = 0  # a wall, image row 0 = top
    Image.fromarray(img).save(tmp_path / "m.png")
    m = str(tmp_path / "m.png")
    assert main(["navfn", m, "--goal", "0.25", "0.25"]) == 2
    assert "resolution" in capsys.readouterr().err
    assert main(["navfn", m, "--goal", "0.25", "0.25", "--resolution", "0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reachable_cells"] == 20 * 30 - 10
