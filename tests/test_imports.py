"""The layering of the package (CONTRIBUTING.md, "Where things live"), checked on the source.

Every module under shakecli/ is parsed with :mod:`ast`; every import counts, at module level or
inside a function. ``from shakecli.x import y`` is an edge to ``shakecli.x.y`` when that is a
module, else to ``shakecli.x``; a package's ``__init__`` is only an edge when it is named.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import shakecli

ROOT = Path(shakecli.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = ("shakecli", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def _resolve_from(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if _is_package(module) else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str) -> set[str]:
    """The shakecli modules ``module`` imports (anywhere in its source)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                name = a.name
                while name and name not in MODULES:  # ``import shakecli.x.y`` where y is an attribute
                    name = name.rpartition(".")[0]
                if name == "shakecli" or name.startswith("shakecli."):
                    out.add(name)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve_from(module, node)
            if not (target == "shakecli" or target.startswith("shakecli.")):
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in MODULES:
                    out.add(sub)
                elif target in MODULES:
                    out.add(target)
    out.discard(module)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_every_module_is_seen():
    for name in ("shakecli.cli", "shakecli.cli.root", "shakecli.case.case", "shakecli.sim.engine",
                 "shakecli.report.render", "shakecli.sweep.sweep", "shakecli.metrics", "shakecli.results"):
        assert name in MODULES, name
    assert "shakecli.cli.common" in GRAPH["shakecli.cli.run"]


def test_only_the_cli_imports_the_cli():
    bad = [(m, t) for m, ts in GRAPH.items() if not _in(m, "shakecli.cli") and m != "shakecli.__main__"
           for t in ts if _in(t, "shakecli.cli")]
    assert not bad, bad


def test_report_does_not_simulate():
    bad = [(m, t) for m, ts in GRAPH.items() if _in(m, "shakecli.report")
           for t in ts if any(_in(t, f"shakecli.{p}") for p in ("sim", "analysis", "sweep"))]
    assert not bad, bad


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


def test_kernel_sources_cover_every_compiled_module():
    """The numba cache key (shakecli._jit.KERNEL_SOURCES) hashes every file that compiles a kernel."""
    from shakecli import _jit

    for rel in _jit.KERNEL_SOURCES:
        assert (ROOT / rel).is_file(), rel
    jit_users = {p.relative_to(ROOT).as_posix() for p in MODULES.values()
                 if "shakecli._jit" in {t for t in GRAPH[_module_name(p)]}}
    assert jit_users <= set(_jit.KERNEL_SOURCES), jit_users - set(_jit.KERNEL_SOURCES)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_imports(name):
    import importlib

    importlib.import_module(name)
