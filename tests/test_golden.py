"""Outputs unchanged: ``formopt paper`` and ``run --json`` against goldens of the old code.

The goldens (``tests/data/golden_*.json``) were captured by ``python -m tests._golden``
from the code before the issue-8 refactor (one pipeline, one plant, result module);
every deterministic field must still match. Timing fields and lines are excluded.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from tests import _golden

# Keys the second round's issues add to run outputs (issues 9-11: robot separation,
# the disturbed leader's tube, reproducibility, fallback rate). Only these may appear
# beside the golden's keys; any other new or missing key fails.
ADDED_KEYS = frozenset({
    "robot_collisions", "min_robot_gap_m", "tube_violations", "formopt_version", "seed",
    "scenario_sha256", "fallback_rate", "stop_reason",
})


def _same(a: Any, b: Any, where: str = "") -> None:
    """Equal structure; floats to 1e-9 relative (bit-level noise only), the rest exactly.

    ``a`` (today's output) may carry :data:`ADDED_KEYS` that ``b`` (the golden) lacks.
    """
    if isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, int | float) and isinstance(b, int | float), where
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a} != {b}"
    elif isinstance(a, dict):
        assert isinstance(b, dict), f"{where}: not a dict"
        added = a.keys() - b.keys()
        assert added <= ADDED_KEYS and b.keys() <= a.keys(), f"{where}: keys differ"
        for k in b:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_same_compares_numbers_and_text():
    _same({"a": [1, 0.1 + 0.2]}, {"a": [1, 0.3]})
    with pytest.raises(AssertionError):
        _same({"a": 0.3}, {"a": 0.3001})
    with pytest.raises(AssertionError):
        _same(["x"], ["y"])
    _same({"a": 1, "robot_collisions": 0}, {"a": 1})
    with pytest.raises(AssertionError):
        _same({"a": 1, "typo": 0}, {"a": 1})
    with pytest.raises(AssertionError):
        _same({"b": 1}, {"a": 1, "b": 1})


@pytest.mark.slow
@pytest.mark.parametrize("name", _golden.EXAMPLES)
def test_run_json_matches_golden(name):
    golden = json.loads(_golden.RUN_GOLDEN.read_text(encoding="utf-8"))[name]
    _same(_golden.run_fields(name), golden, name)


@pytest.mark.slow
def test_paper_matches_golden():
    golden = json.loads(_golden.PAPER_GOLDEN.read_text(encoding="utf-8"))
    now = _golden.paper_fields()
    assert now["stdout"] == golden["stdout"]
    for i, (line, old) in enumerate(zip(now["report"], golden["report"], strict=True)):
        assert line == old, f"report.md line {i + 1}"
