"""Sweep files (TOML) -> a validated :class:`SweepSpec` -> the list of :class:`Run`.

Schema (docs/guide/sweep.md)::

    scenario = "u_trap.toml"     # the base scenario, relative to this file
    repeats = 1                  # runs per point; repeat r uses seed = base seed + r

    [grid]                       # the full product of the lists; keys are dotted paths
    "planner.kind" = ["discrete", "continuous"]
    "formation.robots.left.kp" = [1.0, 2.0]
    "map" = ["maps/a.yaml"]      # file paths relative to this file

    [sample]                     # optional: n seeded random points, each combined
    n = 50                       # with every grid point
    seed = 620
    "formation.robots.left.kd" = { uniform = [0.5, 4.0] }

Every key and value is checked before anything runs; errors name the key.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formopt.exceptions import FormoptError
from formopt.grid import OccupancyGrid
from formopt.scenario import Scenario, load_scenario
from formopt.scenario_io import (
    grid_sha256,
    scenario_sha256,
    scenario_to_mapping,
    scenario_to_toml,
    vary,
)

__all__ = ["SweepError", "Distribution", "SweepSpec", "Run", "load_spec", "spec_from_mapping",
           "expand", "DISTRIBUTIONS"]

_TOP_KEYS = ("scenario", "repeats", "grid", "sample")
DISTRIBUTIONS = ("uniform", "loguniform", "integers", "choice")
RUN_ID_CHARS = 16  # hex digits of the scenario hash: 64 bits, no collision in practice


class SweepError(FormoptError, ValueError):
    """A sweep file is invalid (unknown key, bad path, empty list, wrong value...)."""


@dataclass(frozen=True)
class Distribution:
    """One ``[sample]`` entry: ``uniform``/``loguniform`` ``[low, high]``, ``integers``
    ``[low, high]`` (both included) or ``choice`` ``[v1, v2, ...]``."""

    kind: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value, from ``rng``."""
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "loguniform":
            lo, hi = math.log(self.args[0]), math.log(self.args[1])
            return float(math.exp(rng.uniform(lo, hi)))
        if self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1], endpoint=True))
        return self.args[int(rng.integers(len(self.args)))]

    def extremes(self) -> tuple[Any, ...]:
        """The values to check before sampling (bounds, or every choice)."""
        return self.args

    def to_dict(self) -> dict[str, list[Any]]:
        """As written in the sweep file."""
        return {self.kind: list(self.args)}


@dataclass(frozen=True)
class Run:
    """One run of a sweep: a point, a repeat, and its resolved scenario.

    ``run_id`` is the first :data:`RUN_ID_CHARS` hex digits of the SHA-256 of
    ``scenario_toml`` (= ``scenario_sha256`` of its ``summary.json``).
    """

    run_id: str
    values: tuple[tuple[str, Any], ...]
    repeat: int
    seed: int
    scenario_toml: str
    scenario_sha256: str
    map_path: str | None
    map_resolution_m: float | None
    grid_sha256: str
    robot_names: tuple[str, ...]

    def task(self, keep: bool = False) -> dict[str, Any]:
        """What a worker needs (small and picklable: no grid, no scenario object)."""
        return {"run_id": self.run_id, "scenario_toml": self.scenario_toml,
                "map_path": self.map_path, "map_resolution_m": self.map_resolution_m,
                "grid_sha256": self.grid_sha256, "keep": keep}


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep file.

    Parameters
    ----------
    base : Scenario
        The base scenario every run varies.
    grid : tuple of (key, values)
        Dotted path -> the list of values, in file order.
    sample : tuple of (key, Distribution)
    sample_n, sample_seed : int
        Number of sampled points (0 without ``[sample]``) and the seed drawing them.
    repeats : int
    base_dir : Path
        Directory of the sweep file: ``map`` and ``formation`` values are relative to it.
    source : Path or None
        The sweep file, for messages.
    scenario_file : str or None
        ``scenario`` as written in the sweep file.
    grids : dict
        Maps loaded so far, by (absolute path, cell size): each is read once per sweep.
    """

    base: Scenario
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    sample: tuple[tuple[str, Distribution], ...] = ()
    sample_n: int = 0
    sample_seed: int = 0
    repeats: int = 1
    base_dir: Path = Path(".")
    source: Path | None = None
    scenario_file: str | None = None
    grids: dict[Any, OccupancyGrid] = dataclasses.field(default_factory=dict, repr=False)

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept keys, grid first, in file order (the CSV's value columns)."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.sample)

    def to_dict(self) -> dict[str, Any]:
        """The resolved spec (for ``sweep.json``)."""
        return {
            "file": None if self.source is None else str(Path(self.source).resolve()),
            "scenario": self.scenario_file,
            "base_scenario_sha256": scenario_sha256(self.base),
            "repeats": self.repeats,
            "grid": {k: list(v) for k, v in self.grid},
            "sample": None if not self.sample else {
                "n": self.sample_n, "seed": self.sample_seed,
                **{k: d.to_dict() for k, d in self.sample}},
            "keys": list(self.keys),
        }


def _where(spec_name: str, table: str, key: str) -> str:
    return f"{spec_name}: [{table}] {key!r}" if table else f"{spec_name}: {key}"


def _check_value(spec: SweepSpec, name: str, table: str, key: str, value: Any) -> None:
    try:
        _vary(spec, {key: value})
    except FormoptError as exc:
        msg = str(exc)
        # vary() prefixes the path; we name it ourselves, with the table it came from.
        for prefix in (f"{key}: ", f"{key!r}: "):
            msg = msg[len(prefix):] if msg.startswith(prefix) else msg
        raise SweepError(f"{_where(name, table, key)} = {value!r}: {msg}") from None


def _vary(spec: SweepSpec, values: Mapping[str, Any]) -> Scenario:
    """The base scenario with ``values``; maps are loaded once per (path, cell size)."""
    if "map" not in values:
        return vary(spec.base, values, base_dir=spec.base_dir)
    res = values.get("map_resolution_m", _base_resolution(spec.base))
    key = (str((spec.base_dir / str(values["map"])).resolve()), res)
    if key not in spec.grids:
        # the first time: let the scenario loader read and validate the map
        sc = vary(spec.base, values, base_dir=spec.base_dir)
        spec.grids[key] = sc.grid
        return sc
    rest = {k: v for k, v in values.items() if k not in ("map", "map_resolution_m")}
    sc = dataclasses.replace(spec.base, grid=spec.grids[key], map_path=Path(key[0]))
    return vary(sc, rest, base_dir=spec.base_dir)


def _base_resolution(base: Scenario) -> float | None:
    return scenario_to_mapping(base).get("map_resolution_m")


def _distribution(name: str, key: str, raw: Any) -> Distribution:
    where = _where(name, "sample", key)
    if not isinstance(raw, Mapping) or len(raw) != 1 or next(iter(raw)) not in DISTRIBUTIONS:
        raise SweepError(f"{where}: expected one of {{ uniform = [low, high] }}, "
                         f"{{ loguniform = [low, high] }}, {{ integers = [low, high] }}, "
                         f"{{ choice = [v1, v2, ...] }}, got {raw!r}")
    kind, args = next(iter(raw.items()))
    if not isinstance(args, list) or not args:
        raise SweepError(f"{where}: {kind} expects a non-empty list, got {args!r}")
    if kind == "choice":
        return Distribution(kind, tuple(args))
    if len(args) != 2:
        raise SweepError(f"{where}: {kind} expects [low, high], got {args!r}")
    number = int if kind == "integers" else int | float
    if any(isinstance(a, bool) or not isinstance(a, number) or not math.isfinite(a)
           for a in args):
        what = "integers" if kind == "integers" else "finite numbers"
        raise SweepError(f"{where}: {kind} expects two {what} [low, high], got {args!r}")
    lo, hi = args
    if not lo < hi and not (kind == "integers" and lo == hi):
        raise SweepError(f"{where}: {kind} expects low < high, got {args!r}")
    if kind == "loguniform" and lo <= 0:
        raise SweepError(f"{where}: loguniform expects 0 < low, got {args!r}")
    return Distribution(kind, (lo, hi))


def _int(data: Mapping[str, Any], key: str, default: int, minimum: int, where: str) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SweepError(f"{where}: expected an integer >= {minimum}, got {value!r}")
    return value


def spec_from_mapping(data: Mapping[str, Any], base_dir: str | Path,
                      source: str | Path | None = None) -> SweepSpec:
    """Validate parsed sweep TOML; paths resolve in ``base_dir``. Raises :class:`SweepError`."""
    name = str(source) if source is not None else "sweep"
    base_dir = Path(base_dir)
    for key in data:
        if key not in _TOP_KEYS:
            raise SweepError(f"{name}: unknown key {key!r} (expected one of "
                             f"{', '.join(_TOP_KEYS)})")
    scen = data.get("scenario")
    if not isinstance(scen, str) or not scen:
        raise SweepError(f"{name}: scenario: expected the base scenario's file path, "
                         f"got {scen!r}")
    try:
        base = load_scenario(base_dir / scen)
    except FormoptError as exc:
        raise SweepError(f"{name}: scenario: {exc}") from None
    repeats = _int(data, "repeats", 1, 1, f"{name}: repeats")
    spec = SweepSpec(base=base, repeats=repeats, base_dir=base_dir,
                     source=None if source is None else Path(source), scenario_file=scen)

    grid_tab = data.get("grid", {})
    if not isinstance(grid_tab, Mapping):
        raise SweepError(f"{name}: [grid]: expected a table, got {grid_tab!r}")
    grid = []
    for key, values in grid_tab.items():
        where = _where(name, "grid", key)
        if not isinstance(values, list):
            raise SweepError(f"{where}: expected a list of values, got {values!r}")
        if not values:
            raise SweepError(f"{where}: expected a non-empty list of values, got []")
        for i, v in enumerate(values):
            if any(_same(v, w) for w in values[:i]):
                raise SweepError(f"{where}: value {v!r} is listed twice")
        for v in values:
            _check_value(spec, name, "grid", key, v)
        grid.append((key, tuple(values)))

    sample_tab = data.get("sample")
    sample: list[tuple[str, Distribution]] = []
    n = seed = 0
    if sample_tab is not None:
        if not isinstance(sample_tab, Mapping):
            raise SweepError(f"{name}: [sample]: expected a table, got {sample_tab!r}")
        if "n" not in sample_tab:
            raise SweepError(f"{name}: [sample] n: missing (the number of sampled points)")
        n = _int(sample_tab, "n", 0, 1, f"{name}: [sample] n")
        seed = _int(sample_tab, "seed", 0, 0, f"{name}: [sample] seed")
        for key, raw in sample_tab.items():
            if key in ("n", "seed"):
                continue
            if key in grid_tab:
                raise SweepError(f"{_where(name, 'sample', key)}: also in [grid]; "
                                 f"sweep a key in one of them")
            dist = _distribution(name, key, raw)
            for v in dist.extremes():
                _check_value(spec, name, "sample", key, v)
            sample.append((key, dist))
        if not sample:
            raise SweepError(f"{name}: [sample]: expected at least one key to sample")
    if not grid and not sample and repeats == 1:
        raise SweepError(f"{name}: nothing to sweep: expected a [grid], a [sample] or "
                         f"repeats > 1")
    return dataclasses.replace(spec, grid=tuple(grid), sample=tuple(sample), sample_n=n,
                               sample_seed=seed, grids=spec.grids)


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep TOML file. Raises :class:`SweepError` naming the key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: cannot read sweep file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML ({exc})") from None
    return spec_from_mapping(data, path.resolve().parent, source=path)


def _points(spec: SweepSpec) -> list[dict[str, Any]]:
    grid_points = [dict(zip([k for k, _ in spec.grid], combo, strict=True))
                   for combo in itertools.product(*[v for _, v in spec.grid])]
    if not spec.sample:
        return grid_points
    rng = np.random.default_rng(spec.sample_seed)
    samples = [{k: d.draw(rng) for k, d in spec.sample} for _ in range(spec.sample_n)]
    return [{**g, **s} for g in grid_points for s in samples]


def expand(spec: SweepSpec | str | Path) -> list[Run]:
    """Every run of the sweep, in order: grid product (last key fastest) x samples x repeats.

    Each point's scenario is built and validated here, before anything runs: a
    combination the scenario rejects (e.g. a control period that is no multiple of
    ``dt_s``) raises :class:`SweepError` naming the point. Identical runs (e.g. the same
    integer drawn twice) are kept once.
    """
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    name = str(spec.source) if spec.source is not None else "sweep"
    runs: list[Run] = []
    seen: set[str] = set()
    for values in _points(spec):
        try:
            point = _vary(spec, values)
        except FormoptError as exc:
            raise SweepError(f"{name}: point {values}: {exc}") from None
        for r in range(spec.repeats):
            seed = point.disturbance.seed + r
            sc = dataclasses.replace(
                point, disturbance=dataclasses.replace(point.disturbance, seed=seed))
            text = scenario_to_toml(sc)
            sha = scenario_sha256(sc)
            if sha[:RUN_ID_CHARS] in seen:
                continue
            seen.add(sha[:RUN_ID_CHARS])
            res = scenario_to_mapping(sc).get("map_resolution_m")
            runs.append(Run(
                run_id=sha[:RUN_ID_CHARS], values=tuple(values.items()), repeat=r, seed=seed,
                scenario_toml=text, scenario_sha256=sha,
                map_path=None if sc.map_path is None else str(sc.map_path),
                map_resolution_m=res, grid_sha256=grid_sha256(sc.grid),
                robot_names=tuple(rb.name for rb in sc.formation.robots)))
    return runs
