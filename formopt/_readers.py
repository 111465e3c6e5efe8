"""Guarded readers for map files: values shown without echoing content, regular files of
bounded size, YAML without aliases. Raise :class:`~formopt.exceptions.MapError`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from formopt import limits
from formopt.exceptions import MapError

__all__ = ["show_value", "show_word", "finite", "positive_resolution", "require_regular",
           "read_yaml"]


def show_value(value: Any) -> str:
    """A value for a message: numbers as written, anything else by its type only -- a
    map path may point at a file that is not a map, whose content must not be echoed."""
    if isinstance(value, bool | int | float | np.number) and len(repr(value)) <= 40:
        return repr(value)
    if isinstance(value, int):
        return "an integer too large for a float"
    return f"a {type(value).__name__}"


def show_word(value: Any) -> str:
    """A short word as written (an option such as a mode), anything else by type."""
    if isinstance(value, str) and len(value) <= 20 and value.isidentifier():
        return repr(value)
    return show_value(value)


def finite(value: Any) -> float:
    """``float(value)`` if it is a finite real number; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError("not a number")
    try:
        out = float(value)
    except OverflowError:
        raise ValueError("too large") from None
    if not math.isfinite(out):
        raise ValueError("not finite")
    return out


def positive_resolution(value: Any, where: str) -> float:
    """A cell size within the documented limits, as a float; MapError otherwise."""
    try:
        h = finite(value)
    except ValueError:
        hint = ""
        if isinstance(value, str) and len(value) < 30:
            try:
                float(value)
                hint = " (YAML 1.1 reads 1e-5 as text: write 1.0e-5)"
            except ValueError:
                pass
        raise MapError(f"{where}: expected a positive finite number for the resolution, got "
                       f"{show_value(value)}{hint}") from None
    if not limits.MIN_RESOLUTION_M <= h <= limits.MAX_RESOLUTION_M:
        raise MapError(f"{where}: expected a resolution in [{limits.MIN_RESOLUTION_M:g}, "
                       f"{limits.MAX_RESOLUTION_M:g}] m (docs/limits.md), got {h:g}")
    return h


def require_regular(path: Path, max_bytes: int, what: str, where: str) -> None:
    """Refuse a FIFO, a device, a directory or an oversized file before opening it."""
    try:
        limits.check_regular(path, max_bytes, what)
    except FileNotFoundError:
        raise MapError(f"{where}: expected an existing file, got none") from None
    except OSError as exc:
        raise MapError(f"{where}: expected a readable {what}, got {exc.strerror}") from None
    except ValueError as exc:
        raise MapError(f"{where}: {exc}") from None


def _yaml_loader():  # noqa: ANN202 -- a yaml.SafeLoader subclass, built lazily
    import yaml

    class NoAliasLoader(yaml.SafeLoader):
        """A safe loader that refuses aliases: a map YAML needs none, and nested
        aliases expand a few hundred bytes into gigabytes ("billion laughs")."""

        def compose_node(self, parent, index):  # noqa: ANN001, ANN201
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise yaml.YAMLError(f"aliases (*name) are not supported, at line "
                                     f"{mark.line + 1}, column {mark.column + 1}")
            return super().compose_node(parent, index)

    return NoAliasLoader


def _yaml_problem(exc: Exception) -> str:
    """What is wrong and where, never the offending text itself."""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None)
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    if problem is None:
        return str(exc)
    where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
    # PyYAML quotes the offending character or token in some problems; keep it short.
    return f"{problem[:60]}{where}"


def read_yaml(path: Path) -> dict[str, Any]:
    """The mapping of a map YAML file: regular, at most 1 MiB, UTF-8, without aliases."""
    import yaml

    where = f"map {path}"
    try:
        raw = limits.read_regular(path, limits.MAX_TEXT_BYTES, "YAML file")
    except FileNotFoundError:
        raise MapError(f"{where}: expected an existing file, got none") from None
    except OSError as exc:
        raise MapError(f"{where}: expected a readable YAML file, got {exc.strerror}") from None
    except ValueError as exc:
        raise MapError(f"{where}: {exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MapError(f"{where}: expected a UTF-8 YAML file, got a byte that is not UTF-8 "
                       f"at offset {exc.start}") from None
    try:
        data = yaml.load(text, Loader=_yaml_loader())  # noqa: S506 -- a SafeLoader
    except yaml.YAMLError as exc:
        raise MapError(f"{where}: expected valid YAML, got {_yaml_problem(exc)}") from None
    except RecursionError:
        raise MapError(f"{where}: expected valid YAML, got nesting too deep") from None
    if not isinstance(data, dict):
        raise MapError(
            f"map {path}: expected a YAML mapping with image, resolution, origin..., "
            f"got {type(data).__name__}"
        )
    return data
