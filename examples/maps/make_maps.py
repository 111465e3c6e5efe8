"""Regenerate the small synthetic maps of the examples (deterministic).

    python examples/maps/make_maps.py

``u_trap.npz``: a 10 × 8 m room (0.1 m cells) with a U-shaped trap opening towards the
start, the goal behind it: a greedy planner drives into the U and stays there.
``clutter.npz``: a 16 × 10 m room (0.1 m cells) with seeded random square pillars,
kept clear around the start and the goal, for the sensing example.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formopt.grid import OccupancyGrid, save_npz

HERE = Path(__file__).resolve().parent
H = 0.1


def _walls(rows: int, cols: int) -> np.ndarray:
    occ = np.zeros((rows, cols), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def _box(occ: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> None:
    occ[int(round(y0 / H)) : int(round(y1 / H)), int(round(x0 / H)) : int(round(x1 / H))] = True


def u_trap() -> OccupancyGrid:
    occ = _walls(80, 100)
    _box(occ, 6.0, 6.3, 2.0, 6.0)   # back of the U, facing the start
    _box(occ, 4.0, 6.3, 2.0, 2.3)   # lower arm
    _box(occ, 4.0, 6.3, 5.7, 6.0)   # upper arm
    return OccupancyGrid(occ, H, (0.0, 0.0))


def clutter(seed: int = 3) -> OccupancyGrid:
    occ = _walls(100, 160)
    rng = np.random.default_rng(seed)
    keep_clear = [(2.0, 5.0), (14.0, 5.0)]
    placed = 0
    while placed < 14:
        x, y = rng.uniform(3.5, 12.5), rng.uniform(1.0, 9.0)
        s = rng.uniform(0.3, 0.8)
        if any(np.hypot(x - cx, y - cy) < 2.5 for cx, cy in keep_clear):
            continue
        _box(occ, x, x + s, y, y + s)
        placed += 1
    return OccupancyGrid(occ, H, (0.0, 0.0))


if __name__ == "__main__":
    save_npz(HERE / "u_trap.npz", u_trap())
    save_npz(HERE / "clutter.npz", clutter())
    print("wrote", HERE / "u_trap.npz", HERE / "clutter.npz")
