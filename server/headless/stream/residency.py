"""Residency: which quadtree pages the view needs, in what order to fetch them, which to evict to
stay inside a fixed GPU budget, and which resident pages to draw. A port of
``web/src/stream/residency.ts``: the same formula, the same order, the same cut (held to it by
``tests/render/test_stream_residency.py``); see that module's comment for the rules.

Frames and units: the streaming frame (``quadtree``), pixels of the drawing buffer, MiB budgets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cmp_to_key

from .budget import DEFAULT_BUDGET_MB, MIB, bytes_per_page
from .quadtree import Pyramid, Rect, children, node_key, node_rect, parent_key, parse_key, roots, texel_size
from .view import Box3, StreamCamera, clip_area_px, clip_corners, clip_visible, closest_distance, projected_texel_px

DEFAULT_SSE_PX = 1.0


@dataclass
class NodeInfo:
    """A visited node: footprint ``rect`` (frame), the height range ``z_range`` it was culled with
    (frame units), ``distance`` eye to its box (frame units), ``texel_px`` projected texel
    (pixels), ``area_px`` its box's screen rectangle (pixels); ``leaf``: a wanted leaf."""

    key: str
    z: int
    x: int
    y: int
    rect: Rect
    z_range: tuple[float, float]
    distance: float
    texel_px: float
    area_px: float
    leaf: bool

    @property
    def zxy(self) -> tuple[int, int, int]:
        return self.z, self.x, self.y


@dataclass
class ResidencyUpdate:
    """One update: ``wanted`` leaves (request order), ``needed`` count of the wanted tree,
    ``queue`` requests now pending, ``evict`` keys freed now, ``drawn`` the resident cut,
    ``complete`` (drawn == wanted), ``holes``; bytes of resident / pending pages and the budget."""

    wanted: list[NodeInfo]
    needed: int
    queue: list[NodeInfo]
    evict: list[str]
    drawn: list[NodeInfo]
    complete: bool
    holes: bool
    resident_bytes: int
    pending_bytes: int
    budget_bytes: float


def _request_cmp(a: NodeInfo, b: NodeInfo) -> int:
    """Coarsest first, then larger screen area, then nearer, then y, then x (residency.ts)."""
    for d in (a.z - b.z, b.area_px - a.area_px, a.distance - b.distance, a.y - b.y, a.x - b.x):
        if d:
            return -1 if d < 0 else 1
    return 0


request_key = cmp_to_key(_request_cmp)


def _check_sse(sse: float) -> float:
    if not (isinstance(sse, (int, float)) and math.isfinite(sse) and sse > 0):
        raise ValueError(f"sse must be a positive number of pixels, got {sse!r}")
    return float(sse)


class Residency:
    """The resident set of one tile pyramid under a fixed budget (see residency.ts).

    height_range: the set's heights in frame units (bounds every post at every zoom);
    budget_mb: MiB; sse: pixels per texel; page_bytes: default bytes_per_page(tile_size) with or
    without the colour layer; max_requests: per update (default no limit).
    """

    def __init__(self, pyramid: Pyramid, *, height_range: tuple[float, float], budget_mb: float = DEFAULT_BUDGET_MB,
                 sse: float = DEFAULT_SSE_PX, page_bytes: int | None = None, max_requests: float = math.inf):
        self.pyramid = pyramid
        lo, hi = height_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"height range must be finite [lo, hi], got [{lo}, {hi}]")
        self.height_range = (float(lo), float(hi))
        self.page_bytes = page_bytes if page_bytes is not None else bytes_per_page(pyramid.tile_size, colour=pyramid.colour)
        if not self.page_bytes > 0:
            raise ValueError(f"page bytes must be positive, got {self.page_bytes}")
        if not (isinstance(budget_mb, (int, float)) and math.isfinite(budget_mb) and budget_mb > 0):
            raise ValueError(f"budget must be a positive number of MiB, got {budget_mb!r}")
        self.budget_bytes = budget_mb * MIB
        self.capacity = math.floor(self.budget_bytes / self.page_bytes)
        self._root_keys = {node_key(*r) for r in roots(pyramid)}
        if self.capacity < len(self._root_keys):
            raise ValueError(f"budget {budget_mb} MiB holds {self.capacity} pages; the set's coarsest level "
                             f"needs {len(self._root_keys)}")
        self.sse = _check_sse(sse)
        self.max_requests = max_requests
        self._resident: dict[str, int] = {}  # key -> update number when last needed
        self._pending: dict[str, None] = {}  # insertion-ordered set
        self._ranges: dict[str, tuple[float, float]] = {}
        self._stamp = 0

    def is_resident(self, key: str) -> bool:
        return key in self._resident

    def is_pending(self, key: str) -> bool:
        return key in self._pending

    def resident_keys(self) -> list[str]:
        return list(self._resident)

    def pending_keys(self) -> list[str]:
        return list(self._pending)

    @property
    def resident_bytes(self) -> int:
        return len(self._resident) * self.page_bytes

    def landed(self, key: str, subtree_range: tuple[float, float] | None = None) -> None:
        """A pending page is resident; ``subtree_range`` (frame units) bounds it and every descendant."""
        if key not in self._pending:
            raise ValueError(f"page {key} landed but was not requested")
        del self._pending[key]
        self._resident[key] = self._stamp
        if subtree_range is not None:
            self.set_subtree_range(key, subtree_range)

    def failed(self, key: str) -> None:
        if key not in self._pending:
            raise ValueError(f"page {key} failed but was not requested")
        del self._pending[key]

    def set_subtree_range(self, key: str, rng: tuple[float, float]) -> None:
        lo, hi = rng
        if not lo <= hi:
            raise ValueError(f"subtree range of {key} must be [lo, hi], got [{lo}, {hi}]")
        self._ranges[key] = (float(lo), float(hi))

    def update(self, cam: StreamCamera, *, sse: float | None = None, max_requests: float | None = None) -> ResidencyUpdate:
        sse = _check_sse(self.sse if sse is None else sse)
        max_requests = self.max_requests if max_requests is None else max_requests
        self._stamp += 1
        stamp = self._stamp
        p = self.pyramid
        resident, pending, ranges = self._resident, self._pending, self._ranges
        nodes: dict[str, NodeInfo] = {}
        kids_of: dict[str, list[str]] = {}

        def info(z: int, x: int, y: int, leaf: bool, inherited: tuple[float, float]) -> NodeInfo | None:
            rect = node_rect(p, z, x, y)
            if not (rect.x1 > rect.x0 and rect.y1 > rect.y0):
                return None
            key = node_key(z, x, y)
            zr = ranges.get(key, inherited)
            box = Box3(rect.x0, rect.x1, rect.y0, rect.y1, zr[0], zr[1])
            clip = clip_corners(cam.view_proj, box)
            if not clip_visible(clip):
                return None
            distance = closest_distance(cam.eye, box)
            return NodeInfo(key, z, x, y, rect, zr, distance, projected_texel_px(cam, texel_size(p, z), distance),
                            clip_area_px(cam, clip), leaf)

        def visit(z: int, x: int, y: int, inherited) -> NodeInfo | None:
            n = info(z, x, y, True, inherited)
            if n is None:
                return None
            nodes[n.key] = n
            if z < p.maxzoom and n.texel_px > sse:
                kids = [c for c in (visit(cz, cx, cy, n.z_range) for cz, cx, cy in children(p, z, x, y)) if c is not None]
                if kids:
                    n.leaf = False
                    kids_of[n.key] = [c.key for c in kids]
            return n

        top = [n for n in (visit(z, x, y, self.height_range) for z, x, y in roots(p)) if n is not None]
        needed = sorted(nodes.values(), key=request_key)
        for n in needed:
            if n.key in resident:
                resident[n.key] = stamp

        # the drawn cut
        below: set[str] = set()  # strict ancestors of resident pages
        for k in resident:
            z, x, y = parse_key(k)
            a = parent_key(p, z, x, y)
            while a is not None and a not in below:
                below.add(a)
                z, x, y = z - 1, x >> 1, y >> 1
                a = parent_key(p, z, x, y)

        def cover_below(n: NodeInfo) -> list[NodeInfo] | None:
            kids = [c for c in (info(z, x, y, False, n.z_range) for z, x, y in children(p, n.z, n.x, n.y)) if c is not None]
            if not kids:
                return None
            out: list[NodeInfo] = []
            for c in kids:
                if c.key in resident:
                    out.append(c)
                elif c.key in below:
                    r = cover_below(c)
                    if r is None:
                        return None
                    out.extend(r)
                else:
                    return None
            return out

        replaced: set[str] = set()  # refined nodes whose children's cuts cover them

        def cover(n: NodeInfo) -> tuple[list[NodeInfo], bool]:
            kids = kids_of.get(n.key)
            if kids is None:
                if n.key in resident:
                    return [n], True
                r = cover_below(n) if n.key in below else None
                return (r, True) if r is not None else ([], False)
            parts = [cover(nodes[k]) for k in kids]
            if all(q[1] for q in parts):
                replaced.add(n.key)
                return [c for q in parts for c in q[0]], True
            if n.key in resident:
                return [n], True
            return [c for q in parts for c in q[0]], False

        covers = [cover(n) for n in top]
        drawn = [c for q in covers for c in q[0]]

        # the target and the requests
        held: dict[str, None] = dict.fromkeys([d.key for d in drawn] + list(pending))
        for r in self._root_keys:
            if r in resident:
                held[r] = None
        target: set[str] = set()
        for n in needed:
            if n.key in replaced and n.key not in held:
                continue  # drawn finer: neither fetched nor kept
            if n.key not in held:
                if len(held) >= self.capacity:
                    break
                held[n.key] = None
            target.add(n.key)
        victims = sorted(((k, t, parse_key(k)[0]) for k, t in resident.items() if k not in held and k not in target),
                         key=lambda v: (v[1], -v[2], v[0]))
        vi = 0
        queue: list[NodeInfo] = []
        evict: list[str] = []
        for n in needed:
            if len(queue) >= max_requests:
                break
            if n.key not in target or n.key in resident or n.key in pending:
                continue
            if len(resident) + len(pending) >= self.capacity:
                if vi >= len(victims):
                    break
                k = victims[vi][0]
                vi += 1
                del resident[k]
                evict.append(k)
            pending[n.key] = None
            queue.append(n)

        wanted = [n for n in needed if n.leaf]
        drawn_keys = {d.key for d in drawn}
        complete = len(wanted) == len(drawn) and all(w.key in drawn_keys for w in wanted)
        return ResidencyUpdate(wanted, len(needed), queue, evict, drawn, complete, any(not q[1] for q in covers),
                               len(resident) * self.page_bytes, len(pending) * self.page_bytes, self.budget_bytes)
