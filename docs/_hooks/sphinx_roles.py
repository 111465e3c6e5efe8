"""Griffe extension: Sphinx roles in docstrings (``:func:`x```) become site links.

The code's numpydoc docstrings use Sphinx roles (``:class:`~formopt.grid.OccupancyGrid```,
``:func:`leader_obstacles```), which mkdocstrings would print literally. After the
package is loaded, each role is resolved like Sphinx would (the object's class, its
module, then the package) and rewritten as a cross-reference ``[`name`][full.path]``;
a target outside formopt (``matplotlib.figure.Figure``) stays as code, so the strict
build never fails on a link it cannot make.
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:class|func|mod|meth|attr|data|exc|obj|const):`(~?)([\w.]+)`")


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx roles in every docstring once the whole package is loaded."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: object) -> None:
        """Walk every object of ``pkg`` and rewrite its docstring."""
        for obj in _walk(pkg):
            if obj.docstring is not None:
                obj.docstring.value = _ROLE.sub(lambda m, o=obj: _link(pkg, o, m),
                                                obj.docstring.value)


def _walk(obj: griffe.Object) -> list[griffe.Object]:
    out = [obj]
    for member in obj.members.values():
        if not member.is_alias:
            out.extend(_walk(member))  # type: ignore[arg-type]
    return out


def _rendered(pkg: griffe.Module, path: str) -> bool:
    """Whether ``path`` is an object the site shows (so a link to it resolves).

    The API pages skip private names and ``formopt.commands``, and hide attributes
    without a docstring (mkdocstrings' default).
    """
    if path == pkg.path:
        return True
    if not path.startswith(pkg.path + "."):
        return False
    parts = path[len(pkg.path) + 1:].split(".")
    if parts[0] == "commands" or any(p.startswith("_") for p in parts):
        return False
    try:
        target = pkg[".".join(parts)]
        if target.is_alias:
            target = target.final_target
    except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return False
    return not (target.is_attribute and not target.docstring)


def _link(pkg: griffe.Module, obj: griffe.Object, match: re.Match[str]) -> str:
    short, target = match.group(1) == "~", match.group(2).lstrip(".")
    shown = target.rsplit(".", 1)[-1] if short else target
    scopes = [obj.path, obj.parent.path if obj.parent else "", obj.module.path, pkg.path]
    for scope in ["", *scopes]:
        full = f"{scope}.{target}" if scope else target
        if _rendered(pkg, full):
            return f"[`{shown}`][{full}]"
    return f"`{shown}`"
