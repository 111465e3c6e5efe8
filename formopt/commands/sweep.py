"""``formopt sweep SWEEP.toml --out DIR``: run a campaign of scenarios on Dask.

Writes ``DIR/runs.csv`` (+ ``runs.parquet`` with pyarrow), ``DIR/runs/<run_id>/``,
``DIR/sweep.json``, ``DIR/report.md`` and its figures (docs/guide/sweep.md). Rerunning
the same command resumes: completed runs are skipped.
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from formopt.commands._io import print_json

__all__ = ["run"]


def _terminate(signum: int, frame: Any) -> None:
    # SIGTERM ends a sweep the way Ctrl-C does: finished rows stay, nothing half-written.
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """Validate the sweep file, run what is not done yet, report."""
    from formopt.sweep import SweepOutcome, run_sweep

    outcome = SweepOutcome()
    old = signal.signal(signal.SIGTERM, _terminate)
    try:
        run_sweep(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
                  keep=args.keep, force=args.force, progress=True, outcome=outcome)
    finally:
        signal.signal(signal.SIGTERM, old)
    summary = outcome.to_dict()
    if args.json:
        print_json(summary)
    else:
        c = summary
        print(f"{c['runs']} runs: {c['ok']} ok, {c['infeasible']} infeasible, {c['error']} "
              f"error ({c['skipped']} done before, skipped) in {c['wall_s']:.1f} s; "
              f"report in {args.out}/report.md", file=sys.stdout)
    return 0
