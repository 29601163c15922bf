"""A heights array as a one-level cut of the stream program (issue 13 item 5, "one path").

``array_cut(heights_texels, colour=None, surface="bilinear") -> stream_render.Cut``: the array
(north-up, TEXELS, NaN void) becomes one page level of 256^2 pages, all resident, so that every
headless render goes through web/shaders/stream.fragment.glsl (``render.render`` draws this cut
with ``stream_render.render_cut``). Pure numpy, no GL.

The pyramid (``array_pyramid``): one zoom z, the smallest with 2^z x 256 >= the array's longer
side; its window is the array itself (global pixels (0, 0) .. (cols, rows) at zoom z, so the
frame is the stream frame of docs/streaming.md with one frame unit = one texel of the array);
the pages are the XYZ tiles of zoom z that meet the window, tile (z, x, y) holding rows
256y .. 256y + 255 (from the north) and columns 256x .. 256x + 255, clipped to the window by
the node table. Frame: x east from the array's west edge, y north from its south edge, z up,
texels. Voxel cell (i, j) (row i from the south) covers [j, j+1] x [i, i+1] (as the single
texture did). Bilinear samples stand at texel centres: sample j at x = j + 0.5, half a texel
east (and north) of the single texture's sample j at x = j; the outer half-texel ring of the
window is the edge samples clamped (the stream path's rule at a page edge with no drawn
neighbour), so bilinear surface covers the whole window [0, cols] x [0, rows].

Beyond the array inside the last row / column of pages the page is padded with the edge samples
(``np.pad`` mode "edge"): the bilinear cells of the window's east and south rings read them, and
they equal the clamped samples the stream path uses where no neighbour is drawn; no cell outside
the window is ever drawn (the node table clips every page to its rectangle).

Colour (docs/imagery.md): the colour array is the same resolution as the heights, so its colour node
table is the one level of pages (no refinement: ``build_cut``'s colour node i is page i, its
neighbours the same-zoom pages) and each page's colour carries its mips (``stream_render.colour_mips``),
so a far view of a busy colour map is filtered, not aliased. The padding beyond the array is the edge
colour, which the last mip texels of the east and south pages average in.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import RenderError
from .stream.quadtree import Pyramid, TexelWindow
from .stream_render import Cut, build_cut, one_zoom

PAGE = 256
"""Samples a page side (a tile)."""


def array_zoom(rows: int, cols: int, tile_size: int = PAGE) -> int:
    """The smallest zoom z with 2^z x tile_size >= max(rows, cols)."""
    n = max(int(rows), int(cols), 1)
    return max(0, math.ceil(math.log2(n / tile_size))) if n > tile_size else 0


def array_pyramid(rows: int, cols: int, *, colour: bool = False, tile_size: int = PAGE) -> Pyramid:
    """The one-zoom pyramid whose max-zoom window is a rows x cols array (frame units = texels;
    metres_per_texel 1: the array's heights are texels already)."""
    if rows < 1 or cols < 1:
        raise RenderError(f"heights must be a 2-D array with at least one sample, got {rows} x {cols}")
    z = array_zoom(rows, cols, tile_size)
    win = TexelWindow(z, tile_size, 0, 0, int(cols), int(rows))
    ranges = ((0, 0, (cols - 1) // tile_size, (rows - 1) // tile_size),)
    return Pyramid(z, z, tile_size, win, bool(colour), 1.0, ranges)


def _rgba(colour: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    c = np.asarray(colour)
    if c.ndim != 3 or c.shape[:2] != shape or c.shape[2] not in (3, 4) or c.dtype != np.uint8:
        raise RenderError(f"colour must be uint8 {shape[0]} x {shape[1]} x 3|4 like the heights, got {c.dtype} {c.shape}")
    if c.shape[2] == 3:
        c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return c


def array_cut(heights_texels: np.ndarray, colour: np.ndarray | None = None, surface: str = "bilinear", *,
              wrap: bool = False) -> Cut:
    """The one-level cut of ``heights_texels`` (rows x cols, north-up, texels, NaN void) and its
    optional colour (rows x cols x 3|4 uint8, north-up), every page drawn (see the module
    docstring for the frame). wrap: a tileable map (power-of-two sides), repeated around by the
    stream program's WRAP; its pages are min(256, rows, cols) samples a side, so that they fill
    the window exactly and the neighbour beyond an edge is the page at the opposite edge
    (stream_render.wrap_axes). RenderError naming a bad shape."""
    h = np.asarray(heights_texels, dtype=np.float32)
    if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
        raise RenderError(f"heights must be a 2-D array, got shape {h.shape}")
    rows, cols = h.shape
    if wrap and (cols & (cols - 1) or rows & (rows - 1)):
        raise RenderError(f"wrap needs power-of-two map sizes, got {cols} x {rows}")
    rgba = None if colour is None else _rgba(colour, (rows, cols))
    pyr = array_pyramid(rows, cols, colour=rgba is not None, tile_size=min(PAGE, rows, cols) if wrap else PAGE)
    T = pyr.tile_size
    x0, y0, x1, y1 = pyr.ranges[0]
    pad = ((0, (y1 + 1) * T - rows), (0, (x1 + 1) * T - cols))
    hp = np.pad(h, pad, mode="edge")
    cp = None if rgba is None else np.pad(rgba, pad + ((0, 0),), mode="edge")

    def page(z: int, x: int, y: int) -> np.ndarray:
        return hp[y * T:(y + 1) * T, x * T:(x + 1) * T]

    def page_colour(z: int, x: int, y: int) -> np.ndarray:
        return cp[y * T:(y + 1) * T, x * T:(x + 1) * T]

    extra = {"wrap": True} if wrap else {}
    return build_cut(pyr, one_zoom(pyr, pyr.maxzoom), page, surface, scale=1.0,
                     colour=None if cp is None else page_colour, **extra)
