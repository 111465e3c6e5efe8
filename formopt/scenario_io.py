"""A :class:`~formopt.scenario.Scenario` back to TOML, its hash, and dotted-path variation.

Every run is reproducible from the ``scenario.toml`` written beside its outputs: the
*resolved* scenario (absolute map path, the formation inline, every default spelled
out), so that ``formopt run DIR/scenario.toml`` repeats the run. The file starts with a
comment holding the SHA-256 of the map's cells, so its own SHA-256 (``scenario_sha256``
in ``summary.json``, and the key of a sweep run) changes when the map's content does.

Dotted paths name one value of the scenario file: ``planner.kind``, ``disturbance.seed``,
``formation.leader_accel_max``, ``formation.robots.<name>.kp`` (robots by name),
``map`` ... (:func:`vary`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formopt.exceptions import ScenarioError
from formopt.grid import OccupancyGrid
from formopt.scenario import Scenario, scenario_from_mapping

__all__ = [
    "dumps_toml",
    "grid_sha256",
    "scenario_to_mapping",
    "scenario_to_toml",
    "scenario_sha256",
    "scenario_from_toml",
    "write_scenario",
    "set_path",
    "vary",
    "with_overrides",
]

# Plain image maps need their cell size written back (other formats carry it).
_IMAGE_SUFFIXES = (".png", ".pgm", ".ppm", ".pnm", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff")
_SHA_PREFIX = "# map cells sha256: "


# Grids are frozen: hash each object once (a sweep hashes the same grid for every run).
_GRID_SHA: weakref.WeakKeyDictionary[OccupancyGrid, str] = weakref.WeakKeyDictionary()


def grid_sha256(grid: OccupancyGrid) -> str:
    """SHA-256 of a grid's content: shape, cell size, origin, occupied and unknown cells."""
    try:
        return _GRID_SHA[grid]
    except (KeyError, TypeError):
        pass
    h = hashlib.sha256()
    h.update(repr((grid.shape, float(grid.resolution_m),
                   tuple(float(v) for v in grid.origin_xy))).encode())
    h.update(np.packbits(np.ascontiguousarray(grid.occupied, dtype=bool)).tobytes())
    h.update(np.packbits(np.ascontiguousarray(grid.unknown, dtype=bool)).tobytes())
    digest = h.hexdigest()
    try:
        _GRID_SHA[grid] = digest
    except TypeError:  # not weak-referenceable: just do not cache
        pass
    return digest


def _clean(value: Any) -> Any:
    """TOML-ready: tuples as lists, numpy scalars as Python ones, ``None`` entries dropped."""
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise ScenarioError(f"cannot write {value!r} ({type(value).__name__}) to TOML")


def _toml_key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
    return key if bare else json.dumps(key)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def dumps_toml(data: Mapping[str, Any], _prefix: str = "") -> str:
    """TOML text of a mapping: values first, then tables and arrays of tables, in order.

    Arrays of plain values are written inline, so a scenario stays readable.
    """
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not _is_table_array(v)]
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in data.items():
        name = f"{_prefix}{_toml_key(k)}"
        if isinstance(v, dict):
            text += f"\n[{name}]\n" + dumps_toml(v, f"{name}.")
        elif _is_table_array(v):
            for item in v:
                text += f"\n[[{name}]]\n" + dumps_toml(item, f"{name}.")
    return text


def scenario_to_mapping(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a mapping :func:`formopt.scenario.scenario_from_mapping` reads back.

    The map is its absolute path (omitted for an in-memory grid); the formation is inline.
    """
    sc = scenario
    out: dict[str, Any] = {}
    if sc.map_path is not None:
        out["map"] = str(Path(sc.map_path).resolve())
        if Path(sc.map_path).suffix.lower() in _IMAGE_SUFFIXES:
            out["map_resolution_m"] = float(sc.grid.resolution_m)
    out.update(start=list(sc.start), goal=list(sc.goal), duration_s=sc.duration_s,
               dt_s=sc.dt_s, goal_tolerance_m=sc.goal_tolerance_m)
    out["formation"] = sc.formation.to_dict()
    p = sc.planner
    out["planner"] = {"kind": p.kind, "control_period_s": p.control_period_s,
                      "speed_max": p.speed_max, "kp": p.kp, **dict(p.options)}
    out["disturbance"] = {"model": sc.disturbance.model, "seed": sc.disturbance.seed}
    if sc.sensor is not None:
        out["sensor"] = {"range_m": sc.sensor.range_m}
    if sc.robot is not None:
        out["robot"] = sc.robot.to_dict()
    out["certify"] = {"method": sc.certify_method}
    if sc.controller_period_s is not None:
        out["controller"] = {"period_s": sc.controller_period_s}
    if sc.formation_motion is not None:
        out["formation_motion"] = sc.formation_motion.to_dict()
    return _clean(out)


def scenario_to_toml(scenario: Scenario) -> str:
    """The resolved scenario as TOML text (deterministic: equal scenarios, equal text)."""
    head = ("# Resolved scenario written by formopt: `formopt run` on this file repeats the "
            "run.\n" f"{_SHA_PREFIX}{grid_sha256(scenario.grid)}\n")
    if scenario.map_path is None:
        head += "# the map was an in-memory grid: add `map = ...` to run this file\n"
    return head + dumps_toml(scenario_to_mapping(scenario))


def scenario_sha256(scenario: Scenario) -> str:
    """The ``scenario_sha256`` of ``summary.json`` (and a sweep run's key).

    SHA-256 of the resolved scenario with the map named by its cells' SHA-256 instead of
    its path, so that the same scenario hashes alike in every checkout and on every
    machine, and a changed map changes the hash.
    """
    data = scenario_to_mapping(scenario)
    data.pop("map", None)
    text = f"{_SHA_PREFIX}{grid_sha256(scenario.grid)}\n" + dumps_toml(data)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def scenario_from_toml(text: str, *, grid: OccupancyGrid | None = None,
                       source: Path | None = None) -> Scenario:
    """Read :func:`scenario_to_toml`'s text back; ``grid`` spares loading the map again."""
    data = tomllib.loads(text)
    base = Path("/") if source is None else Path(source).resolve().parent
    sc = scenario_from_mapping(data, base, source=source, grid=grid)
    if grid is not None and isinstance(data.get("map"), str):
        # scenario_from_mapping forgets the path of a grid it was handed: keep it, so the
        # scenario serialises (and hashes) as the file it came from.
        sc = _replace(sc, map_path=(base / data["map"]).resolve())
    return sc


def write_scenario(path: str | Path, scenario: Scenario) -> Path:
    """Write :func:`scenario_to_toml` to ``path`` (through a temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(scenario_to_toml(scenario), encoding="utf-8")
    tmp.replace(path)
    return path


def _replace(scenario: Scenario, **changes: Any) -> Scenario:
    import dataclasses

    return dataclasses.replace(scenario, **changes)


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set the value a dotted path names in a scenario mapping, in place.

    ``formation.robots.<name>.<key>`` addresses a robot by name; missing tables along
    the way are created (the scenario's own validation then rejects unknown keys).

    Raises
    ------
    ScenarioError
        Empty path segments, a robot name the formation does not have, a path through a
        value that is not a table.
    """
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise ScenarioError(f"{path!r}: expected a dotted path such as 'planner.kp'")
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        here = ".".join(parts[: i + 1])
        if here == "formation.robots":
            robots = node.get("robots")
            name = parts[i + 1]
            match = [r for r in robots or () if isinstance(r, dict) and r.get("name") == name]
            if not match:
                names = ", ".join(str(r.get("name")) for r in robots or ())
                raise ScenarioError(f"{path!r}: no robot named {name!r} (robots: {names})")
            if len(parts) != i + 3:
                raise ScenarioError(
                    f"{path!r}: expected formation.robots.<name>.<key>, e.g. "
                    f"'formation.robots.{name}.kp'"
                )
            match[0][parts[-1]] = value
            return
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ScenarioError(f"{path!r}: {here!r} is a value, not a table")
        node = child
    node[parts[-1]] = value


def vary(scenario: Scenario, changes: Mapping[str, Any], *,
         base_dir: str | Path | None = None) -> Scenario:
    """A copy of ``scenario`` with values changed by dotted path.

    >>> vary(sc, {"formation.robots.left.kp": 2.0, "disturbance.seed": 7})  # doctest: +SKIP

    ``map`` and ``formation`` take file paths, relative to ``base_dir`` (default: the
    current directory); the map is loaded only when it changes.

    Raises
    ------
    ScenarioError, FormationError, MapError
        An unknown path or robot, or a value the scenario rejects (the message names the
        path).
    """
    base = Path.cwd() if base_dir is None else Path(base_dir)
    data = copy.deepcopy(scenario_to_mapping(scenario))
    for path, value in changes.items():
        if path == "formation" and isinstance(value, str):
            from formopt.formation import load_formation

            value = load_formation(base / value).to_dict()
        elif path == "map" and isinstance(value, str):
            value = str((base / value).resolve())
        set_path(data, path, _clean(value))
    # Reload the map only when the change touches it (a sweep varies gains far more often).
    grid = None if "map" in changes or "map_resolution_m" in changes else scenario.grid
    if grid is None and "map" not in data:
        raise ScenarioError("map: the scenario has an in-memory grid; set 'map' to a file")
    try:
        sc = scenario_from_mapping(data, base, source=scenario.source, grid=grid)
    except ScenarioError as exc:
        raise ScenarioError(f"{', '.join(changes)}: {exc}") from None
    if grid is not None:
        sc = _replace(sc, map_path=scenario.map_path)
    return sc



def with_overrides(scenario: Scenario, *, planner: str | None = None,
                   seed: int | None = None) -> Scenario:
    """The scenario with ``run --planner`` / ``run --seed`` applied (``None``: unchanged).

    Applied to the scenario itself, so its ``scenario.toml`` and hash say what ran.
    """
    if planner is not None:
        scenario = _replace(scenario, planner=_replace(scenario.planner, kind=planner))
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"--seed: expected an integer >= 0, got {seed!r}")
        scenario = _replace(scenario, disturbance=_replace(scenario.disturbance, seed=seed))
    return scenario
