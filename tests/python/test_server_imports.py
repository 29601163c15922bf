"""No import circle among the server's modules (``server/*.py``, ``server/routes/*.py``).

Every import is counted, at module level or inside a function (a lazy import that keeps a circle
alive is still a circle). The graph is read from the source with ``ast`` (tests/import_graph.py),
so nothing is imported.
"""
from __future__ import annotations

from tests.import_graph import package_graph, strongly_connected


def server_graph() -> dict[str, set[str]]:
    """server.* and server.routes.* modules (not the headless renderer) -> those they import."""
    graph = package_graph("server")
    ours = {m for m in graph if not m.startswith("server.headless")}
    # a package's __init__ is not an edge target worth following (they are empty here)
    return {m: (graph[m] & ours) - {"server", "server.routes"} for m in ours}


def test_server_modules_import_no_circle():
    graph = server_graph()
    assert "server.state" in graph["server.routes.deps"]  # the edge the old circle went through
    assert "server.app" not in graph["server.routes.deps"]
    assert "server.routes.datasets" in graph["server.app"]
    assert strongly_connected(graph) == []
