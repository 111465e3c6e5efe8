"""``with_maps``: a planner moved onto changed maps plans on them (issue 8).

Replaces a test that pinned an implementation detail (a new NLP object): the property is
that after ``with_maps`` the continuous planner's own solution is built for the new
maps, so the exact check on them accepts it, and the applied plan is the new maps'.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_planner_cases import CONFIG, boxed, maps

from formopt.planner import PlannerConfig, make_planner

pytest.importorskip("formopt.planner.continuous")


def _config(**kw):
    base = {f: getattr(CONFIG, f) for f in CONFIG.__dataclass_fields__}
    base.update(kind="continuous", **kw)
    return PlannerConfig(**base)


def test_with_maps_plans_on_the_new_maps():
    occ = boxed(40, 60)
    goal = (5.0, 2.0)
    flo, nf = maps(occ, goal)
    state = (np.array([1.5, 2.0]), np.array([0.8, 0.0]))
    planner = make_planner(_config(), flo, nf)
    first = planner.step(*state)
    # A wall appears across the old plan's way, with a gap far below it.
    walled = occ.copy()
    walled[8:39, 19:21] = True
    flo2, nf2 = maps(walled, goal)
    assert not flo2.is_free(first.plan_positions).all()  # the old plan is now unsafe
    moved = planner.with_maps(flo2, nf2)
    step = moved.step(*state)
    assert flo2.is_free(step.plan_positions).all()
    kp = CONFIG.kp
    assert step.value == pytest.approx(0.5 * kp * float(nf2.value(step.stop_position)),
                                       abs=1e-9)
    # Moving onto the maps is planning on them: the same command as a planner built
    # for them with the same previous command (the receding-horizon cost penalises
    # command changes); a stale NLP, built on the old NF, would optimise the old one.
    fresh_planner = make_planner(_config(), flo2, nf2)
    fresh_planner.previous = first
    fresh = fresh_planner.step(*state)
    np.testing.assert_array_equal(step.accel, fresh.accel)
    assert step.continuous_value == fresh.continuous_value
