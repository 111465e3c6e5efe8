"""The paper's Section IV example as data: obstacle set, formation, scenario.

One definition serves ``formopt paper`` (which must work from an installed package,
without the repository's ``examples/``) and the files in ``examples/``: those are
written by :func:`write_inputs` and a test checks they are byte-identical.

The obstacle set follows the paper's Fig. 4 and text (14 × 8 m, x in [0, 14],
y in [1, 8], 0.1 m cells): a wall at x ≈ 5.4 with a **double passage** either side of
a small pillar at (5.4, 5); the leader can only pass when both followers (1.5 m
behind, ±0.75 m) go through the two openings at once, which turns the double passage
into a **single slot at (7, 5)** of the FLO. An obstacle at x ≈ 9.3–10.3, y = 5 puts a
**ridge of the NF at (8–9, 5)** (going above or below it is equally long). Two small
blocks at the map's edges add texture without closing a route.

The leader starts at (2.5, 3) so that the whole formation starts close to (1, 3) as in
Fig. 7 (the followers at (1, 2.25) and (1, 3.75)); a leader at (1, 3) would put its
followers off the map, which counts as occupied.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formopt.grid import OccupancyGrid

__all__ = [
    "RESOLUTION_M",
    "ORIGIN_XY",
    "SIZE_M",
    "OBSTACLES",
    "START",
    "GOAL",
    "SLOT_XY",
    "RIDGE_X",
    "FORMATION_TOML",
    "SCENARIO_TOML",
    "MAP_YAML",
    "paper_grid",
    "pgm_bytes",
    "write_inputs",
]

RESOLUTION_M = 0.1
ORIGIN_XY = (0.0, 1.0)
SIZE_M = (14.0, 7.0)
# (x_min, x_max, y_min, y_max), m; edges on the 0.1 m cell lines.
OBSTACLES: tuple[tuple[float, float, float, float], ...] = (
    (5.2, 5.6, 1.0, 3.4),    # wall, lower part
    (5.2, 5.6, 4.9, 5.1),    # pillar between the two openings (the obstacle at (5, 5))
    (5.2, 5.6, 6.6, 8.0),    # wall, upper part
    (9.3, 10.3, 4.8, 5.2),   # the obstacle the NF ridge at (8-9, 5) decides about
    (2.0, 3.0, 6.8, 8.0),    # texture: a block at the top edge
    (8.0, 9.0, 1.0, 1.6),    # texture: a block at the bottom edge
)
START = (2.5, 3.0)
GOAL = (13.0, 5.0)
SLOT_XY = (7.0, 5.0)
RIDGE_X = (8.0, 9.0)

FORMATION_TOML = """\
# The triangle of Ögren & Leonard, Example 2.10: kp = kd = 1, disturbance 1/24 m/s^2.
# The paper's Lyapunov bound gives 3/8 m; `formopt certify` (exact) gives ~0.058 m.
# Broadcast mode: the leader's command is fed forward to all robots (Remark 2.6), so
# only the bounded errors w_i disturb the formation, as in the paper's example.
mode = "broadcast"
leader_accel_max = 0.5

[[robots]]
name = "leader"
body_radius = 0.1
disturbance = 0.0

[[robots]]
name = "left"
parent = "leader"
offset = [-1.5, 0.75]
kp = 1.0
kd = 1.0
disturbance = 0.0416666666666667
body_radius = 0.1

[[robots]]
name = "right"
parent = "leader"
offset = [-1.5, -0.75]
kp = 1.0
kd = 1.0
disturbance = 0.0416666666666667
body_radius = 0.1
"""

SCENARIO_TOML = f"""\
# Ögren & Leonard (ICRA 2003), Section IV: the triangle of Example 2.10 through the
# 14 x 8 m obstacle set after Fig. 4. Written by formopt.paper.write_inputs; the
# command `formopt paper` reproduces the whole section from the same definition.
map = "maps/paper.yaml"
# The leader; its followers start 1.5 m behind it, close to (1, 3) as in Fig. 7.
start = [{START[0]}, {START[1]}]
goal = [{GOAL[0]}, {GOAL[1]}]
formation = "paper_triangle.toml"
duration_s = 90.0
dt_s = 0.01

[planner]
kind = "discrete"
control_period_s = 0.1
speed_max = 1.0
kp = 1.0

[disturbance]
model = "none"        # the paper's simulation sets the disturbances to zero

[certify]
method = "paper"      # the paper's Lyapunov bound, 3/8 m; "exact" certifies ~0.058 m
"""

MAP_YAML = f"""\
image: paper.pgm
mode: trinary
resolution: {RESOLUTION_M}
origin: [{ORIGIN_XY[0]}, {ORIGIN_XY[1]}, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
"""


def paper_grid() -> OccupancyGrid:
    """The obstacle set O of the paper's Fig. 4 as an :class:`OccupancyGrid`."""
    h = RESOLUTION_M
    cols, rows = round(SIZE_M[0] / h), round(SIZE_M[1] / h)
    occ = np.zeros((rows, cols), dtype=bool)
    x0, y0 = ORIGIN_XY
    for xa, xb, ya, yb in OBSTACLES:
        occ[round((ya - y0) / h): round((yb - y0) / h),
            round((xa - x0) / h): round((xb - x0) / h)] = True
    return OccupancyGrid(occ, h, ORIGIN_XY)


def pgm_bytes(grid: OccupancyGrid) -> bytes:
    """Binary PGM (P5) of a known grid, map_server trinary: 254 free, 0 occupied.

    Image row 0 is the top of the map, so the grid's rows are flipped.
    """
    img = np.where(grid.occupied[::-1], 0, 254).astype(np.uint8)
    header = f"P5\n{grid.cols} {grid.rows}\n255\n".encode("ascii")
    return header + img.tobytes()


def write_inputs(directory: str | Path) -> dict[str, Path]:
    """Write ``paper.toml``, ``paper_triangle.toml`` and ``maps/paper.{yaml,pgm}``.

    Returns the written paths by role (``scenario``, ``formation``, ``map_yaml``,
    ``map_pgm``). Existing files are replaced: callers decide whether that is allowed.
    """
    out = Path(directory)
    (out / "maps").mkdir(parents=True, exist_ok=True)
    paths = {
        "scenario": out / "paper.toml",
        "formation": out / "paper_triangle.toml",
        "map_yaml": out / "maps" / "paper.yaml",
        "map_pgm": out / "maps" / "paper.pgm",
    }
    paths["scenario"].write_text(SCENARIO_TOML, encoding="utf-8")
    paths["formation"].write_text(FORMATION_TOML, encoding="utf-8")
    paths["map_yaml"].write_text(MAP_YAML, encoding="utf-8")
    paths["map_pgm"].write_bytes(pgm_bytes(paper_grid()))
    return paths
