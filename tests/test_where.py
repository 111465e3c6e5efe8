"""Start/goal diagnostics and ``formopt where`` (formopt.where) on the shared real maps."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from formopt.cli import main
from formopt.exceptions import InfeasibleError
from formopt.grid import OccupancyGrid
from formopt.pipeline import leader_maps, true_grid
from formopt.planner import check_reachable
from formopt.scenario import load_scenario
from formopt.where import blocking_robot, check_endpoints, connected

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="module", params=["turtlebot3_world.toml", "narrow_passage.toml"])
def world(request):
    """A real-map scenario with its true map and FLO (as prepare computes them)."""
    sc = load_scenario(EXAMPLES / request.param)
    truth = true_grid(sc.grid)
    flo = leader_maps(truth, sc.formation, sc.certify_method, None, sc.robot).flo
    return sc, truth, flo, EXAMPLES / request.param


def _suggested(message: str, name: str) -> np.ndarray:
    m = re.search(rf"nearest admissible {name}: \[([-0-9.e]+), ([-0-9.e]+)\]", message)
    assert m, message
    return np.array([float(m.group(1)), float(m.group(2))])


def _flo_only_points(truth, flo, k=4, seed=0):
    """Centres of free map cells that lie in the FLO (some region would hit a wall)."""
    cells = np.argwhere(flo.blocked & ~truth.occupied & ~truth.unknown)
    rng = np.random.default_rng(seed)
    return [truth.cell_center(r, c) for r, c in cells[rng.choice(len(cells), k)]]


def _square_gap(centre, cell, h, origin):
    lo = np.array(origin) + np.array([cell[1], cell[0]]) * h
    g = np.maximum(0.0, np.maximum(lo - centre, centre - (lo + h)))
    return float(np.hypot(*g))


def test_start_or_goal_in_flo_names_robot_obstacle_and_an_admissible_fix(world):
    sc, truth, flo, _ = world
    h = truth.resolution_m
    nf = leader_maps(truth, sc.formation, sc.certify_method, sc.goal, sc.robot).nf
    for xy in _flo_only_points(truth, flo):
        with pytest.raises(InfeasibleError) as err:
            check_endpoints(flo, sc.formation.names, xy, sc.goal)
        msg = str(err.value)
        assert "\n" not in msg and msg.startswith("start [")
        why = blocking_robot(flo, xy)
        assert why is not None and f"robot {sc.formation.names[why.robot]!r}" in msg
        assert f"(row {why.cell[0]}, col {why.cell[1]})" in msg
        # The named obstacle is real, and the named region reaches it from the cell.
        assert why.off_map or truth.occupied[why.cell]
        disc = flo.regions[why.robot]
        gap = _square_gap(xy + np.array(disc.center), why.cell, h, truth.origin_xy)
        assert gap - disc.radius == pytest.approx(why.gap_m, abs=1e-9)
        assert why.gap_m <= h * np.sqrt(2) + 1e-9  # within the leader's closed cell
        # The suggestion is what the planner itself accepts, and near.
        fix = _suggested(msg, "start")
        check_reachable(flo, nf, fix, sc.goal)
        assert np.linalg.norm(fix - xy) <= 2.0
        # The goal side says the same for the goal.
        with pytest.raises(InfeasibleError, match=r"^goal \[.*nearest admissible goal"):
            check_endpoints(flo, sc.formation.names, sc.start, xy)


def test_obstacle_cell_and_cell_boundary_are_refused_with_a_fix(world):
    sc, truth, flo, _ = world
    nf = leader_maps(truth, sc.formation, sc.certify_method, sc.goal, sc.robot).nf
    r, c = np.argwhere(truth.occupied)[len(np.argwhere(truth.occupied)) // 2]
    wall = truth.cell_center(r, c)
    with pytest.raises(InfeasibleError, match="lies in an obstacle cell of the map") as err:
        check_endpoints(flo, sc.formation.names, wall, sc.goal)
    check_reachable(flo, nf, _suggested(str(err.value), "start"), sc.goal)
    # On the edge between a free and a blocked FLO cell: refused (cells are closed),
    # although the free cell's own lookup says free.
    rr, cc = np.argwhere(flo.free[:, 1:] & flo.blocked[:, :-1])[0]
    edge = truth.cell_center(rr, cc + 1) - [truth.resolution_m / 2, 0.0]
    with pytest.raises(InfeasibleError, match="FLO cells are closed|overlaps") as err:
        check_endpoints(flo, sc.formation.names, edge, sc.goal)
    with pytest.raises(InfeasibleError):
        check_reachable(flo, nf, edge, sc.goal)
    check_reachable(flo, nf, _suggested(str(err.value), "start"), sc.goal)
    check_endpoints(flo, sc.formation.names, sc.start, sc.goal)  # the example is fine


def test_unconnected_goal_suggests_a_start_in_the_goal_component():
    occ = np.zeros((30, 60), dtype=bool)
    occ[:, 29:31] = True  # a wall splits the room
    from formopt.flo import Disc, leader_obstacles

    flo = leader_obstacles(OccupancyGrid(occ, 0.1, (0.0, 0.0)), [Disc((0.0, 0.0), 0.2)])
    assert not connected(flo, (1.0, 1.5), (5.0, 1.5))
    with pytest.raises(InfeasibleError, match="not connected") as err:
        check_endpoints(flo, ("robot",), (1.0, 1.5), (5.0, 1.5))
    fix = _suggested(str(err.value), "start")
    assert fix[0] > 3.0 and connected(flo, fix, (5.0, 1.5))


def test_run_prints_one_line_with_the_fix(tmp_path, capsys):
    shutil.copytree(EXAMPLES / "maps" / "turtlebot3_world", tmp_path / "maps" / "turtlebot3_world")
    text = (EXAMPLES / "turtlebot3_world.toml").read_text(encoding="utf-8")
    p = tmp_path / "s.toml"
    p.write_text(text.replace("start = [-1.6, 0.55]", "start = [-2.275, 0.675]"))
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "robot 'port'" in err and "nearest admissible start" in err
    fix = _suggested(err, "start")
    sc = dataclasses.replace(load_scenario(p), start=tuple(fix))
    from formopt.pipeline import prepare

    prepare(sc)  # the suggestion passes every check of a run
    assert main(["where", str(p), "--count", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == err.split("error: ", 1)[1].rstrip("\n")  # the same refusal line
    assert f"[{fix[0]:.6g}, {fix[1]:.6g}]  " in lines[2]  # ... and its fix listed first


def test_where_lists_admissible_positions_on_both_sides(world, capsys):
    sc, truth, flo, path = world
    near = (np.asarray(sc.start) + np.asarray(sc.goal)) / 2
    assert main(["where", str(path), "--near", *map(str, near), "--count", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["connected"] and out["start"]["admissible"] and out["goal"]["admissible"]
    nf = leader_maps(truth, sc.formation, sc.certify_method, sc.goal, sc.robot).nf
    for side in ("start", "goal"):
        cands = out[side]["candidates"]
        assert len(cands) == 4 and out[side]["connected_to"] == {"start": "goal",
                                                                  "goal": "start"}[side]
        dist = [c["distance_m"] for c in cands]
        assert dist == sorted(dist)
        for c in cands:
            xy = np.array([c["x"], c["y"]])
            assert np.linalg.norm(xy - near) == pytest.approx(c["distance_m"])
            if side == "start":
                check_reachable(flo, nf, xy, sc.goal)
            else:
                assert connected(flo, sc.start, xy)
            # The margin is a true clearance to the FLO: points just inside it are free.
            ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            ring = xy + 0.999 * c["margin_m"] * np.stack([np.cos(ang), np.sin(ang)], -1)
            assert flo.is_free(ring).all()
            beyond = xy + (c["margin_m"] + 1.5 * truth.resolution_m) * np.stack(
                [np.cos(ang), np.sin(ang)], -1)
            assert not flo.is_free(beyond).all()


def test_where_text_and_bad_count(capsys):
    path = EXAMPLES / "turtlebot3_world.toml"
    assert main(["where", str(path), "--count", "2"]) == 0
    out = capsys.readouterr().out
    assert "start [-1.6, 0.55]: admissible" in out and out.count(" m away, margin ") == 4
    assert main(["where", str(path), "--count", "0"]) == 2
    assert "--count" in capsys.readouterr().err


def test_min_margin_keeps_only_roomy_positions(capsys):
    path = EXAMPLES / "turtlebot3_world.toml"
    args = ["where", str(path), "--near", "0", "0", "--count", "3", "--json"]
    assert main(args) == 0
    tight = json.loads(capsys.readouterr().out)["start"]["candidates"]
    assert main([*args, "--min-margin", "0.2"]) == 0
    roomy = json.loads(capsys.readouterr().out)["start"]["candidates"]
    assert min(c["margin_m"] for c in tight) < 0.2 <= min(c["margin_m"] for c in roomy)
    assert roomy[0]["distance_m"] >= tight[-1]["distance_m"]
    assert main([*args, "--min-margin", "-1"]) == 2
    assert "--min-margin" in capsys.readouterr().err


def test_map_edge_is_named_as_the_obstacle():
    from formopt.flo import Disc, leader_obstacles

    room = OccupancyGrid(np.zeros((20, 20), dtype=bool), 0.1, (0.0, 0.0))
    flo = leader_obstacles(room, [Disc((0.0, 0.0), 0.1), Disc((-0.5, 0.0), 0.1)])
    xy = (0.55, 1.0)  # the follower's disc would leave the map on the left
    why = blocking_robot(flo, xy)
    assert why is not None and why.robot == 1 and why.off_map and why.cell[1] < 0
    with pytest.raises(InfeasibleError, match="robot 'b'.*beyond the map's edge") as err:
        check_endpoints(flo, ("a", "b"), xy, (1.5, 1.0))
    assert _suggested(str(err.value), "start")[0] > 0.55
