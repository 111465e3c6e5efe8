"""Campaigns: sweep a scenario over gains, seeds, planners and maps, on Dask.

>>> from formopt.sweep import load_spec, expand, run_sweep   # doctest: +SKIP
>>> spec = load_spec("sweep.toml")
>>> len(expand(spec))                                        # the runs, before running
>>> df = run_sweep(spec, "out/", workers=2)                  # a pandas DataFrame

See ``docs/guide/sweep.md``. A single :class:`~formopt.scenario.Scenario` is varied by
dotted path with :func:`formopt.scenario_io.vary` (re-exported here).
"""

from __future__ import annotations

from formopt.scenario_io import vary
from formopt.sweep.engine import SweepOutcome, connect, run_sweep
from formopt.sweep.spec import Run, SweepError, SweepSpec, expand, load_spec, spec_from_mapping

__all__ = ["Run", "SweepError", "SweepOutcome", "SweepSpec", "connect", "expand", "load_spec",
           "run_sweep", "spec_from_mapping", "vary"]
