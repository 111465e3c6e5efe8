"""Sweep engine speed, and the 1,000-run Monte Carlo of the paper triangle.

    python benchmarks/sweep.py [--runs 40] [--duration 3]
    python benchmarks/sweep.py --monte-carlo DIR [--runs 1000] [--workers 2] [--kill-after 100]

Default mode, in one process (ratios, never absolute times): ``--runs`` short runs of the
paper triangle under random disturbances on a small map (a 7 x 6 m room, one pillar),
(a) called directly with ``simulate`` one after the other (the baseline), (b) as a sweep
on a LocalCluster of 1 worker, (c) of 2 workers. Prints the speed-up 2 workers / 1 worker
(target >= 1.7) and the sweep's overhead per run over the direct calls (target <= 10 %),
both for the runs themselves (clusters started and warmed beforehand) and with the
cluster start included.

``--monte-carlo DIR``: ``formopt sweep`` of ``--runs`` seeds of the same triangle to the
goal, killed (SIGKILL of the client) after ``--kill-after`` rows, then rerun to the end;
checks that no row is missing or doubled and prints the report's worst
``max_deviation_to_radius`` (the certificate says <= 1).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Dask's nanny starts workers with one BLAS/OpenMP thread each; give the direct baseline
# the same (numpy is imported after this), or its own threads fight over the cores.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parent.parent
TRIANGLE = ROOT / "examples" / "paper_triangle.toml"


def write_inputs(d: Path, runs: int, duration_s: float) -> Path:
    """Map, base scenario and sweep file (``repeats = runs`` seeds) in ``d``."""
    import numpy as np

    from formopt.grid import OccupancyGrid, save_npz

    d.mkdir(parents=True, exist_ok=True)
    occ = np.zeros((60, 70), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[25:35, 35:38] = True  # a pillar between start and goal
    save_npz(d / "room.npz", OccupancyGrid(occ, 0.1, (0.0, 0.0)))
    (d / "base.toml").write_text(
        f'map = "room.npz"\nstart = [2.0, 3.0]\ngoal = [5.8, 3.0]\n'
        f'formation = "{TRIANGLE}"\nduration_s = {duration_s}\ndt_s = 0.01\n\n'
        f'[planner]\nkind = "discrete"\n\n[disturbance]\nmodel = "random"\nseed = 0\n',
        encoding="utf-8")
    spec = d / "sweep.toml"
    spec.write_text(f'scenario = "base.toml"\nrepeats = {runs}\n', encoding="utf-8")
    return spec


def _cluster(stack: contextlib.ExitStack, n: int) -> tuple[object, float]:
    """The engine's own LocalCluster of ``n`` workers (as ``formopt sweep`` makes it)."""
    from formopt.sweep import connect

    t0 = time.perf_counter()
    client = stack.enter_context(connect(workers=n))
    return client, time.perf_counter() - t0


def speed(runs: int, duration_s: float, repeat: int) -> None:
    """The default mode: direct calls vs 1 worker vs 2 workers, ``repeat`` rounds."""
    from formopt.scenario_io import scenario_from_toml
    from formopt.simulate import simulate
    from formopt.sweep import expand, load_spec, run_sweep

    tmp = Path(tempfile.mkdtemp(prefix="formopt-bench-sweep-"))
    spec = load_spec(write_inputs(tmp / "in", runs, duration_s))
    plan = expand(spec)
    scenarios = [scenario_from_toml(r.scenario_toml) for r in plan]
    simulate(scenarios[0])  # warm-up: imports, numba cache
    stack = contextlib.ExitStack()
    clusters = {n: _cluster(stack, n) for n in (1, 2)}
    for n, (client, _) in clusters.items():
        # One throwaway run per worker so both configurations start equally warm.
        client.gather([client.submit(simulate, scenarios[0], pure=False) for _ in range(n)])
    from formopt.sweep.worker import run_task

    run_task(plan[0].task())
    direct, sweep, cpu, task = [], {1: [], 2: []}, [], []
    direct_cpu: list[float] = []
    worker_cpu: dict[int, list[float]] = {1: [], 2: []}
    # Rounds interleave the three, so a change in the machine's load hits all of them.
    for k in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        for sc in scenarios:
            simulate(sc).summary()
        direct.append(time.perf_counter() - t0)
        direct_cpu.append(time.process_time() - c0)
        # What a worker executes per run, here in-process: parse, map cache, simulate.
        t0 = time.perf_counter()
        for r in plan:
            run_task(r.task())
        task.append(time.perf_counter() - t0)
        for n, (client, _) in clusters.items():
            w0 = sum(client.run(time.process_time).values())
            c0, t0 = time.process_time(), time.perf_counter()
            df = run_sweep(spec, tmp / f"out{n}-{k}", client=client, progress=False,
                           report=False)
            sweep[n].append(time.perf_counter() - t0)
            worker_cpu[n].append(sum(client.run(time.process_time).values()) - w0)
            if n == 1:
                cpu.append(time.process_time() - c0)  # client + in-process scheduler
            assert (df["status"] == "ok").all(), df["message"].dropna().unique()
    stack.close()
    med = statistics.median
    d, t1, t2 = med(direct), med(sweep[1]), med(sweep[2])
    s1, s2 = clusters[1][1], clusters[2][1]
    print(f"{runs} runs of {duration_s:g} s simulated; cores {os.cpu_count()}; load average "
          f"{os.getloadavg()[0]:.1f}; medians of {repeat} interleaved rounds")
    print(f"direct simulate loop       {d:8.2f} s  ({d / runs * 1e3:.0f} ms/run) "
          f"rounds {[round(x, 2) for x in direct]}")
    print(f"sweep, 1 worker            {t1:8.2f} s  rounds {[round(x, 2) for x in sweep[1]]}"
          f" (cluster start {s1:.2f} s, once)")
    print(f"sweep, 2 workers           {t2:8.2f} s  rounds {[round(x, 2) for x in sweep[2]]}"
          f" (cluster start {s2:.2f} s, once)")
    print(f"speed-up 2 vs 1 worker     {t1 / t2:8.2f} x   (target >= 1.7); with cluster "
          f"start {(t1 + s1) / (t2 + s2):.2f} x")
    print(f"overhead per run, 1 worker {100 * (t1 / d - 1):7.1f} %  (target <= 10 %); "
          f"with cluster start {100 * ((t1 + s1) / d - 1):.1f} %")
    print(f"worker's task vs simulate {100 * (med(task) / d - 1):7.1f} %  (run_task in this "
          f"process, rounds {[round(x, 2) for x in task]})")
    cpu_over = (med(worker_cpu[1]) + med(cpu)) / med(direct_cpu) - 1
    print(f"CPU overhead per run       {100 * cpu_over:7.1f} %  (worker + client CPU seconds "
          f"of the 1-worker sweep vs the direct loop's; independent of the machine's load)")
    for n in (1, 2):
        share = med([w / t for w, t in zip(worker_cpu[n], sweep[n], strict=True)])
        print(f"CPU the {n} worker(s) got    {share:8.2f} cores of {n} (the rest went to other "
              f"processes on this machine)")
    print(f"client CPU per run         {med(cpu) / runs * 1e3:8.1f} ms = "
          f"{100 * med(cpu) / d:.1f} % of a direct run (scheduler, files, rows)")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def monte_carlo(out: Path, runs: int, workers: int, kill_after: int,
                duration_s: float) -> None:
    """Run, kill, resume; check the rows and print the worst deviation ratio."""
    import psutil

    spec = write_inputs(out / "inputs", runs, duration_s)
    res_dir = out / "sweep"
    cmd = [sys.executable, "-m", "formopt", "sweep", str(spec), "--out", str(res_dir),
           "--workers", str(workers)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: list[psutil.Process] = []
    csv_path = res_dir / "runs.csv"
    while p.poll() is None:
        if csv_path.exists() and len(csv_path.read_bytes().splitlines()) > kill_after:
            children = psutil.Process(p.pid).children(recursive=True)
            p.send_signal(signal.SIGKILL)
            break
        time.sleep(0.2)
    p.wait()
    first = _rows(csv_path)
    killed_s = time.perf_counter() - t0
    # The workers notice their client is gone and exit; end any that do not, by pid.
    gone, alive = psutil.wait_procs(children, timeout=60)
    for proc in alive:
        proc.kill()
    print(f"killed the client after {killed_s:.1f} s with {len(first)} rows; "
          f"{len(gone)} worker processes exited by themselves, {len(alive)} killed by pid")
    t0 = time.perf_counter()
    res = subprocess.run([*cmd, "--json"], env=env, capture_output=True, text=True)
    resumed_s = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"resume failed: {res.stderr[-2000:]}")
    got = json.loads(res.stdout)
    rows = _rows(csv_path)
    ids = [r["run_id"] for r in rows]
    print(f"resumed: {json.dumps(got)} in {resumed_s:.1f} s")
    print(f"rows {len(rows)}, unique {len(set(ids))}, expected {runs}; the first "
          f"{len(first)} rows unchanged: {ids[: len(first)] == [r['run_id'] for r in first]}")
    ratios = [float(r["max_deviation_to_radius"]) for r in rows if r["status"] == "ok"]
    reached = sum(r["reached_goal"] == "True" for r in rows)
    print(f"worst max_deviation_to_radius {max(ratios):.4f} (<= 1: {max(ratios) <= 1}); "
          f"median {statistics.median(ratios):.4f}; reached the goal {reached}/{len(rows)}; "
          f"collisions {sum(int(r['collisions'] or 0) for r in rows)}")
    worst = [ln for ln in (res_dir / "report.md").read_text().splitlines()
             if "worst max_deviation_to_radius" in ln]
    print("report.md:", worst[0] if worst else "(no worst line)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="simulated s per run")
    ap.add_argument("--monte-carlo", metavar="DIR", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--kill-after", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (speed mode)")
    args = ap.parse_args()
    if args.monte_carlo:
        monte_carlo(Path(args.monte_carlo), args.runs or 1000, args.workers, args.kill_after,
                    args.duration or 20.0)
    else:
        speed(args.runs or 40, args.duration or 3.0, args.repeat)


if __name__ == "__main__":
    main()
