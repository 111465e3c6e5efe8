"""Planners side by side on one scenario: the runs and the metrics of ``formopt compare``.

:func:`run_planners` simulates each planner kind from one :class:`~formopt.pipeline.Setup`
(the certificate, FLO and NF computed once); :func:`compare` turns the runs into the
comparison object (``compare.json``). Besides each run's summary it gives each run's
terminal values ``V(x(T))`` (the value at rest of the applied plan, one per control
step) and ``terminal_value_le_discrete_fraction``: in the continuous run, the fraction
of control steps whose applied value is ``<=`` the best discrete candidate's from the
same state (the continuous solver is warm-started there, so it should rarely be worse;
a fallback applies the discrete best, which counts as equal).
``solver_value_le_discrete_fraction`` is the same fraction for the NLP's own checked
solution before any fallback (a failed or rejected solve counts as worse): the honest
measure of the continuous optimiser against the sampled window.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from formopt.planner.config import KINDS

__all__ = ["PLANNERS", "VALUE_TOLERANCE", "SUMMARY_KEYS", "compare", "run_planners"]

PLANNERS = KINDS
# Values are path lengths (m) times kp/2; the continuous solution is re-evaluated by the
# same exact code as the discrete one, so ties agree to rounding (~1e-12).
VALUE_TOLERANCE = 1e-9
SUMMARY_KEYS = ("reached_goal", "time_to_goal_s", "path_length_m", "min_clearance_m", "solve_ms",
         "fallbacks", "collisions", "ur_violations")


def compare(results: dict[str, Any]) -> dict[str, Any]:
    """The comparison object (``--json``) from runs keyed by planner kind."""
    from formopt.planner.diagnose import run_figures

    out: dict[str, Any] = {
        "planners": {k: {**{key: r.summary()[key] for key in SUMMARY_KEYS}, **run_figures(r)}
                     for k, r in results.items()},
        "terminal_values": {k: [float(v) for v in r.leader_plan_values]
                            for k, r in results.items() if k != "classic"},
    }
    cont = results.get("continuous")
    # The receding-horizon planner computes the discrete best only when it has no
    # shifted plan to start from: compare on those steps (NaN elsewhere).
    known = None if cont is None else np.isfinite(cont.discrete_values)
    if cont is not None and known.any():
        disc = cont.discrete_values[known]
        le = cont.leader_plan_values[known] <= disc + VALUE_TOLERANCE
        out["terminal_value_le_discrete_fraction"] = float(le.mean())
        out["terminal_value_gain_median"] = float(
            np.median(disc - cont.leader_plan_values[known]))
        # The solver's own solution, before any fallback: how often the NLP alone is at
        # least as good as the sampled window (a failed or unchecked solve counts as not).
        own = np.nan_to_num(cont.continuous_values[known], nan=np.inf)
        out["solver_value_le_discrete_fraction"] = float(
            (own <= disc + VALUE_TOLERANCE).mean())
    else:
        out["terminal_value_le_discrete_fraction"] = None
        out["solver_value_le_discrete_fraction"] = None
    return out


def run_planners(scenario: Any, kinds: Sequence[str] = PLANNERS, setup: Any | None = None,
                 *, progress: bool = False) -> dict[str, Any]:
    """Simulate ``scenario`` with each planner kind, from one setup computed once.

    Parameters
    ----------
    scenario : formopt.scenario.Scenario
    kinds : sequence of str
        Planner kinds, in order.
    setup : formopt.pipeline.Setup, optional
        From :func:`formopt.pipeline.prepare`; computed here when not given.
    progress : bool
        Show each run's progress bar.

    Returns
    -------
    dict
        :class:`~formopt.result.SimulationResult` by planner kind.
    """
    from formopt.pipeline import prepare
    from formopt.simulate import simulate

    if setup is None:
        setup = prepare(scenario)
    return {kind: simulate(scenario, setup, planner_kind=kind, progress=progress)
            for kind in kinds}
