"""``formopt run`` / ``formopt flo`` on the rotation examples (issue 12)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from formopt.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of an example (with its map) with one text edit."""
    shutil.copytree(EXAMPLES / "maps", tmp_path / "maps", dirs_exist_ok=True)
    text = (EXAMPLES / name).read_text()
    assert old in text
    out = tmp_path / name
    out.write_text(text.replace(old, new))
    return out


def test_corridor_turn_rotating_reaches_the_goal_certified(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(EXAMPLES / "corridor_turn.toml"), "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reached_goal"] and summary["collisions"] == 0
    assert summary["ur_violations"] == 0 and summary["v_non_increasing"]
    assert abs(abs(summary["heading_deg"]["final"]) - 90) < 10
    traj = np.load(out / "trajectory.npz")
    assert traj["heading"].shape == traj["scale"].shape == traj["t"].shape
    radius = traj["radius"]
    # re-check UR from the written arrays: deviation within the radius used, every step
    assert np.all(traj["deviation"] <= radius[None] + 1e-9)
    for r in summary["robots"]:
        assert r["certified_radius"] >= r["fixed_shape_radius"]
        assert r["max_deviation"] <= r["certified_radius"] + 1e-9
    for name in ("poses.png", "heading_scale.png", "deviation.png"):
        assert (out / name).stat().st_size > 0
    # Reproducible like every run folder: the resolved scenario (motion included) with the
    # summary's hash, committed through the manifest; the rerun refuses nothing it wrote.
    from formopt.scenario import load_scenario
    from formopt.scenario_io import scenario_sha256

    again = load_scenario(out / "scenario.toml")
    assert again.formation_motion == load_scenario(EXAMPLES / "corridor_turn.toml").formation_motion
    assert summary["scenario_sha256"] == scenario_sha256(again)
    manifest = json.loads((out / ".formopt-manifest.json").read_text())
    assert manifest["complete"] and "scenario.toml" in manifest["files"]
    assert not list(out.glob(".formopt-staging-*"))


def test_corridor_turn_fixed_shape_is_not_connected(tmp_path, capsys):
    sc = edited(tmp_path, "corridor_turn.toml", "rotate = true\nheading_rate_max = 10.0     "
                "# deg/s\nheading_accel_max = 10.0    # deg/s²", "rotate = false")
    assert main(["run", str(sc)]) == 2
    assert "not connected" in capsys.readouterr().err


def test_shrink_gap_shrinks_and_grows_back(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(EXAMPLES / "shrink_gap.toml"), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reached_goal"] and summary["collisions"] == 0
    assert summary["ur_violations"] == 0
    assert summary["scale"]["min"] < 0.8 and summary["scale"]["final"] >= 0.85


@pytest.mark.parametrize("old,new,match", [
    ("heading_bins = 36", "heading_bins = 36\nspin = true", "unknown key"),
    ("heading_accel_max = 10.0", "heading_accel_max = 0.0", "heading_accel_max > 0"),
    ("method = \"exact\"", "method = \"paper\"", "only the exact method"),
])
def test_bad_motion_tables_exit_2(tmp_path, capsys, old, new, match):
    sc = edited(tmp_path, "corridor_turn.toml", old, new)
    assert main(["run", str(sc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_flo_heading_slice_and_all_headings(tmp_path, capsys):
    sc = str(EXAMPLES / "corridor_turn.toml")
    npz = tmp_path / "all.npz"
    assert main(["flo", sc, "--all-headings", "--out", str(npz)]) == 0
    lifted = np.load(npz)["flo"]
    assert lifted.shape == (1, 36, 60, 100)
    one = tmp_path / "h90.npz"
    assert main(["flo", sc, "--heading", "90", "--out", str(one)]) == 0
    assert np.array_equal(np.load(one)["flo"], lifted[0, 9])
    assert main(["flo", sc, "--all-headings"]) == 2
    assert "expected --out" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--animate", "--csv"])
def test_unsupported_run_flags_with_a_moving_formation_exit_2(tmp_path, capsys, flag):
    out = tmp_path / "run"
    assert main(["run", str(EXAMPLES / "corridor_turn.toml"), "--out", str(out), flag]) == 2
    assert f"{flag} is not supported" in capsys.readouterr().err
    assert not out.exists()
