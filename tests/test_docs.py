"""The user guides stay true to the code: every key the loaders accept is documented,
every documented key is accepted, and the worked examples certify and load."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from formopt import formation as formation_mod
from formopt import scenario as scenario_mod
from formopt.certify import certify
from formopt.formation import load_formation
from formopt.planner import PlannerConfig
from formopt.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "guide"


def _table_keys(md: str, heading: str) -> set[str]:
    """First-column `keys` of the first table after the heading that starts with ``heading``."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("#")
                 and line.lstrip("#").strip().startswith(heading))
    keys: set[str] = set()
    in_table = False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            in_table = True
            m = re.match(r"\|\s*`([a-z_]+)`\s*\|", line)
            if m:
                keys.add(m.group(1))
        elif in_table or line.startswith("#"):
            break
    return keys


def test_formation_guide_documents_exactly_the_accepted_keys() -> None:
    md = (GUIDE / "formations.md").read_text(encoding="utf-8")
    assert _table_keys(md, "Top level") == set(formation_mod._TOP_KEYS)
    assert _table_keys(md, "Each `[[robots]]` entry") == set(formation_mod._ROBOT_KEYS)


def test_scenario_guide_documents_exactly_the_accepted_keys() -> None:
    md = (GUIDE / "scenarios.md").read_text(encoding="utf-8")
    tables = {"planner", "disturbance", "sensor", "robot", "certify", "controller"}
    # Tables documented on their own theory page; the guide links to each.
    elsewhere = {"formation_motion"}
    for table in elsewhere & set(scenario_mod._TOP_KEYS):
        assert f"`[{table}]`" in md
    top = set(scenario_mod._TOP_KEYS) - tables - elsewhere
    assert _table_keys(md, "Top level") == top
    planner = set(scenario_mod._PLANNER_KEYS) | {
        f.name for f in dataclasses.fields(PlannerConfig) if f.name != "accel_max"}
    assert _table_keys(md, "`[planner]`") == planner
    assert _table_keys(md, "`[disturbance]`") == set(scenario_mod._DISTURBANCE_KEYS)
    assert _table_keys(md, "`[sensor]`") == set(scenario_mod._SENSOR_KEYS)
    assert _table_keys(md, "`[robot]`") == set(scenario_mod._ROBOT_KEYS)
    assert _table_keys(md, "`[certify]`") == set(scenario_mod._CERTIFY_KEYS)
    assert _table_keys(md, "`[controller]`") == set(scenario_mod._CONTROLLER_KEYS)


@pytest.mark.parametrize("name, radii", [
    ("v5_follow", (0.0, 0.0800, 0.1347, 0.0800, 0.1347)),
    ("diamond4_broadcast", (0.0, 0.0218, 0.0218, 0.0388)),
])
def test_guide_formations_certify_to_the_quoted_radii(name: str, radii: tuple) -> None:
    cert = certify(load_formation(ROOT / "examples" / f"{name}.toml"), method="exact")
    cert.check()
    assert cert.radius == pytest.approx(radii, abs=6e-5)
    # The guide prints these radii: they must be the ones the code gives.
    md = (GUIDE / "formations.md").read_text(encoding="utf-8")
    for r in radii[1:]:
        assert f"{r:.4f}" in md


@pytest.mark.parametrize("name", ["v5_depot_sensing", "diamond4_unicycle"])
def test_guide_scenarios_load(name: str) -> None:
    sc = load_scenario(ROOT / "examples" / f"{name}.toml")
    assert sc.planner.kp / 2 <= sc.formation.leader_accel_max
