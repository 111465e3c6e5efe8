"""The package's shape: no import cycle, every public name documented (issue 8).

The import graph is read from the source (``ast``), lazy imports inside functions
included (they are cycles too, only deferred); imports under ``if TYPE_CHECKING:`` are
not executed and do not count. Importing a package's submodule is an edge to that
submodule, not to the package's ``__init__``.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "formopt"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _resolve(name: str) -> str | None:
    """The formopt module an import name refers to (the longest existing prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in MODULES:
            return cand
    return None


def imports_of(path: Path, module: str) -> set[str]:
    """formopt modules imported anywhere in ``path`` (not under TYPE_CHECKING)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                if (m := _resolve(alias.name)) is not None:
                    out.add(m)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                m = _resolve(f"{base}.{alias.name}") or _resolve(base)
                if m is not None:
                    out.add(m)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    out.discard(module)
    return out


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_cycle_finder_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_import_reader_sees_lazy_imports_but_not_type_checking(tmp_path):
    src = tmp_path / "mod.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "from formopt import grid\n"
        "if TYPE_CHECKING:\n    from formopt.flo import Disc\n"
        "def f():\n    from formopt.certify.lemma import x\n    import formopt.navfn\n",
        encoding="utf-8")
    found = imports_of(src, "formopt.mod")
    assert found == {"formopt.grid", "formopt.certify.lemma", "formopt.navfn"}


def test_no_import_cycle_in_formopt():
    graph = {m: imports_of(p, m) for m, p in MODULES.items()}
    cycles = import_cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" ↔ ".join(c) for c in cycles)


def test_no_module_over_600_lines():
    # ~600 (STYLE.md): a little slack for a module's docstring, none for a second topic.
    long = {m: n for m, p in MODULES.items()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 620}
    assert not long, f"modules over ~600 lines: {long}"


# --- documentation ---------------------------------------------------------------------
def _public_modules() -> list[str]:
    return [m for m in MODULES if not any(part.startswith("_") for part in m.split(".")[1:])
            and not m.endswith("__main__")]


def undocumented(module_name: str) -> list[str]:
    """Public functions, classes and their public methods without a docstring summary."""
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:  # an optional dependency (e.g. casadi) is missing
        pytest.skip(f"{module_name}: {exc}")
    missing = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
            continue
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if not (inspect.getdoc(obj) or "").strip():
            missing.append(name)
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                fn = member.fget if isinstance(member, property) else member
                fn = getattr(fn, "__func__", fn)
                if isinstance(member, property) or inspect.isfunction(fn):
                    if not (fn.__doc__ or "").strip():
                        missing.append(f"{name}.{attr}")
    return missing


def test_undocumented_finder_lists_a_bare_function(tmp_path, monkeypatch):
    (tmp_path / "bare_mod.py").write_text(
        "def bare():\n    pass\n\n\nclass K:\n    \"\"\"Doc.\"\"\"\n\n    def m(self):\n"
        "        pass\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert undocumented("bare_mod") == ["bare", "K.m"]


@pytest.mark.parametrize("module_name", _public_modules())
def test_every_public_name_has_a_docstring(module_name):
    assert undocumented(module_name) == []


_SECTION = re.compile(r"^Parameters\n-+\n(.*?)(?:\n\n[A-Z][a-z ]+\n-+\n|\Z)", re.S | re.M)


def stale_parameters(fn: object) -> set[str]:
    """Names a numpydoc ``Parameters`` section lists that the signature does not have."""
    doc = inspect.getdoc(fn) or ""
    found = _SECTION.search(doc)
    if not found:
        return set()
    listed = set()
    for line in found.group(1).splitlines():
        if line and not line.startswith(" "):
            listed |= {p.strip().lstrip("*") for p in line.split(":")[0].split(",")}
    return listed - set(inspect.signature(fn).parameters) - {"self", "cls"}


def test_stale_parameter_finder():
    def f(a, b):
        """Sum.

        Parameters
        ----------
        a, c : int
            Numbers.
        """

    assert stale_parameters(f) == {"c"}


@pytest.mark.parametrize("module_name", _public_modules())
def test_documented_parameters_exist(module_name):
    module = importlib.import_module(module_name)
    stale = {}
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
            continue
        fns = [(name, obj)] if inspect.isfunction(obj) else []
        if inspect.isclass(obj):
            fns = [(f"{name}.{a}", m) for a, m in vars(obj).items()
                   if not a.startswith("_") and inspect.isfunction(m)]
        for qual, fn in fns:
            if extra := stale_parameters(fn):
                stale[qual] = extra
    assert not stale, f"documented parameters missing from the signature: {stale}"
