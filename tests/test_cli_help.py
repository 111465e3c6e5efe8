"""`formopt CMD --help` teaches: a description paragraph and two examples that parse;
tab completion through argcomplete."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from formopt.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ("certify", "flo", "navfn", "run", "compare", "sweep", "paper")


def _subparsers() -> dict:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


@pytest.mark.parametrize("name", COMMANDS)
def test_help_has_description_and_two_examples_that_parse(name: str) -> None:
    sub = _subparsers()[name]
    text = sub.format_help()
    assert sub.description and len(sub.description.split()) >= 25
    examples = [line.strip() for line in text.split("examples:\n", 1)[1].splitlines()
                if line.strip()]
    assert len(examples) == 2
    for example in examples:
        words = shlex.split(example)
        assert words[:2] == ["formopt", name]
        args = build_parser().parse_args(words[1:])   # exits 2 on a stale example
        assert args.command == name
    # Files named by the examples exist in the repository.
    for word in " ".join(examples).split():
        if word.startswith("examples/"):
            assert (ROOT / word).exists(), word


def _complete(line: str, tmp_path: Path) -> list[str]:
    out = tmp_path / "completions.txt"
    env = {**os.environ, "_ARGCOMPLETE": "1", "COMP_LINE": line, "COMP_POINT": str(len(line)),
           "_ARGCOMPLETE_STDOUT_FILENAME": str(out), "_ARGCOMPLETE_IFS": "\n"}
    subprocess.run([sys.executable, "-m", "formopt"], env=env, cwd=ROOT, check=True,
                   timeout=60, stdin=subprocess.DEVNULL)
    return [w.strip() for w in out.read_text().splitlines() if w.strip()]


def test_tab_completion_of_commands_options_and_files(tmp_path: Path) -> None:
    pytest.importorskip("argcomplete")
    assert _complete("formopt ce", tmp_path) == ["certify"]
    assert "--planner" in _complete("formopt run examples/paper.toml --pl", tmp_path)
    files = _complete("formopt certify examples/v5", tmp_path)
    assert "examples/v5_follow.toml" in files
    assert all(f.endswith(".toml") or f.endswith("/") for f in files)


def test_every_command_and_option_is_in_the_cli_reference() -> None:
    """The project's rule: a new CLI option goes into docs/cli.md."""
    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    sections = {}
    for block in text.split("\n## ")[1:]:
        heading = block.splitlines()[0]
        if heading.startswith("`formopt "):
            sections[heading.split()[1]] = block
    for name, sub in _subparsers().items():
        assert name in sections, f"docs/cli.md has no section for `formopt {name}`"
        for action in sub._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    assert option in sections[name], f"{option} of {name} not in docs/cli.md"
