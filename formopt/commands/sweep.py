"""``formopt sweep SWEEP.toml --out DIR``: run a campaign of scenarios on Dask.

Writes ``DIR/runs.csv`` (+ ``runs.parquet`` with pyarrow), ``DIR/runs/<run_id>/``,
``DIR/sweep.json``, ``DIR/report.md`` and its figures (docs/guide/sweep.md). Rerunning
the same command resumes: completed runs are skipped.
"""

from __future__ import annotations

import argparse
import sys

from formopt.commands._io import print_json

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Validate the sweep file, run what is not done yet, report."""
    from formopt.sweep import SweepOutcome, run_sweep

    outcome = SweepOutcome()
    # Ctrl-C and SIGTERM (raised in the main thread by formopt.cli) unwind through
    # run_sweep: queued runs are cancelled, finished rows stay, nothing is half-written.
    run_sweep(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
              keep=args.keep, force=args.force, progress=True, outcome=outcome)
    summary = outcome.to_dict()
    if args.json:
        print_json(summary)
    else:
        c = summary
        print(f"{c['runs']} runs: {c['ok']} ok, {c['infeasible']} infeasible, {c['error']} "
              f"error ({c['skipped']} done before, skipped) in {c['wall_s']:.1f} s; "
              f"report in {args.out}/report.md", file=sys.stdout)
    return 0
