"""Speed of formopt.flo against convolution baselines run in the same process.

Usage: ``python benchmarks/flo.py [--quick] [--wall] [--update-against REV]``

Maps: a 1000 x 1000 random map (boxes, walls and scattered cells; at 0.05 m and at
0.03 m cells) and the ROS warehouse map (1674 x 1006, 0.03 m). Formation: the paper's
triangle plus a fourth robot behind, 4 discs with radii 0.2-0.5 m and offsets up to
3 m (``FORMATION`` below).

Baselines, each computing the same exact FLO (checked cell for cell):

(a) direct convolution as the paper did with Matlab's ``conv2``:
    ``scipy.signal.convolve2d`` of the occupancy (padded with occupied space) with
    (a1) the paper's single kernel, the union of all robots' exact cell kernels placed
    at their offsets, and (a2) each robot's compact exact kernel, then shifted.
    Too slow for the full maps, so timed on a crop of ``CROP`` x ``CROP`` leader cells
    and scaled by area (convolve2d's cost is proportional to the output area).
(b) ``scipy.signal.fftconvolve`` on the full map, (b1) per robot compact kernel,
    (b2) the single union kernel.

Incremental: a 1 m x 1 m patch of the warehouse changes (33 x 33 cells); time
``LeaderObstacleMap.update`` against a full recompute. ``--update-against REV`` only
compares the update of git revision REV's ``formopt/flo.py`` with today's, both as
ratios to today's full recompute (medians, interleaved).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import signal

from formopt.flo import Disc, leader_obstacles
from formopt.grid import OccupancyGrid, load_map

WAREHOUSE = Path("/work/shared/data/ros/nav2_sandbox_warehouse/warehouse.yaml")
FORMATION = (
    Disc((0.0, 0.0), 0.2),  # leader: body only
    Disc((-1.5, 0.75), 0.35),  # paper triangle, UR + body
    Disc((-1.5, -0.75), 0.35),
    Disc((-3.0, 0.0), 0.5),  # fourth robot, larger region (two edges from the leader)
)
CROP = 128


# The machine is shared: CPU time of this (single-threaded) process is far less
# sensitive to other jobs than wall time. ``--wall`` switches to wall-clock time.
_CLOCK = time.process_time


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = _CLOCK()
        out = fn()
        best = min(best, _CLOCK() - t0)
    return best, out


def _kernels(h: float):
    """Per robot ``(mask, r0, c0)`` and the union kernel of the paper."""
    ks = [d.cell_spans(h).mask() for d in FORMATION]
    r0 = min(k[1] for k in ks)
    c0 = min(k[2] for k in ks)
    r1 = max(k[1] + k[0].shape[0] for k in ks)
    c1 = max(k[2] + k[0].shape[1] for k in ks)
    union = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    for m, kr, kc in ks:
        union[kr - r0 : kr - r0 + m.shape[0], kc - c0 : kc - c0 + m.shape[1]] |= m
    return ks, (union, r0, c0)


def _conv_flo(conv, padded, pad, shape, kernels, box=None):
    """FLO by convolution: blocked(a, b) = sum_K src(a + dr, b + dc) > 0 (correlation)."""
    rows, cols = shape
    a0, b0, n_r, n_c = box if box is not None else (0, 0, rows, cols)
    out = np.zeros((n_r, n_c), dtype=bool)
    for mask, r0, c0 in kernels:
        sub = padded[
            pad + r0 + a0 : pad + r0 + a0 + n_r + mask.shape[0] - 1,
            pad + c0 + b0 : pad + c0 + b0 + n_c + mask.shape[1] - 1,
        ].astype(np.float64)
        val = conv(sub, mask[::-1, ::-1].astype(np.float64), mode="valid")
        out |= val > 0.5
    return out


def bench(name: str, grid: OccupancyGrid, repeat: int) -> None:
    h = grid.resolution_m
    rows, cols = grid.shape
    print(f"\n== {name}: {rows} x {cols} cells at {h} m, {len(FORMATION)} robots ==")
    t_ours, flo = _best(lambda: leader_obstacles(grid, FORMATION), repeat)
    ks, union = _kernels(h)
    sizes = ", ".join(f"{m.shape[0]}x{m.shape[1]}" for m, _, _ in ks)
    print(f"kernels per robot: {sizes}; union kernel (paper): {union[0].shape}")
    print(f"formopt.flo (row spans)          {t_ours * 1e3:9.1f} ms")

    src = grid.occupied | grid.unknown
    pad = max(max(abs(r0), abs(r0 + m.shape[0]), abs(c0), abs(c0 + m.shape[1])) for m, r0, c0 in ks)
    pad += 2
    padded = np.pad(src, pad, constant_values=True)
    shape = (rows, cols)

    # (a) direct convolution on a crop in the middle of the map, scaled by area.
    box = (rows // 2 - CROP // 2, cols // 2 - CROP // 2, CROP, CROP)
    scale = rows * cols / (CROP * CROP)
    ref_crop = flo.blocked[box[0] : box[0] + CROP, box[1] : box[1] + CROP]
    results = {}
    for label, kern in (("a1 convolve2d, union kernel", [union]), ("a2 convolve2d, per robot", ks)):
        t, out = _best(
            lambda kern=kern: _conv_flo(signal.convolve2d, padded, pad, shape, kern, box), 3
        )
        assert np.array_equal(out, ref_crop), f"{label} disagrees with formopt.flo"
        results[label] = t * scale
        print(
            f"{label:32s} {t * scale * 1e3:9.1f} ms  (crop {CROP}x{CROP} x {scale:.0f}, same cells)"
        )
    for label, kern in (
        ("b1 fftconvolve, per robot", ks),
        ("b2 fftconvolve, union kernel", [union]),
    ):
        t, out = _best(
            lambda kern=kern: _conv_flo(signal.fftconvolve, padded, pad, shape, kern), repeat
        )
        assert np.array_equal(out, flo.blocked), f"{label} disagrees with formopt.flo"
        results[label] = t
        print(f"{label:32s} {t * 1e3:9.1f} ms  (full map, same cells)")
    a = min(results[k] for k in results if k.startswith("a"))
    b = min(results[k] for k in results if k.startswith("b"))
    print(f"speed-up vs best direct convolution (a): {a / t_ours:8.0f}x   (target >= 1000x)")
    print(f"time / best fftconvolve (b):             {t_ours / b:8.3f}    (target <= 0.5)")
    for k, v in results.items():
        print(f"   ratio ours / {k:30s} {t_ours / v:.4f}")


def bench_update(grid: OccupancyGrid, repeat: int, regions=FORMATION, label="") -> None:
    h = grid.resolution_m
    n = int(round(1.0 / h))
    rows, cols = grid.shape
    rng = np.random.default_rng(0)
    flo = leader_obstacles(grid, regions)
    r0, c0 = rows // 2, cols // 3
    occ = np.array(grid.occupied)
    unk = np.array(grid.unknown)
    occ[r0 : r0 + n, c0 : c0 + n] = rng.random((n, n)) < 0.3
    unk[r0 : r0 + n, c0 : c0 + n] = False
    new = grid.with_cells(occ, unk)
    rr, cc = np.mgrid[r0 : r0 + n, c0 : c0 + n]
    rr, cc = rr.ravel(), cc.ravel()
    # Interleaved, so both see the same machine load; best of each.
    t_inc = t_full = np.inf
    for _ in range(max(repeat, 3) * 3):
        t, upd = _best(lambda: flo.update(new, rr, cc), 5)
        t_inc = min(t_inc, t)
        t, full = _best(lambda: leader_obstacles(new, regions), 1)
        t_full = min(t_full, t)
    assert np.array_equal(upd.blocked, full.blocked), "update differs from a recompute"
    # The reverse change (the patch's obstacles removed again), as a sensor clearing space.
    back = upd
    t_back = np.inf
    for _ in range(max(repeat, 3) * 3):
        t, out = _best(lambda: back.update(grid, rr, cc), 5)
        t_back = min(t_back, t)
    assert np.array_equal(out.blocked, flo.blocked), "reverse update differs from the original"
    print(f"\n== incremental update, {n} x {n} cells (1 m^2) changed on the warehouse{label} ==")
    print(
        f"update {t_inc * 1e3:.2f} ms, full recompute {t_full * 1e3:.1f} ms: "
        f"{t_full / t_inc:.1f}x faster (target >= 20x); equal to the recompute"
    )
    print(
        f"reverse update (obstacles removed) {t_back * 1e3:.2f} ms: {t_full / t_back:.1f}x faster "
        f"than the recompute; equal to the original map's FLO"
    )


def update_against(rev: str, grid: OccupancyGrid, rounds: int = 40) -> None:
    """Median update time of ``rev``'s formopt/flo.py and of today's, same process."""
    import importlib.util
    import subprocess
    import sys
    import tempfile

    import formopt.flo as now

    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(
        ["git", "show", f"{rev}:formopt/flo.py"], cwd=root, check=True, capture_output=True
    ).stdout
    with tempfile.NamedTemporaryFile("wb", suffix=".py", delete=False) as f:
        f.write(text)
    spec = importlib.util.spec_from_file_location("flo_then", f.name)
    then = importlib.util.module_from_spec(spec)
    sys.modules["flo_then"] = then
    spec.loader.exec_module(then)
    Path(f.name).unlink()
    n = int(round(1.0 / grid.resolution_m))
    rows, cols = grid.shape
    rng = np.random.default_rng(0)
    r0, c0 = rows // 2, cols // 3
    occ, unk = np.array(grid.occupied), np.array(grid.unknown)
    occ[r0 : r0 + n, c0 : c0 + n] = rng.random((n, n)) < 0.3
    unk[r0 : r0 + n, c0 : c0 + n] = False
    new = grid.with_cells(occ, unk)
    rr, cc = (m.ravel() for m in np.mgrid[r0 : r0 + n, c0 : c0 + n])
    for label, a, b in (("add", grid, new), ("clear", new, grid)):
        maps = [
            mod.leader_obstacles(a, [mod.Disc(d.center, d.radius) for d in FORMATION])
            for mod in (then, now)
        ]
        ref = now.leader_obstacles(b, FORMATION).blocked
        assert all(np.array_equal(m.update(b, rr, cc).blocked, ref) for m in maps)
        t = np.empty((3, rounds))
        for i in range(rounds):
            for j, m in enumerate(maps):
                t0 = _CLOCK()
                for _ in range(10):
                    m.update(b, rr, cc)
                t[j, i] = (_CLOCK() - t0) / 10
            t0 = _CLOCK()
            now.leader_obstacles(b, FORMATION)
            t[2, i] = _CLOCK() - t0
        u_then, u_now, full = np.median(t, axis=1)
        print(
            f"{label}: full {full * 1e3:.2f} ms | {rev} update {u_then * 1e3:.3f} ms = "
            f"{full / u_then:.1f}x | now {u_now * 1e3:.3f} ms = {full / u_now:.1f}x"
        )


def random_map(rng: np.random.Generator, n: int = 1000, h: float = 0.05) -> OccupancyGrid:
    occ = rng.random((n, n)) < 0.002
    for _ in range(150):  # boxes and walls
        r, c = rng.integers(0, n, 2)
        hr, wc = rng.integers(2, 40, 2)
        occ[r : r + hr, c : c + wc] = True
    return OccupancyGrid(occ, h, (0.0, 0.0))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one repetition each")
    p.add_argument("--wall", action="store_true", help="time wall clock, not process CPU time")
    p.add_argument(
        "--update-against", metavar="REV", help="only compare the update with git revision REV"
    )
    args = p.parse_args()
    global _CLOCK
    if args.wall:
        _CLOCK = time.perf_counter
    print(f"clock: {'wall (perf_counter)' if args.wall else 'process CPU time (process_time)'}")
    if args.update_against:
        update_against(args.update_against, load_map(WAREHOUSE))
        return
    repeat = 1 if args.quick else 3
    bench("random 1000 x 1000", random_map(np.random.default_rng(1), h=0.05), repeat)
    bench("random 1000 x 1000", random_map(np.random.default_rng(1), h=0.03), repeat)
    warehouse = load_map(WAREHOUSE)
    bench("warehouse", warehouse, repeat)
    bench_update(warehouse, repeat)
    # The project's example formation, with its exact certificate (smaller regions).
    from formopt.certify import certify
    from formopt.flo import regions_from_certificate
    from formopt.formation import load_formation

    triangle = Path(__file__).resolve().parents[1] / "examples" / "paper_triangle.toml"
    regions = regions_from_certificate(certify(load_formation(triangle), method="exact"))
    radii = ", ".join(f"{r.radius:.3f}" for r in regions)
    bench_update(warehouse, repeat, regions, f", paper triangle (exact, radii {radii} m)")


if __name__ == "__main__":
    main()
