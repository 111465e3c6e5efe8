"""What runs on a Dask worker: one sweep run, with the maps cached per worker process.

A task is a small dict (:meth:`formopt.sweep.spec.Run.task`): the resolved scenario as
TOML text, the map's path and the SHA-256 of its cells. The worker loads each map once
(the cache is keyed by path, cell size and content hash, so a map edited between sweeps
is read again) and returns a small dict; the client alone writes files.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from formopt.exceptions import InfeasibleError
from formopt.grid import OccupancyGrid

__all__ = ["run_task", "map_loads", "warm_up"]

_GRIDS: dict[tuple[str | None, float | None, str], OccupancyGrid] = {}
_LOADS: list[str] = []


def map_loads() -> list[str]:
    """Paths of the maps this process has loaded, once each (for tests and benchmarks)."""
    return list(_LOADS)


def warm_up() -> bool:
    """Import the simulator, so the first run on a new worker is not slower than the rest."""
    import formopt.certify  # noqa: F401
    import formopt.flo  # noqa: F401
    import formopt.navfn  # noqa: F401
    import formopt.planner  # noqa: F401
    import formopt.simulate  # noqa: F401

    try:  # numba's compiled navigation function, loaded from its cache on first use
        import formopt._octile_numba  # noqa: F401
    except ImportError:
        pass
    return True


def _scenario(task: dict[str, Any]) -> Any:
    from formopt.scenario_io import grid_sha256, scenario_from_toml

    key = (task["map_path"], task["map_resolution_m"], task["grid_sha256"])
    grid = _GRIDS.get(key)
    if grid is not None:
        return scenario_from_toml(task["scenario_toml"], grid=grid)
    sc = scenario_from_toml(task["scenario_toml"])  # reads the map from its absolute path
    if grid_sha256(sc.grid) != task["grid_sha256"]:
        raise RuntimeError(f"map {task['map_path']} on this worker differs from the one the "
                           f"sweep was expanded with (changed since, or another file system)")
    _GRIDS[key] = sc.grid
    _LOADS.append(str(task["map_path"]))
    return sc


def _kept_files(result: Any, summary: dict[str, Any]) -> dict[str, bytes]:
    """Trajectory and figures of one run, as bytes (the worker may not see the client's DIR)."""
    from formopt.commands.run import save_trajectory, write_figures

    with tempfile.TemporaryDirectory(prefix="formopt-sweep-") as tmp:
        out = Path(tmp)
        save_trajectory(out / "trajectory.npz", result)
        paths = [out / "trajectory.npz", *write_figures(out, result, animate=False)]
        return {p.name: p.read_bytes() for p in paths}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep task; never raises for a run's own failure.

    Returns
    -------
    dict
        ``run_id``; ``status`` ``"ok"`` | ``"infeasible"`` | ``"error"``; ``message``
        (empty when ok); ``summary`` (``summary.json``'s object, or ``None``); ``files``
        (name -> bytes, with ``keep``); ``task_s`` (wall time of the task on the worker).
    """
    from formopt.simulate import simulate

    t0 = time.perf_counter()
    out: dict[str, Any] = {"run_id": task["run_id"], "status": "ok", "message": "",
                           "summary": None, "files": {}}
    try:
        scenario = _scenario(task)
        result = simulate(scenario)
        out["summary"] = result.summary()
        if task.get("keep"):
            out["files"] = _kept_files(result, out["summary"])
    except InfeasibleError as exc:
        out.update(status="infeasible", message=" ".join(str(exc).split()))
    except Exception as exc:  # noqa: BLE001 -- one run's failure must not end the sweep
        out.update(status="error", message=f"{type(exc).__name__}: " + " ".join(str(exc).split()))
    out["task_s"] = time.perf_counter() - t0
    return out
