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

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    "RIDGE_Y_RANGE",
    "FORMATION_TOML",
    "SCENARIO_TOML",
    "MAP_YAML",
    "paper_grid",
    "pgm_bytes",
    "write_inputs",
    "PASSAGE_X",
    "free_intervals",
    "ridge_y",
    "single_slot_y",
    "passage_claim",
    "gains_text",
    "fraction_text",
    "MethodResult",
    "PaperReproduction",
    "reproduce",
]

RESOLUTION_M = 0.1
ORIGIN_XY = (0.0, 1.0)
SIZE_M = (14.0, 7.0)
# (x_min, x_max, y_min, y_max), m; edges on the 0.1 m cell lines.
OBSTACLES: tuple[tuple[float, float, float, float], ...] = (
    (5.2, 5.6, 1.0, 3.4),    # wall, lower part
    (5.2, 5.6, 4.9, 5.1),    # pillar between the two openings (the obstacle at (5, 5))
    (5.2, 5.6, 6.6, 8.0),    # wall, upper part
    (9.3, 10.3, 4.9, 5.1),   # the obstacle the NF ridge at (8-9, 5) decides about
    (2.0, 3.0, 6.8, 8.0),    # texture: a block at the top edge
    (8.0, 9.0, 1.0, 1.6),    # texture: a block at the bottom edge
)
START = (2.5, 3.0)
# The goal sits on a cell centre, where the octile NF is exactly 0, so the leader can
# come to rest on it.
GOAL = (13.05, 5.05)
SLOT_XY = (7.0, 5.0)
PASSAGE_X = 5.4          # the wall's centre line, where the double passage is
RIDGE_X = (8.0, 9.0)
RIDGE_Y_RANGE = (4.0, 6.0)  # where the report looks for the NF's ridge on its column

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
kp = 1.0              # CLF weight (DESIGN default): a_max >= (kp/2)·G, G = 1 for octile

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


# --- the reproduction ----------------------------------------------------------------
def free_intervals(free: np.ndarray, grid: OccupancyGrid,
                   x: float) -> tuple[tuple[float, float], ...]:
    """Maximal free runs ``(y_lo, y_hi)`` (cell edges, m) of the grid column containing ``x``."""
    _, col = grid.cell_of(np.array([x, grid.origin_xy[1]]))
    column = np.asarray(free, dtype=bool)[:, int(col)]
    edges = np.diff(np.concatenate(([0], column.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    y0, h = grid.origin_xy[1], grid.resolution_m
    # Rounded to 1e-9 m: cell edges, without the float noise of y0 + k·h.
    return tuple((round(float(y0 + a * h), 9), round(float(y0 + b * h), 9))
                 for a, b in zip(starts, stops, strict=True))


def ridge_y(nf_values: np.ndarray, grid: OccupancyGrid, x: float,
            y_range: tuple[float, float]) -> float | None:
    """y (m) of the highest strict local maximum of the NF on column ``x`` in ``y_range``.

    A ridge of a navigation function is where the shortest paths split: along a line
    across it, the NF has a local maximum between two descending flanks. Only cells
    with finite neighbours inside the range count; a plateau of equal maxima gives its
    centre. ``None`` when there is no such maximum.
    """
    _, col = grid.cell_of(np.array([x, grid.origin_xy[1]]))
    ys = grid.cell_center(np.arange(grid.rows), int(col))[:, 1]
    vals = np.asarray(nf_values, dtype=float)[:, int(col)]
    idx = np.flatnonzero((ys >= y_range[0]) & (ys <= y_range[1]))
    best: tuple[float, list[int]] | None = None
    k = 1
    while k < idx.size - 1:
        # Extend over a plateau of equal values, then compare with both sides.
        end = k
        while end + 1 < idx.size - 1 and vals[idx[end + 1]] == vals[idx[k]]:
            end += 1
        left, right = vals[idx[k - 1]], vals[idx[end + 1]]
        v = vals[idx[k]]
        if np.isfinite([left, v, right]).all() and v > left and v > right:
            if best is None or v > best[0]:
                best = (float(v), list(idx[k:end + 1]))
        k = end + 1
    return None if best is None else float(ys[best[1]].mean())


def single_slot_y(intervals: Sequence[tuple[float, float]]) -> float | None:
    """Centre y (m) of the only free interval of a column, ``None`` unless exactly one."""
    if len(intervals) != 1:
        return None
    lo, hi = intervals[0]
    return round(0.5 * (lo + hi), 9)


_COUNT_WORDS = {1: "single", 2: "double", 3: "triple"}


def passage_claim(grid: OccupancyGrid, flo_frees: Sequence[np.ndarray],
                  passage_x: float = PASSAGE_X, slot_x: float = SLOT_XY[0]) -> str:
    """What the FLOs make of the map's passage, as measured (e.g. Fig. 6's caption).

    Counts the free intervals of the map on the column ``passage_x`` and of each FLO
    on ``slot_x``: "the double passage becomes the single slot at (7, 5)" only when
    every FLO has one free interval there, centred on the same y.
    """
    n_map = len(free_intervals(~grid.occupied, grid, passage_x))
    word = _COUNT_WORDS.get(n_map, f"{n_map}-fold")
    slots = [free_intervals(free, grid, slot_x) for free in flo_frees]
    ys = {single_slot_y(iv) for iv in slots}
    if len(ys) == 1 and None not in ys:
        return f"the {word} passage becomes the single slot at ({slot_x:g}, {ys.pop():g})"
    counts = ", ".join(str(len(iv)) for iv in slots)
    return f"the {word} passage leaves {counts} free intervals on x = {slot_x:g}"


def gains_text(formation: Any) -> str:
    """The followers' PD gains as the report states them, e.g. ``kp = kd = 1``."""
    kp = {r.kp for r in formation.robots if not r.is_leader}
    kd = {r.kd for r in formation.robots if not r.is_leader}
    if len(kp) != 1 or len(kd) != 1:
        return "gains per robot"
    p, d = kp.pop(), kd.pop()
    return f"kp = kd = {p:g}" if p == d else f"kp = {p:g}, kd = {d:g}"


def fraction_text(x: float, max_denominator: int = 1000) -> str:
    """``x`` as a small fraction ``p/q`` when it is one to 1e-12 (``1/24``), else ``%g``."""
    from fractions import Fraction

    f = Fraction(x).limit_denominator(max_denominator)
    if f.denominator > 1 and abs(float(f) - x) <= 1e-12 * max(1.0, abs(x)):
        return f"{f.numerator}/{f.denominator}"
    return f"{x:g}"


@dataclass(frozen=True, eq=False)
class MethodResult:
    """One certification method through the whole pipeline.

    ``certificate`` → ``flo`` (with ``regions``) → ``nf`` over the FLO's free cells →
    ``run`` (closed loop with these regions, the scenario's disturbances; ``None`` when
    not simulated) and ``stress_run`` (the same under the ``worst`` disturbance model).
    """

    method: str
    certificate: Any
    regions: tuple[Any, ...]
    flo: Any
    nf: Any
    run: Any | None
    stress_run: Any | None = None
    compute_s: dict[str, float] = field(default_factory=dict)

    def slot(self, x: float = SLOT_XY[0]) -> tuple[tuple[float, float], ...]:
        """Free y-intervals of the FLO on the column ``x`` (default: the slot's, x = 7)."""
        return free_intervals(self.flo.free, self.flo.grid, x)

    def leader_in_flo(self) -> int:
        """Simulation steps of :attr:`run` at which the leader is in a blocked FLO cell."""
        r = self.run
        return int((~self.flo.is_free(r.positions[:, r.leader_index])).sum())

    def ridge(self) -> tuple[float, float | None]:
        """``(x, y)`` of the NF's ridge on the column midway through :data:`RIDGE_X`."""
        x = 0.5 * (RIDGE_X[0] + RIDGE_X[1])
        return x, ridge_y(self.nf.values, self.flo.grid, x, RIDGE_Y_RANGE)


@dataclass(frozen=True, eq=False)
class PaperReproduction:
    """Everything ``formopt paper`` reports: per method, and the paper's own numbers."""

    scenario: Any
    methods: dict[str, MethodResult]
    iss_gain_unrounded: float
    iss_gain_paper: float
    disturbance: float
    wall_s: float


def _paper_gain(cert: Any) -> tuple[float, float]:
    edges = dict(cert.data.get("edges", {}))
    if not edges:
        return math.nan, math.nan
    first = next(iter(edges.values()))
    return float(first["gain_unrounded"]), float(first["gain_paper"])


def reproduce(scenario: Any, *, methods: Sequence[str] = ("paper", "exact"),
              simulate_runs: bool = True, stress: bool = True,
              progress: bool = False) -> PaperReproduction:
    """Run Section IV for each certification method: certify, FLO, NF, closed loop.

    Each method's maps are computed once by :func:`formopt.pipeline.prepare` (the
    planning formation, as :func:`formopt.simulate.simulate` uses) and shared by its
    runs. The optional numba kernel is compiled before anything is timed.

    Parameters
    ----------
    scenario : formopt.scenario.Scenario
        Usually ``load_scenario(write_inputs(dir)["scenario"])``; its ``certify_method``
        is replaced by each of ``methods`` in turn.
    methods : sequence of str
        Certification methods to compare.
    simulate_runs : bool
        Also simulate the closed loop (the slow part).
    stress : bool
        With ``simulate_runs``, also run each method under the worst-case disturbance
        (bang-bang at the bounds, pushing each follower outward): beyond the paper,
        which ran without disturbances.
    progress : bool
        Show the runs' progress bars.
    """
    from formopt.navfn import warm_up
    from formopt.pipeline import prepare
    from formopt.scenario import DisturbanceSettings
    from formopt.simulate import simulate

    t_all = time.perf_counter()
    # numba compiles its kernel on first use: without this the first method's "navfn"
    # time would be the compiler's, not the navigation function's.
    warm_up()
    results: dict[str, MethodResult] = {}
    for method in methods:
        posed = dataclasses.replace(scenario, certify_method=method)
        setup = prepare(posed)
        times = dict(setup.compute_s)
        run = stress_run = None
        if simulate_runs:
            t0 = time.perf_counter()
            run = simulate(posed, setup, progress=progress)
            times["simulate"] = time.perf_counter() - t0
            if stress:
                t0 = time.perf_counter()
                worst = dataclasses.replace(
                    posed, disturbance=DisturbanceSettings("worst", scenario.disturbance.seed))
                stress_run = simulate(worst, setup, progress=progress)
                times["simulate_worst"] = time.perf_counter() - t0
        results[method] = MethodResult(method, setup.certificate, setup.regions,
                                       setup.true_flo, setup.true_nf, run, stress_run, times)
    gain_unrounded, gain_paper = math.nan, math.nan
    if "paper" in results:
        gain_unrounded, gain_paper = _paper_gain(results["paper"].certificate)
    followers = [r.disturbance for r in scenario.formation.robots if not r.is_leader]
    return PaperReproduction(scenario, results, gain_unrounded, gain_paper,
                             float(max(followers)) if followers else 0.0,
                             time.perf_counter() - t_all)
