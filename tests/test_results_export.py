"""Trajectory exports: SimulationResult.to_pandas / unicycle_state, run --csv, the npz."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import formopt.dynamics as dyn
from formopt.cli import main
from formopt.commands.run import save_trajectory
from formopt.grid import OccupancyGrid
from formopt.scenario import scenario_from_mapping
from formopt.simulate import simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
BASE = ["t", "robot", "x", "y", "vx", "vy", "deviation", "clearance"]
UNICYCLE = ["body_x", "body_y", "heading", "speed", "turn_rate", "force", "torque"]


def small_scenario(robot=None):
    """Two robots around a short wall in a 5 × 3 m room: a run of a few seconds."""
    occ = np.zeros((30, 50), dtype=bool)
    occ[10:20, 24:27] = True
    data = {
        "start": [0.8, 1.5], "goal": [4.2, 1.2], "duration_s": 12.0, "dt_s": 0.01,
        "formation": {"mode": "broadcast", "leader_accel_max": 0.5, "robots": [
            {"name": "a", "body_radius": 0.1},
            {"name": "b", "parent": "a", "offset": [-0.4, 0.0], "kp": 3.0, "kd": 3.0,
             "disturbance": 0.05, "body_radius": 0.1}]},
        "planner": {"kind": "discrete", "control_period_s": 0.1, "speed_max": 0.5, "kp": 0.5},
        "disturbance": {"model": "random", "seed": 1},
    }
    if robot is not None:
        data["robot"] = robot
    return scenario_from_mapping(data, Path("."), grid=OccupancyGrid(occ, 0.1, (0.0, 0.0)))


@pytest.fixture(scope="module")
def unicycle_run():
    """A unicycle run, with the integrator's own state and first-stage F, τ captured."""
    captured = []
    original = dyn.UnicycleFormation.step

    def spy(self, S, a, w):
        out = original(self, S, a, w)
        captured.append((S.copy(), out[2].copy(), out[3].copy()))
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(dyn.UnicycleFormation, "step", spy)
    try:
        r = simulate(small_scenario({"model": "unicycle", "offset_m": 0.05, "mass": 1.0,
                                     "inertia": 0.05}))
    finally:
        mp.undo()
    return r, captured


def test_unicycle_state_is_the_integrators_state_and_inputs(unicycle_run):
    r, captured = unicycle_run
    assert r.reached_goal and len(captured) >= r.t.size - 1 > 100
    u = r.unicycle_state()
    k = r.t.size - 1  # the last recorded step is the final state (not integrated)
    S = np.array([c[0] for c in captured[:k]])
    np.testing.assert_allclose(u["heading"][:k], S[..., 2], atol=1e-9)
    np.testing.assert_allclose(u["speed"][:k], S[..., 3], atol=1e-9)
    np.testing.assert_allclose(u["turn_rate"][:k], S[..., 4], atol=1e-9)
    np.testing.assert_allclose(u["force"][:k], [c[1] for c in captured[:k]], atol=1e-9)
    np.testing.assert_allclose(u["torque"][:k], [c[2] for c in captured[:k]], atol=1e-9)
    assert np.abs(u["force"]).max() > 0.1 and np.abs(u["turn_rate"]).max() > 0.01


def test_to_pandas_one_row_per_step_and_robot(unicycle_run):
    r, _ = unicycle_run
    df = r.to_pandas()
    steps, n = r.deviation.shape
    assert list(df.columns) == BASE + UNICYCLE and len(df) == steps * n
    b = df[df.robot == "b"]
    np.testing.assert_array_equal(b.t, r.t)
    np.testing.assert_array_equal(b[["x", "y"]].to_numpy(), r.positions[:, 1])
    np.testing.assert_array_equal(b[["vx", "vy"]].to_numpy(), r.velocities[:, 1])
    np.testing.assert_array_equal(b.deviation, r.deviation[:, 1])
    np.testing.assert_array_equal(b.clearance, r.clearance[:, 1])
    np.testing.assert_array_equal(b[["body_x", "body_y"]].to_numpy(), r.body_positions[:, 1])
    np.testing.assert_array_equal(b.heading, r.headings[:, 1])


def test_double_integrator_table_has_no_unicycle_columns():
    r = simulate(small_scenario())
    assert r.unicycle_state() is None
    df = r.to_pandas()
    assert list(df.columns) == BASE and len(df) == r.t.size * 2
    assert (df.groupby("robot").size() == r.t.size).all()


def test_npz_stores_unicycle_state(unicycle_run, tmp_path):
    r, _ = unicycle_run
    save_trajectory(tmp_path / "t.npz", r)
    u = r.unicycle_state()
    with np.load(tmp_path / "t.npz") as z:
        for key in ("heading", "speed", "turn_rate", "force", "torque"):
            np.testing.assert_array_equal(z[f"unicycle_{key}"], u[key])


@pytest.fixture()
def trap(tmp_path):
    (tmp_path / "maps").mkdir()
    shutil.copy(EXAMPLES / "maps" / "u_trap.npz", tmp_path / "maps" / "u_trap.npz")
    p = tmp_path / "trap.toml"
    text = (EXAMPLES / "u_trap.toml").read_text(encoding="utf-8")
    p.write_text(text.replace("duration_s = 60.0", "duration_s = 20.0"), encoding="utf-8")
    return p


def test_run_csv_matches_the_npz_and_never_overwrites(trap, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(trap), "--out", str(out), "--csv"]) == 0
    assert "wrote" in capsys.readouterr().out
    df = pd.read_csv(out / "trajectory.csv")
    assert list(df.columns) == BASE
    with np.load(out / "trajectory.npz") as z:
        n = z["positions"].shape[1]
        assert len(df) == z["t"].size * n
        np.testing.assert_allclose(df.t.to_numpy().reshape(-1, n)[:, 0], z["t"], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(df[["x", "y"]].to_numpy().reshape(-1, n, 2),
                                   z["positions"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(df.deviation.to_numpy().reshape(-1, n), z["deviation"],
                                   rtol=0, atol=1e-12)
        assert not any(k.startswith("unicycle_") for k in z.files)
    # formopt may replace its own unchanged csv; a user's edited one needs --force.
    assert main(["run", str(trap), "--out", str(out), "--csv"]) == 0
    (out / "trajectory.csv").write_text("mine\n")
    capsys.readouterr()
    assert main(["run", str(trap), "--out", str(out), "--csv"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory.csv exists" in err and "--force" in err
    assert (out / "trajectory.csv").read_text() == "mine\n"


def test_csv_needs_out(trap, capsys):
    assert main(["run", str(trap), "--csv"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out DIR" in err


def test_plot_and_rich_display(unicycle_run):
    r, _ = unicycle_run
    figs = r.plot()
    assert set(figs) == {"run", "flo_nf_path", "deviation", "values"}
    from matplotlib.figure import Figure

    assert all(isinstance(f, Figure) and f.axes for f in figs.values())
    png = r._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert repr(r).startswith("SimulationResult(planner='discrete', robots=['a', 'b']")
    assert len(repr(r)) < 200
