"""Tests of ``formopt run`` and ``formopt compare`` (formopt.commands.run / compare)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from formopt.cli import main

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

U_TRAP = (EXAMPLES / "u_trap.toml").read_text(encoding="utf-8")


@pytest.fixture()
def trap(tmp_path):
    """A copy of the U-trap example (its map beside it) that tests may edit."""
    (tmp_path / "maps").mkdir()
    shutil.copy(EXAMPLES / "maps" / "u_trap.npz", tmp_path / "maps" / "u_trap.npz")
    p = tmp_path / "trap.toml"
    p.write_text(U_TRAP.replace("duration_s = 60.0", "duration_s = 20.0"), encoding="utf-8")
    return p


def _edit(path: Path, old: str, new: str) -> Path:
    text = path.read_text(encoding="utf-8")
    assert old in text, old
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def test_run_writes_the_design_files(trap, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(trap), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads((out / "summary.json").read_text()) == printed
    for key in ("reached_goal", "collisions", "min_clearance_m", "time_to_goal_s",
                "ur_violations", "planner", "solve_ms", "fallbacks", "path_length_m"):
        assert key in printed
    assert set(printed["solve_ms"]) == {"median", "p95", "max"}
    assert printed["reached_goal"] and printed["collisions"] == 0
    with np.load(out / "trajectory.npz") as z:
        steps = z["t"].shape[0]
        assert z["positions"].shape == (steps, 1, 2)
        assert list(z["names"]) == ["robot"] and z["body_radius"].shape == (1,)
        np.testing.assert_allclose(np.diff(z["t"]), 0.01)
        assert np.linalg.norm(z["positions"][-1, 0] - [8.5, 4.0]) <= 0.1
    for fig in ("run.png", "flo_nf_path.png", "deviation.png", "values.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # formopt may replace its own unchanged outputs; a user's file needs --force.
    assert main(["run", str(trap), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    (out / "summary.json").write_text("{}")
    assert main(["run", str(trap), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1


def test_run_planner_override_and_text_output(trap, capsys):
    assert main(["run", str(trap), "--planner", "classic"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("classic planner: did not reach the goal")


@pytest.mark.slow
def test_run_animate_writes_mp4_with_ffmpeg_else_gif(trap, tmp_path, capsys):
    from formopt.plot import animation_suffix

    _edit(trap, "duration_s = 20.0", "duration_s = 2.0")
    out = tmp_path / "anim"
    assert main(["run", str(trap), "--out", str(out), "--animate"]) == 0
    data = (out / f"run{animation_suffix()}").read_bytes()
    assert data[4:8] == b"ftyp" if animation_suffix() == ".mp4" else data[:3] == b"GIF"
    # An animation of the user's is not overwritten without --force.
    (out / f"run{animation_suffix()}").write_bytes(b"mine")
    assert main(["run", str(trap), "--out", str(out), "--animate"]) == 2


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("dt_s = 0.01", "dt_s = 0.01\nspeed = 2", "unknown key 'speed'"),
        ("kind = \"discrete\"", "kind = \"discrete\"\nlookahead = 3", "unknown key 'lookahead'"),
        ("duration_s = 20.0", "duration_s = \"long\"", "duration_s: expected a number"),
        ("maps/u_trap.npz", "maps/nowhere.npz", "no such map"),
        ("start = [2.0, 4.0]", "start = [6.1, 4.0]", r"start \[6.1, 4.0\] lies in an obstacle"),
        ("start = [2.0, 4.0]", "start = [5.7, 4.0]", "start .* lies in the formation-leader"),
        ("goal = [8.5, 4.0]", "goal = [6.4, 4.0]", "goal .* lies in the formation-leader"),
        ("[disturbance]", "[sensor]\nrange_m = 0.5\n\n[disturbance]",
         "the braking argument needs a range"),
        ("kp = 1.0", "kp = 9.0", "accel_max"),
        ("start = [2.0, 4.0]", "start = [2.0, 4.0", "not valid TOML"),
        ("model = \"none\"", "model = \"evil\"", "model: expected one of"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(trap, capsys, old, new, match):
    import re

    _edit(trap, old, new)
    out = trap.parent / "never"
    assert main(["run", str(trap), "--json", "--out", str(out)]) == 2
    assert not out.exists()  # nothing is created for a scenario that cannot run
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert re.search(match, captured.err), captured.err


def test_inconsistent_kp_is_rejected_naming_both_numbers(trap, capsys):
    _edit(trap, "leader_accel_max = 1.0", "leader_accel_max = 0.5")
    _edit(trap, "kp = 1.0", "kp = 4.0")
    assert main(["run", str(trap), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    # a_max and (kp/2)·G, with G = 1 (the octile NF's slope), and the largest kp
    assert "(kp/2)·G = 2 m/s²" in err and "got accel_max = 0.5 m/s²" in err
    assert "kp = 4" in err and "G = 1 " in err and "largest admissible kp is 1)" in err
    # DESIGN's kp = 1 with the same a_max runs.
    _edit(trap, "kp = 4.0", "kp = 1.0")
    assert main(["run", str(trap), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["reached_goal"]


def test_goal_not_connected_exit_2(tmp_path, capsys):
    from formopt.grid import OccupancyGrid, save_npz

    occ = np.zeros((80, 100), dtype=bool)       # the U-trap's room, split by a wall
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 50:52] = True
    (tmp_path / "maps").mkdir()
    save_npz(tmp_path / "maps" / "u_trap.npz", OccupancyGrid(occ, 0.1, (0.0, 0.0)))
    p = tmp_path / "split.toml"
    p.write_text(U_TRAP, encoding="utf-8")
    assert main(["run", str(p)]) == 2
    assert "not connected" in capsys.readouterr().err


def test_missing_scenario_exit_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


@pytest.mark.slow
def test_compare_reports_side_by_side(trap, tmp_path, capsys):
    pytest.importorskip("formopt.planner.continuous")
    out = tmp_path / "cmp"
    assert main(["compare", str(trap), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert json.loads((out / "compare.json").read_text()) == report
    assert set(report["planners"]) == {"discrete", "continuous", "classic"}
    for p in report["planners"].values():
        assert {"reached_goal", "time_to_goal_s", "path_length_m", "min_clearance_m",
                "solve_ms", "fallbacks"} <= set(p)
    assert report["planners"]["discrete"]["reached_goal"]
    assert report["planners"]["continuous"]["reached_goal"]
    assert not report["planners"]["classic"]["reached_goal"]
    frac = report["terminal_value_le_discrete_fraction"]
    assert 0.0 <= report["solver_value_le_discrete_fraction"] <= frac <= 1.0
    assert len(report["terminal_values"]["continuous"]) > 0
    for kind in ("discrete", "continuous", "classic"):
        assert (out / kind / "summary.json").exists()
    assert (out / "compare.png").exists() and (out / "values.png").exists()


def test_terminal_value_fraction_counts_steps_where_continuous_is_not_worse():
    from types import SimpleNamespace

    from formopt.commands.compare import compare

    def fake(plan, disc, own=None):
        plan, disc = np.array(plan), np.array(disc)
        own = plan if own is None else np.array(own)
        summary = {k: 0 for k in ("reached_goal", "time_to_goal_s", "path_length_m",
                                  "min_clearance_m", "solve_ms", "fallbacks", "collisions",
                                  "ur_violations")}
        summary["simulated_s"] = 1.0
        return SimpleNamespace(leader_plan_values=plan, discrete_values=disc,
                               continuous_values=own, summary=lambda: summary,
                               reached_goal=True, fallbacks=np.zeros(plan.size, dtype=bool))

    runs = {"discrete": fake([3.0, 2.0], [3.0, 2.0]),
            "continuous": fake([2.0, 1.5, 1.2, 1.0], [2.5, 1.5, 1.1, 1.0 - 1e-12],
                               own=[2.0, float("nan"), 1.3, 1.0])}
    report = compare(runs)
    # 2.0 < 2.5, 1.5 = 1.5, 1.2 > 1.1 (worse), 1.0 vs 1.0 - 1e-12 (a tie within rounding)
    assert report["terminal_value_le_discrete_fraction"] == 0.75
    # The solver alone: 2.0 better, no solution (NaN: worse), 1.3 worse, 1.0 a tie.
    assert report["solver_value_le_discrete_fraction"] == 0.5
    assert report["terminal_values"]["continuous"] == [2.0, 1.5, 1.2, 1.0]
