"""Streaming the tile pyramid headless (issue 13): which quadtree pages a view needs, pure Python.

A port of ``web/src/stream/`` (quadtree, budget, view, residency) and of hash.ts's ``v=`` reader:
the same refinement formula, the same request order and the same drawn cut, held to the
TypeScript by ``tests/render/test_stream_residency.py`` (it runs both on shared cameras). Frames
and units: ``docs/streaming.md`` (the streaming frame is the set laid out at its max zoom, in
max-zoom texels, x east, y north, z up; heights in the same units times the exaggeration).

    parse_view(v, ortho=False) -> StreamView         the viewer's URL-hash v= value (ground frame)
    select(tileset, view, width, height, *, budget_mb=192, sse=1.0) -> Selection

``select`` is what the headless host runs before it renders: update -> load every queued page ->
``landed`` (with the page's subtree height range when the set has ``ranges.json``) -> update,
until an update queues nothing. No timing enters, so a camera always gives the same Selection.
After the height cut converges, a set whose colour is finer than its heights (TileJSON
``color_maxzoom`` Zc > maxzoom Zh) picks its refinement colour tiles (zooms Zh + 1..Zc) inside the
E refinement layers of the budget (``imagery.refine_colour``, docs/imagery.md); the budget's
split into L height pages and E refinement layers is ``budget.layers_for``.
Modules: quadtree (pyramid geometry, tile maths), budget (page bytes), view (camera, error
metric), residency (the Residency class), imagery (refinement colour selection), hashview (v=
parsing). No OpenGL anywhere here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from .budget import DEFAULT_BUDGET_MB, MIB, bytes_per_page, colour_layer_bytes, layers_for
from .hashview import StreamView, hash_azimuth, parse_view
from .imagery import refine_colour
from .quadtree import Pyramid, node_key, pyramid_from_tilejson
from .residency import DEFAULT_SSE_PX, Residency, ResidencyUpdate
from .view import SceneBox, StreamCamera, ViewState, eye_of, ortho_half_height, stream_camera

__all__ = ["Selection", "StreamView", "ViewState", "Pyramid", "Residency", "parse_view", "select", "converge",
           "frame_setup", "hash_azimuth", "bytes_per_page", "colour_layer_bytes", "layers_for", "refine_colour",
           "MIB", "DEFAULT_BUDGET_MB", "DEFAULT_SSE_PX"]

MAX_UPDATES = 10_000  # a safety stop; real views converge in tens of updates


@dataclass(frozen=True)
class Selection:
    """The converged residency of one view.

    drawn: the resident nodes to draw, (z, x, y), covering the visible set once (the renderer's
        pages); wanted: the leaves the view wants at ``sse`` (equal to ``drawn`` as sets when
        ``complete``); pages: resident pages (drawn ones and kept ancestors);
    resident_bytes: pages x page_bytes (GPU bytes of heights + max chain + colour with mips) +
        refinement_bytes, never above ``budget_bytes`` (budget_mb x 2^20); complete: the drawn cut
        is the wanted cut; holes:
        some visible area has no resident node (never after convergence: roots are pinned);
    fetched: pages loaded in all; updates: residency updates run; resident: the resident keys
        "z/x/y"; pyramid, view (the frame ViewState), camera: what the cut was computed for;
    colour_maxzoom: Zc; refinement: the refinement colour tiles (z, x, y), zooms above maxzoom,
        in layer order (``imagery.refine_colour``); refinement_capacity: E, the refinement layers
        the budget holds (0 unless Zc > maxzoom); refinement_bytes: len(refinement) x
        colour_layer_bytes (RGBA8 with mips); drawn_ranges: the z-range (lo, hi) of each drawn
        node as the residency culled it (frame units; the refinement boxes' z-ranges).
    """

    drawn: tuple[tuple[int, int, int], ...]
    wanted: tuple[tuple[int, int, int], ...]
    pages: int
    resident_bytes: int
    budget_bytes: float
    page_bytes: int
    complete: bool
    holes: bool
    fetched: int
    updates: int
    resident: tuple[str, ...]
    pyramid: Pyramid
    view: ViewState
    camera: StreamCamera
    colour_maxzoom: int = 0
    refinement: tuple[tuple[int, int, int], ...] = ()
    refinement_capacity: int = 0
    refinement_bytes: int = 0
    drawn_ranges: tuple[tuple[float, float], ...] = ()

    def camera_json(self) -> dict:
        """The view as a headless CAMERA.json dict (``server.headless.camera.parse_camera``) in the
        streaming frame: eye and target in frame units, up +z; fovy_deg, or for orthographic
        ortho_height = 2 x distance x tan(fovy / 2) (camera.ts ``orthoHalfHeight``)."""
        v = self.view
        spec = {"projection": v.projection, "eye": list(eye_of(v)), "target": list(v.target), "up": [0.0, 0.0, 1.0]}
        if v.projection == "orthographic":
            spec["ortho_height"] = 2 * ortho_half_height(v)
        else:
            spec["fovy_deg"] = v.fovy
        return spec

    def summary(self) -> dict:
        """JSON-ready numbers (what ``--json`` prints)."""
        return {"resident_bytes": self.resident_bytes, "budget_bytes": self.budget_bytes, "pages": self.pages,
                "page_bytes": self.page_bytes, "wanted": len(self.wanted), "drawn": len(self.drawn),
                "complete": self.complete, "fetched": self.fetched, "updates": self.updates,
                "zooms": sorted({z for z, _, _ in self.drawn}), "colour_maxzoom": self.colour_maxzoom,
                "refinement": len(self.refinement), "refinement_zooms": sorted({z for z, _, _ in self.refinement}),
                "refinement_bytes": self.refinement_bytes, "refinement_capacity": self.refinement_capacity}


def _tilejson_metadata(tileset) -> tuple[dict, dict]:
    tj = getattr(tileset, "tilejson", None)
    md = getattr(tileset, "metadata", None)
    if not isinstance(tj, dict) or not isinstance(md, dict):
        raise ValueError(f"select needs a tile set with tilejson and metadata dicts, got {type(tileset).__name__}")
    return tj, md


def frame_setup(tileset, exaggeration: float = 1.0) -> tuple[Pyramid, tuple[float, float], SceneBox]:
    """The pyramid, the set's height range (frame units: metadata min/max x exaggeration / ground
    metres per texel) and the scene box of a tile set (``ingest.tileset.TileSet`` or any object
    with ``tilejson`` and ``metadata`` dicts)."""
    tj, md = _tilejson_metadata(tileset)
    p = pyramid_from_tilejson(tj)
    lo, hi = md.get("min"), md.get("max")
    if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"tile set metadata min/max must be finite metres, got {lo!r}, {hi!r}")
    if not (math.isfinite(exaggeration) and exaggeration > 0):
        raise ValueError(f"exaggeration must be a positive number, got {exaggeration!r}")
    scale = exaggeration / p.metres_per_texel  # the order hashview.to_frame and select use
    hr = (lo * scale, hi * scale)
    return p, hr, SceneBox(p.win.width, p.win.height, hr[0], hr[1])


def converge(r: Residency, cam: StreamCamera,
             range_of: Callable[[str], tuple[float, float] | None] = lambda k: None,
             max_updates: int = MAX_UPDATES) -> tuple[ResidencyUpdate, int, int]:
    """Update -> land every queued page (with ``range_of(key)``, frame units) -> update, until an
    update queues nothing. Returns (the last update, pages fetched, updates run)."""
    u = r.update(cam)
    fetched, updates = 0, 1
    while u.queue:
        if updates >= max_updates:
            raise RuntimeError(f"residency did not converge in {max_updates} updates")
        for n in u.queue:
            r.landed(n.key, range_of(n.key))
        fetched += len(u.queue)
        u = r.update(cam)
        updates += 1
    return u, fetched, updates


def select(tileset: Any, view: StreamView | ViewState, width: int, height: int, *,
           budget_mb: float = DEFAULT_BUDGET_MB, sse: float = DEFAULT_SSE_PX, exaggeration: float = 1.0,
           strict: bool = False, refinement_capacity: int | None = None, imagery: bool = True) -> Selection:
    """The drawn cut of ``view`` on a ``width`` x ``height`` pixel picture, inside ``budget_mb``
    MiB at ``sse`` pixels per texel (the viewer's residency rule, converged).

    tileset: an ``ingest.tileset.TileSet`` (or anything with ``tilejson``/``metadata`` dicts).
    Subtree height ranges (metres), when the set has them: ``ranges()`` -> {"z/x/y": (lo, hi)}
    is set on the Residency for every node before the first update (``set_subtree_range``: boxes
    are tight from the start, so no page is fetched for a subtree the tight boxes cull), else
    ``subtree_range(z, x, y)`` is passed to ``landed`` per page; view: a ground view (``parse_view``) or a ViewState already in the frame;
    exaggeration: a factor on heights; strict: view.ts's off-axis bound; refinement_capacity:
    E, refinement colour layers (default: ``layers_for``'s E of the budget; 0: no refinement, the
    height cut unchanged); imagery: False treats the set as if its colour stopped at the heights' max
    zoom (the viewer's ``?imagery=0``: no refinement layers, the whole budget for pages). Raises ValueError naming a bad budget, sse, canvas or tile set.
    """
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        raise ValueError(f"picture must be positive integer pixels, got {width!r} x {height!r}")
    p, hr, box = frame_setup(tileset, exaggeration)
    v = view.to_frame(p, exaggeration) if isinstance(view, StreamView) else view
    fine = bool(imagery) and p.colour and p.colour_maxzoom > p.maxzoom
    page = bytes_per_page(p.tile_size, colour=p.colour)
    clb = colour_layer_bytes(p.tile_size)
    # a fine set's height page pays for one refinement layer too: capacity L (layers_for)
    r = Residency(p, height_range=hr, budget_mb=budget_mb, sse=sse, page_bytes=page + clb if fine else page)
    _, e_layers = layers_for(budget_mb, p.tile_size, p.colour, fine)   # the budget checked by Residency
    if refinement_capacity is not None:
        if not (isinstance(refinement_capacity, int) and not isinstance(refinement_capacity, bool)
                and 0 <= refinement_capacity):
            raise ValueError(f"refinement capacity must be an integer >= 0, got {refinement_capacity!r}")
        e_layers = refinement_capacity
    cam = stream_camera(v, width, height, box, strict=strict)
    scale = exaggeration / p.metres_per_texel
    every = tileset.ranges() if callable(getattr(tileset, "ranges", None)) else None
    sub = getattr(tileset, "subtree_range", None)
    if every is not None:  # the whole ranges.json up front: the tight tree from the first update
        for key, (lo, hi) in every.items():
            r.set_subtree_range(key, (lo * scale, hi * scale))

    def range_of(key: str):
        if every is not None or sub is None:
            return None
        z, x, y = (int(t) for t in key.split("/"))
        m = sub(z, x, y)
        return None if m is None else (m[0] * scale, m[1] * scale)

    u, fetched, updates = converge(r, cam, range_of)
    drawn = tuple((n.z, n.x, n.y) for n in u.drawn)
    refinement = tuple(refine_colour(p, p.colour_maxzoom, drawn, cam, sse, e_layers, {n.key: n.z_range for n in u.drawn})
                       if fine else ())
    pages = len(r.resident_keys())
    return Selection(
        drawn=drawn, wanted=tuple((n.z, n.x, n.y) for n in u.wanted),
        pages=pages, resident_bytes=pages * page + len(refinement) * clb, budget_bytes=r.budget_bytes,
        page_bytes=page, complete=u.complete, holes=u.holes, fetched=fetched, updates=updates,
        resident=tuple(r.resident_keys()), pyramid=p, view=v, camera=cam, colour_maxzoom=p.colour_maxzoom,
        refinement=refinement, refinement_capacity=e_layers if fine else 0, refinement_bytes=len(refinement) * clb,
        drawn_ranges=tuple(n.z_range for n in u.drawn))
