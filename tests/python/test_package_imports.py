"""The packages' one-way rule and no import circles anywhere in the Python tree (read with ast).

ingest is the bottom layer: it imports neither the server nor usdexport; usdexport reads finished
tile sets and imports no server; nothing in ingest, usdexport or server imports another module of
its own circle (packages' ``__init__`` re-exports included).
"""
from __future__ import annotations

from tests.import_graph import package_graph, strongly_connected


def test_the_checker_finds_a_circle_and_only_circles():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_ingest_usdexport_or_server():
    graph = package_graph("ingest", "usdexport", "server")
    assert "ingest.pipeline" in graph and "server.headless.render" in graph
    assert strongly_connected(graph) == []


def test_ingest_imports_neither_the_server_nor_usdexport():
    graph = package_graph("ingest", "usdexport", "server")
    upward = {(m, d) for m, deps in graph.items() if m.startswith("ingest")
              for d in deps if d.startswith(("server", "usdexport"))}
    assert upward == set()


def test_usdexport_imports_no_server_module():
    graph = package_graph("ingest", "usdexport", "server")
    assert {(m, d) for m, deps in graph.items() if m.startswith("usdexport")
            for d in deps if d.startswith("server")} == set()
