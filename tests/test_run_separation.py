"""Robot-to-robot separation in closed loop: refused when not certified, measured when run."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from formopt.cli import main
from formopt.exceptions import InfeasibleError
from formopt.simulate import simulate
from tests.test_simulate import pair_scenario


def _tight(sc, offset_x: float):
    robots = tuple(dataclasses.replace(r, offset=(offset_x, 0.0)) if r.parent else r
                   for r in sc.formation.robots)
    return dataclasses.replace(sc, formation=dataclasses.replace(sc.formation, robots=robots))


def test_run_refuses_pair_that_may_touch():
    # Bodies 0.1 + 0.1 m at 0.21 m nominal distance: the certified deviation of the
    # pair (> 0.01 m under K = 0.05) leaves contact possible, so the run is refused.
    sc = _tight(pair_scenario("follow", "worst"), -0.21)
    with pytest.raises(InfeasibleError, match=r"robots 'a' and 'b' may touch"):
        simulate(sc)


def test_summary_robot_gap_matches_brute_force():
    r = simulate(dataclasses.replace(pair_scenario("follow", "worst"), duration_s=6.0))
    s = r.summary()
    gaps = [np.linalg.norm(r.body_positions[:, i] - r.body_positions[:, j], axis=1)
            - r.body_radius[i] - r.body_radius[j]
            for i, j in itertools.combinations(range(len(r.names)), 2)]
    assert s["min_robot_gap_m"] == pytest.approx(float(np.min(gaps)), abs=1e-12)
    assert s["robot_collisions"] == sum(int((g < 0).sum()) for g in gaps) == 0
    # The certified separation holds along the run.
    pair = r.certificate.pairs[0]
    assert s["min_robot_gap_m"] >= pair.min_distance_m - 1e-9


def test_cli_run_refuses_touching_pair_with_exit_2(tmp_path, capsys):
    form = tmp_path / "f.toml"
    form.write_text(
        'mode = "follow"\nleader_accel_max = 0.5\n'
        '[[robots]]\nname = "a"\nbody_radius = 0.1\n'
        '[[robots]]\nname = "b"\nparent = "a"\noffset = [-0.21, 0.0]\nkp = 3.0\nkd = 3.0\n'
        'disturbance = 0.05\nbody_radius = 0.1\n', encoding="utf-8")
    sc = tmp_path / "s.toml"
    sc.write_text(
        'map = "m.npz"\nstart = [1.0, 1.0]\ngoal = [3.0, 1.0]\nformation = "f.toml"\n'
        'duration_s = 5.0\ndt_s = 0.01\n', encoding="utf-8")
    from formopt.grid import OccupancyGrid, save_npz
    save_npz(tmp_path / "m.npz", OccupancyGrid(np.zeros((20, 40), dtype=bool), 0.1, (0.0, 0.0)))
    assert main(["run", str(sc), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'a' and 'b' may touch" in err[0]


def test_certify_json_pairs_listed(tmp_path, capsys):
    from pathlib import Path
    ex = Path(__file__).resolve().parents[1] / "examples" / "paper_triangle.toml"
    assert main(["certify", str(ex), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {(p["a"], p["b"]) for p in out["pairs"]} == {
        tuple(sorted(ab, key=[r["name"] for r in out["robots"]].index))
        for ab in itertools.combinations([r["name"] for r in out["robots"]], 2)}
