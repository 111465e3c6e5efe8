"""Run a sweep on Dask distributed: a LocalCluster by default, or an existing scheduler.

The client submits every run not done yet, collects results with ``as_completed`` as
they finish, and records each one (:class:`formopt.sweep.store.Store`) before the next.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from formopt.exceptions import FormoptError
from formopt.sweep.spec import Run, SweepSpec, expand, load_spec
from formopt.sweep.store import Store, columns, fingerprint, flatten
from formopt.sweep.worker import run_task, warm_up

__all__ = ["run_sweep", "SweepOutcome", "connect"]

# Seconds to wait for a scheduler given by address before saying it is not there.
CONNECT_TIMEOUT_S = 15


class SweepOutcome:
    """Counts of a finished (or resumed) sweep, as ``--json`` prints them."""

    def __init__(self) -> None:
        self.counts = {"runs": 0, "ok": 0, "infeasible": 0, "error": 0, "skipped": 0}
        self.wall_s = 0.0

    def to_dict(self) -> dict[str, Any]:
        """``{"runs", "ok", "infeasible", "error", "skipped", "wall_s"}``."""
        return {**self.counts, "wall_s": self.wall_s}


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None,
            client: Any = None) -> Iterator[Any]:
    """A Dask client: the one given, one on ``scheduler``, or a new LocalCluster's.

    The LocalCluster has ``workers`` single-threaded worker processes (default: the
    cores): the runs are CPU-bound Python, so processes, not threads, run them in parallel.
    """
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            cl = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise FormoptError(f"--scheduler: cannot connect to {scheduler} ({exc})") from None
        try:
            yield cl
        finally:
            cl.close()
        return
    import dask

    n = workers if workers is not None else (os.cpu_count() or 1)
    # Hand every task to a worker at once: by default the scheduler feeds a worker its
    # next run only when one finishes, a round trip through this (often busy) process
    # per run. Runs are alike, and work stealing still rebalances between workers.
    # No statistical profiler in the workers: it samples the run's stack every 10 ms.
    with dask.config.set({"distributed.scheduler.worker-saturation": float("inf"),
                          "distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
    cl = Client(cluster)
    try:
        cl.run(warm_up)
        yield cl
    finally:
        cl.close()
        cluster.close()


def _row(run: Run, keys: tuple[str, ...], res: dict[str, Any]) -> dict[str, Any]:
    # A list value (a goal, say) as JSON text, as in runs.csv: hashable, groupable.
    values = {k: json.dumps(v) if isinstance(v, list | dict) else v for k, v in run.values}
    row: dict[str, Any] = {"run_id": run.run_id, **values, "repeat": run.repeat,
                           "seed": run.seed, "status": res["status"],
                           "message": res["message"]}
    if res["summary"] is not None:
        row.update(flatten(res["summary"]))
    return row


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def run_sweep(spec: SweepSpec | str | Path, out: str | Path | None = None, *,
              workers: int | None = None, scheduler: str | None = None, client: Any = None,
              keep: bool = False, force: bool = False, progress: bool = True,
              report: bool = True, outcome: SweepOutcome | None = None) -> Any:
    """Run every point of a sweep and return one row per run as a pandas DataFrame.

    Parameters
    ----------
    spec : SweepSpec or path
        A spec (:func:`formopt.sweep.load_spec`) or the sweep file.
    out : path, optional
        The sweep directory (``runs.csv``, ``runs/``, ``sweep.json``, ``report.md``).
        Runs already recorded there are skipped. ``None``: nothing is written.
    workers : int, optional
        Worker processes of the LocalCluster (default: the cores).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) instead.
    client : distributed.Client, optional
        Use this client (its cluster stays up).
    keep : bool
        Also keep each run's ``trajectory.npz`` and figures.
    force : bool
        Discard a directory made by another sweep.
    progress : bool
        A tqdm bar on stderr.
    report : bool
        Write ``report.md`` and its figures at the end.
    outcome : SweepOutcome, optional
        Filled with the counts (for ``--json``).

    Returns
    -------
    pandas.DataFrame
        Columns as ``runs.csv``: every run of the sweep (including skipped ones).
    """
    from formopt.sweep import report as rep

    t0 = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise FormoptError(f"--workers: expected an integer >= 1, got {workers!r}")
    if workers is not None and (scheduler is not None or client is not None):
        raise FormoptError("--workers: the LocalCluster's size; not used with --scheduler")
    runs = expand(spec)
    keys = spec.keys
    names = list(dict.fromkeys(n for r in runs for n in r.robot_names))
    header = columns(keys, names)
    outcome = outcome if outcome is not None else SweepOutcome()
    outcome.counts["runs"] = len(runs)

    store = None
    if out is not None:
        store = Store(Path(out), header, spec.to_dict(),
                      fingerprint(keys, [r.run_id for r in runs]), force=force,
                      report_files=rep.report_files(keys))
    try:
        return _run(runs, keys, header, store, outcome, t0, workers=workers,
                    scheduler=scheduler, client=client, keep=keep, progress=progress,
                    report=report)
    finally:
        if store is not None:
            store.close()


def _run(runs: list[Run], keys: tuple[str, ...], header: list[str], store: Store | None,
         outcome: SweepOutcome, t0: float, *, workers: int | None, scheduler: str | None,
         client: Any, keep: bool, progress: bool, report: bool) -> Any:
    """Submit what is not done, record results as they come, then the files of the end."""
    import pandas as pd
    from tqdm import tqdm

    from formopt.sweep import report as rep

    rows: dict[str, dict[str, Any]] = {}
    if store is not None:
        store.write_meta(formopt_version=_version(), started=_now(), ended=None,
                         runs=len(runs))
    done = set(store.done) if store is not None else set()
    todo = [r for r in runs if r.run_id not in done]
    outcome.counts["skipped"] = len(runs) - len(todo)
    failed = sum(1 for rid in done if store is not None and store.done[rid]["status"] != "ok")

    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc="sweep", unit="run",
               file=sys.stderr, disable=not progress, dynamic_ncols=True)
    bar.set_postfix(failed=failed)
    try:
        if todo:
            by_id = {r.run_id: r for r in todo}
            with connect(workers, scheduler, client) as cl:
                from distributed import as_completed

                futures = [cl.submit(run_task, r.task(keep), key=f"formopt-run-{r.run_id}",
                                     pure=False) for r in todo]
                try:
                    for fut in as_completed(futures):
                        try:
                            res = fut.result()
                        except Exception as exc:  # noqa: BLE001 -- e.g. a worker died 3 times
                            res = {"run_id": fut.key.removeprefix("formopt-run-"),
                                   "status": "error", "summary": None, "files": {},
                                   "message": f"{type(exc).__name__}: "
                                              + " ".join(str(exc).split())}
                        run = by_id[res["run_id"]]
                        row = _row(run, keys, res)
                        if store is not None:
                            store.add(row, run.scenario_toml, res["summary"], res["files"])
                        rows[run.run_id] = row
                        failed += res["status"] != "ok"
                        bar.update(1)
                        bar.set_postfix(failed=failed)
                finally:
                    # Interrupted: drop what is still queued, so workers stop promptly.
                    cl.cancel([f for f in futures if not f.done()])
    finally:
        bar.close()

    if store is not None:
        # Ids and messages stay text (a hex id of digits only would read as a number).
        df = pd.read_csv(store.csv, dtype={"run_id": str, "status": str, "message": str})
    else:
        df = pd.DataFrame([rows[r.run_id] for r in runs if r.run_id in rows], columns=header)
    for status in ("ok", "infeasible", "error"):
        outcome.counts[status] = int((df["status"] == status).sum())
    outcome.wall_s = time.perf_counter() - t0
    if store is not None:
        written = [store.csv]
        parquet = _parquet(df, store.out / "runs.parquet")
        if parquet is not None:
            written.append(parquet)
        if report:
            written += rep.write_report(df, keys, store.out, worst_limit=1.0)
        from formopt.commands._io import record_outputs

        record_outputs(written)
        store.write_meta(ended=_now(), counts=outcome.to_dict())
    return df




def _parquet(df: Any, path: Path) -> Path | None:
    """``runs.parquet`` beside the CSV when pyarrow is installed."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


def _version() -> str:
    from formopt import __version__

    return __version__
