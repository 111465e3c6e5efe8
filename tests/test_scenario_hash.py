"""``scenario_sha256`` names the map by content: portable across checkouts, yet sensitive."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from formopt.scenario import load_scenario
from formopt.scenario_io import scenario_from_toml, scenario_sha256, scenario_to_toml

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_same_scenario_in_another_checkout_hashes_alike(tmp_path):
    shutil.copytree(EXAMPLES, tmp_path / "examples")
    here = load_scenario(EXAMPLES / "u_trap.toml")
    there = load_scenario(tmp_path / "examples" / "u_trap.toml")
    assert here.map_path != there.map_path
    assert scenario_sha256(here) == scenario_sha256(there)


def test_map_content_and_motion_change_the_hash():
    sc = load_scenario(EXAMPLES / "u_trap.toml")
    occ = sc.grid.occupied.copy()
    free = np.argwhere(~occ)[0]
    occ[tuple(free)] = True
    other = dataclasses.replace(sc, grid=sc.grid.with_cells(occupied=occ))
    assert scenario_sha256(other) != scenario_sha256(sc)
    turn = load_scenario(EXAMPLES / "corridor_turn.toml")
    motion = dataclasses.replace(turn.formation_motion,
                                 heading_bins=turn.formation_motion.heading_bins + 1)
    assert scenario_sha256(dataclasses.replace(turn, formation_motion=motion)) != \
        scenario_sha256(turn)


def test_rotating_scenario_round_trips_its_motion(tmp_path):
    sc = load_scenario(EXAMPLES / "corridor_turn.toml")
    back = scenario_from_toml(scenario_to_toml(sc), grid=sc.grid,
                              source=tmp_path / "scenario.toml")
    assert back.formation_motion == sc.formation_motion
