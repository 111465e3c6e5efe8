"""Helpers shared by the commands: output paths that never overwrite silently, JSON.

formopt never overwrites a file a user wrote. An output directory keeps a small
manifest (``.formopt-manifest.json``) of the files formopt itself wrote there, with
their SHA-256; such a file may be replaced by a later run as long as nobody changed
it since. Anything else that would be overwritten needs ``--force``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from formopt.exceptions import FormoptError

__all__ = ["MANIFEST", "output_path", "output_dir", "record_outputs", "print_json"]

MANIFEST = ".formopt-manifest.json"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _manifest(directory: Path) -> dict[str, str]:
    try:
        data = json.loads((directory / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _ours(path: Path) -> bool:
    """Whether ``path`` was written by formopt and is unchanged since."""
    digest = _manifest(path.parent).get(path.name)
    return digest is not None and path.is_file() and _sha256(path) == digest


def output_path(path: str | Path, suffixes: tuple[str, ...], force: bool) -> Path:
    """Validate an output file path: known suffix, parent exists, no silent overwrite."""
    out = Path(path)
    if out.suffix.lower() not in suffixes:
        raise FormoptError(
            f"--out: expected a file ending in {' or '.join(suffixes)}, got {str(out)!r}"
        )
    if out.is_dir():
        raise FormoptError(f"--out: {out} is a directory, expected a file name")
    if out.exists() and not force and not _ours(out):
        raise FormoptError(f"--out: {out} exists; pass --force to overwrite it")
    if not out.parent.exists():
        raise FormoptError(f"--out: directory {out.parent} does not exist")
    return out


def output_dir(path: str | Path, names: Iterable[str], force: bool) -> Path:
    """Create an output directory; refuse to overwrite a user's file among ``names``.

    Files formopt wrote there before (recorded by :func:`record_outputs`, unchanged
    since) may be replaced without ``force``.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FormoptError(f"--out: {out} exists and is not a directory")
    if not force and out.is_dir():
        clash = [n for n in names if (out / n).exists() and not _ours(out / n)]
        if clash:
            raise FormoptError(f"--out: {out / clash[0]} exists; pass --force to overwrite it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormoptError(f"--out: cannot create directory {out} ({exc.strerror})") from None
    return out


def record_outputs(paths: Iterable[str | Path]) -> None:
    """Note files formopt just wrote in their directories' manifests."""
    by_dir: dict[Path, list[Path]] = {}
    for p in paths:
        p = Path(p)
        by_dir.setdefault(p.parent, []).append(p)
    for directory, files in by_dir.items():
        manifest = _manifest(directory)
        manifest.update({f.name: _sha256(f) for f in files if f.is_file()})
        (directory / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")
