"""CPU reference for the streamed (multi-level) ray cast: a Python port of ``CutCaster``
(web/src/stream/cast.ts), float64, one ray at a time. Used only by the tests (tests/render).

Frame: docs/streaming.md (max-zoom texels; x east, y north from the window's south edge, z up).
It builds its own tree from the drawn list and the pages (it never reads the node table the GPU
gets): node boxes rect x [z_floor, bound], bound = the largest height of the drawn samples below
(a drawn node: the samples its cells use, bilinear with the neighbour / clamped ones of its border
cells; an inner node: the max of its children), children visited front to back by box entry, an
Amanatides-Woo walk inside a drawn node with the exact voxel or bilinear test, walls at node
borders. Geometry (node rectangles, page origins, texel sizes) comes from
``server.headless.stream_render.Pyramid``, the port of quadtree.ts (a definition, checked by the
one-level tests against tests/render/reference.py).

Also ``flatten_voxel``: a voxel cut as one max-zoom heightfield (each texel of zoom z repeated
2^(maxzoom - z) times a side), on which tests/render/reference.py's vectorised DDA gives the same
first hits (a second, independent referee for voxel cuts).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from server.headless.stream.quadtree import Pyramid
from tests.render.reference import perpendicular


@dataclass
class CutHit:
    t: float
    position: tuple[float, float, float]
    node: tuple[int, int, int]
    z: int
    texel: tuple[int, int]      # (column from the west, row from the NORTH) as cast.ts reports it


class _Node:
    __slots__ = ("key", "rect", "bound", "kids", "page", "cells", "origin", "texel")

    def __init__(self, key, rect):
        self.key = key
        self.rect = rect
        self.bound = -math.inf
        self.kids: list[_Node] = []
        self.page = None
        self.cells = None
        self.origin = None
        self.texel = None


def _slab(o, d, lo, hi):
    t0, t1 = 0.0, math.inf
    for k in range(3):
        if d[k] == 0:
            if o[k] < lo[k] or o[k] > hi[k]:
                return None
            continue
        a = (lo[k] - o[k]) / d[k]
        b = (hi[k] - o[k]) / d[k]
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
        if t0 > t1:
            return None
    return t0, t1


def _first_non_positive(a, b, c, smax):
    roots = []
    if abs(a) < 1e-12 * (abs(b) + abs(c) + 1):
        if b != 0:
            roots.append(-c / b)
    else:
        disc = b * b - 4 * a * c
        if disc < 0:
            return None
        q = -0.5 * (b + math.copysign(1.0, b if b != 0 else 1.0) * math.sqrt(disc))
        roots.append(q / a)
        if q != 0:
            roots.append(c / q)
    best = None
    for r in roots:
        if 0 <= r <= smax and (best is None or r < best):
            best = r
    if best is not None:
        return best
    return smax if a * smax * smax + b * smax + c <= 0 else None


class CutCaster:
    """cast.ts ``CutCaster``. pages[i]: the drawn[i] page, T x T, row 0 = SOUTH, frame units
    (heights x scale), NaN void; z_floor: at or below every finite sample."""

    def __init__(self, pyramid: Pyramid, drawn, pages: np.ndarray, z_floor: float, surface: str = "voxel"):
        self.p = pyramid
        self.surface = surface
        self.z_floor = float(z_floor)
        allnodes: dict[tuple, _Node] = {}

        def make(key):
            n = allnodes.get(key)
            if n is None:
                n = allnodes[key] = _Node(key, pyramid.rect(*key))
            return n

        self.drawn_at: dict[tuple, _Node] = {}
        for key, pg in zip(drawn, pages):
            key = tuple(int(v) for v in key)
            n = make(key)
            if n.page is not None:
                raise ValueError(f"node {key} drawn twice")
            n.page = np.asarray(pg, np.float64).tolist()     # [q][j], q from the south
            t = pyramid.texel(key[0])
            ox, oy = pyramid.origin(*key)
            half = t / 2 if surface == "bilinear" else 0.0
            n.texel, n.origin = t, (ox + half, oy + half)
            self.drawn_at[key] = n
        for n in self.drawn_at.values():
            n.cells = self._cells(n)
            j0, j1, q0, q1 = n.cells
            extra = 1 if surface == "bilinear" else 0
            b = -math.inf
            for q in range(q0, q1 + extra + 1):
                for j in range(j0, j1 + extra + 1):
                    v = self._sample(n, j, q)
                    if v > b:          # NaN compares False: void never raises a bound
                        b = v
            n.bound = b
        self.roots: list[_Node] = []
        for n in self.drawn_at.values():
            child = n
            while child.key[0] > pyramid.minzoom:
                z, x, y = child.key
                par = make((z - 1, x >> 1, y >> 1))
                if par.page is not None:
                    raise ValueError(f"drawn node {par.key} is an ancestor of another drawn node")
                if child not in par.kids:
                    par.kids.append(child)
                par.bound = max(par.bound, child.bound)
                child = par
            if child not in self.roots:
                self.roots.append(child)

    def _sample(self, n: _Node, j: int, q: int) -> float:
        T = self.p.tile_size
        if 0 <= j < T and 0 <= q < T:
            return n.page[q][j]
        dx = -1 if j < 0 else (1 if j >= T else 0)
        dq = -1 if q < 0 else (1 if q >= T else 0)
        z, x, y = n.key
        nb = self.drawn_at.get((z, x + dx, y - dq))      # north is y - 1
        if nb is not None:
            return nb.page[q - dq * T][j - dx * T]
        return n.page[min(T - 1, max(0, q))][min(T - 1, max(0, j))]

    def _cells(self, n: _Node):
        t = n.texel
        ox, oy = n.origin
        T = self.p.tile_size
        lo = -1 if self.surface == "bilinear" else 0
        c = lambda v: min(T - 1, max(lo, v))  # noqa: E731
        x0, y0, x1, y1 = n.rect
        return (c(math.floor((x0 - ox) / t)), c(math.ceil((x1 - ox) / t) - 1),
                c(math.floor((y0 - oy) / t)), c(math.ceil((y1 - oy) / t) - 1))

    def height_at(self, x: float, y: float) -> float:
        """cast.ts ``heightAt``: the surface height at frame point (x, y); NaN outside the cut."""
        nodes = self.roots
        while True:
            n = next((c for c in nodes if c.rect[0] <= x < c.rect[2] and c.rect[1] <= y < c.rect[3]), None)
            if n is None:
                return math.nan
            if n.page is None:
                nodes = n.kids
                continue
            t = n.texel
            u, v = (x - n.origin[0]) / t, (y - n.origin[1]) / t
            j, q = math.floor(u), math.floor(v)
            if self.surface == "voxel":
                return self._sample(n, j, q)
            fu, fv = u - j, v - q
            return (self._sample(n, j, q) * (1 - fu) * (1 - fv) + self._sample(n, j + 1, q) * fu * (1 - fv)
                    + self._sample(n, j, q + 1) * (1 - fu) * fv + self._sample(n, j + 1, q + 1) * fu * fv)

    def cast(self, o, d) -> CutHit | None:
        """The first hit of a ray (origin o, direction d; frame units) with the cut, or None."""
        o = [float(v) for v in o]
        d = [float(v) for v in d]
        return self._visit(self.roots, o, d)

    def _visit(self, nodes, o, d):
        entered = []
        for n in nodes:
            if not n.bound > -math.inf:
                continue
            x0, y0, x1, y1 = n.rect
            s = _slab(o, d, (x0, y0, self.z_floor - 1e-6), (x1, y1, n.bound + 1e-6))
            if s is not None:
                entered.append((s[0], s[1], n))
        entered.sort(key=lambda e: e[0])
        for t0, t1, n in entered:
            hit = self._walk(n, o, d, t0, t1) if n.page is not None else self._visit(n.kids, o, d)
            if hit is not None:
                return hit
        return None

    def _walk(self, n: _Node, o, d, t_enter, t_exit):
        T = self.p.tile_size
        t = n.texel
        ox, oy = n.origin
        j0, j1, q0, q1 = n.cells
        H = n.page
        j = min(j1, max(j0, math.floor((o[0] + d[0] * t_enter - ox) / t)))
        q = min(q1, max(q0, math.floor((o[1] + d[1] * t_enter - oy) / t)))
        sx = 1 if d[0] > 0 else -1
        sy = 1 if d[1] > 0 else -1
        dtx = abs(t / d[0]) if d[0] != 0 else math.inf
        dty = abs(t / d[1]) if d[1] != 0 else math.inf
        tmx = (ox + (j + (1 if d[0] > 0 else 0)) * t - o[0]) / d[0] if d[0] != 0 else math.inf
        tmy = (oy + (q + (1 if d[1] > 0 else 0)) * t - o[1]) / d[1] if d[1] != 0 else math.inf
        t0 = t_enter
        bil = self.surface == "bilinear"
        while True:
            t1 = min(tmx, tmy, t_exit)
            if t1 >= t0:
                th = None
                z0 = o[2] + d[2] * t0
                if not bil:
                    h = H[q][j]
                    if h == h:
                        if z0 <= h:
                            th = t0
                        elif o[2] + d[2] * t1 <= h:
                            th = (h - o[2]) / d[2]
                else:
                    h00, h10 = self._sample(n, j, q), self._sample(n, j + 1, q)
                    h01, h11 = self._sample(n, j, q + 1), self._sample(n, j + 1, q + 1)
                    if h00 == h00 and h10 == h10 and h01 == h01 and h11 == h11:
                        u0 = (o[0] + d[0] * t0 - ox) / t - j
                        v0 = (o[1] + d[1] * t0 - oy) / t - q
                        du, dv = d[0] / t, d[1] / t
                        A, B, K = h10 - h00, h01 - h00, h00 - h10 - h01 + h11
                        a = -K * du * dv
                        b = d[2] - (A * du + B * dv + K * (u0 * dv + v0 * du))
                        c = z0 - (h00 + A * u0 + B * v0 + K * u0 * v0)
                        ds = 0.0 if c <= 0 else _first_non_positive(a, b, c, t1 - t0)
                        if ds is not None:
                            th = t0 + ds
                if th is not None:
                    return CutHit(th, (o[0] + d[0] * th, o[1] + d[1] * th, o[2] + d[2] * th), n.key, n.key[0],
                                  (j, T - 1 - q))
            if t1 >= t_exit:
                return None
            if tmx < tmy:
                j += sx
                t0 = tmx
                tmx += dtx
            else:
                q += sy
                t0 = tmy
                tmy += dty
            if j < j0 or j > j1 or q < q0 or q > q1:
                return None


def cast_rays(caster: CutCaster, o: np.ndarray, d: np.ndarray):
    """Cast N rays: (hit bool (N,), t (N,) NaN on a miss, position (N, 3), zoom (N,) -1 on a miss)."""
    o = np.asarray(o, np.float64).reshape(-1, 3)
    d = np.asarray(d, np.float64).reshape(-1, 3)
    n = o.shape[0]
    hit = np.zeros(n, bool)
    t = np.full(n, np.nan)
    pos = np.full((n, 3), np.nan)
    zoom = np.full(n, -1, np.int64)
    for i in range(n):
        h = caster.cast(o[i], d[i])
        if h is not None:
            hit[i], t[i], pos[i], zoom[i] = True, h.t, h.position, h.z
    return hit, t, pos, zoom


@dataclass
class CutReference:
    hit: np.ndarray
    t: np.ndarray
    position: np.ndarray
    zoom: np.ndarray
    ambiguous: np.ndarray     # a +-delta sideways nudge of the origin changes the answer


def cut_reference(caster: CutCaster, origin, direction, *, delta: float, pos_tol: float) -> CutReference:
    """Cast the rays and flag those whose answer a +-delta nudge (perpendicular) changes: hit or
    miss, or the hit point by more than pos_tol (knife edges a float32 renderer cannot decide)."""
    o = np.asarray(origin, np.float64).reshape(-1, 3)
    d = np.asarray(direction, np.float64).reshape(-1, 3)
    e = perpendicular(d)
    base = cast_rays(caster, o, d)
    amb = np.zeros(o.shape[0], bool)
    for s in (delta, -delta):
        r = cast_rays(caster, o + e * s, d)
        amb |= r[0] != base[0]
        both = r[0] & base[0]
        amb[both] |= np.linalg.norm(r[2][both] - base[2][both], axis=1) > pos_tol
    return CutReference(base[0], base[1], base[2], base[3], amb)


def flatten_voxel(pyramid: Pyramid, drawn, pages: np.ndarray) -> np.ndarray:
    """A voxel cut as one heightfield over the max-zoom window (rows x cols, row 0 = SOUTH, frame
    units, NaN void or outside the cut): each texel of zoom z repeated 2^(maxzoom - z) a side."""
    W, H = pyramid.win.width, pyramid.win.height
    out = np.full((H, W), np.nan)
    for key, pg in zip(drawn, pages):
        z = key[0]
        t = int(pyramid.texel(z))
        ox, oy = (int(round(v)) for v in pyramid.origin(*key))
        big = np.repeat(np.repeat(np.asarray(pg, np.float64), t, axis=0), t, axis=1)
        x0, y0, x1, y1 = (int(v) for v in pyramid.rect(*key))
        out[y0:y1, x0:x1] = big[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
    return out


# ---- test cases shared by tests/render/test_stream_*.py ------------------------------------

def random_cut(pyramid: Pyramid, rng: np.random.Generator, p_split: float = 0.6) -> list[tuple[int, int, int]]:
    """A random cut: from the minzoom tiles, split each node into its existing children with
    probability p_split (always down to at least one level below minzoom where one exists)."""
    out = []

    def visit(z, x, y):
        kids = [(z + 1, 2 * x + dx, 2 * y + dy) for dy in (0, 1) for dx in (0, 1) if pyramid.exists(z + 1, 2 * x + dx, 2 * y + dy)]
        kids = [k for k in kids if _nonempty(pyramid, k)]
        if kids and (z == pyramid.minzoom or rng.random() < p_split):
            for k in kids:
                visit(*k)
        else:
            out.append((z, x, y))

    x0, y0, x1, y1 = pyramid.ranges[0]
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            if _nonempty(pyramid, (pyramid.minzoom, x, y)):
                visit(pyramid.minzoom, x, y)
    return out


def _nonempty(p: Pyramid, key) -> bool:
    x0, y0, x1, y1 = p.rect(*key)
    return x1 > x0 and y1 > y0


def level_offset_pages(pyramid: Pyramid, drawn, rng: np.random.Generator, *, relief: float = 12.0,
                       step: float = 3.0, holes: bool = True):
    """page(z, x, y) in METRES x metres_per_texel (so frame units = these values): smooth
    random hills plus ``step`` per zoom level below maxzoom (every level border is a wall), with a
    void rectangle in some pages."""
    T = pyramid.tile_size
    pages = {}
    for key in drawn:
        z = key[0]
        yy, xx = np.mgrid[0:T, 0:T]
        a, b, c = rng.uniform(0.02, 0.2, 3)
        h = relief * (0.5 + 0.25 * np.sin(a * xx + c) * np.cos(b * yy) + 0.25 * rng.random((T, T)))
        h += step * (pyramid.maxzoom - z)
        if holes and rng.random() < 0.3:
            r0, c0 = rng.integers(0, T - 20, 2)
            h[r0:r0 + rng.integers(3, 20), c0:c0 + rng.integers(3, 20)] = np.nan
        pages[key] = (h * pyramid.metres_per_texel).astype(np.float32)
    return lambda z, x, y: pages[(z, x, y)]


def cameras_for_frame(width: float, height: float, lo: float, top: float) -> dict[str, dict]:
    """Views of a frame W x H with heights lo..top (frame units), as render_cases.cameras_for:
    oblique perspective, orthographic, grazing (low, along the set) and one inside the box."""
    span = float(max(width, height))
    c = [width / 2, height / 2, (top + lo) / 2]
    return {
        "perspective": {"projection": "perspective", "eye": [width * 1.1, -0.6 * span, top + 0.7 * span],
                        "target": c, "up": [0, 0, 1], "fovy_deg": 50},
        "ortho": {"projection": "orthographic", "eye": [-0.3 * span, -0.4 * span, top + 0.8 * span],
                  "target": c, "up": [0, 0, 1], "ortho_height": 1.1 * span},
        "grazing": {"projection": "perspective", "eye": [-4.0, height * 0.3, top + 0.02 * (top - lo) + 0.35],
                    "target": [width, height * 0.7, lo + 0.6 * (top - lo)], "up": [0, 0, 1], "fovy_deg": 40},
        "inside": {"projection": "perspective", "eye": [width * 0.3, height * 0.25, top - 0.05 * (top - lo)],
                   "target": [width * 0.8, height * 0.9, lo], "up": [0, 0, 1], "fovy_deg": 70},
    }
