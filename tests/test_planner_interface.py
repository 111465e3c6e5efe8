"""The planner seams: one Planner protocol, one kind list, one NF interpolant."""

from __future__ import annotations

import numpy as np
import pytest
from test_planner_cases import CONFIG, maps, random_map, u_trap

from formopt.planner import BUILDERS, KINDS, Planner, PlannerConfig, make_planner
from formopt.scenario import PLANNER_KINDS


def test_every_kind_has_one_builder_and_scenarios_use_the_same_list():
    assert tuple(BUILDERS) == KINDS == PLANNER_KINDS


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_implements_the_protocol_without_inheriting_another(kind):
    occ, start, goal = u_trap()
    flo, nf = maps(occ, goal)
    planner = make_planner(PlannerConfig(**{**_kw(CONFIG), "kind": kind}), flo, nf)
    assert isinstance(planner, Planner) and planner.kind == kind
    others = {type(make_planner(PlannerConfig(**{**_kw(CONFIG), "kind": k}), flo, nf))
              for k in KINDS if k != kind}
    assert not any(issubclass(type(planner), o) for o in others)
    plan = planner.step(start, (0.0, 0.0))
    again = planner.with_maps(flo, nf)
    assert isinstance(again, type(planner)) and again.previous is plan


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_planner_scores_with_the_navfn_interpolant(seed):
    """One interpolant: on the cells the planner uses, its value is the NF's own."""
    occ, _, goal = random_map(seed)
    flo, nf = maps(occ, goal)
    prob = make_planner(CONFIG, flo, nf).problem
    rng = np.random.default_rng(seed)
    rows, cols = occ.shape
    h = nf.resolution_m
    pts = rng.uniform([0, 0], [cols * h, rows * h], size=(2000, 2))
    mine = prob.cells.value(pts)
    ok = np.isfinite(mine)
    assert ok.sum() > 100
    assert np.array_equal(mine[ok], nf.value(pts[ok]))


def _kw(cfg):
    return {f: getattr(cfg, f) for f in cfg.__dataclass_fields__}


def _fake(reached, positions, velocities, values, admissible):
    from types import SimpleNamespace

    sc = SimpleNamespace(goal=(5.0, 0.0), goal_tolerance_m=0.1,
                         planner=SimpleNamespace(control_period_s=0.1))
    return SimpleNamespace(reached_goal=reached, leader_index=0, scenario=sc,
                           positions=np.asarray(positions, float)[:, None, :],
                           velocities=np.asarray(velocities, float)[:, None, :],
                           leader_values=np.asarray(values, float),
                           admissible=np.asarray(admissible))


def test_not_reached_reason_names_each_case():
    from formopt.planner.diagnose import not_reached_reason

    rest = [[1.0, 0.0]] * 30
    still = [[0.0, 0.0]] * 30
    assert not_reached_reason(_fake(True, rest, still, [1.0] * 30, [1] * 30)) is None
    stalled = not_reached_reason(_fake(False, rest, still, [2.0] * 30, [1] * 30))
    assert stalled.startswith("stalled: V constant at 2") and "4.00 m from the goal" in stalled
    moving = not_reached_reason(_fake(False, rest, [[0.5, 0.0]] * 30, [2.0] * 30, [1] * 30))
    assert moving.startswith("still moving at the time limit (0.50 m/s")
    blind = not_reached_reason(_fake(False, rest, still, [2.0] * 30, [1] * 29 + [0]))
    assert blind == "no admissible candidate in 1 control steps"
    falling = not_reached_reason(_fake(False, rest, still, np.linspace(3, 2, 30), [1] * 30))
    assert falling.startswith("at rest 4.00 m from the goal")
