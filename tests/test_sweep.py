"""Tests of ``formopt sweep`` and :mod:`formopt.sweep` (spec, engine on Dask, store, report)."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formopt.cli import main
from formopt.grid import OccupancyGrid, save_npz
from formopt.scenario import load_scenario
from formopt.scenario_io import scenario_sha256, scenario_to_toml, vary
from formopt.sweep import expand, load_spec, run_sweep
from formopt.sweep.store import columns, flatten
from formopt.sweep.worker import run_task

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
FORMOPT = [PYTHON, "-m", "formopt"]
DASK = str(Path(PYTHON).parent / "dask")

# A 7 x 6 m room (0.1 m cells) with one pillar; the paper triangle, 1 s simulated.
SCENARIO = """\
map = "room.npz"
start = [2.0, 3.0]
goal = [5.8, 3.0]
duration_s = 1.0
dt_s = 0.01

[formation]
mode = "broadcast"
leader_accel_max = 0.5

[[formation.robots]]
name = "leader"
body_radius = 0.1

[[formation.robots]]
name = "left"
parent = "leader"
offset = [-1.5, 0.75]
kp = 1.0
kd = 1.0
disturbance = 0.0416666666666667
body_radius = 0.1

[[formation.robots]]
name = "right"
parent = "leader"
offset = [-1.5, -0.75]
kp = 1.0
kd = 1.0
disturbance = 0.0416666666666667
body_radius = 0.1

[disturbance]
model = "random"
seed = 10
"""

# The documented first columns of runs.csv after the swept keys (issue 11, sweep.md).
DOCUMENTED = ["repeat", "seed", "status", "message", "reached_goal", "collisions",
              "ur_violations", "min_clearance_m", "time_to_goal_s", "path_length_m",
              "solve_ms_median", "solve_ms_p95", "max_deviation_to_radius", "wall_s"]
# Timing-dependent summary values: everything else must repeat exactly.
TIMING = ("wall_s", "realtime_factor", "solve_ms")


@pytest.fixture()
def room(tmp_path):
    """Map, base scenario and a helper writing sweep files into ``tmp_path``."""
    occ = np.zeros((60, 70), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[25:35, 35:38] = True
    save_npz(tmp_path / "room.npz", OccupancyGrid(occ, 0.1, (0.0, 0.0)))
    (tmp_path / "base.toml").write_text(SCENARIO, encoding="utf-8")
    return tmp_path


def _sweep(d: Path, body: str, name: str = "sweep.toml") -> Path:
    p = d / name
    p.write_text('scenario = "base.toml"\n' + body, encoding="utf-8")
    return p


# goal 3.6 lies in the pillar: that point is infeasible, the sweep goes on.
GRID = """
repeats = 2
[grid]
"formation.robots.left.kp" = [1.0, 2.0]
"goal" = [[5.8, 3.0], [3.6, 3.0]]
"""


@pytest.fixture(scope="module")
def client():
    """A real LocalCluster: 2 single-threaded worker processes."""
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    cl = Client(cluster)
    yield cl
    cl.close()
    cluster.close()


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------- spec


def test_expand_grid_sample_repeats_and_seeds(room):
    spec = load_spec(_sweep(room, """
repeats = 3
[grid]
"planner.kind" = ["discrete", "continuous"]
[sample]
n = 4
seed = 620
"formation.robots.left.kd" = { uniform = [0.5, 4.0] }
"""))
    runs = expand(spec)
    assert spec.keys == ("planner.kind", "formation.robots.left.kd")
    assert len(runs) == 2 * 4 * 3
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.seed for r in runs[:3]] == [10, 11, 12] and [r.repeat for r in runs[:3]] == [0, 1, 2]
    kds = [dict(r.values)["formation.robots.left.kd"] for r in runs]
    assert all(0.5 <= k <= 4.0 for k in kds) and len(set(kds)) == 4
    # Same file, same runs: seeded samples and hashes of the resolved scenarios.
    assert [r.run_id for r in expand(load_spec(spec.source))] == [r.run_id for r in runs]
    r = runs[5]
    sc = load_scenario(room / "base.toml")
    v = dict(r.values)
    want = vary(sc, {**v, "disturbance.seed": r.seed})
    assert scenario_to_toml(want) == r.scenario_toml
    assert r.run_id == scenario_sha256(want)[:16]


def test_vary_a_scenario_by_dotted_path_from_python(room):
    sc = load_scenario(room / "base.toml")
    v = vary(sc, {"formation.robots.right.kd": 3.0, "planner.kind": "continuous",
                  "disturbance.seed": 4, "sensor.range_m": 6.0})
    right = v.formation.robots[2]
    assert right.name == "right" and right.kd == 3.0 and v.formation.robots[1].kd == 1.0
    assert v.planner.kind == "continuous" and v.disturbance.seed == 4
    assert v.sensor is not None and v.sensor.range_m == 6.0
    assert v.grid is sc.grid  # the map is not reloaded for a gain
    assert sc.formation.robots[2].kd == 1.0  # the original is untouched


BAD_SPECS = [
    ('bogus = 1\n[grid]\n"planner.kp" = [1.0]\n', "'bogus'"),
    ('[grid]\n"planner.foo" = [1.0]\n', "planner.foo"),
    ('[grid]\n"nothing.here" = [1.0]\n', "nothing.here"),
    ('[grid]\n"formation.robots.bob.kp" = [1.0]\n', "bob"),
    ('[grid]\n"formation.robots.left" = [1.0]\n', "formation.robots.left"),
    ('[grid]\n"planner.kp" = []\n', "planner.kp"),
    ('[grid]\n"planner.kp" = 2.0\n', "planner.kp"),
    ('[grid]\n"planner.kp" = ["fast"]\n', "planner.kp"),
    ('[grid]\n"planner.kind" = ["discrete", "discrete"]\n', "planner.kind"),
    ('[grid]\n"disturbance.seed" = [1.5]\n', "disturbance.seed"),
    ('[grid]\n"formation.robots.left.kp" = [-1.0]\n', "formation.robots.left.kp"),
    ('[grid]\n"map" = ["missing.npz"]\n', "map"),
    ('[grid]\n"start.x" = [1.0]\n', "start.x"),
    ('repeats = 0\n[grid]\n"planner.kp" = [1.0]\n', "repeats"),
    ('\n', "nothing to sweep"),
    ('[sample]\nseed = 1\n"planner.kp" = { uniform = [0.5, 1.0] }\n', "[sample] n"),
    ('[sample]\nn = 2\n"planner.kp" = { normal = [0.5, 1.0] }\n', "planner.kp"),
    ('[sample]\nn = 2\n"planner.kp" = { uniform = [2.0, 1.0] }\n', "planner.kp"),
    ('[sample]\nn = 2\n"planner.kp" = { uniform = [-1.0, 1.0] }\n', "planner.kp"),
    ('[grid]\n"planner.kp" = [1.0]\n[sample]\nn = 2\n"planner.kp" = { uniform = [1, 2] }\n',
     "planner.kp"),
    ('[grid]\n"planner.control_period_s" = [0.1, 0.105]\n', "planner.control_period_s"),
]


@pytest.mark.parametrize(("body", "named"), BAD_SPECS)
def test_bad_spec_exits_2_naming_the_key_before_anything_runs(room, capsys, body, named):
    out = room / "out"
    assert main(["sweep", str(_sweep(room, body)), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formopt sweep: error:"), err
    assert named in err[0]
    assert not out.exists()


def test_bad_scenario_and_missing_file_exit_2(room, capsys):
    assert main(["sweep", str(room / "nope.toml"), "--out", str(room / "o")]) == 2
    p = room / "s.toml"
    p.write_text('scenario = "nope.toml"\n[grid]\n"planner.kp" = [1.0]\n')
    assert main(["sweep", str(p), "--out", str(room / "o")]) == 2
    assert "scenario" in capsys.readouterr().err
    assert main(["sweep", str(_sweep(room, GRID)), "--out", str(room / "o"),
                 "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_a_failing_run_is_an_error_row_not_the_end(room):
    run = expand(load_spec(_sweep(room, GRID)))[0]
    task = run.task()
    task["grid_sha256"] = "0" * 64  # the map on "this worker" is not the sweep's
    res = run_task(task)
    assert res["status"] == "error" and "differs" in res["message"]
    assert res["summary"] is None


# ----------------------------------------------------------------------------- engine


def test_local_cluster_sweep_files_columns_and_resume(room, client):
    spec = load_spec(_sweep(room, GRID))
    out = room / "out"
    df = run_sweep(spec, out, client=client, progress=False)
    runs = expand(spec)
    assert len(df) == len(runs) == 8
    # Both workers ran, and each loaded the map at most once for its four or so runs.
    from formopt.sweep.worker import map_loads

    here = str((room / "room.npz").resolve())
    loads = [[p for p in v if p == here] for v in client.run(map_loads).values()]
    assert 1 <= sum(len(v) for v in loads) <= 2
    assert all(len(v) <= 1 for v in loads)

    rows = _rows(out / "runs.csv")
    header = list(rows[0])
    assert header == columns(spec.keys, ["leader", "left", "right"])
    assert header[:3] == ["run_id", "formation.robots.left.kp", "goal"]
    assert header[3:3 + len(DOCUMENTED)] == DOCUMENTED
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in runs)
    status = {r["run_id"]: r["status"] for r in rows}
    bad = [r.run_id for r in runs if dict(r.values)["goal"] == [3.6, 3.0]]
    assert {status[b] for b in bad} == {"infeasible"}
    assert {status[r.run_id] for r in runs if r.run_id not in bad} == {"ok"}
    assert all("obstacle" in r["message"] for r in rows if r["status"] == "infeasible")

    # Every scalar of summary.json has its column; the run directory holds the two files.
    ok = next(r for r in rows if r["status"] == "ok")
    d = out / "runs" / ok["run_id"]
    summary = json.loads((d / "summary.json").read_text())
    assert set(flatten(summary)) <= set(header)
    assert summary["scenario_sha256"].startswith(ok["run_id"]) and summary["seed"] == int(
        ok["seed"])
    assert float(ok["max_deviation_to_radius"]) == summary["max_deviation_to_radius"]
    assert sorted(p.name for p in d.iterdir() if not p.name.startswith(".")) == [
        "scenario.toml", "summary.json"]
    assert not (out / "runs" / bad[0] / "summary.json").exists()

    meta = json.loads((out / "sweep.json").read_text())
    assert meta["spec"]["keys"] == list(spec.keys) and meta["formopt_version"]
    assert meta["started"] and meta["ended"] and meta["counts"]["infeasible"] == 4
    report = (out / "report.md").read_text()
    worst = max(float(r["max_deviation_to_radius"]) for r in rows if r["status"] == "ok")
    assert f"worst max_deviation_to_radius: {worst:.4f}" in report
    assert report.count("infeasible: ") == 4  # one line per failing run
    for name in ("report_formation.robots.left.kp.png", "report_goal.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"

    # Rerun: everything is skipped, nothing is written twice.
    before = (out / "runs.csv").read_bytes()
    from formopt.sweep import SweepOutcome

    outcome = SweepOutcome()
    run_sweep(spec, out, client=client, progress=False, outcome=outcome)
    assert outcome.to_dict()["skipped"] == 8 and outcome.to_dict()["ok"] == 4
    assert (out / "runs.csv").read_bytes() == before

    # Another spec into the same DIR refuses without --force, then starts over with it.
    other = _sweep(room, '[grid]\n"formation.robots.left.kp" = [3.0]\n', "other.toml")
    with pytest.raises(Exception, match="--force"):
        run_sweep(other, out, client=client, progress=False)
    df2 = run_sweep(other, out, client=client, progress=False, force=True)
    assert len(df2) == 1 and len(_rows(out / "runs.csv")) == 1


def test_keep_writes_trajectories_and_figures(room, client):
    spec = load_spec(_sweep(room, '[grid]\n"formation.robots.left.kp" = [1.0]\n'))
    run_sweep(spec, room / "out", client=client, progress=False, keep=True, report=False)
    (d,) = (room / "out" / "runs").iterdir()
    names = {p.name for p in d.iterdir()}
    assert {"trajectory.npz", "run.png", "summary.json", "scenario.toml"} <= names


def test_one_sweep_row_equals_the_point_run_alone(room, client, capsys):
    spec = load_spec(_sweep(room, GRID))
    out = room / "out"
    run_sweep(spec, out, client=client, progress=False, report=False)
    # kp 1.0 and the feasible goal are the base file's values: the point is the base
    # scenario with the repeat's seed, run by hand with `run --seed`.
    row = next(r for r in _rows(out / "runs.csv") if r["status"] == "ok"
               and r["repeat"] == "1" and r["formation.robots.left.kp"] == "1.0")
    swept = json.loads((out / "runs" / row["run_id"] / "summary.json").read_text())
    base = room / "base.toml"
    assert main(["run", str(base), "--seed", row["seed"], "--out", str(room / "alone"),
                 "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert alone["scenario_sha256"] == swept["scenario_sha256"]
    assert alone["scenario_sha256"][:16] == row["run_id"] and alone["seed"] == int(row["seed"])
    for key, value in swept.items():
        if key not in TIMING and key != "scenario":
            assert alone[key] == value, key
    # The resolved scenario.toml written by `run` is the sweep's, byte for byte.
    assert ((room / "alone" / "scenario.toml").read_text()
            == (out / "runs" / row["run_id"] / "scenario.toml").read_text())
    for col in ("collisions", "ur_violations", "path_length_m", "max_deviation_to_radius"):
        assert float(row[col]) == float(alone[col]), col


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sweep_on_a_scheduler_started_as_a_separate_process(room, capsys):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([DASK, "worker", addr, "--nthreads", "1", "--nworkers",
                                       "1", "--no-dashboard"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        spec = _sweep(room, '[grid]\n"formation.robots.left.kd" = [1.0, 2.0]\n')
        assert main(["sweep", str(spec), "--out", str(room / "out"), "--scheduler", addr,
                     "--json"]) == 0
        got = json.loads(capsys.readouterr().out)
        assert got["runs"] == 2 and got["ok"] == 2 and got["skipped"] == 0
        assert got["wall_s"] > 0
        assert len(_rows(room / "out" / "runs.csv")) == 2
        assert main(["sweep", str(spec), "--out", str(room / "o2"), "--scheduler", addr,
                     "--workers", "2"]) == 2
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)


def test_a_missing_scheduler_is_one_line_and_exit_2(room, capsys):
    spec = _sweep(room, '[grid]\n"formation.robots.left.kd" = [1.0]\n')
    import formopt.sweep.engine as engine

    old, engine.CONNECT_TIMEOUT_S = engine.CONNECT_TIMEOUT_S, 2
    try:
        code = main(["sweep", str(spec), "--out", str(room / "out"), "--scheduler",
                     f"tcp://127.0.0.1:{_free_port()}"])
    finally:
        engine.CONNECT_TIMEOUT_S = old
    assert code == 2 and "--scheduler" in capsys.readouterr().err


N_RESUME = 16  # runs of the interrupted sweep: enough that it is still running at row 2


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_resume_after_sigint_no_duplicate_no_missing_row(room, sig):
    kds = [round(0.6 + 0.2 * k, 1) for k in range(N_RESUME)]
    spec_path = _sweep(room, f'[grid]\n"formation.robots.left.kd" = {kds}\n')
    out = room / "out"
    cmd = [*FORMOPT, "sweep", str(spec_path), "--out", str(out), "--workers", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        csv_path = out / "runs.csv"
        if csv_path.exists() and len(csv_path.read_bytes().splitlines()) >= 3:  # 2 rows
            break
        time.sleep(0.05)
    assert p.poll() is None, "the sweep ended before it could be interrupted"
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err.decode()[-500:]
    assert b"Traceback" not in err
    first = _rows(out / "runs.csv")
    assert 2 <= len(first) < N_RESUME
    assert (out / "runs.csv").read_bytes().endswith(b"\n")

    res = subprocess.run([*cmd, "--json"], env=env, capture_output=True, timeout=300)
    assert res.returncode == 0, res.stderr.decode()[-500:]
    got = json.loads(res.stdout)
    assert got["skipped"] == len(first) and got["runs"] == got["ok"] == N_RESUME
    ids = [r["run_id"] for r in _rows(out / "runs.csv")]
    assert len(ids) == len(set(ids)) == N_RESUME
    assert set(ids) == {r.run_id for r in expand(load_spec(spec_path))}
    assert [r["run_id"] for r in _rows(out / "runs.csv")[: len(first)]] == [
        r["run_id"] for r in first]


def test_parquet_beside_the_csv_when_pyarrow_is_installed(room, client):
    pytest.importorskip("pyarrow")
    import pandas as pd

    spec = load_spec(_sweep(room, '[grid]\n"formation.robots.left.kp" = [1.0, 2.0]\n'))
    df = run_sweep(spec, room / "out", client=client, progress=False, report=False)
    pq = pd.read_parquet(room / "out" / "runs.parquet")
    assert list(pq.columns) == list(df.columns) == list(_rows(room / "out" / "runs.csv")[0])
    assert sorted(pq["run_id"]) == sorted(df["run_id"])
    assert pq["max_deviation_to_radius"].tolist() == df["max_deviation_to_radius"].tolist()


def test_run_sweep_without_out_returns_the_rows_and_writes_nothing(room, client):
    spec = load_spec(_sweep(room, '[grid]\n"goal" = [[5.8, 3.0], [3.6, 3.0]]\n'))
    before = sorted(p.name for p in room.iterdir())
    df = run_sweep(spec, None, client=client, progress=False)
    assert sorted(p.name for p in room.iterdir()) == before
    assert list(df.columns) == columns(spec.keys, ["leader", "left", "right"])
    assert df.set_index("goal")["status"].to_dict() == {"[5.8, 3.0]": "ok",
                                                         "[3.6, 3.0]": "infeasible"}


def test_a_lost_worker_loses_no_row_and_doubles_none(room):
    import threading

    from formopt.sweep import connect

    kds = [round(0.6 + 0.2 * k, 1) for k in range(12)]
    spec = load_spec(_sweep(room, f'[grid]\n"formation.robots.left.kd" = {kds}\n'))
    out = room / "out"
    done: dict[str, object] = {}
    with connect(workers=2) as cl:
        pids = list(cl.run(os.getpid).values())
        th = threading.Thread(target=lambda: done.update(
            df=run_sweep(spec, out, client=cl, progress=False, report=False)))
        th.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (
                (out / "runs.csv").exists() and len(_rows(out / "runs.csv")) >= 1):
            time.sleep(0.02)
        at_kill = len(_rows(out / "runs.csv"))
        os.kill(pids[0], signal.SIGKILL)  # a worker process this test started
        th.join(timeout=300)
    assert at_kill < 12, "the sweep ended before the worker was killed"
    assert "df" in done and len(done["df"]) == 12
    rows = _rows(out / "runs.csv")
    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)) == 12
    assert set(ids) == {r.run_id for r in expand(spec)}
    assert {r["status"] for r in rows} == {"ok"}


def test_two_sweeps_never_write_one_directory_at_once(room):
    from formopt.exceptions import FormoptError
    from formopt.sweep.store import Store

    header = columns((), ["leader"])
    first = Store(room / "out", header, {}, "fp", force=False)
    try:
        with pytest.raises(FormoptError, match="another formopt process"):
            Store(room / "out", header, {}, "fp", force=False)
    finally:
        first.close()
    Store(room / "out", header, {}, "fp", force=False).close()  # free again
