"""Tests of scenario loading and validation (formopt.scenario)."""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formopt.exceptions import FormoptError, ScenarioError
from formopt.grid import OccupancyGrid, save_npz
from formopt.planner import PlannerConfig
from formopt.scenario import Scenario, load_scenario, scenario_from_mapping

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

FORMATION = {
    "mode": "broadcast",
    "leader_accel_max": 1.0,
    "robots": [
        {"name": "lead", "body_radius": 0.1},
        {"name": "wing", "parent": "lead", "offset": [-0.6, 0.0], "kp": 2.0, "kd": 2.0,
         "disturbance": 0.02, "body_radius": 0.1},
    ],
}


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _to_toml(data: dict) -> str:
    """A tiny TOML writer for the shapes used here (tables and arrays of tables)."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, table in tables:
        lines.append(f"[{name}]")
        sub = []
        for k, v in table.items():
            if isinstance(v, list) and v and isinstance(v[0], dict):
                sub.append((k, v))
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, items in sub:
            for item in items:
                lines.append(f"[[{name}.{k}]]")
                lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in item.items())
    return "\n".join(lines) + "\n"


@pytest.fixture()
def world(tmp_path):
    occ = np.zeros((30, 50), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    (tmp_path / "maps").mkdir()
    save_npz(tmp_path / "maps" / "room.npz", OccupancyGrid(occ, 0.1, (0.0, 0.0)))
    return tmp_path


def _base():
    return {
        "map": "maps/room.npz",
        "start": [1.0, 1.5],
        "goal": [4.0, 1.5],
        "duration_s": 10.0,
        "dt_s": 0.01,
        "formation": copy.deepcopy(FORMATION),
        "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 0.5, "kp": 1.0},
        "disturbance": {"model": "random", "seed": 7},
    }


def _write(directory: Path, data: dict, name="s.toml") -> Path:
    p = directory / name
    p.write_text(_to_toml(data), encoding="utf-8")
    return p


def test_inline_and_file_formations_agree_and_paths_are_relative(world, tmp_path):
    s1 = load_scenario(_write(world, _base()))
    form_file = world / "form.toml"
    form_file.write_text(_formation_toml(), encoding="utf-8")
    data = _base()
    data["formation"] = "form.toml"
    sub = world / "elsewhere"
    sub.mkdir()
    old = os.getcwd()
    try:
        os.chdir(sub)  # relative paths resolve against the scenario file, not the cwd
        s2 = load_scenario(Path("..") / _write(world, data, "s2.toml").name)
    finally:
        os.chdir(old)
    assert s1.formation == s2.formation
    assert s1.start == (1.0, 1.5) and s1.disturbance.model == "random"
    assert s1.disturbance.seed == 7 and s1.sensor is None and s1.robot is None
    assert s1.steps_per_control == 10 and s1.grid.shape == (30, 50)
    assert s2.map_path == (world / "maps" / "room.npz").resolve()


def _formation_toml() -> str:
    out = ['mode = "broadcast"', "leader_accel_max = 1.0"]
    for r in FORMATION["robots"]:
        out.append("[[robots]]")
        out.extend(f"{k} = {_toml_value(v)}" for k, v in r.items())
    return "\n".join(out) + "\n"


def test_optional_tables_load(world):
    data = _base()
    data["sensor"] = {"range_m": 2.5}
    data["robot"] = {"model": "unicycle", "offset_m": 0.1, "mass": 3.0, "inertia": 0.2,
                     "force_max": 20.0, "torque_max": 2.0}
    data["certify"] = {"method": "paper"}
    data["goal_tolerance_m"] = 0.2
    s = load_scenario(_write(world, data))
    assert s.sensor.range_m == 2.5 and s.robot.offset_m == 0.1 and s.robot.mass == 3.0
    assert s.certify_method == "paper" and s.goal_tolerance_m == 0.2
    d = s.to_dict()
    assert d["sensor"] == {"range_m": 2.5} and d["robot"]["force_max"] == 20.0


@pytest.mark.parametrize(
    ("where", "key"),
    [(None, "speed"), ("planner", "horizon_s"), ("disturbance", "amplitude"),
     ("sensor", "fov_deg"), ("robot", "wheelbase"), ("certify", "tolerance")],
)
def test_unknown_keys_are_rejected_by_name(world, where, key):
    data = _base()
    data.setdefault("sensor", {"range_m": 3.0})
    data.setdefault("robot", {"offset_m": 0.1})
    data.setdefault("certify", {"method": "exact"})
    (data if where is None else data[where])[key] = 1
    with pytest.raises(ScenarioError, match=repr(key)):
        load_scenario(_write(world, data))


def _set(data, path, value):
    *head, last = path
    d = data
    for k in head:
        d = d[k]
    if value is _DELETE:
        del d[last]
    else:
        d[last] = value


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("start",), "here", "start"),
        (("start",), [1.0], "start"),
        (("goal",), [1.0, "x"], r"goal\[1\]"),
        (("duration_s",), -1.0, "duration_s"),
        (("dt_s",), 0, "dt_s"),
        (("dt_s",), True, "dt_s"),
        (("planner", "kind"), "astar", "kind"),
        (("planner", "speed_max"), 0.0, "speed_max"),
        (("planner", "control_period_s"), 0.015, "whole multiple"),
        (("disturbance", "model"), "gaussian", "model"),
        (("disturbance", "seed"), -3, "seed"),
        (("disturbance", "seed"), 1.5, "seed"),
        (("map",), "maps/missing.npz", "no such map"),
        (("map",), 3, "map"),
        (("formation",), "missing.toml", "formation"),
        (("formation",), 12, "formation"),
        (("formation", "robots", 1, "kp"), -1.0, "kp"),
        (("start",), [10.0, 1.0], "inside the map"),
        (("duration_s",), 0.05, "at least one control period"),
        (("map",), _DELETE, "missing key 'map'"),
        (("dt_s",), _DELETE, "missing key 'dt_s'"),
    ],
)
def test_bad_values_name_the_key(world, path, value, match):
    data = _base()
    _set(data, path, value)
    with pytest.raises(FormoptError, match=match) as info:
        load_scenario(_write(world, data))
    assert "\n" not in str(info.value)


def test_bad_tables_and_files(world):
    for table, value, match in [("sensor", {}, "range_m"), ("sensor", {"range_m": 0}, "range_m"),
                                ("robot", {"model": "car", "offset_m": 0.1}, "model"),
                                ("robot", {"mass": 1.0}, "offset_m")]:
        data = _base()
        data[table] = value
        with pytest.raises(ScenarioError, match=match):
            load_scenario(_write(world, data))
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(world / "nope.toml")
    bad = world / "bad.toml"
    bad.write_text("start = [1, 2\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


def test_scenario_dataclass_is_frozen_and_validated(world):
    s = load_scenario(_write(world, _base()))
    with pytest.raises(AttributeError):
        s.dt_s = 0.5  # type: ignore[misc]
    with pytest.raises(ScenarioError):
        Scenario(grid="not a grid", start=(0, 0), goal=(1, 1), formation=s.formation,
                 duration_s=1.0, dt_s=0.1)


_KEY = st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)


_FIXTURE_OK = [HealthCheck.function_scoped_fixture]  # the map fixture is read-only


@settings(max_examples=40, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(key=_KEY, table=st.sampled_from([None, "planner", "disturbance", "sensor", "certify"]))
def test_any_unknown_key_is_rejected(world, key, table):
    allowed = {
        None: {"map", "map_resolution_m", "start", "goal", "formation", "duration_s", "dt_s",
               "goal_tolerance_m", "planner", "disturbance", "sensor", "robot", "certify"},
        # The base four plus every PlannerConfig field but accel_max (the formation's).
        "planner": {"kind", "control_period_s", "speed_max", "kp"} | {
            f.name for f in dataclasses.fields(PlannerConfig)} - {"accel_max"},
        "disturbance": {"model", "seed"},
        "sensor": {"range_m"},
        "certify": {"method"},
    }[table]
    if key in allowed:
        return
    data = _base()
    data["sensor"] = {"range_m": 3.0}
    data["certify"] = {"method": "exact"}
    (data if table is None else data[table])[key] = 1
    with pytest.raises(ScenarioError, match=repr(key)):
        scenario_from_mapping(data, world)


@settings(max_examples=40, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(x=st.floats(0.0, 4.999), y=st.floats(0.0, 2.999), dt=st.sampled_from([0.005, 0.01, 0.02]),
       mult=st.integers(1, 20), model=st.sampled_from(["none", "random", "worst"]),
       seed=st.integers(0, 2**31))
def test_valid_mappings_round_trip(world, x, y, dt, mult, model, seed):
    data = _base()
    data.update(start=[x, y], dt_s=dt, duration_s=dt * mult * 3)
    data["planner"]["control_period_s"] = dt * mult
    data["disturbance"] = {"model": model, "seed": seed}
    s = scenario_from_mapping(data, world)
    assert s.start == (x, y) and s.steps_per_control == mult
    d = s.to_dict()
    assert d["disturbance"] == {"model": model, "seed": seed}
    assert d["formation"] == load_formation_dict(FORMATION)


def load_formation_dict(mapping):
    from formopt.formation import formation_from_mapping

    return formation_from_mapping(mapping).to_dict()


def test_examples_load():
    names = sorted(p.name for p in EXAMPLES.glob("*.toml"))
    scenarios = [n for n in names if _is_scenario(EXAMPLES / n)]
    assert scenarios, "expected scenario examples"
    for n in scenarios:
        s = load_scenario(EXAMPLES / n)
        assert isinstance(s, Scenario)


def _is_scenario(path: Path) -> bool:
    import tomllib

    return "map" in tomllib.loads(path.read_text(encoding="utf-8"))



@pytest.mark.parametrize(("key", "value", "match"), [
    ("max_iter", 0, r"\[planner\] max_iter"),
    ("solver", "snopt", r"\[planner\] solver"),
    ("angles", 2.5, r"\[planner\] angles"),
])
def test_planner_options_are_validated_at_load(world, key, value, match):
    data = _base()
    data["planner"][key] = value
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_write(world, data))


def test_planner_options_reach_the_planner_config(world):
    from formopt.simulate import _planner_config

    data = _base()
    data["planner"].update(angles=12, radii=5, solver="sqpmethod")
    s = load_scenario(_write(world, data))
    cfg = _planner_config(s, "continuous")
    assert (cfg.angles, cfg.radii, cfg.solver, cfg.kind) == (12, 5, "sqpmethod", "continuous")
    assert cfg.accel_max == s.formation.leader_accel_max and cfg.speed_max == 0.5


def test_plain_image_maps_need_map_resolution(world):
    from PIL import Image

    img = np.full((30, 50), 255, dtype=np.uint8)
    img[0, :] = img[-1, :] = img[:, 0] = img[:, -1] = 0
    Image.fromarray(img).save(world / "maps" / "room.png")
    data = _base()
    data["map"] = "maps/room.png"
    with pytest.raises(ScenarioError, match="map_resolution_m: a plain image map"):
        load_scenario(_write(world, data))
    data["map_resolution_m"] = 0.1
    s = load_scenario(_write(world, data))
    assert s.grid.shape == (30, 50) and s.grid.resolution_m == 0.1
    assert s.grid.occupied[0].all() and not s.grid.occupied[15, 25]
