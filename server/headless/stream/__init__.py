"""Streaming the tile pyramid headless (issue 13): which quadtree pages a view needs, pure Python.

A port of ``web/src/stream/`` (quadtree, budget, view, residency): the same refinement formula,
the same request order and the same drawn cut, held to the TypeScript module by
``tests/render/test_stream_residency.py``. Frames and units: see ``docs/streaming.md`` (the
streaming frame is the set laid out at its max zoom, in max-zoom texels, x east, y north, z up).

Public API (consumed by the headless stream renderer):

    parse_view(v, ortho=False) -> StreamView      the viewer's URL-hash ``v=`` value (ground frame)
    select(tileset, view, width, height, *, budget_mb=192, sse=1.0) -> Selection
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StreamView:
    """A view in the ground frame, as the URL hash stores it (stub: filled in below)."""

    lon: float
    lat: float
    height: float
    distance: float
    azimuth: float
    elevation: float
    fovy: float
    projection: str = "perspective"


@dataclass(frozen=True)
class Selection:
    """What the converged residency draws (stub)."""

    drawn: tuple[tuple[int, int, int], ...]
    wanted: tuple[tuple[int, int, int], ...]
    pages: int
    resident_bytes: int
    budget_bytes: int
    complete: bool


def parse_view(v: str, ortho: bool = False) -> StreamView:
    raise NotImplementedError


def select(tileset, view: StreamView, width: int, height: int, *, budget_mb: float = 192,
           sse: float = 1.0) -> Selection:
    raise NotImplementedError
