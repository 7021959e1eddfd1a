"""The package's module structure: no import circles, and each layer imports only the layers
below it.  Imports inside functions count as well: a circle hidden in a function is still one
(it only fails later, at the call)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("feast_rl_ros", "msg_adapters")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its file (a package's own
    ``__init__`` left out: importing a submodule of it is not a circle)."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                base = here[:len(here) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                deps.update(t for t in [target, *(f"{target}.{a.name}" for a in node.names)]
                            if t in mods)
        graph[name] = {d for d in deps if d != name and not name.startswith(d + ".")}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_circles_are_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_circle():
    graph = import_graph()
    assert len(graph) > 50 and graph["feast_rl_ros.experiments.runner"], "the scan found nothing"
    assert circles(graph) == []


def _reaches(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for d in graph[todo.pop()]:
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


def test_each_layer_imports_only_the_layers_below_it():
    """``config.py`` (the preset reader) takes its records from ``settings/`` and ``core/``, not
    from the nodes or the experiments; the experiments run no ROS process (the pipeline and
    the evaluation through the nodes sit above them); the learner core imports neither."""
    graph = import_graph()
    up = {
        "feast_rl_ros.config": ("feast_rl_ros.nodes", "feast_rl_ros.experiments"),
        "feast_rl_ros.core": ("feast_rl_ros.nodes", "feast_rl_ros.experiments", "feast_rl_ros.config"),
        "feast_rl_ros.settings": ("feast_rl_ros.nodes", "feast_rl_ros.experiments"),
    }
    for mod in graph:
        if mod.startswith("feast_rl_ros.experiments"):
            up[mod] = ("feast_rl_ros.pipeline", "feast_rl_ros.evaluate_nodes", "feast_rl_ros.nodes")
    wrong = []
    for mod, above in up.items():
        for start in [m for m in graph if m == mod or m.startswith(mod + ".")]:
            wrong += [(start, d) for d in _reaches(graph, start)
                      if any(d == a or d.startswith(a + ".") for a in above)]
    assert wrong == []
