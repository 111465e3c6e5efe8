"""A sweep's output directory: ``runs.csv`` (appended), ``runs/<run_id>/``, ``sweep.json``.

Only the client writes here. A completed run is written in this order: its directory
(``scenario.toml``, ``summary.json``, kept files; each through a temporary file and a
rename), then its row, appended to ``runs.csv`` as one line and fsynced. A run is done
exactly when its row is there, so an interruption loses at most the runs in flight, never
leaves half a row (a torn last line is cut on the next start), and no row is written twice.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from formopt.commands._io import (
    lock_directory,
    output_dir,
    record_outputs,
    to_json,
    write_atomic,
)
from formopt.exceptions import FormoptError

__all__ = ["SUMMARY_COLUMNS", "ROBOT_FIELDS", "columns", "flatten", "fingerprint", "Store",
           "atomic_write"]

# The documented order first (docs/guide/sweep.md), then the rest of summary.json.
SUMMARY_COLUMNS = (
    "reached_goal", "collisions", "ur_violations", "min_clearance_m", "time_to_goal_s",
    "path_length_m", "solve_ms_median", "solve_ms_p95", "max_deviation_to_radius", "wall_s",
    "robot_collisions", "min_robot_gap_m", "solve_ms_max", "planner", "fallbacks",
    "actuator_violations", "tube_violations", "final_distance_to_goal_m", "final_value", "steps",
    "control_steps", "simulated_s", "realtime_factor", "mode", "disturbance", "robot_model",
    "certify_method", "sensor_range_m", "sensor_scans", "sensor_known_fraction",
    "ur_tolerance_m", "formopt_version", "scenario_sha256",
)
ROBOT_FIELDS = ("certified_radius_m", "max_deviation_m", "deviation_to_radius",
                "min_clearance_m", "collisions", "ur_violations", "actuator_violations")
# Summary keys that are columns already (seed) or only describe where the file was.
_NOT_FLATTENED = ("seed", "scenario")
FILES = ("sweep.json", "runs.csv", "runs.parquet")


def columns(keys: Sequence[str], robot_names: Iterable[str]) -> list[str]:
    """``runs.csv``'s header: ids, swept keys as written, status, the summary flattened."""
    robots = [f"robots_{name}_{f}" for name in robot_names for f in ROBOT_FIELDS]
    return ["run_id", *keys, "repeat", "seed", "status", "message", *SUMMARY_COLUMNS, *robots]


def flatten(summary: dict[str, Any]) -> dict[str, Any]:
    """``summary.json`` as one flat row: nested keys joined by ``_``, robots by name."""
    row: dict[str, Any] = {}
    for key, value in summary.items():
        if key in _NOT_FLATTENED:
            continue
        if key == "robots":
            for r in value:
                for f, v in r.items():
                    if f != "name":
                        row[f"robots_{r['name']}_{f}"] = v
        elif isinstance(value, dict):
            row.update({f"{key}_{k}": v for k, v in value.items()})
        elif value is None and key == "sensor":
            continue
        else:
            row[key] = value
    return row


def fingerprint(keys: Sequence[str], run_ids: Iterable[str]) -> str:
    """What makes a sweep directory the same sweep: its keys and the runs' scenario hashes."""
    h = hashlib.sha256("\n".join(keys).encode())
    for rid in run_ids:
        h.update(b"\n" + rid.encode())
    return h.hexdigest()


def atomic_write(path: Path, data: bytes | str, *, durable: bool = False) -> Path:
    """Write through a temporary file and a rename: a reader never sees half a file.

    ``durable`` also fsyncs it. A run's own files are not fsynced: a killed process still
    leaves them whole (rename), only a power cut could lose them while their row (fsynced,
    the commit point) survives.
    """
    write_atomic(path, data.encode("utf-8") if isinstance(data, str) else data,
                 durable=durable)
    return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return " ".join(str(value).split())  # one physical line per row


class Store:
    """The output directory of one sweep, opened for writing (and resuming).

    Parameters
    ----------
    out : Path
    header : list of str
        ``runs.csv``'s columns (:func:`columns`).
    spec : dict
        The resolved spec (``sweep.json``'s ``spec``).
    fp : str
        :func:`fingerprint` of the sweep; a directory with another refuses without force.
    force : bool
        Start over in a directory made by another sweep (or holding other files).
    report_files : sequence of str
        Files the report will write, protected like every output.
    """

    def __init__(self, out: Path, header: list[str], spec: dict[str, Any], fp: str, *,
                 force: bool, report_files: Sequence[str] = ()) -> None:
        self.out = Path(out)
        self.header = header
        self.csv = self.out / "runs.csv"
        self.meta = self.out / "sweep.json"
        self.done: dict[str, dict[str, str]] = {}
        self._lock_fd: int | None = None
        self._lock()
        try:
            self._open(header, spec, fp, force, report_files)
        except BaseException:
            self.close()
            raise

    def _lock(self) -> None:
        """Create DIR and hold an exclusive flock on it: one writer, or rows could double."""
        if self.out.exists() and not self.out.is_dir():
            raise FormoptError(f"--out: {self.out} exists and is not a directory")
        self._lock_fd = lock_directory(self.out)

    def close(self) -> None:
        """Release the directory (idempotent)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    def _open(self, header: list[str], spec: dict[str, Any], fp: str, force: bool,
              report_files: Sequence[str]) -> None:
        prev = self._previous()
        if prev is not None and prev.get("fingerprint") != fp:
            if not force:
                raise FormoptError(
                    f"--out: {self.out} holds a different sweep (its sweep.json has another "
                    f"spec); pass --force to discard it and start over, or choose another DIR"
                )
            self._wipe()
            prev = None
        if prev is None:
            if not force:
                clash = [n for n in ("runs.csv", "runs.parquet", "runs") if
                         (self.out / n).exists()]
                if clash:
                    raise FormoptError(f"--out: {self.out / clash[0]} exists but {self.out} "
                                       f"has no sweep.json; pass --force to overwrite it")
            else:
                self._wipe()
        output_dir(self.out, list(report_files), force)
        (self.out / "runs").mkdir(exist_ok=True)
        if prev is not None and self.csv.exists():
            self._load(force)
        # sweep.json before runs.csv: a directory with rows always says which spec made them.
        self.meta_data: dict[str, Any] = {**(prev or {}), "fingerprint": fp, "spec": spec}
        self.write_meta()
        if not self.csv.exists():
            atomic_write(self.csv, self._line(self.header), durable=True)

    def _previous(self) -> dict[str, Any] | None:
        if not self.meta.exists():
            return None
        try:
            data = json.loads(self.meta.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            data = None
        if not isinstance(data, dict):
            raise FormoptError(f"--out: {self.meta} is not a sweep.json formopt wrote; "
                               f"choose another DIR")
        return data

    def _wipe(self) -> None:
        for name in FILES:
            (self.out / name).unlink(missing_ok=True)
        shutil.rmtree(self.out / "runs", ignore_errors=True)

    def _load(self, force: bool) -> None:
        raw = self.csv.read_bytes()
        # A torn last line (killed while appending) is not a row: cut it.
        end = raw.rfind(b"\n") + 1
        if end < len(raw):
            with open(self.csv, "r+b") as fh:
                fh.truncate(end)
                os.fsync(fh.fileno())
            raw = raw[:end]
        rows = list(csv.reader(io.StringIO(raw.decode("utf-8"))))
        if not rows or rows[0] != self.header:
            if not force:
                raise FormoptError(f"--out: {self.csv} has other columns than this sweep "
                                   f"writes; pass --force to start over")
            self._wipe()
            (self.out / "runs").mkdir(exist_ok=True)
            return
        for r in rows[1:]:
            row = dict(zip(self.header, r, strict=True))
            self.done[row["run_id"]] = row

    @staticmethod
    def _line(values: Sequence[Any]) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
        return buf.getvalue()

    def write_meta(self, **fields: Any) -> None:
        """Update ``sweep.json`` (atomically) with ``fields``."""
        self.meta_data.update(fields)
        atomic_write(self.meta, to_json(self.meta_data), durable=True)
        record_outputs([self.meta])

    def add(self, row: dict[str, Any], scenario_toml: str, summary: dict[str, Any] | None,
            files: dict[str, bytes]) -> None:
        """Record one finished run: its directory first, then its row (appended, fsynced)."""
        rid = row["run_id"]
        if rid in self.done:  # never twice, whatever the engine delivers
            return
        d = self.out / "runs" / rid
        d.mkdir(parents=True, exist_ok=True)
        written = [atomic_write(d / "scenario.toml", scenario_toml)]
        if summary is not None:
            written.append(atomic_write(d / "summary.json", to_json(summary)))
        written += [atomic_write(d / name, data) for name, data in files.items()]
        record_outputs(written)
        line = self._line([row.get(c) for c in self.header]).encode("utf-8")
        fd = os.open(self.csv, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, line)  # one write of one whole line
            os.fsync(fd)
        finally:
            os.close(fd)
        self.done[rid] = {c: _cell(row.get(c)) for c in self.header}
