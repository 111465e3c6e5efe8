"""Deterministic outputs of ``formopt run --json`` and ``formopt paper``, for golden tests.

``python -m tests._golden`` (from the repository root) rewrites ``tests/data/golden_*.json``
from the current code; the goldens were first captured from the code before the issue-8
refactor, so a test comparing against them shows that refactoring changed no output.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
RUN_GOLDEN = DATA / "golden_run.json"
PAPER_GOLDEN = DATA / "golden_paper.json"
# Every example scenario with a map (chain5/tree7/paper_triangle are formations).
EXAMPLES = ("paper", "u_trap", "narrow_passage", "sensing_clutter", "unicycle",
            "turtlebot3_world")
# Wall-clock fields: everything else in the summary is a function of the inputs.
TIMING_KEYS = {"solve_ms", "wall_s", "realtime_factor"}
# Provenance added after the goldens (issue 11); the scenario hash covers the map's
# absolute path, so it differs between checkouts. tests/test_sweep.py checks them.
PROVENANCE_KEYS = {"formopt_version", "seed", "scenario_sha256"}
# report.md lines that carry wall-clock numbers.
_TIMED = re.compile(r"^(Written by |\| planner solve time|\| simulated / wall time|"
                    r"\| (certify|flo|navfn|simulate|simulate_worst), s \|)")


def _cli(argv: list[str]) -> str:
    from formopt.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(argv)
    assert code == 0, argv
    return buf.getvalue()


def run_fields(name: str) -> dict[str, Any]:
    """``formopt run examples/NAME.toml --json`` without its timing fields."""
    summary = json.loads(_cli(["run", str(ROOT / "examples" / f"{name}.toml"), "--json"]))
    summary.pop("scenario", None)  # the path as given, not an output of the run
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS | PROVENANCE_KEYS}


def paper_fields() -> dict[str, Any]:
    """``formopt paper``: its stdout and report.md, lines with wall-clock numbers masked."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "paper"
        stdout = _cli(["paper", "--out", str(out)])
        report = (out / "report.md").read_text(encoding="utf-8").splitlines()
    return {
        "stdout": [ln for ln in stdout.splitlines() if not ln.startswith("wrote ")],
        "report": [("<timed>" if _TIMED.match(ln) else ln) for ln in report],
    }


def main() -> None:
    """Rewrite the golden files from the current code."""
    which = sys.argv[1:] or ["run", "paper"]
    if "run" in which:
        RUN_GOLDEN.write_text(json.dumps({n: run_fields(n) for n in EXAMPLES}, indent=1,
                                         sort_keys=True) + "\n", encoding="utf-8")
    if "paper" in which:
        PAPER_GOLDEN.write_text(json.dumps(paper_fields(), indent=1, ensure_ascii=False)
                                + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
