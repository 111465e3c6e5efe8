"""Write the maps of the rotation examples (issue 12): ``python make_rotation_maps.py``.

``corridor_turn.npz``: two rooms (0.1 m cells, 10 x 6 m) joined by a 1.8 m wide, 2.4 m
long corridor: a line abreast (3.8 m wide) must turn into a column to pass.
``shrink_gap.npz``: a 11 x 6 m room split by a wall with a 2 m gap: the triangle
(2.14 m wide with its regions) must shrink to pass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formopt.grid import OccupancyGrid, save_npz

HERE = Path(__file__).resolve().parent


def corridor_turn() -> OccupancyGrid:
    occ = np.zeros((60, 100), dtype=bool)
    occ[:, 38:62] = True
    occ[21:39, 38:62] = False
    return OccupancyGrid(occ, 0.1)


def shrink_gap() -> OccupancyGrid:
    occ = np.zeros((60, 110), dtype=bool)
    occ[:, 50:54] = True
    occ[20:40, 50:54] = False
    return OccupancyGrid(occ, 0.1)


if __name__ == "__main__":
    save_npz(HERE / "corridor_turn.npz", corridor_turn())
    save_npz(HERE / "shrink_gap.npz", shrink_gap())
    print("wrote", HERE / "corridor_turn.npz", HERE / "shrink_gap.npz")
