"""``report.md`` and its figures: how a sweep's outcomes depend on each swept key.

A run *succeeds* when it ran (``status = ok``), reached the goal, and had no collision
and no uncertainty-region violation. A run *fails* when it did not run (infeasible,
error) or ran unsafely (a collision or a violation); each failing run gets a line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["report_files", "write_report", "success"]

# Failing runs listed one per line in report.md before "and N more" (runs.csv has all).
MAX_FAIL_LINES = 200
_METRICS = (("success", "success rate"), ("time_to_goal_s", "time to goal (s)"),
            ("max_deviation_to_radius", "max deviation / certified radius"))


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def report_files(keys: Sequence[str]) -> list[str]:
    """Names of the files :func:`write_report` writes for these swept keys."""
    return ["report.md", *(f"report_{_slug(k)}.png" for k in keys)]


def success(df: Any) -> Any:
    """Per-row bool Series: ran, reached the goal, no collision, no violation."""
    ok = df["status"] == "ok"
    reached = df["reached_goal"].astype(str).str.lower() == "true"
    return ok & reached & (df["collisions"].fillna(0) == 0) & (df["ur_violations"].fillna(0) == 0)


def _failing(df: Any) -> Any:
    unsafe = (df["collisions"].fillna(0) > 0) | (df["ur_violations"].fillna(0) > 0)
    return (df["status"] != "ok") | unsafe


def _group_stats(df: Any, key: str) -> Any:
    """Per value of ``key`` (and per planner): runs, success rate, means and the worst ratio."""
    d = df.assign(success=success(df).astype(float))
    by = [key] if key == "planner" or d["planner"].nunique(dropna=True) <= 1 else [key, "planner"]
    g = d.groupby(by, dropna=False, sort=True)
    return g.agg(runs=("run_id", "size"), success=("success", "mean"),
                 time_to_goal_s=("time_to_goal_s", "mean"),
                 max_deviation_to_radius=("max_deviation_to_radius", "max")).reset_index()


def _figure(df: Any, key: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    d = df.assign(success=success(df).astype(float))
    planners = sorted(d["planner"].dropna().unique()) if "planner" in d else []
    groups = [(p, d[d["planner"] == p]) for p in planners] if len(planners) > 1 else [("", d)]
    numeric = pd.api.types.is_numeric_dtype(d[key])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (col, label) in zip(axes, _METRICS, strict=True):
        for name, part in groups:
            agg = "max" if col == "max_deviation_to_radius" else "mean"
            s = part.groupby(key, sort=True)[col].agg(agg)
            x = s.index.to_numpy() if numeric else [str(v) for v in s.index]
            ax.plot(x, s.to_numpy(dtype=float), "o-", label=name or None)
        if col == "success":
            ax.set_ylim(-0.05, 1.05)
        if col == "max_deviation_to_radius":
            ax.axhline(1.0, color="red", lw=0.8, ls="--", label="certified bound")
        ax.set_xlabel(key)
        ax.set_ylabel(label + (" (worst)" if col == "max_deviation_to_radius" else ""))
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _table(stats: Any) -> list[str]:
    cols = list(stats.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(_fmt(v) for v in row) + " |"
            for row in stats.itertuples(index=False)]
    return out


def write_report(df: Any, keys: Sequence[str], out: Path, *,
                 worst_limit: float = 1.0) -> list[Path]:
    """Write ``report.md`` and one PNG per swept key into ``out``; return the paths."""
    from formopt.sweep.store import atomic_write

    ran = df[df["status"] == "ok"]
    n = len(df)
    lines = ["# Sweep report", ""]
    counts = df["status"].value_counts().to_dict()
    lines += [f"- runs: {n} (ok {counts.get('ok', 0)}, infeasible "
              f"{counts.get('infeasible', 0)}, error {counts.get('error', 0)})",
              f"- success rate (reached the goal, no collision, no violation): "
              f"{int(success(df).sum())}/{n}" + (f" = {success(df).mean():.1%}" if n else ""),
              f"- collisions (steps, all runs): {int(ran['collisions'].sum())}",
              f"- uncertainty-region violations (steps, all runs): "
              f"{int(ran['ur_violations'].sum())}",
              f"- actuator violations (steps, all runs): "
              f"{int(ran['actuator_violations'].sum())}"]
    ratio = ran["max_deviation_to_radius"].dropna()
    if len(ratio):
        worst = ran.loc[ratio.idxmax()]
        verdict = "within" if ratio.max() <= worst_limit else "OUTSIDE"
        lines.append(f"- worst max_deviation_to_radius: {ratio.max():.4f} (run "
                     f"{worst['run_id']}, seed {worst['seed']}): {verdict} the certified "
                     f"region (bound {worst_limit:g})")
    else:
        lines.append("- worst max_deviation_to_radius: – (no run finished)")
    if ran["time_to_goal_s"].notna().any():
        lines.append(f"- time to goal: median {ran['time_to_goal_s'].median():.3g} s over "
                     f"the runs that reached it")
    written = []
    for key in keys:
        lines += ["", f"## {key}", ""]
        lines += _table(_group_stats(df, key))
        png = out / report_files([key])[1]
        written.append(_figure(df, key, png))
        lines += ["", f"![{key}]({png.name})"]
    fail = df[_failing(df)]
    lines += ["", f"## Failing runs ({len(fail)})", ""]
    for r in fail.head(MAX_FAIL_LINES).to_dict("records"):
        what = (r["message"] if r["status"] != "ok" else
                f"collisions {r['collisions']}, ur_violations {r['ur_violations']}")
        values = ", ".join(f"{k} = {_fmt(r[k])}" for k in keys)
        lines.append(f"- `{r['run_id']}` ({values}; repeat {r['repeat']}, seed {r['seed']}): "
                     f"{r['status']}: {what}")
    if len(fail) > MAX_FAIL_LINES:
        lines.append(f"- ... and {len(fail) - MAX_FAIL_LINES} more (see runs.csv)")
    if not len(fail):
        lines.append("none")
    written.insert(0, atomic_write(out / "report.md", "\n".join(lines) + "\n"))
    return written
