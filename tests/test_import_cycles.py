"""No import circles among nicag's modules (and the built-in plugins'): every import
statement counts, those inside functions too, since a deferred import that closes a
circle is still a circle, only one that fails later and harder to see."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"nicag": ROOT / "nicag", "nicag_plugins": ROOT / "plugins"}

# Circles allowed, each with the reason it cannot be broken simply. None today.
ALLOWED: set[frozenset[str]] = set()


def _modules() -> dict[str, tuple[Path, bool]]:
    """{dotted module name: (file, is a package's __init__)}."""
    found = {}
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = [package, *path.relative_to(folder).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return found


def _imported(node, here: list[str]) -> list[str]:
    """The dotted names an import statement may load, from most to least specific."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:  # relative: `here` is the importing module's package
        base = ".".join(here[: len(here) - (node.level - 1)] + ([base] if base else []))
    return [f"{base}.{alias.name}" for alias in node.names] + [base]


def import_graph() -> dict[str, set[str]]:
    """{module: the modules of nicag (and nicag_plugins) its import statements name}.

    `from a.b import c` names a.b.c when that is a module, and a.b itself (its __init__
    runs). The parent packages a module's import also initializes are not edges: a
    package's __init__ importing its own submodules would otherwise close a circle with
    every submodule that imports a sibling, which Python resolves by design."""
    modules = _modules()
    graph = {}
    for name, (path, is_package) in modules.items():
        here = name.split(".") if is_package else name.split(".")[:-1]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for target in _imported(node, here):
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.add(target)
        graph[name] = edges
    return graph


def circles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle_and_misses_none():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set(), "f": {"g"}, "g": {"f"}}
    assert sorted(map(sorted, circles(graph))) == [["a", "b", "c"], ["f", "g"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_graph_sees_imports_inside_functions_and_relative_ones():
    graph = import_graph()
    assert "nicag.plugins" in graph["nicag.hand"]  # module level
    assert "nicag.kinematics" in graph["nicag.hand"]  # inside Hand.kinematics
    assert "nicag.cl.template" in graph["nicag.cl"]  # the package's __init__
    assert "nicag.cl" in graph["nicag_plugins.regularized"]


def test_no_import_circles():
    found = [sorted(c) for c in circles(import_graph()) if c not in ALLOWED]
    assert not found, f"import circles: {found}"
