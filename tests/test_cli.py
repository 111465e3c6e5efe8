"""Tests of the CLI shell: usage errors are one line with exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from formopt.cli import main


@pytest.mark.parametrize(
    "argv",
    [[], ["bogus"], ["certify"], ["navfn", "m.map", "--goal", "1", "x"],
     ["certify", "f.toml", "--method", "magic"], ["run", "s.toml", "--planner", "fast"]],
)
def test_usage_errors_are_one_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_help_and_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "formopt", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for command in ("certify", "flo", "navfn", "run", "compare", "paper"):
        assert command in out
