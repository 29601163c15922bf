"""CPU twin of the stream program's filtered colour (albedoAt() in web/shaders/_stream_surface.glsl,
docs/imagery.md "Sampling"), float64. Used only by the tests (tests/render).

Given a cut (``stream_render.Cut``: its height node table, colour node table and colour layers with
their mips, ``cut.colour_levels``), the drawn height node a hit lies in, the hit point p (frame
units, in the window) and the footprint w (frame units a pixel at the hit: perspective
uPixelSpread x the path length from the eye, orthographic uPixelSpread; ``footprint``):

- node: n = field 7 of the height node; while texel(n) > w and n has children, the child slot of
  the quadrant holding p (x >= ox + texel T / 2: east, y >= oy + texel T / 2: north); stop at a slot
  whose layer < 0; else n = that child (``colour_node``);
- lod = clamp(log2(w / texel(n)), 0, log2 T); L0 = min(floor(lod), log2 T - 1);
  colour = mix(B(L0), B(L0 + 1), lod - L0);
- B(L): bilinear at level L of n's layer, texels at their centres (tl = texel 2^L, u = (p - o) / tl
  - 1/2); a texel outside [0, T >> L) comes from the same-zoom neighbour's layer (colour fields 2, 3)
  at the wrapped index, else the page's nearest own texel (clamped). RGB in 0..1 (texel / 255).
"""
from __future__ import annotations

import math

import numpy as np

from server.headless import scene_params as P
from server.headless.camera import parse_camera


def _neighbour(nb: np.ndarray, dx: int, dq: int) -> int:
    """The layer in colour fields 2 | 3 (nb: (2, 4)) of the same-zoom neighbour (dx, dq north)."""
    if dq == 0:
        return int(nb[0, 0] if dx < 0 else nb[0, 1])
    if dx == 0:
        return int(nb[0, 2] if dq < 0 else nb[0, 3])
    if dq < 0:
        return int(nb[1, 0] if dx < 0 else nb[1, 1])
    return int(nb[1, 2] if dx < 0 else nb[1, 3])


def colour_node(cut, node: int, p, w: float) -> int:
    """The colour node albedoAt samples for a hit in height node ``node`` at p with footprint w (-1
    where the cut has no colour)."""
    if cut.colour_table is None:
        return -1
    ct = cut.colour_table.table
    T = cut.pyramid.tile_size
    n = int(cut.table[node, 7, 0])
    if n < 0:
        return -1
    while ct[n, 0, 2] > w and ct[n, 1, 1] > 0:
        ox, oy, tx = (float(v) for v in ct[n, 0, :3])
        hs = 0.5 * tx * T
        c = int(ct[n, 1, 0]) + (1 if p[0] >= ox + hs else 0) + (2 if p[1] >= oy + hs else 0)
        if ct[c, 0, 3] < 0:
            break
        n = c
    return n


def _texel(cut, n: int, j: int, q: int, lv: int) -> np.ndarray:
    ct = cut.colour_table.table
    layer = int(ct[n, 0, 3])
    S = cut.pyramid.tile_size >> lv
    if not (0 <= j < S and 0 <= q < S):
        dx = -1 if j < 0 else (1 if j >= S else 0)
        dq = -1 if q < 0 else (1 if q >= S else 0)
        nb = _neighbour(ct[n, 2:4], dx, dq)
        if nb >= 0:
            layer, j, q = nb, j - dx * S, q - dq * S
        j, q = min(S - 1, max(0, j)), min(S - 1, max(0, q))
    return cut.colour_levels[lv][layer, q, j, :3].astype(np.float64) / 255.0


def bilinear(cut, n: int, p, lv: int) -> np.ndarray:
    """B(lv) of colour node n at frame point p (RGB 0..1)."""
    ox, oy, tx = (float(v) for v in cut.colour_table.table[n, 0, :3])
    tl = tx * 2.0 ** lv
    u, v = (p[0] - ox) / tl - 0.5, (p[1] - oy) / tl - 0.5
    j, q = math.floor(u), math.floor(v)
    fx, fy = u - j, v - q
    a, b = _texel(cut, n, j, q, lv), _texel(cut, n, j + 1, q, lv)
    d, e = _texel(cut, n, j, q + 1, lv), _texel(cut, n, j + 1, q + 1, lv)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (d * (1 - fx) + e * fx) * fy


def lod_of(cut, n: int, w: float) -> float:
    """clamp(log2(w / texel(n)), 0, log2 T)."""
    top = int(round(math.log2(cut.pyramid.tile_size)))
    return min(float(top), max(0.0, math.log2(max(w, 1e-30) / float(cut.colour_table.table[n, 0, 2]))))


def colour_at(cut, node: int, p, w: float) -> np.ndarray:
    """albedoAt's colour (RGB 0..1) of a hit in height node ``node`` at p (frame units, in the
    window) with footprint w; None where the cut has no colour."""
    n = colour_node(cut, node, p, w)
    if n < 0:
        return None
    top = int(round(math.log2(cut.pyramid.tile_size)))
    lod = lod_of(cut, n, w)
    l0 = max(0, min(math.floor(lod), top - 1))
    f = min(1.0, max(0.0, lod - l0))
    c = bilinear(cut, n, p, l0)
    if f > 0:
        c = c * (1 - f) + bilinear(cut, n, p, min(l0 + 1, top)) * f
    return c


def nearest_at(cut, node: int, p) -> np.ndarray:
    """The colour as the stream program drew it before filtering (texelFetch of the drawn page's
    level-0 texel holding p, clamped): the aliasing baseline."""
    T = cut.pyramid.tile_size
    n = int(cut.table[node, 7, 0])
    ox, oy, tx = (float(v) for v in cut.colour_table.table[n, 0, :3])
    j = min(T - 1, max(0, math.floor((p[0] - ox) / tx)))
    q = min(T - 1, max(0, math.floor((p[1] - oy) / tx)))
    return cut.colour_levels[0][int(cut.colour_table.table[n, 0, 3]), q, j, :3].astype(np.float64) / 255.0


def pixel_spread(camera: dict, size: tuple[int, int]) -> float:
    """uPixelSpread of a CAMERA.json at ``size`` (scene_params.pixel_spread)."""
    return P.pixel_spread(parse_camera(camera), size)


def footprint(camera: dict, size: tuple[int, int], path: np.ndarray) -> np.ndarray:
    """w per pixel: perspective uPixelSpread x path length (the hit's t from the eye: the dump's t),
    orthographic uPixelSpread."""
    s = pixel_spread(camera, size)
    path = np.asarray(path, np.float64)
    return np.full(path.shape, s) if camera.get("projection") == "orthographic" else s * path


def drawn_node_at(cut, xy) -> int:
    """The height-table index of the drawn node whose rectangle holds frame point xy (half-open; the
    east / north window edge belongs to the node there), or -1 (stream_render's drawnAt)."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    for k in cut.drawn:
        x0, y0, x1, y1 = cut.pyramid.rect(*k)
        if (x0 <= xy[0] < x1 or xy[0] == x1 == W) and (y0 <= xy[1] < y1 or xy[1] == y1 == H):
            return cut.nodes.index(k)
    return -1
