"""Tests of formation loading and validation (formopt.formation)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from formopt.exceptions import FormationError
from formopt.formation import Formation, Robot, formation_from_mapping, load_formation

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _data(**over):
    robots = [
        {"name": "L", "body_radius": 0.1},
        {"name": "a", "parent": "L", "offset": [-1.5, 0.75], "kp": 1.0, "kd": 1.0,
         "disturbance": 0.04, "body_radius": 0.1},
        {"name": "b", "parent": "a", "offset": [-1.0, 0.0], "kp": 2.0, "kd": 3.0},
    ]
    data = {"mode": "follow", "leader_accel_max": 0.5, "robots": robots}
    data.update(over)
    return data


def test_paper_triangle_loads():
    f = load_formation(EXAMPLES / "paper_triangle.toml")
    assert f.n == 3 and f.leader.name == "leader" and f.mode == "broadcast"
    np.testing.assert_allclose(f.offsets_from_leader(), [[0, 0], [-1.5, 0.75], [-1.5, -0.75]])
    assert math.isclose(f.robots[1].disturbance, 1 / 24, rel_tol=1e-12)


@pytest.mark.parametrize("name", ["paper_triangle", "chain5", "tree7"])
def test_examples_load_and_roundtrip(name):
    f = load_formation(EXAMPLES / f"{name}.toml")
    assert formation_from_mapping(f.to_dict()) == f


def test_tree_structure():
    f = formation_from_mapping(_data())
    assert f.parent_indices == (-1, 0, 1)
    assert f.path_to_leader(2) == (2, 1) and f.depth(2) == 2 and f.depth(0) == 0
    assert f.topological_order() == (0, 1, 2)
    np.testing.assert_allclose(f.offsets_from_leader()[2], [-2.5, 0.75])
    assert f.robots[2].disturbance == 0.0 and f.robots[2].body_radius == 0.0


def _robots_with(i, **changes):
    data = _data()
    data["robots"][i].update(changes)
    return data


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        (_data(mode="swarm"), "mode"),
        (_data(leader_accel_max=0.0), "leader_accel_max"),
        (_data(leader_accel_max=True), "leader_accel_max"),
        (_data(colour="red"), "unknown key 'colour'"),
        (_robots_with(1, kpp=1.0), "robot 'a': unknown key 'kpp'"),
        (_robots_with(1, kp=-1.0), "robot 'a': kp must be > 0"),
        (_robots_with(1, kd=0.0), "robot 'a': kd must be > 0"),
        (_robots_with(2, kd="x"), "robot 'b': kd must be a number"),
        (_robots_with(1, disturbance=-0.1), "robot 'a': disturbance must be >= 0"),
        (_robots_with(1, body_radius=-0.1), "robot 'a': body_radius must be >= 0"),
        (_robots_with(1, offset=[1.0]), "robot 'a': offset must be a 2-vector"),
        (_robots_with(1, offset=[1.0, float("nan")]), "robot 'a': offset[1] must be finite"),
        (_robots_with(1, parent="ghost"), "robot 'a': parent 'ghost' is not a robot"),
        (_robots_with(1, parent="a"), "robot 'a': parent is the robot itself"),
        (_robots_with(1, parent="b"), "cycle"),
        (_robots_with(2, name="L"), "robot 'L': name is not unique"),
        (_robots_with(0, parent="b", offset=[1, 0], kp=1, kd=1), "exactly one leader"),
        (_robots_with(2, parent=None, offset=[0, 0]), "exactly one leader"),
        (_robots_with(0, offset=[1.0, 0.0]), "robot 'L': the leader has no parent"),
    ],
)
def test_invalid_formations_name_robot_and_field(data, fragment):
    with pytest.raises(FormationError, match=None) as info:
        formation_from_mapping(data)
    assert fragment in str(info.value)


def test_missing_follower_fields():
    data = _data()
    del data["robots"][1]["kp"]
    with pytest.raises(FormationError, match="robot 'a': kp is required"):
        formation_from_mapping(data)
    data = _data()
    del data["robots"][1]["offset"]
    with pytest.raises(FormationError, match="robot 'a': missing key 'offset'"):
        formation_from_mapping(data)


def test_file_errors(tmp_path):
    with pytest.raises(FormationError, match="no such formation file"):
        load_formation(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mode = = 'x'")
    with pytest.raises(FormationError, match="not valid TOML"):
        load_formation(bad)


def test_frozen():
    f = formation_from_mapping(_data())
    with pytest.raises(AttributeError):
        f.mode = "broadcast"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        f.robots[0].name = "x"  # type: ignore[misc]
    assert isinstance(f.robots[0], Robot) and isinstance(f, Formation)


@pytest.mark.parametrize("name", ["leader", "r_1", "R2-d2.left", "_x", "a" * 64])
def test_identifier_names_are_accepted(name):
    assert Robot(name).name == name


@pytest.mark.parametrize("name", ["", "1st", "a b", "le\nft", "\x1b[31mred", "a" * 65, "é"])
def test_other_names_are_refused(name):
    with pytest.raises(FormationError, match="expected an identifier"):
        Robot(name)


def test_two_robots_at_one_place_are_refused():
    robots = (Robot("l"), Robot("a", "l", (1.0, 0.0), 1.0, 1.0),
              Robot("b", "a", (-1.0, 0.0), 1.0, 1.0))  # b sits on the leader
    with pytest.raises(FormationError, match="robot 'b'.*same position as robot 'l'"):
        Formation(robots)


@pytest.mark.parametrize("kp, kd, fragment", [
    (1e4, 100.0, "kp must be in"), (1.0, 2e-4, "kd must be in"),
    (1.0, 100.0, "damping ratio"), (100.0, 0.1, "damping ratio"),
])
def test_gains_outside_the_documented_limits_are_refused(kp, kd, fragment):
    with pytest.raises(FormationError, match=fragment):
        Robot("a", "l", (1.0, 0.0), kp, kd)


def test_robot_count_is_limited_before_building():
    from formopt.limits import MAX_ROBOTS

    raw = [{"name": "r0"}] + [{"name": f"r{i}", "parent": "r0", "offset": [float(i), 0.0],
                               "kp": 1.0, "kd": 1.0} for i in range(1, MAX_ROBOTS + 1)]
    with pytest.raises(FormationError, match=f"at most {MAX_ROBOTS} robots"):
        formation_from_mapping({"leader_accel_max": 1.0, "robots": raw})
    assert formation_from_mapping({"leader_accel_max": 1.0, "robots": raw[:MAX_ROBOTS]}).n == \
        MAX_ROBOTS
