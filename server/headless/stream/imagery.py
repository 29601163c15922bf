"""Which refinement colour tiles a view needs (docs/imagery.md "Refinement selection"): pure
geometry, no OpenGL, no timing. Ported to ``web/src/stream/imagery.ts`` (the same order, held
equal by ``tests/web/fixtures/imagery_selection.json``, written by
``tests/render/gen_imagery_fixture.py``).

Frame: the streaming frame at the set's **height** max zoom Zh (x east, y north, z up, in Zh
texels = frame units; ``quadtree``). A colour tile (z, x, y) beyond Zh has texels of
2^(Zh - z) < 1 frame units (``quadtree.texel_size``) and its rectangle is the XYZ tile clipped to
the window (``quadtree.node_rect``), as a height node's.

The rule: start from every drawn height node at Zh (only when Zc > Zh and the capacity E > 0). A
tile P (zoom z < Zc) is refined into its children that meet the window and the view frustum
(``refinement_visible``: the residency's clip test of the child's rectangle x P's z-range) when its
texel projects to more than ``sse`` pixels: ``projected_texel_px(cam, texel(z), closest_distance(eye, box of P))``,
the box being P's rectangle times the z-range of the drawn height node it lies in (that node's
subtree range, frame units). Tiles are refined in decreasing projected size (ties: z, y, x
ascending); a refinement adds all its children at once (in QUADRANTS order SW, SE, NW, NE) and the
selection stops at the first refinement whose children no longer fit in E.
"""
from __future__ import annotations

import heapq
import math
from typing import Mapping, Sequence

from .quadtree import MAX_COLOUR_ZOOMS, Pyramid, node_key, node_rect, texel_size
from .view import Box3, StreamCamera, clip_corners, clip_visible, closest_distance, projected_texel_px

QUADRANTS = ((0, 1), (1, 1), (0, 0), (1, 0))
"""(dx, dy) of the four children, XYZ child (2x + dx, 2y + dy): SW, SE, NW, NE (as the node tables)."""

__all__ = ["QUADRANTS", "refine_colour", "refinement_children", "refinement_texel_px", "refinement_visible"]


def refinement_children(p: Pyramid, z: int, x: int, y: int) -> list[tuple[int, int, int]]:
    """The children of colour tile (z, x, y) whose rectangles meet the window (non-empty after
    clipping), in QUADRANTS order."""
    out = []
    for dx, dy in QUADRANTS:
        c = (z + 1, 2 * x + dx, 2 * y + dy)
        r = node_rect(p, *c)
        if r.x1 > r.x0 and r.y1 > r.y0:
            out.append(c)
    return out


def refinement_visible(p: Pyramid, cam: StreamCamera, z: int, x: int, y: int, z_range: tuple[float, float]) -> bool:
    """Whether colour tile (z, x, y)'s rectangle x ``z_range`` (frame units) may be on screen: the
    residency's conservative clip test (``clip_visible`` of its eight corners)."""
    r = node_rect(p, z, x, y)
    return clip_visible(clip_corners(cam.view_proj, Box3(r.x0, r.x1, r.y0, r.y1, z_range[0], z_range[1])))


def refinement_texel_px(p: Pyramid, cam: StreamCamera, z: int, x: int, y: int, z_range: tuple[float, float]) -> float:
    """Pixels that a texel of colour tile (z, x, y) spans at most: its texel (frame units) at the
    closest distance from the eye to its rectangle x ``z_range`` (frame units)."""
    r = node_rect(p, z, x, y)
    box = Box3(r.x0, r.x1, r.y0, r.y1, z_range[0], z_range[1])
    return projected_texel_px(cam, texel_size(p, z), closest_distance(cam.eye, box))


def refine_colour(p: Pyramid, color_maxzoom: int, drawn: Sequence[tuple[int, int, int]], cam: StreamCamera,
                  sse: float, capacity: int, ranges: Mapping[str, tuple[float, float]]) -> list[tuple[int, int, int]]:
    """The refinement colour tiles of a view, (z, x, y) XYZ keys of zooms Zh + 1..Zc, in the order
    they were chosen (each refinement's children in QUADRANTS order): the order their colour
    layers L.. are filled in.

    p: the height pyramid (Zh = p.maxzoom); color_maxzoom: Zc (Zh..Zh + 6); drawn: the drawn height
    cut (only its Zh nodes start refinements); cam: the residency camera; sse: pixels a texel may
    span; capacity: E, refinement layers; ranges: "z/x/y" -> (lo, hi) frame units, the z-range of
    every drawn Zh node (its subtree range as the residency culled it). Raises ValueError naming a
    bad Zc, sse, capacity or a drawn Zh node without a range.
    """
    zh = p.maxzoom
    if not (isinstance(color_maxzoom, int) and not isinstance(color_maxzoom, bool)
            and zh <= color_maxzoom <= zh + MAX_COLOUR_ZOOMS):
        raise ValueError(f"color_maxzoom must be an integer {zh}..{zh + MAX_COLOUR_ZOOMS}, got {color_maxzoom!r}")
    if not (isinstance(sse, (int, float)) and math.isfinite(sse) and sse > 0):
        raise ValueError(f"sse must be a positive number of pixels, got {sse!r}")
    if not (isinstance(capacity, int) and not isinstance(capacity, bool) and capacity >= 0):
        raise ValueError(f"refinement capacity must be an integer >= 0, got {capacity!r}")
    if color_maxzoom == zh or capacity == 0:
        return []
    # heap entries: (-texel px, z, y, x, z-range); Python orders -inf first (closest: largest)
    heap: list[tuple[float, int, int, int, tuple[float, float]]] = []
    for z, x, y in drawn:
        if z != zh:
            continue
        key = node_key(z, x, y)
        zr = ranges.get(key)
        if zr is None:
            raise ValueError(f"drawn node {key} has no z-range")
        heap.append((-refinement_texel_px(p, cam, z, x, y, zr), z, y, x, (float(zr[0]), float(zr[1]))))
    heapq.heapify(heap)
    out: list[tuple[int, int, int]] = []
    while heap:
        neg_px, z, y, x, zr = heapq.heappop(heap)
        if not -neg_px > sse:
            break  # every tile left is as small or smaller
        if z >= color_maxzoom:
            continue
        # children off screen are left out (absent slots: their parent's colour shows there)
        kids = [c for c in refinement_children(p, z, x, y) if refinement_visible(p, cam, *c, zr)]
        if len(out) + len(kids) > capacity:
            break
        out.extend(kids)
        for c in kids:
            heapq.heappush(heap, (-refinement_texel_px(p, cam, *c, zr), c[0], c[2], c[1], zr))
    return out
