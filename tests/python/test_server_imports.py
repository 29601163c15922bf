"""No import circle among the server's modules (``server/*.py``, ``server/routes/*.py``).

Every import is counted, at module level or inside a function (a lazy import that keeps a circle
alive is still a circle). The graph is read from the source with ``ast``, so nothing is imported.
"""
from __future__ import annotations

import ast
from pathlib import Path

SERVER = Path(__file__).resolve().parents[2] / "server"


def module_name(path: Path) -> str:
    rel = path.relative_to(SERVER.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def server_imports(path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``path`` imports, resolving relative imports."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                root = ".".join(base + ([node.module] if node.module else []))
            else:
                root = node.module or ""
            targets = [root] + [f"{root}.{a.name}" for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known and t != name}
    return out


def import_graph() -> dict[str, set[str]]:
    files = sorted(SERVER.glob("*.py")) + sorted((SERVER / "routes").glob("*.py"))
    known = {module_name(p) for p in files}
    # a package's __init__ is not an edge target worth following (they are empty here)
    return {module_name(p): server_imports(p, known) - {"server", "server.routes"} for p in files}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary circle found by depth-first search (each reported once per start node)."""
    found, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return found


def test_the_checker_sees_a_circle_when_there_is_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_server_modules_import_no_circle():
    graph = import_graph()
    assert "server.state" in graph["server.routes.deps"]  # the edge the old circle went through
    assert "server.app" not in graph["server.routes.deps"]
    assert cycles(graph) == [], cycles(graph)
