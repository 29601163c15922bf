"""The headless package's import graph: no circle, and the pure modules never load OpenGL.

The graph is read from the source with ``ast`` (nothing is imported). Every import counts for
circles, at module level or inside a function (a lazy import that keeps a circle alive is still a
circle); only module-level imports count for "loads OpenGL on import".
"""
from __future__ import annotations

import ast
from pathlib import Path

from tests.import_graph import strongly_connected

HEADLESS = Path(__file__).resolve().parents[2] / "server" / "headless"
PACKAGE = "server.headless"
PURE = ["errors", "modes", "camera", "scene", "frame", "inputs", "programs", "cli", "array_cut", "render"]
"""Modules importable without a GL library (the CLI's parser, input loading, scene maths, shader text)."""


def _imports(path: Path, *, module_level_only: bool) -> set[str]:
    """Modules ``path`` imports: server.headless ones by their short name, others by top package."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level == 1:
                # "from . import egl" names a module; "from .scene import Scene" names one too
                out |= {a.name for a in node.names} if node.module is None else {node.module}
            elif node.level == 0 and node.module:
                if node.module == PACKAGE:
                    out |= {a.name for a in node.names}
                else:
                    out.add(node.module)
    local = {p.stem for p in HEADLESS.glob("*.py")}
    short = {m.removeprefix(PACKAGE + ".") for m in out}
    return {m for m in short if m in local} | {m.split(".")[0] for m in out if not m.startswith(PACKAGE)}


def import_graph(*, module_level_only: bool = False) -> dict[str, set[str]]:
    """module -> modules it imports (server.headless modules by short name, e.g. 'scene')."""
    return {p.stem: _imports(p, module_level_only=module_level_only) - {p.stem, "__init__"}
            for p in sorted(HEADLESS.glob("*.py")) if p.stem != "__init__"}


def reaches(graph: dict[str, set[str]], start: str, target: str) -> bool:
    seen, todo = set(), [start]
    while todo:
        n = todo.pop()
        if n == target:
            return True
        if n not in seen:
            seen.add(n)
            todo.extend(graph.get(n, ()))
    return False


def test_the_checker_sees_a_circle_and_a_path_when_there_is_one():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b", "numpy"}, "b": set()}) == []
    assert reaches({"a": {"b"}, "b": {"OpenGL"}}, "a", "OpenGL")
    assert not reaches({"a": {"b"}, "b": set()}, "a", "OpenGL")


def test_headless_modules_import_no_circle():
    graph = import_graph()
    assert {"render", "scene", "inputs", "errors", "gpu", "array_cut", "frame"} <= graph.keys()
    assert "render" not in graph["inputs"]   # the edge of the old render <-> scenes circle
    assert graph["render"] >= {"scene", "frame", "array_cut", "stream_render"}
    assert strongly_connected(graph) == [], strongly_connected(graph)


def test_pure_headless_modules_do_not_load_opengl_on_import():
    graph = import_graph(module_level_only=True)
    assert reaches(graph, "gpu", "OpenGL")   # the check can fail: gpu does load it
    loaders = [m for m in PURE if reaches(graph, m, "OpenGL")]
    assert loaders == [], f"{loaders} import OpenGL at import time (keep GL out of the pure modules)"


def test_every_headless_error_has_the_one_base():
    from server.headless import errors

    classes = [c for c in vars(errors).values() if isinstance(c, type) and issubclass(c, Exception)]
    assert len(classes) >= 6
    assert all(issubclass(c, errors.HeadlessError) for c in classes)
    # no module of the package defines an exception class of its own outside errors.py
    for path in HEADLESS.glob("*.py"):
        if path.name == "errors.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases}
                assert not any(b.endswith(("Error", "Exception", "Unavailable")) for b in bases), (
                    f"{path.name}: class {node.name}({', '.join(sorted(bases))}) belongs in errors.py")


def _documented_layout() -> dict[str, set[str]]:
    """module -> the imports the package docstring's layout table gives it ("-> a, b" columns)."""
    import re

    import server.headless as pkg

    out: dict[str, set[str]] = {}
    current = None
    for line in (pkg.__doc__ or "").splitlines():
        m = re.match(r"^    (\w+) {2,}\S", line)
        if m:
            current = m.group(1)
            out[current] = set()
            arrow = line.find("-> ", 70)   # the column of imports, right of the one-line job
            line = line[arrow + 3:] if arrow >= 0 else ""
        elif current and re.match(r"^ {20,}\w", line):
            pass   # a continuation of the "->" column
        else:
            current = None
            continue
        out[current] |= {w for w in re.split(r"[,\s]+", line.strip()) if w}
    return out


def test_the_package_docstring_draws_the_real_import_graph():
    graph = import_graph()
    local = set(graph)
    documented = _documented_layout()
    assert set(documented) == local, set(documented) ^ local
    for module, deps in graph.items():
        assert documented[module] == (deps & local) - {"errors"}, module
