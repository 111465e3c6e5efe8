"""Helpers shared by the commands: output paths that never overwrite silently, JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from formopt.exceptions import FormoptError

__all__ = ["output_path", "output_dir", "print_json"]


def output_path(path: str | Path, suffixes: tuple[str, ...], force: bool) -> Path:
    """Validate an output file path: known suffix, parent exists, no silent overwrite."""
    out = Path(path)
    if out.suffix.lower() not in suffixes:
        raise FormoptError(
            f"--out: expected a file ending in {' or '.join(suffixes)}, got {str(out)!r}"
        )
    if out.exists() and not force:
        raise FormoptError(f"--out: {out} exists; pass --force to overwrite it")
    if not out.parent.exists():
        raise FormoptError(f"--out: directory {out.parent} does not exist")
    return out


def output_dir(path: str | Path, names: tuple[str, ...], force: bool) -> Path:
    """Create an output directory; refuse to overwrite any of ``names`` without ``force``."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FormoptError(f"--out: {out} exists and is not a directory")
    if not force:
        clash = [n for n in names if (out / n).exists()]
        if clash:
            raise FormoptError(f"--out: {out / clash[0]} exists; pass --force to overwrite it")
    out.mkdir(parents=True, exist_ok=True)
    return out


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")
