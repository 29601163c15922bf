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

from server.headless import scene_params as SP
from server.headless.stream.quadtree import Pyramid
from server.headless.stream_render import neighbour_key, seam_source
from tests.render.reference import perpendicular


@dataclass
class CutHit:
    t: float
    position: tuple[float, float, float]
    node: tuple[int, int, int]
    z: int
    texel: tuple[int, int]      # (column from the west, row from the NORTH) as cast.ts reports it
    wall: bool = False          # bilinear: entered its cell more than WALL_EPS under the patch
    shift: tuple[float, float] = (0.0, 0.0)   # wrap: the offset of the period copy hit (frame units)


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
    (heights x scale), NaN void; z_floor: at or below every finite sample. wrap: a tileable set
    (docs/streaming.md "Wrap"): neighbours across the window's edge (stream_render.neighbour_key),
    the ray box the window and scene.json's wrapPeriods periods beyond every side, the ray cast in
    each period copy it crosses, nearest first, shifted by the copy's offset."""

    def __init__(self, pyramid: Pyramid, drawn, pages: np.ndarray, z_floor: float, surface: str = "voxel",
                 wrap: bool = False):
        self.p = pyramid
        self.surface = surface
        self.wrap = bool(wrap)
        self.period = (float(pyramid.win.width), float(pyramid.win.height))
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
        if self.wrap and self.surface == "bilinear" and not (
                0 <= n.origin[0] + j * n.texel < self.period[0] and 0 <= n.origin[1] + q * n.texel < self.period[1]):
            src = seam_source(self.p, n.key, j, q)          # a point outside the window: across the seam
            m = None if src is None else self.drawn_at.get(src[:3])
            if m is not None:
                return m.page[src[4]][src[3]]
        if 0 <= j < T and 0 <= q < T:
            return n.page[q][j]
        dx = -1 if j < 0 else (1 if j >= T else 0)
        dq = -1 if q < 0 else (1 if q >= T else 0)
        z, x, y = n.key
        nb = self.drawn_at.get(neighbour_key(self.p, z, x, y, dx, dq, self.wrap))      # north is y - 1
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
        """cast.ts ``heightAt``: the surface height at frame point (x, y); NaN outside the cut (wrap:
        at the point's period copy in the window)."""
        x, y = self.wrap_point(x, y)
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
        return self.trace(o, d).first

    # ---- the general cast (stream.fragment.glsl castCut): occluders, penumbra, classic ----------

    @property
    def root_rect(self):
        """The rectangle of the node table's root (build_cut: the lowest common ancestor of the drawn
        nodes, clipped to the window)."""
        if not hasattr(self, "_root_rect"):
            keys = list(self.drawn_at)
            z = min(k[0] for k in keys)
            while True:
                anc = {(z, k[1] >> (k[0] - z), k[2] >> (k[0] - z)) for k in keys}
                if len(anc) == 1:
                    break
                z -= 1
            self._root_rect = self.p.rect(*anc.pop())
        return self._root_rect

    @property
    def top(self) -> float:
        """The root's bound: the largest bound of the drawn nodes."""
        return max(n.bound for n in self.drawn_at.values())

    @property
    def box_rect(self):
        """The ray box's x, y extent: the root's rectangle; wrap: the window and wrapPeriods periods
        beyond every side (scene_params.ray_box)."""
        if not self.wrap:
            return self.root_rect
        lo, hi = SP.ray_box(0.0, 1.0, self.period, wrap_size=self.period)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def wrap_point(self, x: float, y: float) -> tuple[float, float]:
        """wrapPoint(): wrap, the point's period copy in the window; else (x, y)."""
        if not self.wrap:
            return x, y
        W, H = self.period
        x, y = x - math.floor(x / W) * W, y - math.floor(y / H) * H
        return (0.0 if x >= W else x), (0.0 if y >= H else y)

    def root_slab(self, o, d, z_top: float | None = None):
        """(t0, t1) of the ray in the ray box (box_rect) x [z_floor, z_top (default: the root's bound)]."""
        x0, y0, x1, y1 = self.box_rect
        top = self.top if z_top is None else z_top
        return _slab(o, d, (x0, y0, self.z_floor - 1e-6), (x1, y1, top + 1e-6))

    def trace(self, o, d, *, t_max: float = math.inf, want: int = 1, penumbra: tuple[float, float] | None = None,
              classic: bool = False, classic_steps: int | None = None) -> "Trace":
        """castCut: the ray over (0, t_max]: the first occluder, the occluding cells met (up to
        ``want``), and with ``penumbra`` = (k, min_t) the min over the cells crossed above the
        surface of k * clearance / (the cell's exit t) for cells ending after min_t (node boxes up
        to the root's bound for such rays, so every cell the ray crosses in the root's box counts).
        classic: the fixed-step march (samples at t_root + i * texel / max|d| in each drawn node,
        t_root the ray's entry into the root's box), ``classic_steps`` samples at most. wrap: over
        the period copies the ray crosses in the ray box, nearest first (a 2-D DDA over copies),
        each copy's stretch [t, te] cast with the origin shifted by the copy's offset; classic's
        t_root is the ray box's entry."""
        o = [float(v) for v in o]
        d = [float(v) for v in d]
        st = Trace(want=want, pen=penumbra, samples=math.inf if classic_steps is None else classic_steps)
        rs = self.root_slab(o, d)
        if rs is None or rs[0] > min(rs[1], t_max):
            return st
        st.t_root = rs[0]
        st.classic = classic
        st.t_max = t_max
        if not self.wrap:
            self._trace_visit(self.roots, o, d, st)
        else:
            self._trace_copies(o, d, rs[0], min(rs[1], t_max), st)
        if st.first is not None:
            th = st.first.t
            st.first.position = (o[0] + d[0] * th, o[1] + d[1] * th, o[2] + d[2] * th)
        return st

    def _trace_copies(self, o, d, t_in: float, t_out: float, st) -> None:
        W, H = self.period
        bx0, by0, bx1, by1 = self.box_rect
        cmin = (math.floor(bx0 / W), math.floor(by0 / H))
        cmax = (math.ceil(bx1 / W) - 1, math.ceil(by1 / H) - 1)
        c = [min(cmax[k], max(cmin[k], math.floor((o[k] + d[k] * t_in) / (W, H)[k]))) for k in range(2)]
        stp = [1 if d[k] > 0 else -1 for k in range(2)]
        t = t_in
        while True:
            te = [((c[k] + max(stp[k], 0)) * (W, H)[k] - o[k]) / d[k] if d[k] != 0 else math.inf for k in range(2)]
            t_end = min(te[0], te[1], t_out)
            shift = (c[0] * W, c[1] * H)
            if t_end >= t:
                st.t_min, st.t_max, st.shift = t, t_end, shift
                if self._trace_visit(self.roots, [o[0] - shift[0], o[1] - shift[1], o[2]], d, st):
                    return
            if t_end >= t_out:
                return
            k = 0 if te[0] < te[1] else 1
            c[k] += stp[k]
            t = max(t, t_end)
            if not (cmin[k] <= c[k] <= cmax[k]):
                return

    def _trace_visit(self, nodes, o, d, st) -> bool:
        entered = []
        top = self.top
        for n in nodes:
            if not n.bound > -math.inf:
                continue
            x0, y0, x1, y1 = n.rect
            s = _slab(o, d, (x0, y0, self.z_floor - 1e-6), (x1, y1, (top if st.pen else n.bound) + 1e-6))
            if s is None:
                continue
            s = (max(s[0], st.t_min), min(s[1], st.t_max))
            if s[0] > s[1]:
                continue
            entered.append((s[0], s[1], n))
        entered.sort(key=lambda e: e[0])
        for t0, t1, n in entered:
            if n.page is None:
                stop = self._trace_visit(n.kids, o, d, st)
            elif st.classic:
                stop = self._march(n, o, d, t0, t1, st)
            else:
                stop = self._walk_all(n, o, d, t0, t1, st)
            if stop:
                return True
        return False

    def _march(self, n: _Node, o, d, t_enter, t_exit, st) -> bool:
        T = self.p.tile_size
        ts = n.texel
        ox, oy = n.origin
        j0, j1, q0, q1 = n.cells
        dt = ts / max(abs(d[0]), abs(d[1]), abs(d[2]))
        i = max(math.ceil((t_enter - st.t_root) / dt), 0)
        while True:
            t = st.t_root + i * dt
            i += 1
            if t > t_exit:
                return False
            if st.samples <= 0:
                st.exhausted = True
                return True
            st.samples -= 1
            p = (o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t)
            u, v = (p[0] - ox) / ts, (p[1] - oy) / ts
            j, q = min(j1, max(j0, math.floor(u))), min(q1, max(q0, math.floor(v)))
            if self.surface == "voxel":
                s = self._sample(n, j, q)
            else:
                fx, fy = u - j, v - q
                a, b = self._sample(n, j, q), self._sample(n, j + 1, q)
                c, e = self._sample(n, j, q + 1), self._sample(n, j + 1, q + 1)
                s = (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + e * fx) * fy   # NaN if any is
            if s == s and p[2] < s and st.occluder(t, n, (j, T - 1 - q)):
                return True

    def _walk_all(self, n: _Node, o, d, t_enter, t_exit, st) -> bool:
        """walk() of the shader: every cell from t_enter to t_exit; True when the cast may stop."""
        T = self.p.tile_size
        t = n.texel
        ox, oy = n.origin
        j0, j1, q0, q1 = n.cells
        j = min(j1, max(j0, math.floor((o[0] + d[0] * t_enter - ox) / t)))
        q = min(q1, max(q0, math.floor((o[1] + d[1] * t_enter - oy) / t)))
        sx = 1 if d[0] > 0 else -1
        sy = 1 if d[1] > 0 else -1
        t0 = t_enter
        bil = self.surface == "bilinear"
        while True:
            tmx = (ox + (j + (1 if d[0] > 0 else 0)) * t - o[0]) / d[0] if d[0] != 0 else math.inf
            tmy = (oy + (q + (1 if d[1] > 0 else 0)) * t - o[1]) / d[1] if d[1] != 0 else math.inf
            t1 = min(tmx, tmy, t_exit)
            if t1 >= t0:
                z0 = o[2] + d[2] * t0
                texel = (j, T - 1 - q)
                if not bil:
                    h = n.page[q][j]
                    if h == h:
                        z1 = o[2] + d[2] * t1
                        if z0 <= h:
                            if st.occluder(t0, n, texel):
                                return True
                        elif z1 <= h:
                            if st.occluder((h - o[2]) / d[2], n, texel):
                                return True
                        elif st.pen:
                            st.soften(min(z0, z1) - h, t1)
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
                        L = t1 - t0
                        ds = 0.0 if c <= 0 else _first_non_positive(a, b, c, L)
                        if ds is not None:
                            if st.occluder(t0 + ds, n, texel, c < -WALL_EPS):
                                return True
                        elif st.pen:
                            clr = min(c, (a * L + b) * L + c)
                            sv = -b / (2 * a) if a > 0 else -1.0
                            if 0 < sv < L:
                                clr = min(clr, (a * sv + b) * sv + c)
                            st.soften(clr, t1)
                if st.pen and st.penumbra <= 0:
                    return True
            if t1 >= t_exit:
                return False
            if tmx < tmy:
                j += sx
                t0 = tmx
            else:
                q += sy
                t0 = tmy
            if j < j0 or j > j1 or q < q0 or q > q1:
                return False

    def hit_cell(self, hit: CutHit):
        """Where a hit lies in its drawn node: (node, j, q, texel, (ox, oy) the page corner, (x, y, z)
        the hit in its period copy (wrap: minus hit.shift, as shade() does)); j, q its cell, q from
        the page's south row."""
        n = self.drawn_at[hit.node]
        T = self.p.tile_size
        x, y, z = hit.position
        return (n, hit.texel[0], T - 1 - hit.texel[1], n.texel, self.p.origin(*hit.node),
                (x - hit.shift[0], y - hit.shift[1], z))

    def normal_at(self, hit: CutHit) -> tuple[np.ndarray, bool]:
        """normalAt() of stream.fragment.glsl at a hit, and whether a float32 shader may pick
        another face (voxel: the two nearest faces within 1e-3 of a texel)."""
        n, j, q, ts, (ox, oy), (x, y, z) = self.hit_cell(hit)
        if self.surface == "voxel":
            fx, fy = (x - ox) / ts - j, (y - oy) / ts - q
            cands = [(abs(z - self._sample(n, j, q)) / ts, (0, 0, 1)), (fx, (-1, 0, 0)), (1 - fx, (1, 0, 0)),
                     (fy, (0, -1, 0)), (1 - fy, (0, 1, 0))]
            best = min(cands, key=lambda c: c[0])          # the first of equals, as the shader's strict <
            ties = sorted(c[0] for c in cands)
            return np.array(best[1], float), ties[1] - ties[0] < 1e-3
        from tests.render.normal_reference import smooth_normal   # the smooth bilinear normal (issue 15)

        return smooth_normal(self, hit), False

    def entry_face_normal(self, o, d) -> np.ndarray:
        """entryFaceNormal(): the outward normal of the ray box's face (the root's box) the ray enters
        through (the axis of the latest entry), and whether another face's entry is within 1e-5."""
        x0, y0, x1, y1 = self.root_rect
        lo, hi = (x0, y0, self.z_floor - 1e-6), (x1, y1, self.top + 1e-6)
        e = [min((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]) if d[k] != 0 else -math.inf for k in range(3)]
        n = np.zeros(3)
        k = 2 if (e[2] >= e[0] and e[2] >= e[1]) else (0 if e[0] >= e[1] else 1)
        n[k] = -1.0 if d[k] > 0 else 1.0
        a, b = sorted(e)[1:]
        return n, b - a <= 1e-5 * max(1.0, abs(b))

    def wall_normal(self, o, d, hit: CutHit) -> np.ndarray:
        """wallNormal(): the outward normal of the side of the hit's cell (clipped to its node's
        rectangle) that the ray entered through (the axis crossed last), and whether the other axis
        is crossed within 1e-5 of it."""
        n = self.drawn_at[hit.node]
        T = self.p.tile_size
        j, q = hit.texel[0], T - 1 - hit.texel[1]
        ts = n.texel
        ox, oy = n.origin
        x0, y0, x1, y1 = n.rect
        lo = (max(ox + j * ts, x0), max(oy + q * ts, y0))
        hi = (min(ox + (j + 1) * ts, x1), min(oy + (q + 1) * ts, y1))
        side = [(lo[k] if d[k] > 0 else hi[k]) + hit.shift[k] for k in range(2)]
        t = [(side[k] - o[k]) / d[k] if d[k] != 0 else -math.inf for k in range(2)]
        v = np.zeros(3)
        k = 0 if t[0] >= t[1] else 1
        v[k] = -1.0 if d[k] > 0 else 1.0
        return v, abs(t[0] - t[1]) <= 1e-5 * max(1.0, abs(hit.t))

    def hit_normal(self, o, d, hit: CutHit) -> tuple[np.ndarray, bool, str]:
        """hitNormal() of stream.fragment.glsl: (normal, tie, kind). kind "entry": a hit at the ray
        box's entry (t0 > 0; the box's face normal); "wall": a bilinear hit that came in under the
        patch (the side's normal); "surface": normal_at (tie as normal_at's). An entry or wall hit is
        a tie where the ray's entry t lies within 1e-5 (relative) of another face's."""
        o = [float(v) for v in o]
        d = [float(v) for v in d]
        rs = self.root_slab(o, d)
        if rs is not None and rs[0] > 0 and hit.t <= rs[0]:
            return (*self.entry_face_normal(o, d), "entry")
        if self.surface == "bilinear" and hit.wall and (rs is None or hit.t > rs[0]):
            return (*self.wall_normal(o, d, hit), "wall")
        n, tie = self.normal_at(hit)
        return n, tie, "surface"

    def bed_at(self, x: float, y: float) -> bool:
        """bedAt(): a drawn cell with a surface under (x, y) (water lies only there)."""
        return bool(self.height_at(x, y) == self.height_at(x, y))


SHADOW_OFFSET = 1.0e-3     # frame units along the normal (the shader's SHADOW_OFFSET)
WALL_EPS = 1.0e-3          # frame units under its patch at its cell's entry that make a bilinear hit a wall hit


class Trace:
    """What one castCut found: first (CutHit or None), occluders, penumbra, exhausted."""

    def __init__(self, want: int = 1, pen: tuple[float, float] | None = None, samples: float = math.inf):
        self.want, self.pen, self.samples = want, pen, samples
        self.first: CutHit | None = None
        self.occluders = 0
        self.penumbra = 1.0
        self.exhausted = False
        self.t_root = 0.0
        self.t_min = 0.0
        self.t_max = math.inf
        self.shift = (0.0, 0.0)     # the period copy being cast (wrap)
        self.classic = False

    def occluder(self, th: float, n: _Node, texel, wall: bool = False) -> bool:
        if self.occluders == 0:
            self.first = CutHit(th, None, n.key, n.key[0], texel, wall, self.shift)
        self.occluders += 1
        return self.occluders >= self.want

    def soften(self, clr: float, tb: float) -> None:
        k, min_t = self.pen
        if tb > min_t:
            self.penumbra = min(self.penumbra, k * max(clr, 0.0) / tb)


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


def light_at(caster: CutCaster, p, normal, *, kind: str, light, shadows: str, translucency: float = 0.2,
             penumbra_k: float = 8.0, penumbra_min_t: float = 2.0, classic: bool = False,
             delta: float = 1e-3) -> tuple[float, bool]:
    """lightVisibility() of stream.fragment.glsl at hit point p with shading normal ``normal``: the
    shadow ray from p + normal * SHADOW_OFFSET towards the sun (kind "sun", light a unit direction)
    or up to the point light (kind "point", light its position), cast through the cut (hard: 0 / 1;
    translucent: 1 - occluders x translucency; penumbra: 0 on a hit, else the penumbra; classic has
    no penumbra: hard). Returns (visibility, ambiguous): ambiguous when a +-delta sideways nudge of
    the shadow ray's origin changes the answer by more than 1e-9 (hard / translucent) or 0.02."""
    p = np.asarray(p, np.float64)
    if kind == "point":
        dl = np.asarray(light, np.float64) - p
        tl = float(np.linalg.norm(dl))
        L = dl / max(tl, 1e-20)
    else:
        L = np.asarray(light, np.float64)
        tl = math.inf
    o = p + np.asarray(normal, np.float64) * SHADOW_OFFSET
    e = perpendicular(L[None])[0]
    out = []
    for shift in (0.0, delta, -delta):
        oo = o + e * shift
        if shadows == "hard" or (shadows == "penumbra" and classic):
            v = 0.0 if caster.trace(oo, L, t_max=tl, classic=classic).first is not None else 1.0
        elif shadows == "translucent":
            want = math.ceil(1.0 / max(translucency, 1e-3))
            r = caster.trace(oo, L, t_max=tl, want=want, classic=classic)
            v = max(0.0, 1.0 - r.occluders * translucency)
        elif shadows == "penumbra":
            r = caster.trace(oo, L, t_max=tl, penumbra=(penumbra_k, penumbra_min_t))
            v = 0.0 if r.first is not None else min(1.0, max(0.0, r.penumbra))
        else:
            v = 1.0
        out.append(v)
    tol = 0.02 if shadows == "penumbra" and not classic else 1e-9
    return out[0], abs(out[1] - out[0]) > tol or abs(out[2] - out[0]) > tol


def water_at(caster: CutCaster, o, d, hit_t: float | None, level: float) -> float | None:
    """main()'s water test: the ray parameter where the ray meets the plane z = level inside the
    root's rectangle x [z_floor, max(its bound, level)], before the terrain (hit_t; None: a
    miss) and over a bed; None where it does not."""
    if not (o[2] > level and d[2] < 0):
        return None
    tb = caster.root_slab(o, d, max(caster.top, level))
    if tb is None:
        return None
    t = (level - o[2]) / d[2]
    if not (tb[0] <= t <= tb[1]) or (hit_t is not None and not t < hit_t):
        return None
    return t if caster.bed_at(o[0] + d[0] * t, o[1] + d[1] * t) else None


def reflected_ray(o, d, tw: float) -> tuple[np.ndarray, np.ndarray]:
    """The reflected ray at the water point o + d tw: origin SHADOW_OFFSET above it, d mirrored in z."""
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    return o + d * tw + np.array([0.0, 0.0, SHADOW_OFFSET]), d * np.array([1.0, 1.0, -1.0])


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
