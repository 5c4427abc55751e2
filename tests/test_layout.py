"""The import graph of our packages: no circle, and every arrow the layout allows.

Every ``import`` and ``from ... import`` in the source (module level or inside a function,
lazy imports included) is an arrow from the importing module to the module it names
(``from package import name`` names ``package.name`` when that is a module). The rules
are those of DEVELOPERS.md: planner and hal import nothing else of ours, yamabico never
imports sim_hal, and planner's layers are stacked one way.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "hal", "sim_hal", "yamabico", "tools")
#: planner's layers, lowest first; a layer may import only those before it.
LAYERS = ("curves", "world", "roadmaps", "endportions", "query")
#: planner's foundation modules, which every layer may import and which import no layer.
FOUNDATION = ("errors", "geometry", "limits", "config", "parallel")
#: What each package may import of ours, besides itself.
ALLOWED = {
    "planner": set(),
    "hal": set(),
    "sim_hal": {"planner", "hal"},
    "yamabico": {"planner", "hal"},
    "tools": {"planner", "hal", "sim_hal", "yamabico"},
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _arrows(name: str, path: Path, known: dict[str, Path]) -> Iterator[str]:
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES:
                    yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            if module.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                yield sub if sub in known else module


def _graph() -> dict[str, set[str]]:
    known = _modules()
    return {name: {t for t in _arrows(name, path, known) if t != name}
            for name, path in known.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (``a -> ... -> a``), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return [*stack[stack.index(v):], v]
            if v not in state and (found := visit(v)) is not None:
                return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (found := visit(u)) is not None:
            return found
    return None


def _layer(module: str) -> int | None:
    """The index of a planner module's layer (-1 for the foundation), or None."""
    parts = module.split(".")
    if parts[0] != "planner" or len(parts) < 2:
        return None
    if parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    return -1 if parts[1] in FOUNDATION else None


def test_the_graph_sees_every_package() -> None:
    graph = _graph()
    assert {m.split(".")[0] for m in graph} == set(PACKAGES)
    assert "planner.query.planner" in graph["planner.query"]


def test_no_import_circle() -> None:
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()) or [])


def test_a_circle_is_found() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_packages_import_only_what_the_layout_allows() -> None:
    wrong = [f"{src} -> {dst}" for src, dsts in _graph().items() for dst in dsts
             if (a := src.split(".")[0]) != (b := dst.split(".")[0])
             and b not in ALLOWED[a]]
    assert not wrong, "\n".join(sorted(wrong))


@pytest.mark.parametrize("layer", [-1, *range(len(LAYERS))])
def test_planner_layers_are_stacked_one_way(layer: int) -> None:
    wrong = []
    for src, dsts in _graph().items():
        if src == "planner" or _layer(src) != layer:
            continue
        wrong += [f"{src} -> {dst}" for dst in dsts
                  if dst == "planner" or ((d := _layer(dst)) is not None and d > layer)]
    assert not wrong, "\n".join(sorted(wrong))


def test_the_command_imports_no_top_level_tools() -> None:
    # tools/cli is installed as yamabico_cli: an absolute "tools" import would not resolve
    # there (or would find PyPI's tools), and benchmarks and dev programs stay out of it.
    wrong = []
    for path in (ROOT / "tools" / "cli").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom)
                     and not node.level else [])
            wrong += [f"{path.relative_to(ROOT)}: {n}" for n in names
                      if n.split(".")[0] in ("tools", "yamabico_cli")]
    graph = _graph()
    wrong += [f"{src} -> {dst}" for src, dsts in graph.items() if src.startswith("tools.cli")
              for dst in dsts if dst.startswith("tools.") and not dst.startswith("tools.cli")]
    assert not wrong, "\n".join(sorted(wrong))


def test_the_wheel_lists_every_package() -> None:
    import tomllib

    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setup["packages"])
    mapped = {name: ROOT / folder for name, folder in setup["package-dir"].items()}
    found = {_module_name(p.parent) for pkg in ("planner", "hal", "sim_hal", "yamabico")
             for p in (ROOT / pkg).rglob("__init__.py")}
    found |= {name + _module_name(p.parent)[len(_module_name(folder)):]
              for name, folder in mapped.items() for p in folder.rglob("__init__.py")}
    assert listed == found
