"""Render a drawn cut of a tile pyramid (issue 13 step 3, headless): page arrays, the node table and
the GPU descent of web/shaders/stream.fragment.glsl, through EGL.

Frame (docs/streaming.md "Frame"): the set laid out at its **max zoom**: x columns east from the
west edge of the max-zoom texel window, y rows north from its south edge, z up, all in max-zoom
texels ("frame units"); heights are metres x exaggeration / ``metres_per_texel`` (the window's
central-latitude ground scale). Node (z, x, y) is XYZ tile (z, x, y); its texel is
2^(maxzoom - z) frame units; its rectangle is the tile clipped to the window. The geometry is
``server/headless/stream/quadtree.py`` (the port of ``web/src/stream/quadtree.ts`` and tiles.ts's
``windowForBounds`` the residency uses too, so the cut and its selection share one frame) and the
page bytes ``stream/budget.py``.

``build_cut(pyramid, drawn, pages, surface)`` -> ``Cut`` (the node table, pure numpy);
``render_cut(cut, camera, size=...)`` -> ``StreamResult`` (GL); ``render_tileset(folder, drawn,
camera, ...)`` reads the pages with ``ingest.tileset.TileSet`` and does both.

The node table (an RGBA32F texture, NODE_ROW texels a row; node i's field k is texel
i * NODE_FIELDS + k, row-major). Node 0 is the root, a node's children are contiguous:

    field 0  rect x0, y0, x1, y1                       frame units (clipped to the window)
    field 1  bound, layer, first child, child count    bound: max surface height below the node
                                                       (frame units; -1e30: all void); layer:
                                                       the page's array layer, -1 inner node
    field 2  ox, oy, texel, z                          the page's unclipped south-west corner
                                                       (frame units), texel size, zoom
    field 3  j0, j1, q0, q1                            the cells that meet the rect (q: rows from
                                                       the south; bilinear cells run -1..T-1)
    field 4  layers of the W, E, S, N neighbours       same zoom, drawn; -1 none
    field 5  layers of the SW, SE, NW, NE neighbours
    field 6  bounds of the four child slots            inner nodes (void: an absent child)
    field 7  colour node index, 0, 0, 0                drawn nodes: the index of its own tile's
                                                       node in the colour node table (= its layer);
                                                       -1 on inner nodes and where the set has no colour

Above the drawn nodes the table holds their ancestors up to the one node that contains them all
(below minzoom these are plain XYZ tiles too, clipped to the window), so there is one root. An
inner node has four child slots in QUADRANTS order (SW, SE, NW, NE; an absent child is a
placeholder entry with a void bound) and keeps their bounds in field 6, so that the shader tests
all four children's boxes from the parent's fields alone (a child's rectangle is its quadrant of
the parent's tile clipped to the parent's rectangle). ``bound`` of a drawn node is the largest of the samples its cells
use (bilinear: with the neighbour or clamped samples of its border cells), of an inner node the
largest of its children: the coarse bound covers its finer children (crack-free rule,
docs/streaming.md).

Pages: one R32F ``TEXTURE_2D_ARRAY`` of tile_size^2 samples per layer (row 0 = SOUTH, frame
units, VOID_HEIGHT for holes) with levels 1..log2(tile_size) its max chain (the rule: ``leaf_max``,
``max_chain``: level k the max over 2^k x 2^k leaf cells, voxel cells the samples, bilinear cells
0..T-1 with the neighbour's samples beyond the page; built by the maxmip_reduce pass over the
host's leaf_max, ``build_chains_gpu``, or uploaded from max_chain with ``chains="cpu"``), and an
RGBA8 array of the colour tiles with the same layer. ``resident_bytes`` = pages x ``bytes_per_page``
(web/src/stream/budget.ts's formula).

Colour (docs/imagery.md "GPU data"): the colour array (``uPageColour``, unit 2) is RGBA8, T x T,
row 0 = SOUTH, with all mip levels 0..log2 T (``colour_mips``: level k+1 texel = (a + b + c + d + 2)
>> 2 of its 2 x 2 level-k texels, alpha too); layers 0..L-1 the drawn pages' own colour tiles
(layer i = height layer i), layers L..L+E-1 the refinement colour tiles (zooms above the drawn
node's, up to the set's colour max zoom Zc). The colour node table (``uColourNodes``, unit 3,
RGBA32F, COLOUR_NODE_FIELDS texels a node, COLOUR_NODE_ROW texels a row, row-major as the node
table) is built by ``build_colour_table``; its docstring gives the layout and the order.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ingest.cli_options import image_size
from ingest.tileset import TileSet, TileSetError

from . import modes as _modes
from . import scene_params as P
from .accumulate import check_samples
from .scene_params import aa_jitter
from .camera import parse_camera, pixel_rays, view_projection
from .errors import RenderError
from .scene import Scene, make_scene
from .stream.budget import bytes_per_page, colour_layer_bytes
from .stream.quadtree import Pyramid, window_for_bounds
from .stream.quadtree import pyramid_from_tilejson as _pyramid_from_tilejson

__all__ = ["Cut", "StreamResult", "Pyramid", "build_cut", "bytes_per_page", "cut_from_tileset", "default_camera",
           "leaf_max", "max_chain", "one_zoom", "parse_drawn", "pyramid_from_tilejson", "render_cut", "render_tileset",
           "window_for_bounds", "wrap_axes", "neighbour_key", "seam_source", "cut_sample", "ColourTable",
           "build_colour_table", "colour_mips", "COLOUR_NODE_FIELDS", "COLOUR_NODE_ROW"]
NODE_FIELDS = 8
NODE_ROW = 1024          # texels per row of the node table (128 nodes)
VOID = -1.0e30           # the shaders' VOID_HEIGHT
SURFACES = _modes.SURFACES
SHADOWS = _modes.SHADOWS
"""Shadow rays at the hit, through the same descent (modes.SHADOWS, scene.json's codes): none, hard, translucent (by
occluding cells met), penumbra (Quilez; classic has none: hard)."""
MODES = _modes.MODES
"""Traversal inside a drawn page (modes.MODES, scene.json's codes): classic marches fixed steps of the
drawn node's texel; dda walks every cell of level 0; maxmip descends the page's max chain (bilinear
cells bounded by the chain's nodes of the samples they use, the neighbour's beyond the page)."""
DEBUG = _modes.DEBUG
LIGHT_KINDS = _modes.LIGHT_KINDS
QUADRANTS = ((0, 1), (1, 1), (0, 0), (1, 0))
"""(dx, dy) of an inner node's four child slots, XYZ child (2x + dx, 2y + dy): SW, SE, NW, NE
(slot i: frame quadrant (i & 1, i >> 1) of the parent's tile, x east, y north)."""
NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1))
"""(dx, dq) of the neighbours in fields 4 and 5 (dq: rows north, so tile y - dq)."""
COLOUR_NODE_FIELDS = 4
COLOUR_NODE_ROW = 1024   # texels per row of the colour node table (256 nodes)
NOT_DRAWN_T = -2.0
REDUCE_MAX_OF_CHILDREN = 2
"""maxmip_reduce's ``uReduceMode`` above level 1 (0 at level 1: the leaves' max as given)."""


# ---- geometry: server/headless/stream/quadtree.py (Pyramid, window_for_bounds) and budget.py ----

def pyramid_from_tilejson(tj: dict) -> Pyramid:
    """``stream.quadtree.pyramid_from_tilejson`` with its ValueError as a RenderError (bad input)."""
    try:
        return _pyramid_from_tilejson(tj)
    except ValueError as exc:
        raise RenderError(str(exc)) from None


# ---- the cut and its node table ------------------------------------------------------------

@dataclass
class Cut:
    """A drawn cut ready to render: the node table, the pages (frame units) and what they came from.

    nodes: (z, x, y) per table index (0 = the root); drawn: the drawn nodes in layer order;
    pages: float32 (layers, T, T), row 0 = SOUTH, frame units, NaN void; table: float32
    (N, NODE_FIELDS, 4) the node table as described in the module docstring; colour: None or
    uint8 (L + E, T, T, 4), row 0 = SOUTH: layers 0..L-1 the drawn pages' colour, L.. the
    refinement tiles (colour_table.refinement); colour_levels: its mip levels 0..log2 T
    (``colour_mips``, what render_cut uploads); colour_table: the colour node table.
    """

    pyramid: Pyramid
    surface: str
    nodes: list[tuple[int, int, int]]
    drawn: list[tuple[int, int, int]]
    pages: np.ndarray
    colour: np.ndarray | None
    table: np.ndarray
    z_floor: float
    z_top: float
    scale: float                 # frame units per metre (exaggeration / metres_per_texel)
    wrap: bool = False           # tileable: the window repeats with period (width, height) (WRAP)
    colour_table: ColourTable | None = None
    colour_levels: list[np.ndarray] | None = None

    @property
    def resident_bytes(self) -> int:
        """The drawn pages (bytes_per_page) and the refinement colour layers (colour_layer_bytes)."""
        T = self.pyramid.tile_size
        extra = len(self.colour_table.refinement) * colour_layer_bytes(T) if self.colour_table is not None else 0
        return len(self.drawn) * bytes_per_page(T, colour=self.colour is not None) + extra

    def zoom_of(self, index: np.ndarray) -> np.ndarray:
        """The zoom of each node index (-1 where the index is -1)."""
        zs = np.array([n[0] for n in self.nodes] + [-1], np.int32)
        idx = np.asarray(index, np.int64)
        return zs[np.where(idx >= 0, idx, len(self.nodes))]


def _cells(p: Pyramid, z: int, x: int, y: int, surface: str) -> tuple[int, int, int, int]:
    """cast.ts ``cells``: [j0, j1, q0, q1] of the node's cells that meet its rectangle."""
    t = p.texel(z)
    ox, oy = p.origin(z, x, y)
    if surface == "bilinear":
        ox, oy = ox + t / 2, oy + t / 2
    x0, y0, x1, y1 = p.rect(z, x, y)
    T = p.tile_size
    lo = -1 if surface == "bilinear" else 0
    c = lambda v: min(T - 1, max(lo, v))  # noqa: E731
    return (c(math.floor((x0 - ox) / t)), c(math.ceil((x1 - ox) / t) - 1),
            c(math.floor((y0 - oy) / t)), c(math.ceil((y1 - oy) / t) - 1))


def wrap_axes(p: Pyramid, z: int) -> tuple[bool, bool]:
    """Whether zoom z's tiles fill the window exactly along x and along y (its west / south edge a
    tile edge and its width / height whole tiles): there a tileable set's tile beyond the window
    edge is the one at the opposite edge, exactly one tile on (docs/streaming.md "Wrap")."""
    span = p.tile_size * p.texel(z)
    x0, y0, x1, y1 = p.ranges[z - p.minzoom]
    ox, oy = p.origin(z, x0, y1)          # the south-west tile's corner
    return (ox == 0 and (x1 - x0 + 1) * span == p.win.width, oy == 0 and (y1 - y0 + 1) * span == p.win.height)


def neighbour_key(p: Pyramid, z: int, x: int, y: int, dx: int, dq: int, wrap: bool) -> tuple[int, int, int]:
    """The same-zoom neighbour (dx east, dq north) of tile (z, x, y); wrap: across the window's edge
    the tile at the opposite edge, along an axis where zoom z's tiles fill the window (wrap_axes;
    elsewhere the plain neighbour, which is outside the set, so the border is clamped)."""
    nx, ny = x + dx, y - dq
    if wrap:
        ax, ay = wrap_axes(p, z)
        x0, y0, x1, y1 = p.ranges[z - p.minzoom]
        if ax:
            nx = x0 + (nx - x0) % (x1 - x0 + 1)
        if ay:
            ny = y0 + (ny - y0) % (y1 - y0 + 1)
    return z, nx, ny


def seam_source(p: Pyramid, key: tuple[int, int, int], j: int, q: int) -> tuple[int, int, int, int, int] | None:
    """WRAP, bilinear: where sample (j, q) (q rows from the south) of node ``key``'s grid comes from
    when its point (the texel's centre) lies outside the window: (z, x, y, j', q'), the same-zoom tile
    holding the point's period copy in the window and the sample's index there. None where the point
    is inside the window, or where the window's side is not a multiple of the texel along an axis the
    point is outside on (there the grid does not continue across the seam: the sample is clamped,
    docs/streaming.md "Wrap")."""
    z, x, y = key
    t = p.texel(z)
    ox, oy = p.origin(z, x, y)
    sx, sy = ox + (j + 0.5) * t, oy + (q + 0.5) * t
    W, H = float(p.win.width), float(p.win.height)
    outx, outy = not 0 <= sx < W, not 0 <= sy < H
    if not (outx or outy) or (outx and W % t) or (outy and H % t):
        return None
    wx, wy = sx - math.floor(sx / W) * W, sy - math.floor(sy / H) * H
    span = p.tile_size * t
    tx = math.floor((wx + p.win.px0) / span)
    ty = math.floor((H - wy + p.win.py0) / span)
    mx, my = p.origin(z, tx, ty)
    return z, tx, ty, math.floor((wx - mx) / t), math.floor((wy - my) / t)


def cut_sample(p: Pyramid, key: tuple[int, int, int], j: int, q: int, page_of: Callable, *, surface: str = "voxel",
               wrap: bool = False) -> float:
    """Sample (j, q) of drawn node ``key``'s grid (q rows from the south; stream.fragment.glsl
    sampleAt, cast.ts sample): WRAP (bilinear), a point outside the window the drawn same-zoom
    sample at its period copy (``seam_source``) where there is one; else its own inside the page,
    beyond the page the drawn same-zoom neighbour's (``neighbour_key``), else the nearest own one
    (clamped). page_of(key): the drawn node's T x T page (row 0 south, frame units) or None."""
    T = p.tile_size
    if wrap and surface == "bilinear":
        src = seam_source(p, key, j, q)
        if src is not None:
            pg = page_of(src[:3])
            if pg is not None:
                return float(pg[src[4], src[3]])
    own = page_of(key)
    if 0 <= j < T and 0 <= q < T:
        return float(own[q, j])
    dx = -1 if j < 0 else (1 if j >= T else 0)
    dq = -1 if q < 0 else (1 if q >= T else 0)
    nb = page_of(neighbour_key(p, key[0], key[1], key[2], dx, dq, wrap))
    if nb is not None:
        return float(nb[q - dq * T, j - dx * T])
    return float(own[min(T - 1, max(0, q)), min(T - 1, max(0, j))])


# ---- colour: the mip levels and the colour node table (docs/imagery.md) ------------------------

def colour_mips(rgba: np.ndarray) -> list[np.ndarray]:
    """Levels 0..log2 S of colour pages: ``rgba`` (..., S, S, 4) uint8 (S a power of two; row order
    as given, e.g. row 0 = south) -> [level 0 (the input), level 1 (S/2 x S/2), ..., 1 x 1], each
    uint8 with the page axes leading as given. Level k+1 texel = (a + b + c + d + 2) >> 2 per channel
    (alpha too) of its 2 x 2 level-k texels (docs/imagery.md "GPU data"; the CPU twin and both hosts
    use this rule, so the shader's mips are exact integers, not the driver's glGenerateMipmap)."""
    a = np.asarray(rgba)
    if a.dtype != np.uint8 or a.ndim < 3 or a.shape[-1] != 4 or a.shape[-2] != a.shape[-3]:
        raise RenderError(f"colour pages must be uint8 (..., S, S, 4), got {a.dtype} {a.shape}")
    s = a.shape[-2]
    if s < 1 or s & (s - 1):
        raise RenderError(f"colour page side must be a power of two, got {s}")
    out = [np.ascontiguousarray(a)]
    while s > 1:
        h = s // 2
        v = out[-1].astype(np.uint16).reshape(a.shape[:-3] + (h, 2, h, 2, 4))
        m = (v[..., :, 0, :, 0, :] + v[..., :, 0, :, 1, :] + v[..., :, 1, :, 0, :] + v[..., :, 1, :, 1, :] + 2) >> 2
        out.append(np.ascontiguousarray(m.astype(np.uint8)))
        s = h
    return out


@dataclass
class ColourTable:
    """The colour node table of a cut (``build_colour_table``).

    table: float32 (N, COLOUR_NODE_FIELDS, 4); nodes: the tile (z, x, y) of each entry (absent child
    slots too); layer_of: resident colour tile -> its colour layer; refinement: the refinement tiles
    in layer order (refinement[i] has layer L + i unless ``layers`` gave others)."""

    table: np.ndarray
    nodes: list[tuple[int, int, int]]
    layer_of: dict[tuple[int, int, int], int]
    refinement: list[tuple[int, int, int]]


def build_colour_table(pyramid: Pyramid, drawn: Sequence[tuple[int, int, int]],
                       refinement: Sequence[tuple[int, int, int]] = (), *,
                       layers: dict | None = None) -> ColourTable:
    """The colour node table (docs/imagery.md "GPU data") of a drawn cut and its refinement colour tiles.

    drawn: the drawn height nodes in height-layer order (drawn[i] has page layer i, L of them);
    refinement: colour tiles (z, x, y) finer than the drawn node they lie in (any order; each one's
    parent must be a drawn node or another refinement tile; each must meet the window and have
    z <= the pyramid's colour max zoom Zc); layers: optional {refinement tile: colour layer} (a host
    whose residency puts them in its own layers; default: L + the tile's rank in table order below).

    Layout (RGBA32F, COLOUR_NODE_FIELDS = 4 texels a node, COLOUR_NODE_ROW = 1024 texels a row;
    node i's field k is texel i * 4 + k, row-major):

        field 0  ox, oy, texel, layer     the tile's unclipped south-west corner (frame units:
                                          Pyramid.origin), its texel 2^(Zh - z) frame units (< 1 above
                                          Zh), its colour layer (-1: an absent child slot)
        field 1  first child, child count (0 or 4), z, 0
        field 2  colour layers of the W, E, S, N same-zoom neighbours (-1: none)
        field 3  colour layers of the SW, SE, NW, NE neighbours

    Order (deterministic, for the hosts' dump test): entries 0..L-1 are the drawn nodes' own tiles
    in drawn (layer) order, entry i with layer i, so a drawn height node's field 7 is its layer.
    Then breadth first: the entries are visited in index order (0, 1, 2, ...); a resident entry
    (layer >= 0) any of whose four children is a refinement tile gets four contiguous child slots
    appended at the end of the table, in QUADRANTS order (SW, SE, NW, NE: slot i = frame quadrant
    (i & 1, i >> 1), XYZ child (2x + dx, 2y + dy)); a slot whose tile is not a refinement tile has
    layer -1 and no children (it is never descended into). Default refinement layers: L, L + 1, ...
    in the order their slots appear in the table (not the order given).

    Neighbours (fields 2, 3; resident entries only, absent slots -1): the layer of the same-zoom
    tile (z, x + dx, y - dq) (NEIGHBOURS' order, dq rows north) where that tile is a resident colour
    tile of this table, drawn (its height page's own colour, at the drawn node's zoom) or
    refinement; else -1 (the sampler clamps to the page's own border texel). Across a tileable
    set's period seam there is no look-up (the plain neighbour is outside the set: -1).

    RenderError naming the tile for a refinement tile that is drawn, outside the window, above Zc,
    given twice, or whose parent is neither drawn nor a refinement tile.
    """
    p = pyramid
    drawn = [tuple(int(v) for v in d) for d in drawn]
    L = len(drawn)
    refine = [tuple(int(v) for v in k) for k in refinement]
    want = set(refine)
    name = lambda k: f"{k[0]}/{k[1]}/{k[2]}"  # noqa: E731
    if len(want) != len(refine):
        dup = next(k for k in refine if refine.count(k) > 1)
        raise RenderError(f"refinement colour tile {name(dup)} given twice")
    drawn_set = set(drawn)
    for k in refine:
        if k in drawn_set:
            raise RenderError(f"refinement colour tile {name(k)} is a drawn node")
        if k[0] > p.colour_maxzoom:
            raise RenderError(f"refinement colour tile {name(k)} is above the colour max zoom {p.colour_maxzoom}")
        x0, y0, x1, y1 = p.rect(*k)
        if not (x0 < x1 and y0 < y1):
            raise RenderError(f"refinement colour tile {name(k)} is outside the window")
    nodes: list[tuple[int, int, int]] = list(drawn)
    layer: list[int] = list(range(L))
    first: dict[int, int] = {}
    placed: list[tuple[int, int, int]] = []
    i = 0
    while i < len(nodes):
        if layer[i] >= 0:
            z, x, y = nodes[i]
            kids = [(z + 1, 2 * x + dx, 2 * y + dy) for dx, dy in QUADRANTS]
            if any(c in want for c in kids):
                first[i] = len(nodes)
                for c in kids:
                    nodes.append(c)
                    if c in want:
                        layer.append(L + len(placed) if layers is None else int(layers[c]))
                        placed.append(c)
                    else:
                        layer.append(-1)
        i += 1
    if len(placed) != len(want):
        lost = next(k for k in refine if k not in set(placed))
        raise RenderError(f"refinement colour tile {name(lost)} has no drawn or refinement parent in the cut")
    layer_of = {k: l for k, l in zip(nodes, layer) if l >= 0}
    table = np.zeros((len(nodes), COLOUR_NODE_FIELDS, 4), np.float32)
    for idx, (k, l) in enumerate(zip(nodes, layer)):
        z, x, y = k
        ox, oy = p.origin(z, x, y)
        table[idx, 0] = (ox, oy, p.texel(z), l)
        table[idx, 1] = (first.get(idx, 0), 4 if idx in first else 0, z, 0)
        if l >= 0:
            nb = [layer_of.get((z, x + dx, y - dq), -1) for dx, dq in NEIGHBOURS]
            table[idx, 2] = nb[:4]
            table[idx, 3] = nb[4:]
        else:
            table[idx, 2:] = -1
    return ColourTable(table, nodes, layer_of, placed)


def build_cut(pyramid: Pyramid, drawn: Sequence[tuple[int, int, int]], page: Callable[[int, int, int], np.ndarray],
              surface: str = "voxel", *, scale: float | None = None,
              colour: Callable[[int, int, int], np.ndarray] | None = None, wrap: bool = False,
              refine: dict | None = None) -> Cut:
    """The node table of a drawn cut.

    drawn: (z, x, y) nodes, none an ancestor of another (a cut); page(z, x, y): the tile's
    T x T heights in METRES, row 0 = north, NaN void; scale: frame units per metre (default
    1 / metres_per_texel); colour(z, x, y): optional T x T x 3|4 uint8 (row 0 = north); wrap: the set
    is tileable (neighbour fields across the window's edge: ``neighbour_key``); refine: optional
    {(z, x, y): T x T x 3|4 uint8 colour page, row 0 = north} refinement colour tiles finer than the
    drawn nodes (docs/imagery.md; needs colour): they get colour layers L.. in the order of
    ``build_colour_table`` (cut.colour_table.refinement).
    Raises RenderError naming the node for a node outside the pyramid, drawn twice, or an
    ancestor of another drawn node (and build_colour_table's for a bad refinement tile).
    """
    if surface not in SURFACES:
        raise RenderError(f"surface must be one of {sorted(SURFACES)}, got {surface!r}")
    p = pyramid
    T = p.tile_size
    scale = 1.0 / p.metres_per_texel if scale is None else float(scale)
    drawn = [tuple(int(v) for v in d) for d in drawn]
    if not drawn:
        raise RenderError("the drawn cut is empty")
    layer_of: dict[tuple[int, int, int], int] = {}
    for d in drawn:
        if not p.exists(*d):
            raise RenderError(f"drawn node {d[0]}/{d[1]}/{d[2]} is not a tile of the pyramid")
        if d in layer_of:
            raise RenderError(f"node {d[0]}/{d[1]}/{d[2]} drawn twice")
        layer_of[d] = len(layer_of)
    pages = np.empty((len(drawn), T, T), np.float32)
    for i, d in enumerate(drawn):
        h = np.asarray(page(*d), np.float64)
        if h.shape != (T, T):
            raise RenderError(f"page {d[0]}/{d[1]}/{d[2]} has shape {h.shape}, not {T} x {T}")
        pages[i] = (h * scale).astype(np.float32)[::-1]
    cols = ctab = None
    if refine and colour is None:
        raise RenderError("refinement colour tiles need the drawn pages' colour (colour=None)")
    if colour is not None:
        ctab = build_colour_table(p, drawn, list(refine or ()))
        keys = drawn + ctab.refinement
        cols = np.empty((len(keys), T, T, 4), np.uint8)
        for i, d in enumerate(keys):
            c = np.asarray(colour(*d) if i < len(drawn) else refine[d])
            if c.dtype != np.uint8 or c.ndim != 3 or c.shape[:2] != (T, T) or c.shape[2] not in (3, 4):
                raise RenderError(f"colour page {d[0]}/{d[1]}/{d[2]} must be uint8 {T} x {T} x 3|4, got {c.dtype} {c.shape}")
            if c.shape[2] == 3:
                c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
            cols[i] = c[::-1]

    def page_of(k):
        n = layer_of.get(k)
        return None if n is None else pages[n]

    def sample(i: int, d, j: int, q: int) -> float:
        return cut_sample(p, d, j, q, page_of, surface=surface, wrap=wrap)

    W, H = p.win.width, p.win.height

    bound: dict[tuple[int, int, int], float] = {}
    cells: dict[tuple[int, int, int], tuple[int, int, int, int]] = {}
    for i, d in enumerate(drawn):
        j0, j1, q0, q1 = cells[d] = _cells(p, *d, surface)
        if surface == "voxel":
            block = pages[i, q0:q1 + 1, j0:j1 + 1]
            b = float(np.nanmax(block)) if np.isfinite(block).any() else -math.inf
        else:
            jj0, qq0 = max(j0, 0), max(q0, 0)
            block = pages[i, qq0:q1 + 2, jj0:j1 + 2]
            b = float(np.nanmax(block)) if np.isfinite(block).any() else -math.inf
            # the samples beyond the page that its border cells use: the block's outer ring (wrap:
            # also those outside the window, which come from across the seam)
            ox, oy = p.origin(*d)
            t = p.texel(d[0])
            ring = itertools.chain(((j, q) for q in range(q0, q1 + 2) for j in (j0, j1 + 1)),
                                   ((j, q) for j in range(j0, j1 + 2) for q in (q0, q1 + 1)))
            for j, q in ring:
                outside = not (0 <= ox + (j + 0.5) * t < W and 0 <= oy + (q + 0.5) * t < H)
                if not (0 <= j < T and 0 <= q < T) or (wrap and outside):
                    v = sample(i, d, j, q)
                    if v > b:
                        b = v
        bound[d] = b

    # ancestors up to one root (below minzoom too: plain XYZ tiles, clipped to the window)
    kids: dict[tuple[int, int, int], list[tuple[int, int, int]]] = {}
    allnodes = set(drawn)
    while True:
        tops = {n for n in allnodes if all((n[0] - k, n[1] >> k, n[2] >> k) not in allnodes for k in range(1, n[0] + 1))}
        if len(tops) <= 1:
            break
        zmax = max(n[0] for n in tops)
        for n in [n for n in tops if n[0] == zmax]:
            par = (n[0] - 1, n[1] >> 1, n[2] >> 1)
            if par in layer_of:
                raise RenderError(f"drawn node {par[0]}/{par[1]}/{par[2]} is an ancestor of another drawn node")
            kids.setdefault(par, []).append(n)
            allnodes.add(par)
    # an ancestor of a drawn node drawn too (the loop above links only the tops)
    for d in drawn:
        for k in range(1, d[0] + 1):
            a = (d[0] - k, d[1] >> k, d[2] >> k)
            if a in layer_of:
                raise RenderError(f"drawn node {a[0]}/{a[1]}/{a[2]} is an ancestor of another drawn node")
    (root,) = tops

    def subtree_bound(n) -> float:
        if n in bound:
            return bound[n]
        b = max(subtree_bound(c) for c in kids[n])
        bound[n] = b
        return b

    subtree_bound(root)
    # breadth first; an inner node's children fill four slots in QUADRANTS order (an absent one is
    # a placeholder entry with a void bound), so the shader finds a child's rectangle from its slot
    order = [root]
    first: dict[tuple[int, int, int], int] = {}
    i = 0
    while i < len(order):
        n = order[i]
        if n in kids:
            first[n] = len(order)
            order.extend((n[0] + 1, 2 * n[1] + dx, 2 * n[2] + dy) for dx, dy in QUADRANTS)
        i += 1
    table = np.zeros((len(order), NODE_FIELDS, 4), np.float32)
    for idx, n in enumerate(order):
        z, x, y = n
        table[idx, 0] = p.rect(z, x, y)
        b = bound.get(n, -math.inf)
        inner = n in kids
        table[idx, 1] = (b if b > -math.inf else VOID, layer_of.get(n, -1), first.get(n, 0), 4 if inner else 0)
        ox, oy = p.origin(z, x, y)
        table[idx, 2] = (ox, oy, p.texel(z), z)
        if n in layer_of:
            table[idx, 3] = cells[n]
            nb = [layer_of.get(neighbour_key(p, z, x, y, dx, dq, wrap), -1) for dx, dq in NEIGHBOURS]
            table[idx, 4] = nb[:4]
            table[idx, 5] = nb[4:]
        if inner:
            kb = [bound.get((z + 1, 2 * x + dx, 2 * y + dy), -math.inf) for dx, dy in QUADRANTS]
            table[idx, 6] = [v if v > -math.inf else VOID for v in kb]
        # field 7: the drawn node's colour node (entry i of the colour table is drawn node i)
        table[idx, 7, 0] = layer_of[n] if (n in layer_of and ctab is not None) else -1
    finite = pages[np.isfinite(pages)]
    lo = float(finite.min()) if finite.size else 0.0
    hi = float(finite.max()) if finite.size else 1.0
    return Cut(p, surface, order, drawn, pages, cols, table, z_floor=lo - P.FLOOR_PAD, z_top=hi, scale=scale,
               wrap=bool(wrap), colour_table=ctab, colour_levels=None if cols is None else colour_mips(cols))


def cut_from_tileset(ts, drawn: Sequence[tuple[int, int, int]], surface: str = "voxel", *, exaggeration: float = 1.0,
                     with_colour: bool = True, wrap: bool | None = None,
                     refinement: Sequence[tuple[int, int, int]] = ()) -> Cut:
    """``build_cut`` over an ``ingest.tileset.TileSet`` (its height and colour tiles); wrap: default
    the TileJSON's ``wrap`` (a tileable set); refinement: colour tiles (z, x, y) above the height
    max zoom to load too (``stream.select``'s ``Selection.refinement``; ignored without colour)."""

    if not isinstance(ts, TileSet):
        ts = TileSet(ts)
    pyr = pyramid_from_tilejson(ts.tilejson)
    if not exaggeration > 0:
        raise RenderError(f"exaggeration must be > 0, got {exaggeration}")
    if wrap is None:
        wrap = bool(ts.tilejson.get("wrap", False))
    colour = with_colour and pyr.colour
    refine = {tuple(k): ts.colour_tile(*k) for k in refinement} if colour and refinement else None
    return build_cut(pyr, drawn, ts.height_tile, surface, scale=exaggeration / pyr.metres_per_texel,
                     colour=ts.colour_tile if colour else None, wrap=wrap, refine=refine)


def leaf_max(cut: "Cut", i: int) -> np.ndarray:
    """What level 1 of page i's max chain reduces (T x T float32, VOID for holes): voxel, the
    samples; bilinear, the max of the four samples of each cell 0..T-1 (cell j joins samples j and
    j + 1: beyond the page the drawn same-zoom neighbour's, else the page's own clamped ones, as
    cast.ts samples them; wrap: the samples of its cells' outer ring outside the window from across
    the seam, ``cut_sample``). So a bilinear chain depends on which neighbours are drawn."""
    pg = np.where(np.isfinite(cut.pages[i]), cut.pages[i], np.float32(VOID)).astype(np.float32)
    if cut.surface == "voxel":
        return pg
    T = pg.shape[0]
    z, x, y = cut.drawn[i]
    layer = {k: n for n, k in enumerate(cut.drawn)}
    other = lambda dx, dq: layer.get(neighbour_key(cut.pyramid, z, x, y, dx, dq, cut.wrap))  # noqa: E731  (dq: north)
    v = lambda n: np.where(np.isfinite(cut.pages[n]), cut.pages[n], np.float32(VOID))  # noqa: E731
    e = np.empty((T + 1, T + 1), np.float32)     # samples 0..T a side, row 0 = south
    e[:T, :T] = pg
    east, north, ne = other(1, 0), other(0, 1), other(1, 1)
    e[:T, T] = v(east)[:, 0] if east is not None else pg[:, T - 1]
    e[T, :T] = v(north)[0, :] if north is not None else pg[T - 1, :]
    e[T, T] = v(ne)[0, 0] if ne is not None else pg[T - 1, T - 1]
    if cut.wrap:
        p = cut.pyramid
        j0, j1, q0, q1 = _cells(p, z, x, y, "bilinear")
        ring = itertools.chain(((j, q) for q in range(q0, q1 + 2) for j in (j0, j1 + 1)),
                               ((j, q) for j in range(j0, j1 + 2) for q in (q0, q1 + 1)))
        page_of = lambda k: None if layer.get(k) is None else cut.pages[layer[k]]  # noqa: E731
        for j, q in ring:
            if 0 <= j <= T and 0 <= q <= T and seam_source(p, (z, x, y), j, q) is not None:
                h = cut_sample(p, (z, x, y), j, q, page_of, surface="bilinear", wrap=True)
                e[q, j] = h if h == h else VOID
    return np.maximum(np.maximum(e[:T, :T], e[1:, :T]), np.maximum(e[:T, 1:], e[1:, 1:]))


def max_chain(page: np.ndarray) -> list[np.ndarray]:
    """Levels 1..log2(T) of one page from its leaf_max (T x T float32, VOID for holes): level k the
    max of 2^k x 2^k leaf values."""
    out = []
    a = page
    while a.shape[0] > 1:
        r = a.shape[0] // 2
        a = a.reshape(r, 2, r, 2).max(axis=(1, 3))
        out.append(np.ascontiguousarray(a))
    return out


# ---- rendering -----------------------------------------------------------------------------

@dataclass
class StreamResult:
    """One frame of a cut (image row 0 = top; frame units).

    node: table index of the drawn node hit (-1 miss); zoom: its z (-1 miss); light: visibility
    of the light at the hit (1 lit .. 0 in shadow: hard 0 / 1, translucent and penumbra between;
    1 on a miss or without shadows); water: the view ray met the water plane first; water_t: its
    ray parameter there (NaN elsewhere); reflect_t: the reflected ray's hit parameter (NaN where
    it met nothing or there is no water); position: origin + direction x t (float32, as the shader).
    """

    image: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    hit: np.ndarray
    t: np.ndarray
    position: np.ndarray
    node: np.ndarray
    zoom: np.ndarray
    exhausted: np.ndarray
    light: np.ndarray
    water: np.ndarray
    water_t: np.ndarray
    reflect_t: np.ndarray
    fetches: np.ndarray     # node-table and page texel fetches per pixel (view, shadow and reflected rays)
    drawn: np.ndarray
    cut: Cut
    scene: Scene            # the light and water settings drawn (make_scene's parse of the camera)
    resident_bytes: int
    gl_renderer: str
    seconds: float          # upload + draw + readback
    draw_seconds: float     # the draw alone (glFinish before and after)
    view_proj: np.ndarray | None = None   # frame units -> clip space (row-major; gl_FragDepth's matrix)

    def summary(self) -> dict:
        return {"resident_bytes": self.resident_bytes, "pages": len(self.cut.drawn), "nodes": len(self.cut.nodes),
                "drawn": ["/".join(map(str, d)) for d in self.cut.drawn], "hits": int(self.hit.sum()),
                "exhausted": int(self.exhausted.sum()), "mean_fetches": float(self.fetches.mean()),
                "water": int(self.water.sum()), "gl_renderer": self.gl_renderer, "seconds": self.seconds,
                "draw_seconds": self.draw_seconds}

    def save_dump(self, path: str | Path) -> None:
        """The per-pixel dump (.npz): origin, direction, hit, t, position (frame units), zoom (-1 on
        a miss), node, fetches, exhausted, light, water, water_t, reflect_t, resident_bytes (of the
        drawn pages)."""
        np.savez_compressed(path, origin=self.origin, direction=self.direction, hit=self.hit, t=self.t,
                            position=self.position, zoom=self.zoom, node=self.node, fetches=self.fetches,
                            exhausted=self.exhausted, light=self.light, water=self.water, water_t=self.water_t,
                            reflect_t=self.reflect_t, resident_bytes=np.array(self.resident_bytes))


def effects(camera: dict, *, shadows: str | None = None, sun: Sequence[float] | None = None,
            ambient: float | None = None) -> Scene:
    """The light and water of a CAMERA.json dict (its ``light`` and ``water`` objects, exactly as
    render()'s array path reads them: scene.make_scene's validation and defaults, one source), with
    shadows / sun (a direction) / ambient overriding the camera's. Lengths (a point light's position,
    the water level, penumbra_min_t) are frame units here. Only the light and water fields of the
    returned Scene are meaningful."""
    cam = dict(camera)
    light = dict(cam.get("light") or {})
    if shadows is not None:
        light["shadows"] = shadows
    if sun is not None:
        light["kind"], light["direction"] = "sun", list(map(float, sun))
    if ambient is not None:
        light["ambient"] = float(ambient)
    cam["light"] = light
    return make_scene(np.zeros((1, 1), np.float32), cam, mode="dda", surface="voxel")


_PROGRAMS: dict = {}


def _program(defines: dict[str, str]):
    # GL modules are imported where a frame is drawn: the CLI imports this module to parse its
    # arguments and to select pages, which needs no GL library (tests/render/test_headless_imports.py).
    from .programs import link_program

    key = tuple(sorted(defines.items()))
    if key not in _PROGRAMS:
        _PROGRAMS[key] = link_program("stream", dict(key))
    return _PROGRAMS[key]


def render_cut(cut: Cut, camera: dict, *, size: tuple[int, int] = (320, 200), mode: str = "maxmip",
               shadows: str | None = None, sun: Sequence[float] | None = None, ambient: float | None = None,
               max_steps: int = P.DEFAULTS["streamMaxSteps"], classic_steps: int = P.DEFAULTS["classicSteps"],
               debug: str = "none", samples: int = 1, jitter: Sequence[float] | None = None,
               heat_max: float | None = None, chains: str = "gpu", chain_probe: list | None = None,
               program=None, repeats: int = 1, depth_probe: float | None = None,
               atmosphere: bool | str | None = None) -> StreamResult:
    """Render ``cut`` seen by ``camera`` (a CAMERA.json dict in frame units) through EGL.

    samples: anti-aliasing, the rounded mean of that many draws whose primary rays leave the pixel at
    scene_params.aa_jitter(k) (accumulate.py; the dump is sample 0's, the centre ray); jitter: one
    draw's primary-ray offset instead (pixels, [-0.5, 0.5)^2; with samples 1).
    mode: "classic", "dda" or "maxmip" (MODES); the camera's ``light`` ({kind: sun | point,
    direction | position, shadows: none | hard | translucent | penumbra, ambient, translucency,
    penumbra_k, penumbra_min_t}) and ``water`` ({level, colour, tint}) as render()'s array
    path reads them (``effects``; frame units), shadows / sun / ambient overriding them;
    max_steps: the iteration budget of one descent (nodes and cells together); classic_steps:
    classic's samples per ray (uClassicSteps); debug: "none", "heat", "exhausted", "normals";
    heat_max: the fetch count drawn as full heat. chains: "gpu" (the pages' max chains by the
    maxmip_reduce pass, ``build_chains_gpu``) or "cpu" (``max_chain`` uploaded); chain_probe: a
    list that receives every layer's chain levels as read back from the array (tests); program: draw
    with this linked stream program (programs.Program: the unspecialised one in tests, another
    revision's in benchmarks) instead of the one specialised for the settings; repeats: draw that many
    times, draw_seconds the fastest (benchmarks); depth_probe: clear a depth buffer to this value and
    draw with GL_LESS, so that only fragments whose gl_FragDepth is nearer are ``drawn`` (the test of
    gl_FragDepth: the hit's depth, or the water plane's where it is in front, 1.0 on a miss);
    atmosphere: haze and the sun in the sky (True / False / "on" / "off"; None: the camera's
    ``atmosphere``, else scene.json's default), scaled by the pyramid's metres per texel and the
    cut's height scale.
    """
    from . import egl

    if mode not in MODES:
        raise RenderError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    if shadows is not None and shadows not in SHADOWS:
        raise RenderError(f"shadows must be one of {sorted(SHADOWS)}, got {shadows!r}")
    if debug not in DEBUG:
        raise RenderError(f"debug must be one of {sorted(DEBUG)}, got {debug!r}")
    if chains not in ("gpu", "cpu"):
        raise RenderError(f"chains must be 'gpu' or 'cpu', got {chains!r}")
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise RenderError(f"size must be positive, got {size!r}")
    cam = parse_camera(camera)
    fx = effects(camera, shadows=shadows, sun=sun, ambient=ambient)
    try:
        atmo = P.atmosphere_on(camera.get("atmosphere") if atmosphere is None else atmosphere)
    except ValueError as exc:
        raise RenderError(str(exc)) from None
    if heat_max is None:
        heat_max = P.heat_max(int(math.log2(cut.pyramid.tile_size)), cut.surface)
    samples = check_samples(samples)
    if jitter is not None and samples != 1:
        raise RenderError(f"jitter offsets one draw: give it with samples 1, got samples {samples}")
    jitters = [aa_jitter(k) for k in range(samples)] if jitter is None else [(float(jitter[0]), float(jitter[1]))]
    with egl.current() as ctx:
        return _render(cut, cam, ctx, width, height, mode, fx, int(max_steps), int(classic_steps), debug,
                       float(heat_max), chains, chain_probe, program=program, repeats=repeats,
                       depth_probe=depth_probe, atmosphere=atmo, jitters=jitters)


def _render(cut: Cut, cam, ctx, width: int, height: int, mode: str, fx: Scene, max_steps: int, classic_steps: int,
            debug: str, heat_max: float, chains: str, chain_probe: list | None, *, program=None,
            repeats: int = 1, depth_probe: float | None = None, atmosphere: bool = True,
            jitters: Sequence[tuple[float, float]] = ((0.0, 0.0),)) -> StreamResult:
    """One render of ``cut``: the pages, chains, colour and node table uploaded once, then one draw
    per primary-ray offset in ``jitters`` (pixels); the image is the rounded mean of the draws' RGBA8
    images (accumulate.py's rule), everything else the first draw's (the centre ray)."""
    from OpenGL import GLES3 as gl

    from .gpu import check_fbo, renderer

    r = renderer()
    t_start = time.perf_counter()
    p = cut.pyramid
    T = p.tile_size
    L = len(cut.pages)
    max_layers = int(gl.glGetIntegerv(gl.GL_MAX_ARRAY_TEXTURE_LAYERS))
    if L > max_layers:
        raise RenderError(f"the cut draws {L} pages, more than this GL's {max_layers} array layers "
                          f"(GL_MAX_ARRAY_TEXTURE_LAYERS; WebGL2 guarantees 256)")
    # the box and its draw margin by scene.json's rule (scene_params; the browser's drawStream too):
    # the window x [floorPad below the terrain and water, topPad above]; its floor is uZFloor
    zmin = cut.z_floor + P.FLOOR_PAD                  # the cut's lowest sample
    draw_min, draw_max = P.draw_box(*P.stream_box(p.win.width, p.win.height, zmin, cut.z_top,
                                                  fx.water_level if fx.water else None, cut.wrap))
    textures = list(gl.glGenTextures(4))
    fbo = gl.glGenFramebuffers(1)
    rbs = gl.glGenRenderbuffers(5)
    try:
        # pages: R32F array, level 0 the samples, levels 1.. the max chain (maxmip_reduce, or uploaded)
        levels = int(math.log2(T)) + 1
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_2D_ARRAY, textures[0])
        gl.glTexStorage3D(gl.GL_TEXTURE_2D_ARRAY, levels, gl.GL_R32F, T, T, L)
        _nearest(gl, gl.GL_TEXTURE_2D_ARRAY, levels)
        gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 4)
        for i in range(L):
            lv0 = np.ascontiguousarray(np.where(np.isfinite(cut.pages[i]), cut.pages[i], np.float32(VOID)), np.float32)
            gl.glTexSubImage3D(gl.GL_TEXTURE_2D_ARRAY, 0, 0, 0, i, T, T, 1, gl.GL_RED, gl.GL_FLOAT, lv0)
            if chains == "cpu":
                for k, lv in enumerate(max_chain(leaf_max(cut, i)), start=1):
                    s = lv.shape[0]
                    gl.glTexSubImage3D(gl.GL_TEXTURE_2D_ARRAY, k, 0, 0, i, s, s, 1, gl.GL_RED, gl.GL_FLOAT, lv)
        if chains == "gpu":
            build_chains_gpu(cut, textures[0])
        if chain_probe is not None:
            chain_probe.extend(read_chains(cut, textures[0]))
        # colour: RGBA8 array, layers 0..L-1 the pages' own, L.. the refinement tiles, every mip level
        # (colour_mips; one white texel when the set has none)
        gl.glActiveTexture(gl.GL_TEXTURE2)
        gl.glBindTexture(gl.GL_TEXTURE_2D_ARRAY, textures[2])
        gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
        if cut.colour is not None:
            lc = len(cut.colour)
            if lc > max_layers:
                raise RenderError(f"the cut has {lc} colour layers, more than this GL's {max_layers} array layers")
            gl.glTexStorage3D(gl.GL_TEXTURE_2D_ARRAY, len(cut.colour_levels), gl.GL_RGBA8, T, T, lc)
            for k, lv in enumerate(cut.colour_levels):
                s = lv.shape[1]
                gl.glTexSubImage3D(gl.GL_TEXTURE_2D_ARRAY, k, 0, 0, 0, s, s, lc, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE,
                                   np.ascontiguousarray(lv))
            _nearest(gl, gl.GL_TEXTURE_2D_ARRAY, len(cut.colour_levels))
            ctab = cut.colour_table.table
        else:
            gl.glTexStorage3D(gl.GL_TEXTURE_2D_ARRAY, 1, gl.GL_RGBA8, 1, 1, 1)
            gl.glTexSubImage3D(gl.GL_TEXTURE_2D_ARRAY, 0, 0, 0, 0, 1, 1, 1, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE,
                               np.full(4, 255, np.uint8))
            _nearest(gl, gl.GL_TEXTURE_2D_ARRAY, 1)
            ctab = np.full((1, COLOUR_NODE_FIELDS, 4), -1.0, np.float32)
        _upload_table(gl, gl.GL_TEXTURE3, textures[3], ctab, COLOUR_NODE_ROW)   # the colour node table
        _upload_table(gl, gl.GL_TEXTURE1, textures[1], cut.table, NODE_ROW)     # the node table

        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        for i, fmt in enumerate([gl.GL_RGBA8, gl.GL_RGBA32F, gl.GL_RGBA32F, gl.GL_RGBA32F]):
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[i])
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, width, height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0 + i, gl.GL_RENDERBUFFER, rbs[i])
        if depth_probe is not None:
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[4])
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, width, height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER, rbs[4])
        gl.glDrawBuffers(4, [gl.GL_COLOR_ATTACHMENT0 + i for i in range(4)])
        check_fbo("stream target")
        gl.glViewport(0, 0, width, height)
        gl.glClearBufferfv(gl.GL_COLOR, 0, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 1, np.array([0, 0, 0, NOT_DRAWN_T], np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 2, np.array([0, 0, 0, -1], np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 3, np.array([1, -1, -1, 0], np.float32))
        if depth_probe is not None:
            gl.glClearBufferfv(gl.GL_DEPTH, 0, np.array([depth_probe], np.float32))

        vp = view_projection(cam, (width, height), draw_min, draw_max)
        prog = program or _program({"MODE": str(MODES[mode]), "SURFACE": str(SURFACES[cut.surface]),
                         "WRAP": "true" if cut.wrap else "false", "SHADOWS": str(SHADOWS[fx.shadows]), "WATER": "true" if fx.water else "false",
                         "DEBUG_VIEW": str(DEBUG[debug])})
        gl.glUseProgram(prog.handle)
        u = prog.loc
        gl.glUniform1i(u("uPages"), 0)
        gl.glUniform1i(u("uNodes"), 1)
        gl.glUniform1i(u("uPageColour"), 2)
        gl.glUniform1i(u("uColourNodes"), 3)
        P.set_uniforms(prog, P.stream_uniforms(
            width=p.win.width, height=p.win.height, zmin=zmin, zmax=cut.z_top, tile_size=T,
            has_colour=cut.colour is not None, fx=fx, cam=cam, size=(width, height), vp=vp, mode=mode,
            surface=cut.surface, debug=debug, heat=heat_max, steps=max_steps, classic_steps=classic_steps,
            wrap=cut.wrap, jitter=jitters[0], atmosphere=atmosphere, metres_per_unit=p.metres_per_texel, height_scale=cut.scale))
        gl.glEnable(gl.GL_CULL_FACE)
        gl.glCullFace(getattr(gl, "GL_" + P.cull_face()))   # the box's back faces, eye inside or out
        (gl.glEnable if P.RASTER["streamDepthTest"] or depth_probe is not None else gl.glDisable)(gl.GL_DEPTH_TEST)
        if depth_probe is not None:
            gl.glDepthFunc(gl.GL_LESS)
        gl.glBindVertexArray(r.vao)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        draw_seconds = 0.0
        total = None
        for k, j in enumerate(jitters):
            if k:   # the next sample: only the offset changes (the box covers the same pixels)
                gl.glUniform2f(u("uJitter"), float(j[0]), float(j[1]))
                if depth_probe is not None:
                    gl.glClearBufferfv(gl.GL_DEPTH, 0, np.array([depth_probe], np.float32))
            fastest = math.inf
            for _ in range(max(1, int(repeats))):
                gl.glFinish()
                t_draw = time.perf_counter()
                gl.glDrawArrays(gl.GL_TRIANGLES, 0, 36)
                gl.glFinish()
                fastest = min(fastest, time.perf_counter() - t_draw)
            draw_seconds += fastest
            image = _read(gl, 0, width, height, gl.GL_UNSIGNED_BYTE, np.uint8)
            if k == 0:
                ot, dn, lf = (_read(gl, i, width, height, gl.GL_FLOAT, np.float32) for i in (1, 2, 3))
            if len(jitters) > 1:
                total = image.astype(np.float64) if total is None else total + image
        if total is not None:
            image = np.rint(total / len(jitters)).astype(np.uint8)
        seconds = time.perf_counter() - t_start
    finally:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
        gl.glDeleteRenderbuffers(5, rbs)
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glDeleteTextures(4, textures)
        gl.glDisable(gl.GL_CULL_FACE)

    rays = pixel_rays(cam, np.linalg.inv(vp), (width, height))
    drawn = ot[..., 3] > -1.5
    flags = np.rint(lf[..., 3]).astype(np.int64)
    hit = drawn & (flags & 1).astype(bool)
    water = drawn & ((flags >> 2) & 1).astype(bool)
    node = np.where(hit, np.rint(dn[..., 3]).astype(np.int64), -1)
    image[~drawn] = np.append(np.rint(np.array(P.SKY_HORIZON) * 255), 255).astype(np.uint8)   # the clear colour
    if atmosphere and debug == "none":
        # the atmosphere's sky where the box was not drawn (the viewer's sky.fragment.glsl pass), by its CPU twin
        from .atmosphere import sky as atmosphere_sky

        rgb = atmosphere_sky(rays[1][~drawn].astype(np.float64), None if fx.light_kind == "point" else fx.light)
        image[~drawn, :3] = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)
    origin = np.where(drawn[..., None], ot[..., :3], rays[0])
    direction = np.where(drawn[..., None], dn[..., :3], rays[1])
    t = np.where(hit, ot[..., 3], np.nan).astype(np.float32)
    return StreamResult(
        image=image, origin=origin, direction=direction, hit=hit, t=t,
        position=np.where(hit[..., None], origin + direction * t[..., None], np.nan).astype(np.float32),
        node=node, zoom=cut.zoom_of(node), exhausted=drawn & ((flags >> 1) & 1).astype(bool),
        light=np.where(hit, lf[..., 0], 1.0).astype(np.float32), water=water,
        water_t=np.where(water, lf[..., 1], np.nan).astype(np.float32),
        reflect_t=np.where(water & (lf[..., 2] >= 0), lf[..., 2], np.nan).astype(np.float32),
        fetches=np.where(drawn, flags >> 3, 0).astype(np.int32), drawn=drawn, cut=cut, scene=fx,
        resident_bytes=cut.resident_bytes, gl_renderer=ctx.renderer, seconds=seconds, draw_seconds=draw_seconds,
        view_proj=vp)


def build_chains_gpu(cut: Cut, array_tex: int) -> None:
    """Levels 1..log2(T) of every layer of the page array by the maxmip_reduce program (the
    pass that built the retired single texture's chain): the layer's ``leaf_max`` (voxel: the samples themselves;
    bilinear: each cell's four samples' max, which needs the drawn neighbours, so the host makes
    it) goes to level 0 of a scratch T x T texture, the pass builds its levels in place (level 1
    uReduceMode 0, the leaves' 2 x 2 max; above it 2), and each level is blitted into the layer.
    The same numbers as ``max_chain(leaf_max(cut, i))`` (a max is exact). Context current, the
    array bound or not."""
    from OpenGL import GLES3 as gl

    from .gpu import check_fbo, renderer, texture

    r = renderer()
    T = cut.pyramid.tile_size
    top = int(math.log2(T))
    gl.glActiveTexture(gl.GL_TEXTURE3)
    scratch = texture(T, T, gl.GL_R32F, top + 1)
    fbos = list(gl.glGenFramebuffers(2))
    try:
        gl.glUseProgram(r.reduce.handle)
        gl.glBindVertexArray(r.vao)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glUniform1i(r.reduce.loc("uSource"), 3)
        gl.glUniform1i(r.reduce.loc("uWrap"), 0)
        gl.glUniform2i(r.reduce.loc("uCells"), T, T)
        gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 4)
        for i in range(len(cut.drawn)):
            gl.glBindTexture(gl.GL_TEXTURE_2D, scratch)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, 0)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, top)
            leaf = np.ascontiguousarray(leaf_max(cut, i), np.float32)
            gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, T, T, gl.GL_RED, gl.GL_FLOAT, leaf)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbos[0])
            gl.glDrawBuffers(1, [gl.GL_COLOR_ATTACHMENT0])
            for k in range(1, top + 1):
                gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, scratch, k)
                check_fbo(f"stream chain layer {i} level {k}")
                gl.glViewport(0, 0, T >> k, T >> k)
                gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, k - 1)
                gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, k - 1)
                # level 1: the leaves are cells already (their max): mode 0 takes them as they are
                gl.glUniform1i(r.reduce.loc("uReduceMode"), 0 if k == 1 else REDUCE_MAX_OF_CHILDREN)
                gl.glUniform2i(r.reduce.loc("uSourceSize"), T >> (k - 1), T >> (k - 1))
                gl.glDrawArrays(gl.GL_TRIANGLES, 0, 3)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, 0)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, top)
            for k in range(1, top + 1):
                sk = T >> k
                gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, fbos[0])
                gl.glFramebufferTexture2D(gl.GL_READ_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, scratch, k)
                gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
                gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, fbos[1])
                gl.glFramebufferTextureLayer(gl.GL_DRAW_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, array_tex, k, i)
                gl.glDrawBuffers(1, [gl.GL_COLOR_ATTACHMENT0])
                gl.glBlitFramebuffer(0, 0, sk, sk, 0, 0, sk, sk, gl.GL_COLOR_BUFFER_BIT, gl.GL_NEAREST)
    finally:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(2, fbos)
        gl.glDeleteTextures(1, [scratch])
        gl.glActiveTexture(gl.GL_TEXTURE0)


def read_chains(cut: Cut, array_tex: int) -> list[list[np.ndarray]]:
    """Levels 1.. of every layer of the page array read back (per layer, float32, row 0 = south)."""
    from OpenGL import GLES3 as gl

    T = cut.pyramid.tile_size
    out = []
    fbo = gl.glGenFramebuffers(1)
    try:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        for i in range(len(cut.drawn)):
            lv = []
            for k in range(1, int(math.log2(T)) + 1):
                sk = T >> k
                gl.glFramebufferTextureLayer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, array_tex, k, i)
                gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
                buf = np.empty((sk, sk, 4), np.float32)
                gl.glReadPixels(0, 0, sk, sk, gl.GL_RGBA, gl.GL_FLOAT, buf)
                lv.append(buf[..., 0].copy())
            out.append(lv)
    finally:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
    return out


def _upload_table(gl, unit: int, texture: int, table: np.ndarray, row: int) -> None:
    """A node table (RGBA32F texels, row-major, ``row`` texels a row, zero-padded to whole rows) as
    the TEXTURE_2D ``texture`` on ``unit``."""
    flat = table.reshape(-1, 4)
    rows = -(-flat.shape[0] // row)
    data = np.zeros((rows * row, 4), np.float32)
    data[:flat.shape[0]] = flat
    gl.glActiveTexture(unit)
    gl.glBindTexture(gl.GL_TEXTURE_2D, texture)
    gl.glTexStorage2D(gl.GL_TEXTURE_2D, 1, gl.GL_RGBA32F, row, rows)
    _nearest(gl, gl.GL_TEXTURE_2D, 1)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 4)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, row, rows, gl.GL_RGBA, gl.GL_FLOAT, data)


def _nearest(gl, target: int, levels: int) -> None:
    gl.glTexParameteri(target, gl.GL_TEXTURE_MIN_FILTER, gl.GL_NEAREST_MIPMAP_NEAREST if levels > 1 else gl.GL_NEAREST)
    gl.glTexParameteri(target, gl.GL_TEXTURE_MAG_FILTER, gl.GL_NEAREST)
    for prm in (gl.GL_TEXTURE_WRAP_S, gl.GL_TEXTURE_WRAP_T):
        gl.glTexParameteri(target, prm, gl.GL_CLAMP_TO_EDGE)


def _read(gl, i: int, width: int, height: int, typ: int, dtype) -> np.ndarray:
    gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0 + i)
    buf = np.empty((height, width, 4), dtype=dtype)
    gl.glReadPixels(0, 0, width, height, gl.GL_RGBA, typ, buf)
    return buf[::-1].copy()


def render_tileset(folder: Path | str, drawn: Sequence[tuple[int, int, int]], camera: dict, *,
                   surface: str = "voxel", exaggeration: float = 1.0,
                   refinement: Sequence[tuple[int, int, int]] = (), **kwargs) -> StreamResult:
    """Read the drawn pages (and the ``refinement`` colour tiles, ``Selection.refinement``) of the
    tile set at ``folder`` and render them (``render_cut`` kwargs)."""
    return render_cut(cut_from_tileset(folder, drawn, surface, exaggeration=exaggeration, refinement=refinement),
                      camera, **kwargs)


def one_zoom(pyramid: Pyramid, z: int) -> list[tuple[int, int, int]]:
    """Every tile of zoom z (a one-level cut)."""
    x0, y0, x1, y1 = pyramid.ranges[z - pyramid.minzoom]
    return [(z, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]


def default_camera(cut: Cut) -> dict:
    """An oblique view of the whole window from the south-east (frame units)."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    lo, top = cut.z_floor, cut.z_top
    span = float(max(W, H))
    return {"projection": "perspective", "eye": [1.1 * W, -0.6 * span, top + 0.7 * span],
            "target": [W / 2, H / 2, (lo + top) / 2], "up": [0, 0, 1], "fovy_deg": 50}


def parse_drawn(text: str) -> list[tuple[int, int, int]]:
    """"z/x/y,z/x/y,..." -> [(z, x, y), ...]; RenderError naming the bad entry."""
    out = []
    for part in text.split(","):
        bits = part.strip().split("/")
        try:
            if len(bits) != 3:
                raise ValueError
            out.append(tuple(int(b) for b in bits))
        except ValueError:
            raise RenderError(f"--drawn entries must be z/x/y integers, got {part.strip()!r}") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m server.headless.stream_render TILESET (--zoom Z | --drawn z/x/y,...) ...``:
    render a drawn cut of a tile set; --json prints the summary (resident_bytes, pages, hits,
    mean_fetches, ...), --dump writes per-pixel origin, direction, hit, t, position, zoom (-1 on a
    miss), node, fetches, exhausted, light, water, water_t, reflect_t (.npz)."""

    ap = argparse.ArgumentParser(prog="python -m server.headless.stream_render", description=main.__doc__.split("\n")[0])
    ap.add_argument("tileset", type=Path)
    cut_arg = ap.add_mutually_exclusive_group(required=True)
    cut_arg.add_argument("--zoom", type=int, help="draw every tile of this zoom (a one-level cut)")
    cut_arg.add_argument("--drawn", help="the drawn cut: z/x/y,z/x/y,... (no node an ancestor of another)")
    ap.add_argument("--camera", type=Path, help="CAMERA.json in frame units (max-zoom texels; docs/streaming.md); "
                                                "its exaggeration scales heights, its light and water as for "
                                                "heightcast render; default: oblique from the south-east")
    ap.add_argument("--surface", choices=list(SURFACES), default="bilinear")
    ap.add_argument("--mode", choices=list(MODES), default="maxmip")
    ap.add_argument("--shadows", choices=list(SHADOWS), help="shadow rays (default: the camera's light.shadows, else none)")
    ap.add_argument("--debug", choices=list(DEBUG), default="none")
    ap.add_argument("--size", type=image_size, default=(1280, 720), help="WIDTHxHEIGHT pixels")
    ap.add_argument("--out", type=Path, help="PNG to write")
    ap.add_argument("--dump", type=Path, help="per-pixel dump (.npz)")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = ap.parse_args(argv)
    try:
        camera = json.loads(args.camera.read_text(encoding="utf-8")) if args.camera else None
        if camera is not None and not isinstance(camera, dict):
            raise RenderError(f"{args.camera}: a camera must be a JSON object, got {type(camera).__name__}")
        ts = TileSet(args.tileset)
        pyr = pyramid_from_tilejson(ts.tilejson)
        if args.zoom is not None:
            if not pyr.minzoom <= args.zoom <= pyr.maxzoom:
                raise RenderError(f"--zoom {args.zoom} is outside the set's zooms {pyr.minzoom}..{pyr.maxzoom}")
            drawn = one_zoom(pyr, args.zoom)
        else:
            drawn = parse_drawn(args.drawn)
        exaggeration = float((camera or {}).get("exaggeration", 1.0))
        cut = cut_from_tileset(ts, drawn, args.surface, exaggeration=exaggeration)
        r = render_cut(cut, camera or default_camera(cut), size=args.size, mode=args.mode, shadows=args.shadows,
                       debug=args.debug)
        if args.out:
            from .frame import write_png

            write_png(r.image, args.out)
        if args.dump:
            r.save_dump(args.dump)
    except (RenderError, TileSetError, json.JSONDecodeError) as exc:
        print(f"stream_render: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"stream_render: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(r.summary()))
    else:
        s = r.summary()
        print(f"{args.size[0]}x{args.size[1]} {args.mode}/{args.surface}, {s['pages']} pages "
              f"({s['resident_bytes']} B resident) on {r.gl_renderer}: {r.hit.mean():.1%} hit, "
              f"{s['mean_fetches']:.1f} mean fetches/pixel, {r.seconds:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
