"""The package layout is the architecture: layers import only downwards, no cycles.

The layers and what each may import are listed in ``docs/architecture.md``;
:data:`ALLOWED` is that table. Imports inside functions count (a lazy import
is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "ivpose"

#: Layer -> the layers it may import (besides itself).
ALLOWED: dict[str, set[str]] = {
    "interval": set(),
    "model": {"interval"},
    "sets": {"interval", "model"},
    "estimation": {"interval", "model", "sets"},
    "io": {"model"},
    "baselines": {"model"},
    "sim": {"model", "io"},
    "vision": {"interval", "model", "sets", "estimation", "io"},
    "fusion": {"interval", "model", "sets", "estimation", "baselines"},
    "evaluation": {
        "interval",
        "model",
        "sets",
        "estimation",
        "io",
        "baselines",
        "sim",
        "vision",
        "fusion",
    },  # fmt: skip
    "bench": {
        "interval",
        "model",
        "sets",
        "estimation",
        "io",
        "baselines",
        "sim",
        "vision",
        "fusion",
        "evaluation",
    },  # fmt: skip
    "cli": {
        "interval",
        "model",
        "sets",
        "estimation",
        "io",
        "baselines",
        "sim",
        "vision",
        "fusion",
        "evaluation",
        "bench",
    },  # fmt: skip
}


def _modules(root: Path = SRC) -> dict[str, Path]:
    """Dotted name -> file of every module of the package under ``root``."""
    out = {}
    for path in (root / PACKAGE).rglob("*.py"):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Package modules imported by ``module`` (module level and inside functions)."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # ``from X import a``: the submodule X.a when there is one, else X itself
            names = [
                f"{stem}.{a.name}" if f"{stem}.{a.name}" in modules else stem for a in node.names
            ]
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            # a submodule importing an ancestor package's __init__ is the re-export pattern
            if name and name != module and not module.startswith(name + "."):
                found.add(name)
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[1:] == ["__main__"]:  # ``python -m ivpose`` is the command line
        return "cli"
    return parts[1] if len(parts) > 1 else None


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, p, mods) for m, p in mods.items()}


def test_every_module_belongs_to_a_layer(graph):
    stray = [m for m in graph if m != PACKAGE and _layer(m) not in ALLOWED]
    assert not stray, f"modules outside the layers of docs/architecture.md: {stray}"


def test_layers_import_only_downwards(graph):
    upward = []
    for mod, deps in graph.items():
        src = _layer(mod)
        if src is None:  # the top-level package exposes the public API
            continue
        for dep in deps:
            dst = _layer(dep)
            if dst is not None and dst != src and dst not in ALLOWED[src]:
                upward.append(f"{mod} -> {dep}")
    assert not upward, "imports against the layer order:\n" + "\n".join(sorted(upward))


def test_no_import_cycles(graph):
    edges = graph
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
                cycles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_a_planted_cycle_and_an_upward_import(tmp_path):
    """The rules above can fail: a two-module cycle and a model -> io import are caught."""
    pkg = tmp_path / PACKAGE
    for sub in ("model", "io"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "model" / "a.py").write_text("from ivpose.io import b\n")
    (pkg / "io" / "b.py").write_text("def f():\n    from ivpose.model import a\n")
    mods = _modules(tmp_path)
    g = {m: _imports(m, p, mods) for m, p in mods.items()}
    assert "ivpose.io.b" in g["ivpose.model.a"]
    assert "ivpose.model.a" in g["ivpose.io.b"]
    assert "io" not in ALLOWED["model"]
