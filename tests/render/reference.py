"""CPU reference ray caster in numpy (float64), vectorised over rays: the referee of the shader.

Frames: heightfield space, texels (x = column, y = row with row 0 = south, z up). ``heights`` is
the texture-order array the shader saw (``RenderResult.heights`` / the dump's ``heights``), NaN
for void. Surface models as in the retired single-texture program (stream.fragment.glsl draws them per page):
- voxel: cell (i, j) is the column [j, j+1] x [i, i+1] x (-inf, H(i, j)];
- bilinear: samples at grid points (x = j, y = i), the cell [j, j+1] x [i, i+1] is the bilinear
  patch of its four corners; a ray hits where z_ray <= h(x, y) first holds (solid below).
The traversal is a plain 2-D DDA (every cell the ray crosses, in order); nothing here looks at
the max-mip chain, so a wrong chain or a skipped cell in the shader shows as a mismatch.

The renderer draws an array in the stream frame (server/headless/array_cut.py: bilinear samples at
texel centres x = j + 0.5, the window [0, cols] x [0, rows] with its outer half-texel ring the
clamped edge samples). ``stream_frame`` maps these functions onto it: voxel is the same frame;
bilinear traces the edge-padded array (one clamped sample more on every side) with every point
shifted by +1/2 texel in x and y (wrap: the array itself, shifted by -1/2). Used only by the tests
(tests/render).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SHADOW_OFFSET = 1.0e-3


def leaf_cells(shape: tuple[int, int], surface: str, wrap: bool) -> tuple[int, int]:
    """Leaf cells (x, y) of a rows x cols map per surface model: voxel one per sample (cols, rows);
    bilinear one patch between four samples (cols - 1, rows - 1, at least 0); wrap (tileable): the
    last patch joins the last column to the first, so (cols, rows) for either surface."""
    rows, cols = shape
    if wrap or surface == "voxel":
        return cols, rows
    return max(cols - 1, 0), max(rows - 1, 0)


@dataclass
class Trace:
    """Per ray: the first occluder and what was met on the way."""

    hit: np.ndarray        # bool (N,)
    t: np.ndarray          # float64 (N,), NaN on a miss
    cell: np.ndarray       # int64 (N, 2) leaf cell (x, y) of the first hit (unwrapped)
    occluders: np.ndarray  # int64 (N,): occluding cells met (up to ``want``)
    penumbra: np.ndarray   # float64 (N,): min over leaves of k * clearance / t (1 when none)


def box_interval(box_min, box_max, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t0, t1) of each ray inside the box, t0 clipped at 0 (empty where t0 > t1)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.abs(d) < 1e-30, np.copysign(1e30, np.where(d == 0, 1.0, d)), 1.0 / np.where(d == 0, 1.0, d))
        ta = (np.asarray(box_min) - o) * inv
        tb = (np.asarray(box_max) - o) * inv
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    return np.maximum(lo.max(axis=1), 0.0), hi.min(axis=1)


def _corners(h: np.ndarray, cell: np.ndarray, wrap: bool):
    rows, cols = h.shape
    out = []
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        x, y = cell[:, 0] + dx, cell[:, 1] + dy
        if wrap:
            x, y = np.mod(x, cols), np.mod(y, rows)
        else:
            x, y = np.clip(x, 0, cols - 1), np.clip(y, 0, rows - 1)
        out.append(h[y, x])
    return out


def leaf_test(h: np.ndarray, surface: str, wrap: bool, o, d, cell, ta, tb):
    """Exact test of each ray in its leaf cell over [ta, tb]: (hit, t_hit, clearance).

    clearance: the least height of the ray above the surface over [ta, tb] where there is no hit
    (NaN over a hole or on a hit).
    """
    if surface == "voxel":
        hv = _corners(h, cell, wrap)[0]
        valid = np.isfinite(hv)
        za = o[:, 2] + d[:, 2] * ta
        zb = o[:, 2] + d[:, 2] * tb
        wall = valid & (za <= hv)
        top = valid & ~wall & (zb <= hv)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.clip((hv - o[:, 2]) / d[:, 2], ta, tb)
        th = np.where(wall, ta, np.where(top, tt, np.nan))
        hit = wall | top
        return hit, th, np.where(valid & ~hit, np.minimum(za, zb) - hv, np.nan)
    h00, h10, h01, h11 = _corners(h, cell, wrap)
    valid = np.isfinite(h00) & np.isfinite(h10) & np.isfinite(h01) & np.isfinite(h11)
    pa = o + d * ta[:, None]
    u0, v0 = pa[:, 0] - cell[:, 0], pa[:, 1] - cell[:, 1]
    b, c, e = h10 - h00, h01 - h00, h00 - h10 - h01 + h11
    du, dv = d[:, 0], d[:, 1]
    A = -e * du * dv
    B = d[:, 2] - (b * du + c * dv + e * (u0 * dv + v0 * du))
    C = pa[:, 2] - (h00 + b * u0 + c * v0 + e * u0 * v0)
    L = tb - ta
    below = valid & (C <= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = np.where(B < 0, -C / B, -1.0)
        D = B * B - 4 * A * C
        sq = np.sqrt(np.maximum(D, 0.0))
        q = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1 = q / A
        r2 = np.where(q != 0, C / q, -1.0)
        lo, hi = np.minimum(r1, r2), np.maximum(r1, r2)
        quad = np.where(D >= 0, np.where(lo > 0, lo, hi), -1.0)
    s = np.where(A == 0, lin, quad)
    cross = valid & ~below & (s > 0) & (s <= L)
    th = np.where(below, ta, np.where(cross, ta + s, np.nan))
    hit = below | cross
    clr = np.minimum(C, (A * L + B) * L + C)
    with np.errstate(divide="ignore", invalid="ignore"):
        sv = np.where(A > 0, -B / (2 * A), -1.0)
    inner = (sv > 0) & (sv < L)
    clr = np.where(inner, np.minimum(clr, (A * sv + B) * sv + C), clr)
    return hit, th, np.where(valid & ~hit, clr, np.nan)


def trace(heights: np.ndarray, surface: str, o: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray,
          *, wrap: bool = False, want: int = 1, penumbra_k: float | None = None,
          penumbra_min_t: float = 1.0) -> Trace:
    """DDA every ray over [t0, t1] (arrays (N,3), (N,3), (N,), (N,)), float64."""
    h = np.asarray(heights, dtype=np.float64)
    o = np.asarray(o, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(d, dtype=np.float64).reshape(-1, 3)
    t0 = np.asarray(t0, dtype=np.float64).ravel().copy()
    t1 = np.asarray(t1, dtype=np.float64).ravel()
    n = o.shape[0]
    cx, cy = leaf_cells(h.shape, surface, wrap)
    res = Trace(np.zeros(n, bool), np.full(n, np.nan), np.zeros((n, 2), np.int64),
                np.zeros(n, np.int64), np.ones(n))
    if cx == 0 or cy == 0:
        return res
    p = o + d * t0[:, None]
    cell = np.floor(p[:, :2]).astype(np.int64)
    if not wrap:
        cell = np.clip(cell, 0, [cx - 1, cy - 1])
    stp = np.where(d[:, :2] >= 0, 1, -1)
    t = t0
    idx = np.nonzero(t0 <= t1)[0]
    while idx.size:
        oi, di, ci, ti = o[idx], d[idx], cell[idx], t[idx]
        bnd = (ci + np.maximum(stp[idx], 0)).astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            tm = np.where(np.abs(di[:, :2]) < 1e-30, 1e30, (bnd - oi[:, :2]) / di[:, :2])
        tn = np.maximum(np.minimum(tm.min(axis=1), t1[idx]), ti)
        hit, th, clr = leaf_test(h, surface, wrap, oi, di, ci, ti, tn)
        first = hit & (res.occluders[idx] == 0)
        res.hit[idx[first]] = True
        res.t[idx[first]] = th[first]
        res.cell[idx[first]] = ci[first]
        res.occluders[idx[hit]] += 1
        done = res.occluders[idx] >= want
        if penumbra_k is not None:
            ok = ~hit & (tn > penumbra_min_t) & np.isfinite(clr)
            with np.errstate(divide="ignore", invalid="ignore"):
                val = penumbra_k * np.maximum(clr, 0.0) / tn
            res.penumbra[idx[ok]] = np.minimum(res.penumbra[idx[ok]], val[ok])
            done |= res.penumbra[idx] <= 0
        done |= tn >= t1[idx]
        stepx = tm[:, 0] < tm[:, 1]
        ci = ci.copy()
        ci[stepx, 0] += stp[idx[stepx], 0]
        ci[~stepx, 1] += stp[idx[~stepx], 1]
        cell[idx] = ci
        t[idx] = tn
        if not wrap:
            done |= (ci[:, 0] < 0) | (ci[:, 1] < 0) | (ci[:, 0] >= cx) | (ci[:, 1] >= cy)
        idx = idx[~done]
    return res


def normals(heights: np.ndarray, surface: str, wrap: bool, p: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """Surface normals at hit points p (N,3) in leaf cells (N,2), as normalAt() in the shader."""
    h = np.asarray(heights, dtype=np.float64)
    if surface == "bilinear":
        h00, h10, h01, h11 = _corners(h, cell, wrap)
        f = np.clip(p[:, :2] - cell, 0, 1)
        e = h00 - h10 - h01 + h11
        dx = (h10 - h00) + e * f[:, 1]
        dy = (h01 - h00) + e * f[:, 0]
        nv = np.stack([-dx, -dy, np.ones_like(dx)], axis=1)
        return nv / np.linalg.norm(nv, axis=1, keepdims=True)
    hv = _corners(h, cell, wrap)[0]
    f = p[:, :2] - cell
    dist = np.stack([np.abs(p[:, 2] - hv), f[:, 0], 1 - f[:, 0], f[:, 1], 1 - f[:, 1]], axis=1)
    faces = np.array([[0, 0, 1], [-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0]], np.float64)
    return faces[np.argmin(dist, axis=1)]


def entry_face_normals(box_min, box_max, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Outward normal (N,3) of the box face each ray enters through (as entryFaceNormal())."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.abs(d) < 1e-30, np.copysign(1e30, np.where(d == 0, 1.0, d)), 1.0 / np.where(d == 0, 1.0, d))
        lo = np.minimum((np.asarray(box_min) - o) * inv, (np.asarray(box_max) - o) * inv)
    axis = np.where((lo[:, 2] >= lo[:, 0]) & (lo[:, 2] >= lo[:, 1]), 2, np.where(lo[:, 0] >= lo[:, 1], 0, 1))
    n = np.zeros_like(o, dtype=np.float64)
    rows = np.arange(o.shape[0])
    n[rows, axis] = np.where(d[rows, axis] > 0, -1.0, 1.0)
    return n


WALL_EPS = 1e-3   # as in _stream_cast.glsl: texels below its patch that make a bilinear hit a wall hit


def wall_normals(heights: np.ndarray, wrap: bool, o: np.ndarray, d: np.ndarray, t: np.ndarray,
                 cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear hits on the side of their cell the ray entered through and below the patch there
    (the ray came up through a void cell's open side: a wall of the solid terrain), as wallNormal():
    (mask (N,), outward normals of those sides (N,3))."""
    h = np.asarray(heights, dtype=np.float64)
    p = o + d * t[:, None]
    h00, h10, h01, h11 = _corners(h, cell, wrap)
    f = np.clip(p[:, :2] - cell, 0, 1)
    z = (h00 * (1 - f[:, 0]) + h10 * f[:, 0]) * (1 - f[:, 1]) + (h01 * (1 - f[:, 0]) + h11 * f[:, 0]) * f[:, 1]
    below = z - p[:, 2] > WALL_EPS
    side = cell + np.where(d[:, :2] > 0, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(np.abs(d[:, :2]) < 1e-30, -1e30, (side - o[:, :2]) / np.where(d[:, :2] == 0, 1.0, d[:, :2]))
    on_side = np.abs(t - ts.max(axis=1)) <= 1e-4 * np.maximum(1.0, t)
    n = np.zeros_like(p)
    xs = ts[:, 0] >= ts[:, 1]
    n[xs, 0] = np.where(d[xs, 0] > 0, -1.0, 1.0)
    n[~xs, 1] = np.where(d[~xs, 1] > 0, -1.0, 1.0)
    return below & on_side, n


def hit_normals(heights: np.ndarray, surface: str, wrap: bool, o: np.ndarray, d: np.ndarray, t: np.ndarray,
                cell: np.ndarray, box_min, box_max) -> np.ndarray:
    """Shading normals of hits at o + d t (as hitNormal()): a hit at the box entry (t0 > 0) lies on
    the box's cut face (the ray was inside the terrain when it entered) and takes that face's
    normal; a bilinear hit on a wall seen through a void (wall_normals()) the wall's; any other
    hit the surface's (normals())."""
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    p = o + d * t[:, None]
    n = normals(heights, surface, wrap, p, cell)
    if surface == "bilinear" and len(t):
        wall, wn = wall_normals(heights, wrap, o, d, t, cell)
        n[wall] = wn[wall]
    t0, _ = box_interval(box_min, box_max, o, d)
    entry = (t0 > 0) & (t <= t0 + 1e-6 * np.maximum(1.0, t0))   # at the entry up to float64 rounding
    n[entry] = entry_face_normals(box_min, box_max, o[entry], d[entry])
    return n


def bed_exists(heights: np.ndarray, surface: str, wrap: bool, p: np.ndarray) -> np.ndarray:
    """Whether a surface exists under each point p (N,3) (as bedAt()): water lies only there."""
    h = np.asarray(heights, dtype=np.float64)
    cx, cy = leaf_cells(h.shape, surface, wrap)
    c = np.floor(p[:, :2]).astype(np.int64)
    inside = np.ones(p.shape[0], bool)
    if not wrap:
        inside = (c[:, 0] >= 0) & (c[:, 1] >= 0) & (c[:, 0] <= cx) & (c[:, 1] <= cy)
        c = np.minimum(np.maximum(c, 0), [max(cx - 1, 0), max(cy - 1, 0)])
    corners = _corners(h, c, wrap)
    if surface == "voxel":
        corners = corners[:1]
    ok = inside
    for v in corners:
        ok = ok & np.isfinite(v)
    return ok


def perpendicular(d: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each direction (a generic one, for perturbation tests)."""
    g = np.array([0.5773, -0.6214, 0.7801])
    e = g - d * (d @ g)[:, None]
    bad = np.linalg.norm(e, axis=1) < 1e-6
    e[bad] = np.cross(d[bad], [1.0, 0.0, 0.0])
    return e / np.linalg.norm(e, axis=1, keepdims=True)


@dataclass
class ViewReference:
    """Reference results for the view rays of a dump (flattened to N = H * W)."""

    hit: np.ndarray
    t: np.ndarray
    position: np.ndarray
    cell: np.ndarray
    ambiguous: np.ndarray  # a perturbation of the origin by +-delta (perpendicular) changes the answer
    water: np.ndarray


def view_reference(heights, surface: str, origin, direction, box_min, box_max, *, wrap: bool = False,
                   delta: float = 2e-4, water_level: float | None = None) -> ViewReference:
    """Trace the view rays of a dump; flag rays whose answer changes under a +-delta nudge."""
    o = np.asarray(origin, np.float64).reshape(-1, 3)
    d = np.asarray(direction, np.float64).reshape(-1, 3)
    results = []
    e = perpendicular(d)
    for shift in (0.0, delta, -delta):
        oo = o + e * shift
        t0, t1 = box_interval(box_min, box_max, oo, d)
        results.append(trace(heights, surface, oo, d, t0, t1, wrap=wrap))
    base = results[0]
    pos = o + d * base.t[:, None]
    amb = np.zeros(o.shape[0], bool)
    for r in results[1:]:
        amb |= r.hit != base.hit
        both = r.hit & base.hit
        p2 = o + d * r.t[:, None]
        amb[both] |= np.linalg.norm(p2[both] - pos[both], axis=1) > 0.05
    water = np.zeros(o.shape[0], bool)
    if water_level is not None:
        t0, t1 = box_interval(box_min, box_max, o, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            tw = (water_level - o[:, 2]) / d[:, 2]
        water = (o[:, 2] > water_level) & (d[:, 2] < 0) & (t0 <= t1) & (tw >= t0) & (tw <= t1) \
            & (~base.hit | (tw < base.t))
        pw = o + d * np.where(water, tw, 0.0)[:, None]
        water &= bed_exists(heights, surface, wrap, pw)   # voids are holes: no water over them
    return ViewReference(base.hit, base.t, pos, base.cell, amb, water)


def light_reference(heights, surface: str, p: np.ndarray, cell: np.ndarray, box_min, box_max, *,
                    kind: str, light: np.ndarray, shadows: str, wrap: bool = False,
                    translucency: float = 0.2, penumbra_k: float = 8.0, penumbra_min_t: float = 1.0,
                    delta: float = 2e-4, normal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Light visibility at hit points (as lightVisibility() in the shader) and an ambiguity flag.

    A point is ambiguous when moving its shadow ray's origin by +-delta (perpendicular) changes
    the (hard / translucent) answer. normal: the shading normals (N,3) at p (default normals(); pass
    hit_normals() for view hits, whose box-entry hits take the box face's normal as in the shader).
    """
    p = np.asarray(p, np.float64)
    nrm = normals(heights, surface, wrap, p, cell) if normal is None else np.asarray(normal, np.float64)
    if kind == "point":
        dl = np.asarray(light, np.float64) - p
        tl = np.linalg.norm(dl, axis=1)
        L = dl / np.maximum(tl, 1e-20)[:, None]
    else:
        L = np.broadcast_to(np.asarray(light, np.float64), p.shape).copy()
        tl = np.full(p.shape[0], 1e30)
    o = p + nrm * SHADOW_OFFSET
    e = perpendicular(L)
    out = []
    for shift in (0.0, delta, -delta):
        oo = o + e * shift
        t0, t1 = box_interval(box_min, box_max, oo, L)
        t1 = np.minimum(t1, tl)
        if shadows == "hard":
            r = trace(heights, surface, oo, L, t0, t1, wrap=wrap)
            v = np.where(r.hit, 0.0, 1.0)
        elif shadows == "translucent":
            want = int(np.ceil(1.0 / max(translucency, 1e-3)))
            r = trace(heights, surface, oo, L, t0, t1, wrap=wrap, want=want)
            v = np.maximum(0.0, 1.0 - r.occluders * translucency)
        else:
            r = trace(heights, surface, oo, L, t0, t1, wrap=wrap, penumbra_k=penumbra_k,
                      penumbra_min_t=penumbra_min_t)
            v = np.where(r.hit, 0.0, np.clip(r.penumbra, 0, 1))
        v = np.where(t0 <= t1, v, 1.0)
        out.append(v)
    amb = (np.abs(out[1] - out[0]) > 1e-9) | (np.abs(out[2] - out[0]) > 1e-9)
    return out[0], amb


@dataclass
class StreamFrame:
    """This module's functions in the stream frame of an array as render.render draws it
    (points, origins, boxes and a point light's position in that frame; t and directions are the
    same in both). ``heights`` is what the DDA traces (bilinear: the edge-padded array) and
    ``shift`` what is added to a stream-frame point to get its place there; the ``cell`` of a
    ViewReference is a cell of ``heights`` (pass it back to these methods)."""

    heights: np.ndarray
    surface: str
    wrap: bool
    shift: np.ndarray
    box_min: np.ndarray     # the box, reference frame
    box_max: np.ndarray

    def _p(self, p) -> np.ndarray:
        return np.asarray(p, np.float64).reshape(-1, 3) + self.shift

    def box_interval(self, o, d):
        return box_interval(self.box_min, self.box_max, self._p(o), np.asarray(d, np.float64).reshape(-1, 3))

    def view(self, origin, direction, *, delta: float = 2e-4, water_level: float | None = None) -> ViewReference:
        v = view_reference(self.heights, self.surface, self._p(origin), direction, self.box_min, self.box_max,
                           wrap=self.wrap, delta=delta, water_level=water_level)
        v.position = v.position - self.shift
        return v

    def hit_normals(self, o, d, t, cell) -> np.ndarray:
        """hit_normals, the bilinear surface's normal the smooth one the stream program shades with
        (normal_reference.grid_normals over ``heights``; box-entry and wall hits as hit_normals)."""
        o, d = self._p(o), np.asarray(d, np.float64).reshape(-1, 3)
        t = np.asarray(t, np.float64)
        n = hit_normals(self.heights, self.surface, self.wrap, o, d, t, cell, self.box_min, self.box_max)
        if self.surface == "bilinear" and len(t):
            from tests.render.normal_reference import grid_normals

            wall, _ = wall_normals(self.heights, self.wrap, o, d, t, cell)
            t0, _ = box_interval(self.box_min, self.box_max, o, d)
            surf = ~wall & ~((t0 > 0) & (t <= t0 + 1e-6 * np.maximum(1.0, t0)))
            n[surf] = grid_normals(self.heights, self.wrap, o[surf] + d[surf] * t[surf, None], cell[surf])
        return n

    def edge_distance(self, p) -> np.ndarray:
        """Texels from each stream-frame point (N, 3) to the nearest side of the array's window
        (negative outside). Within 1.5 texels of a side the bilinear shading normal's edge samples
        differ by host detail (a page border has no sample beyond it, a page's padding repeats the
        edge sample), so normal comparisons leave that band out."""
        p = np.asarray(p, np.float64).reshape(-1, 3)
        lo, hi = self.box_min[:2] - self.shift[:2], self.box_max[:2] - self.shift[:2]
        return np.minimum(p[:, :2] - lo, hi - p[:, :2]).min(axis=1)

    def wall_normals(self, o, d, t, cell):
        return wall_normals(self.heights, self.wrap, self._p(o), d, t, cell)

    def bed_exists(self, p) -> np.ndarray:
        return bed_exists(self.heights, self.surface, self.wrap, self._p(p))

    def light(self, p, cell, *, kind: str, light, **kw):
        light = np.asarray(light, np.float64)
        if kind == "point":
            light = light + self.shift
        return light_reference(self.heights, self.surface, self._p(p), cell, self.box_min, self.box_max,
                               kind=kind, light=light, wrap=self.wrap, **kw)


def stream_frame(heights, surface: str, box_min, box_max, *, wrap: bool = False) -> StreamFrame:
    """The reference for an array drawn by render.render: ``heights`` texture order (row 0 south,
    RenderResult.heights), the stream box (RenderResult.scene.box_min / box_max)."""
    h = np.asarray(heights, np.float64)
    if surface != "bilinear":
        shift = np.zeros(3)
    elif wrap:
        shift = np.array([-0.5, -0.5, 0.0])
    else:
        h = np.pad(h, 1, mode="edge")
        shift = np.array([0.5, 0.5, 0.0])
    return StreamFrame(h, surface, wrap, shift, np.asarray(box_min, np.float64) + shift,
                       np.asarray(box_max, np.float64) + shift)


def frame_of(result) -> StreamFrame:
    """``stream_frame`` of a RenderResult."""
    s = result.scene
    return stream_frame(result.heights, s.surface, s.box_min, s.box_max, wrap=s.wrap)
