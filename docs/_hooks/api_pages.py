"""MkDocs hook: the API reference, one generated page per public module of formopt.

Modules are found on disk (``formopt/**/*.py``, skipping private ``_name`` modules, the
``commands`` package, which is the CLI's inside and documented in docs/cli.md, and
``__main__``), so a module that another change adds, moves or removes needs no edit of
``mkdocs.yml``: the ``API reference`` entry of the nav is replaced by an index page and
one page per module, grouped by package. Each page is just ``::: formopt.module``;
mkdocstrings renders it from the numpydoc docstrings.

It also turns a missing docstring on a public module, class or function into a build
warning, so ``mkdocs build --strict`` fails on it (the project's rule: every public
function and class has one). ``CHANGELOG.md`` at the repository root is published as
``changelog.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files

if TYPE_CHECKING:
    from griffe import Alias, Object

log = logging.getLogger("mkdocs.plugins.formopt_api")

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "formopt"
SKIP = {"commands", "__main__"}
NAV_TITLE = "API reference"


def public_modules(root: Path = ROOT) -> list[str]:
    """Dotted names of the documented modules, the package itself first, then sorted."""
    pkg = root / PACKAGE
    names = []
    for path in sorted(pkg.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        inner = parts[1:]
        if any(p.startswith("_") or p in SKIP for p in inner):
            continue
        names.append(".".join(parts))
    return sorted(names, key=lambda n: (n != PACKAGE, n.count(".") > 1, n))


def _page(name: str) -> str:
    return f"api/{name}.md"


def _module_nav(modules: list[str]) -> list:
    """Nav entries: the index, top-level modules, then one section per subpackage."""
    nav: list = [{"Overview": "api/index.md"}, {PACKAGE: _page(PACKAGE)}]
    packages = {m for m in modules if any(o.startswith(m + ".") for o in modules)}
    for m in modules:
        if m == PACKAGE or m.count(".") > 1:
            continue
        if m in packages:
            subs = [m, *(s for s in modules if s.startswith(m + "."))]
            nav.append({m: [{s: _page(s)} for s in subs]})
        else:
            nav.append({m: _page(m)})
    return nav


def on_config(config: MkDocsConfig) -> MkDocsConfig:
    """Replace the nav's ``API reference`` entry by the generated pages."""
    modules = public_modules()
    for k, entry in enumerate(config.nav or []):
        if isinstance(entry, dict) and NAV_TITLE in entry:
            config.nav[k] = {NAV_TITLE: _module_nav(modules)}
    return config


def _index(modules: list[str]) -> str:
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings (numpydoc style) of every public module. The",
        "command line (`formopt.commands`) is documented in [the CLI reference](../cli.md).",
        "",
        "| module | summary |",
        "|---|---|",
    ]
    for m in modules:
        lines.append(f"| [`{m}`]({m}.md) | {_summary(m)} |")
    return "\n".join(lines) + "\n"


def _summary(module: str) -> str:
    """First line of the module's docstring (read statically, nothing imported)."""
    import ast

    path = ROOT.joinpath(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return doc.strip().splitlines()[0].replace("|", "\\|") if doc.strip() else ""


def on_files(files: Files, config: MkDocsConfig) -> Files:
    """Add the generated API pages and the changelog."""
    modules = public_modules()
    files.append(File.generated(config, "api/index.md", content=_index(modules)))
    for m in modules:
        files.append(File.generated(config, _page(m), content=f"# `{m}`\n\n::: {m}\n"))
    changelog = ROOT / "CHANGELOG.md"
    if changelog.exists():
        files.append(File.generated(config, "changelog.md",
                                    content=changelog.read_text(encoding="utf-8")))
    _check_docstrings(modules)
    _nav_omitted(files, config)
    return files


def _nav_paths(entry: object) -> set[str]:
    if isinstance(entry, str):
        return {entry}
    if isinstance(entry, dict):
        return set().union(*(_nav_paths(v) for v in entry.values()))
    if isinstance(entry, list):
        return set().union(*(_nav_paths(v) for v in entry)) if entry else set()
    return set()


def _nav_omitted(files: Files, config: MkDocsConfig) -> None:
    """A page someone added to docs/ but not to the nav goes under "More pages".

    Several people add pages; a page missing from ``mkdocs.yml`` should be findable on
    the site, not fail the strict build. (A broken link still does.)
    """
    listed = _nav_paths(config.nav)
    extra = sorted(f.src_uri for f in files.documentation_pages()
                   if f.src_uri not in listed and not f.src_uri.startswith("api/"))
    if extra and config.nav is not None:
        config.nav.append({"More pages": extra})


def _check_docstrings(modules: list[str]) -> None:
    """Warn (a strict-build failure) for each public object without a docstring."""
    import griffe

    pkg = griffe.load(PACKAGE, search_paths=[str(ROOT)], docstring_parser="numpy",
                      allow_inspection=False)
    missing: list[str] = []
    for m in modules:
        mod = pkg if m == PACKAGE else pkg[m[len(PACKAGE) + 1:]]
        if not mod.docstring:
            missing.append(m)
        for member in _public_members(mod):
            if not member.docstring:
                missing.append(member.path)
    for path in missing:
        log.warning("missing docstring: %s", path)


def _public_members(obj: Object | Alias) -> Iterator[Object | Alias]:
    """Public functions and classes of a module, and the public methods of its classes."""
    for name, member in obj.members.items():
        if name.startswith("_") or member.is_alias:
            continue
        if member.is_function:
            yield member
        elif member.is_class:
            yield member
            if any("Protocol" in str(b) for b in member.bases):
                continue  # a Protocol's methods are specified in its class docstring
            for sub_name, sub in member.members.items():
                if (sub.is_function and not sub_name.startswith("_") and not sub.is_alias
                        and not getattr(sub, "is_inherited", False)):
                    yield sub
