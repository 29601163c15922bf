"""Error-bounded simplification of a height grid: a right-triangulated irregular network (RTIN).

The scheme is Mapbox's Martini (after Evans, Kirkpatrick & Townsend 2001): the grid is padded to
``(2^k + 1)²`` posts, split into two right isosceles triangles, and each triangle is split at the
midpoint of its hypotenuse, level by level, until the triangles are one post wide. A triangle is
kept whole when every post inside it lies within the error threshold of its plane, so the mesh is
an adaptive, crack-free subset of the grid's posts.

Differences from Martini, for correctness here:

- The error of a triangle is **exact**: the largest vertical distance between any post inside it
  (edges included) and the plane through its three corners (Martini uses the midpoint's deviation
  from the hypotenuse, maxed over descendants, which under-estimates: pymartini's meshes of the
  San Francisco quad miss their threshold by up to 2x, see tests/python/test_decimate.py).
  So ``max_error`` is a guarantee over every post the mesh covers, and the achieved maximum is
  reported exactly.
- Voids (NaN) become holes: a triangle with a void post anywhere in it has infinite error, so it
  splits down to one-post triangles, and those touching a void post are dropped. No triangle ever
  touches a void; heights are never filled with zero. The padding is void too, so it is cut away
  the same way.
- Every level is computed with numpy over all triangles of the level at once (triangles of a
  level share one shape in at most eight orientations, so the barycentric weights of the posts
  they contain are computed once per orientation).

Cost of the padding: an RTIN edge can only follow a grid line at a multiple of a power of two, so
the data's far edges (and every void's edge) are cut at one-post resolution, with a graded band
beside them. For smooth terrain and a loose bound this dominates: a 257² grid meets 5 m with 284
vertices, a 300² crop of the same surface needs 1562. A vertex budget too small for that is met
by stopping the splits earlier (``threshold_for_budget``): triangles of the last level that
hold a void or padding are dropped whole, and the report counts the posts lost.

Frames: everything here is in grid space — x = column, y = row (row 0 is the first row of the
array, the north for north-up grids), heights in the grid's units (metres).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import IngestError

# Posts gathered per numpy chunk when measuring triangle errors (bounds the temporaries: ~8 bytes
# per post for each of a few arrays).
_CHUNK_POSTS = 1 << 22


class DecimationError(IngestError):
    """A request the simplifier cannot meet (the message names the offending value)."""


@dataclass
class Hierarchy:
    """The RTIN error hierarchy of one padded grid.

    size: posts per side of the padded grid (2^k + 1).
    heights: float64 (size, size) padded heights, NaN void (padding is void).
    level_errors: per hierarchy level (0 = the two root triangles, 2k - 1 the last with a post at
        the hypotenuse midpoint), the exact error of each triangle of the level (metres, inf
        when a void lies in it), in ``_children`` order.
    level_void: per level, True for triangles holding no valid post (dropped without splitting).
    level_mids: per level, the flat post index (int32) of each triangle's hypotenuse midpoint
        (the children of triangle i of level L are 2i and 2i + 1 of level L + 1).
    level_of: int8 (size*size,) the level at which each post is a midpoint (-1 at the corners).
    rows, cols: the unpadded grid's shape.
    """

    size: int
    heights: np.ndarray
    level_errors: list[np.ndarray]
    level_void: list[np.ndarray]
    level_mids: list[np.ndarray]
    level_of: np.ndarray
    rows: int
    cols: int
    _errors: dict = field(default_factory=dict, repr=False)

    @property
    def levels(self) -> int:
        """Levels that can split (2k); triangles of level 2k are one post wide."""
        return len(self.level_errors)

    def errors(self, depth: int | None = None) -> np.ndarray:
        """Per-post split error (metres) when triangles may split down to level ``depth``.

        The error of a post is the largest exact error of the (one or two) triangles whose
        hypotenuse midpoint it is, or of any of their descendants above ``depth``, so a triangle
        splits whenever a descendant must and the errors grow monotonically towards the root.
        0 at the four corners and at posts of levels >= depth.
        """
        depth = self.levels if depth is None else int(depth)
        if depth not in self._errors:
            errors = np.zeros(self.size * self.size)
            for lvl in range(depth - 1, -1, -1):
                e = self.level_errors[lvl]
                if lvl < depth - 1:
                    child = errors[self.level_mids[lvl + 1]]
                    e = np.maximum(e, np.maximum(child[0::2], child[1::2]))
                # The two triangles of a diamond share the midpoint: the larger error decides for both.
                np.maximum.at(errors, self.level_mids[lvl], e)
            self._errors[depth] = errors
        return self._errors[depth]


@dataclass(frozen=True)
class Simplified:
    """A simplified mesh over a grid.

    rows, cols: int32 (V,) grid position of each vertex (pixels of the input array).
    heights: float64 (V,) grid height at each vertex (metres; never NaN).
    triangles: int32 (T, 3) vertex indices, counter-clockwise seen from above when x = column
        runs east and row 0 is north (so right-handed with +z up in east/north/up).
    max_error: the largest |grid height - mesh height| over every valid post the mesh covers
        (metres, exact; the mesh is linear over each triangle in grid space).
    threshold: the split threshold used (metres): every triangle kept has error <= threshold
        (when ``depth == levels``; a lowered depth can keep coarser ones, and max_error says so).
    dropped_posts: valid posts that no triangle covers (every triangle around them touches a void).
    depth: the level triangles were allowed to split down to (``levels`` = one-post triangles);
        a budget too small to cut voids out at full resolution lowers it (holes then grow).
    levels: the hierarchy's full depth (2k).
    """

    rows: np.ndarray
    cols: np.ndarray
    heights: np.ndarray
    triangles: np.ndarray
    max_error: float
    threshold: float
    dropped_posts: int
    depth: int
    levels: int

    @property
    def vertex_count(self) -> int:
        return int(self.rows.shape[0])


def _children(ax, ay, bx, by, cx, cy):
    """Split triangles (a, b, c; right angle at c) at their hypotenuse midpoints m.

    The children of triangle i are 2i (the left half, c a m) and 2i + 1 (the right half, b c m),
    as in Martini; interleaving keeps neighbours in space close in memory at every level.
    """
    mx = (ax + bx) >> 1
    my = (ay + by) >> 1

    def pair(left, right):
        out = np.empty(2 * left.shape[0], dtype=left.dtype)
        out[0::2] = left
        out[1::2] = right
        return out

    return pair(cx, bx), pair(cy, by), pair(ax, cx), pair(ay, cy), pair(mx, mx), pair(my, my)


def _roots(tile: int):
    """The two root triangles of a (tile + 1)² grid, as Martini orders them."""
    t = tile
    dt = np.int32 if (t + 1) ** 2 < 2**31 else np.int64
    ax = np.array([t, 0], dtype=dt)
    ay = np.array([t, 0], dtype=dt)
    bx = np.array([0, t], dtype=dt)
    by = np.array([0, t], dtype=dt)
    cx = np.array([0, t], dtype=dt)
    cy = np.array([t, 0], dtype=dt)
    return ax, ay, bx, by, cx, cy


def _offsets(ux: int, uy: int, vx: int, vy: int):
    """Integer posts of the triangle c + s*u + r*v (s, r >= 0, s + r <= 1), relative to c.

    u = a - c and v = b - c are orthogonal legs of equal length. Returns (ox, oy, wa, wb, wc):
    offsets and the barycentric weights of a, b and c at each post.
    """
    dt = np.int32 if max(abs(ux), abs(uy)) <= 8192 else np.int64  # p.u + p.v must fit
    xs = np.arange(min(0, ux, vx), max(0, ux, vx) + 1, dtype=dt)
    ys = np.arange(min(0, uy, vy), max(0, uy, vy) + 1, dtype=dt)
    px, py = np.meshgrid(xs, ys)
    px = px.ravel()
    py = py.ravel()
    uu = ux * ux + uy * uy
    # Exact rational tests in integers: s = (p.u)/|u|², r = (p.v)/|v|², |u| = |v|.
    pu = px * ux + py * uy
    pv = px * vx + py * vy
    inside = (pu >= 0) & (pv >= 0) & (pu + pv <= uu)
    pu, pv = pu[inside], pv[inside]
    wa = pu / uu
    wb = pv / uu
    return px[inside], py[inside], wa, wb, 1.0 - wa - wb


def _groups(size: int, ax, ay, bx, by, cx, cy):
    """Group triangles by shape: yields (indices, flat post offsets from c, wa, wb, wc)."""
    ux, uy, vx, vy = ax - cx, ay - cy, bx - cx, by - cy
    # Triangles of one level are congruent, so the signs of their legs name the orientation.
    key = (np.sign(ux) + 1) + 3 * (np.sign(uy) + 1) + 9 * (np.sign(vx) + 1) + 27 * (np.sign(vy) + 1)
    for g in np.flatnonzero(np.bincount(key, minlength=81)):
        sel = np.flatnonzero(key == g)
        i0 = sel[0]
        ox, oy, wa, wb, wc = _offsets(int(ux[i0]), int(uy[i0]), int(vx[i0]), int(vy[i0]))
        yield sel, oy * size + ox, wa, wb, wc


def _level_errors(h: np.ndarray, size: int, rows: int, cols: int, ax, ay, bx, by, cx, cy):
    """Exact error of each triangle, and whether it holds no valid post at all.

    Returns (errors, void_only): errors = max |h(p) - plane(p)| over the posts p in the closed
    triangle (metres; inf when any of them is void); void_only = every post in it is void.
    Triangles wholly in the padding (beyond ``rows`` x ``cols``) are not measured.
    """
    flat = h.ravel()
    n = ax.shape[0]
    out = np.full(n, np.inf)
    void_only = np.ones(n, dtype=bool)
    inside = (np.minimum(np.minimum(ax, bx), cx) < cols) & (np.minimum(np.minimum(ay, by), cy) < rows)
    todo = np.flatnonzero(inside)
    if todo.shape[0] == 0:
        return out, void_only
    sub = [v[todo] for v in (ax, ay, bx, by, cx, cy)]
    sax, say, sbx, sby, scx, scy = sub
    for sel, off, wa, wb, wc in _groups(size, *sub):
        off = off.astype(ax.dtype)
        k_posts = off.shape[0]
        step = max(1, _CHUNK_POSTS // k_posts)
        for s in range(0, sel.shape[0], step):
            idx = sel[s:s + step]
            base = scy[idx] * size + scx[idx]
            ha = flat[say[idx] * size + sax[idx]]
            hb = flat[sby[idx] * size + sbx[idx]]
            hc = flat[base]
            if k_posts <= 32:
                # Many small triangles: one pass per post position, all triangles at once
                # (a short inner axis makes numpy's axis reductions slow).
                acc = np.zeros(idx.shape[0])
                valid = np.zeros(idx.shape[0], dtype=bool)
                for k in range(k_posts):
                    d = flat[base + off[k]]
                    nan = np.isnan(d)
                    valid |= ~nan
                    d -= ha * wa[k]
                    d -= hb * wb[k]
                    d -= hc * wc[k]
                    np.abs(d, out=d)
                    np.maximum(acc, d, out=acc)
                    acc[nan] = np.nan
                e = acc
            else:
                posts = flat[base[:, None] + off]
                valid = ~np.isnan(posts).all(axis=1)
                plane = ha[:, None] * wa + hb[:, None] * wb + hc[:, None] * wc
                e = np.abs(posts - plane).max(axis=1)
            e[np.isnan(e)] = np.inf
            out[todo[idx]] = e
            void_only[todo[idx]] = ~valid
    return out, void_only


def pad_size(rows: int, cols: int) -> int:
    """Posts per side of the smallest (2^k + 1)² grid holding rows x cols posts (k >= 1)."""
    k = max(1, int(np.ceil(np.log2(max(rows, cols, 2) - 1))))
    return (1 << k) + 1


def build_hierarchy(heights: np.ndarray) -> Hierarchy:
    """Exact RTIN errors for a height grid (metres, NaN void), padded with void to (2^k + 1)².

    The grid sits at the padded grid's origin (row 0, column 0), so only the last rows and
    columns are padding.
    """
    heights = np.asarray(heights)
    if heights.ndim != 2 or min(heights.shape) < 2:
        raise DecimationError(f"need a 2-D grid of at least 2 x 2 posts, got shape {heights.shape}")
    rows, cols = heights.shape
    size = pad_size(rows, cols)
    tile = size - 1
    h = np.full((size, size), np.nan)
    h[:rows, :cols] = heights
    # Levels 0 .. 2k-1 have a post at their hypotenuse midpoint; level 2k (one-post legs) does not.
    levels = 2 * int(np.log2(tile))
    tris = _roots(tile)
    level_errors, level_void, mids = [], [], []
    level_of = np.full(size * size, -1, dtype=np.int8)
    for lvl in range(levels):
        ax, ay, bx, by, cx, cy = tris
        err, void_only = _level_errors(h, size, rows, cols, *tris)
        level_errors.append(err)
        level_void.append(void_only)
        mids.append(((ay + by) >> 1) * size + ((ax + bx) >> 1))
        level_of[mids[-1]] = lvl
        tris = _children(*tris)
    return Hierarchy(size=size, heights=h, level_errors=level_errors, level_void=level_void,
                     level_mids=mids, level_of=level_of, rows=rows, cols=cols)


def threshold_for_budget(hier: Hierarchy, max_vertices: int) -> tuple[float, int]:
    """The finest (threshold metres, depth) whose mesh has at most ``max_vertices`` vertices.

    The vertices of the mesh at (t, depth) are the valid corners and every valid post of a level
    above ``depth`` with error > t (void posts never become vertices; posts whose triangles are
    all dropped still count, so the count is an upper bound). Cutting voids out at full
    resolution can need more vertices than the budget: then the depth is reduced, level by
    level, until the void edges fit — triangles of the last level that hold a void are dropped
    whole, so the holes grow by up to that level's triangle size.
    """
    if max_vertices < 3:
        raise DecimationError(f"max_vertices={max_vertices} is below the 3 vertices of a triangle")
    valid = ~np.isnan(hier.heights.ravel())
    s = hier.size
    corners = np.array([0, s - 1, (s - 1) * s, s * s - 1])
    valid_corners = int(valid[corners].sum())
    room = max_vertices - valid_corners
    if room < 0:
        raise DecimationError(f"max_vertices={max_vertices} is below the {valid_corners} corners of the mesh")
    for depth in range(hier.levels, 0, -1):
        mask = valid & (hier.level_of >= 0) & (hier.level_of < depth)
        errs = np.sort(hier.errors(depth)[mask])[::-1]
        if room >= errs.shape[0]:
            return 0.0, depth
        t = float(errs[room])  # at most `room` errors are strictly greater than this
        if np.isfinite(t):
            return t, depth
    raise DecimationError(f"max_vertices={max_vertices} is too small for this grid's voids")


def extract(hier: Hierarchy, threshold: float, depth: int | None = None) -> Simplified:
    """The RTIN mesh at ``threshold`` (metres): triangles split while their error exceeds it.

    depth: the last level that may split is ``depth - 1`` (default: all, down to one-post
    triangles). Kept triangles that hold a void are dropped.
    """
    if not threshold >= 0.0:
        raise DecimationError(f"threshold must be >= 0 metres, got {threshold}")
    s = hier.size
    flat = hier.heights.ravel()
    levels = hier.levels if depth is None else int(depth)
    errors = hier.errors(levels)
    tris = _roots(s - 1)
    idx = np.arange(2)
    out_a, out_b, out_c = [], [], []
    kept = []
    achieved = 0.0
    for lvl in range(levels + 1):
        ax, ay, bx, by, cx, cy = tris
        if lvl < hier.levels:
            # A triangle with no valid post is a hole as a whole: no need to split it.
            live = ~hier.level_void[lvl][idx]
            if not live.all():
                tris = tuple(v[live] for v in tris)
                ax, ay, bx, by, cx, cy = tris
                idx = idx[live]
        if lvl < levels:
            mid = ((ay + by) >> 1) * s + ((ax + bx) >> 1)
            split = errors[mid] > threshold
        else:
            split = np.zeros(ax.shape[0], dtype=bool)
        keep = ~split
        ka, kb, kc = ay[keep] * s + ax[keep], by[keep] * s + bx[keep], cy[keep] * s + cx[keep]
        if lvl < hier.levels:
            # A triangle's exact error is inf when it holds a void anywhere: drop it.
            e = hier.level_errors[lvl][idx[keep]]
            ok = np.isfinite(e)
            if ok.any():
                achieved = max(achieved, float(e[ok].max()))
        else:
            # One-post triangles: a void can only be at a corner.
            ok = ~(np.isnan(flat[ka]) | np.isnan(flat[kb]) | np.isnan(flat[kc]))
        kept.append(tuple(v[keep][ok] for v in tris))
        out_a.append(ka[ok])
        out_b.append(kb[ok])
        out_c.append(kc[ok])
        if not split.any():
            break
        tris = _children(ax[split], ay[split], bx[split], by[split], cx[split], cy[split])
        parents = idx[split]
        idx = np.empty(2 * parents.shape[0], dtype=np.int64)
        idx[0::2] = 2 * parents
        idx[1::2] = 2 * parents + 1
    a = np.concatenate(out_a)
    b = np.concatenate(out_b)
    c = np.concatenate(out_c)
    tri_posts = np.stack([a, b, c], axis=1)
    used, inverse = np.unique(tri_posts.ravel(), return_inverse=True)
    triangles = inverse.reshape(-1, 3).astype(np.int32)
    vr = (used // s).astype(np.int32)
    vc = (used % s).astype(np.int32)
    triangles = _counter_clockwise(triangles, vc, vr)
    valid_posts = int((~np.isnan(flat)).sum())
    covered = _covered_posts(hier, kept)
    return Simplified(rows=vr, cols=vc, heights=flat[used], triangles=triangles,
                      max_error=achieved, threshold=float(threshold),
                      dropped_posts=valid_posts - covered, depth=levels, levels=hier.levels)


def _counter_clockwise(tris: np.ndarray, x: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Reorder each triangle to be counter-clockwise in (east, north) = (column, -row)."""
    y = -row.astype(np.int64)
    x = x.astype(np.int64)
    p0, p1, p2 = tris[:, 0], tris[:, 1], tris[:, 2]
    cross = (x[p1] - x[p0]) * (y[p2] - y[p0]) - (y[p1] - y[p0]) * (x[p2] - x[p0])
    flip = cross < 0
    out = tris.copy()
    out[flip, 1], out[flip, 2] = tris[flip, 2], tris[flip, 1]
    return out


def _covered_posts(hier: Hierarchy, kept: list[tuple]) -> int:
    """How many valid posts lie in (or on) some kept triangle; kept triangles hold no voids."""
    s = hier.size
    covered = np.zeros(s * s, dtype=bool)
    for ax, ay, bx, by, cx, cy in kept:
        for sel, off, _wa, _wb, _wc in _groups(s, ax, ay, bx, by, cx, cy):
            step = max(1, _CHUNK_POSTS // off.shape[0])
            for i in range(0, sel.shape[0], step):
                idx = sel[i:i + step]
                covered[(cy[idx] * s + cx[idx])[:, None] + off] = True
    return int(covered.sum())


def simplify(heights: np.ndarray, *, max_error: float | None = None,
             max_vertices: int | None = None) -> Simplified:
    """Simplify a height grid (metres, NaN void) to an error bound and/or a vertex budget.

    max_error: metres; every covered post lies within it of the mesh.
    max_vertices: the mesh has at most this many vertices; the threshold is the smallest that
        fits. With both, the budget must be reachable within the error bound, else
        DecimationError names the error the budget needs.
    With neither, the mesh is exact (threshold 0: only posts off their triangle's plane split).
    """
    if max_error is not None and not (np.isfinite(max_error) and max_error >= 0.0):
        raise DecimationError(f"max_error must be a finite number of metres >= 0, got {max_error}")
    hier = build_hierarchy(heights)
    t = float(max_error) if max_error is not None else 0.0
    depth = hier.levels
    if max_vertices is not None:
        tb, depth = threshold_for_budget(hier, int(max_vertices))
        t = max(t, tb)
    mesh = extract(hier, t, depth)
    if mesh.triangles.shape[0] == 0 and max_vertices is not None and depth < hier.levels:
        raise DecimationError(
            f"max_vertices={max_vertices} is too small: cutting this grid's voids and edges out "
            f"within it leaves no triangle")
    if max_error is not None and mesh.max_error > max_error:
        raise DecimationError(
            f"max_vertices={max_vertices} needs an error of {mesh.max_error:.3f} m, over "
            f"max_error={max_error} m")
    return mesh
