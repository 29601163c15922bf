"""Error-bounded simplification of a height grid: a right-triangulated irregular network (RTIN).

The scheme is Mapbox's Martini (after Evans, Kirkpatrick & Townsend 2001): each square block of
``(2^k + 1)²`` posts is split into two right isosceles triangles, and each triangle is split at
the midpoint of its hypotenuse, level by level, until the triangles are one post wide. A triangle
is kept whole when every post inside it lies within the error threshold of its plane, so the mesh
is an adaptive, crack-free subset of the grid's posts.

Differences from Martini, for correctness and speed here:

- The error of a triangle is **exact**: the largest vertical distance between any valid post
  inside it (edges included) and the plane through its three corners (Martini uses the
  midpoint's deviation from the hypotenuse, maxed over descendants, which under-estimates:
  pymartini's meshes of the San Francisco quad miss their threshold by up to 2x, see
  tests/python/test_decimate.py). So ``max_error`` is a guarantee over every post the mesh
  covers, and the achieved maximum is reported exactly.
- Not one square but a **rectangle of blocks**: the grid is padded to ``(nr·2^k + 1) x (nc·2^k + 1)``
  posts, blocks sharing their edges, with the largest k that keeps the padding small
  (``padded_shape``). A 1201 x 2 profile pads to 1217 x 33 posts, not 2049²; a 3000² grid to
  3073², not 4097². Blocks share their border posts and the diamond rule (the two triangles on a
  hypotenuse share its midpoint's error) runs across block borders, so the mesh stays conforming.
- **Padding is "don't care"**: padded posts hold a point-reflected extension of the data
  (``h(C + j) = 2 h(C) - h(C - j)``, C the last column or row), are never measured, and kept
  triangles reaching into the padding are clipped to the data rectangle. RTIN edges run at 0°,
  45° or 90°, so every clip point is itself a post on the last column or row; its height is the
  triangle's plane there (within the triangle's error of the DEM), so the bound stays exact and
  the mesh covers exactly the data's rectangle. Smooth terrain no longer pays one-post cuts along
  the far edges: at 5 m a smooth 257² surface needs 394 vertices and its 300² extension 591
  (1675 with void padding; bench/bench_usd.py --part grids).
- Voids (NaN) become holes: a triangle with a void post anywhere in it has infinite error, so it
  splits until its parts hold no valid post (dropped whole, found with a summed-area table of the
  valid posts over the triangle's bounding box) or are one post wide (dropped when a corner is
  void). No triangle ever touches a void; heights are never filled with zero. A triangle without
  a valid post carries no error, so its diamond partner is not forced to split beside a hole.
- Every level is computed with numpy over all triangles of the level at once (triangles of a
  level share one shape in at most eight orientations, so the barycentric weights of the posts
  they contain are computed once per orientation).

A vertex budget too small to cut voids out at full resolution is met by stopping the splits
earlier (``threshold_for_budget``): triangles of the last level that hold a void are dropped
whole, and the report counts the posts lost.

Frames: everything here is in grid space — x = column, y = row (row 0 is the first row of the
array, the north for north-up grids), heights in the grid's units (metres).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ingest.errors import IngestError

# Posts gathered per numpy chunk when measuring triangle errors (bounds the temporaries: ~8 bytes
# per post for each of a few arrays).
_CHUNK_POSTS = 1 << 22
# padded_shape: the padding may add this fraction of the grid's posts (or up to _SMALL_GRID
# posts in all), whichever allows the larger blocks.
_PAD_SLACK = 0.3
_SMALL_GRID = 1 << 16


class DecimationError(IngestError):
    """A request the simplifier cannot meet (the message names the offending value)."""


@dataclass
class Hierarchy:
    """The RTIN error hierarchy of one padded grid.

    shape: (H, W) posts of the padded grid, (nr·tile + 1, nc·tile + 1).
    tile: posts per block side minus one (2^k).
    heights: float64 (H, W) corner heights: the grid's (NaN void), padding extrapolated.
    valid: bool (H*W,) posts of the grid (not padding) that are not void.
    level_errors: per hierarchy level (0 = the two root triangles of each block, 2k - 1 the last
        with a post at the hypotenuse midpoint), the exact error of each triangle of the level
        (metres over its valid posts; inf when a void lies in it; 0 when it holds no valid post),
        in ``_children`` order.
    level_void: per level, True for triangles holding no valid post (dropped without splitting).
    level_mids: per level, the flat post index of each triangle's hypotenuse midpoint
        (the children of triangle i of level L are 2i and 2i + 1 of level L + 1).
    level_of: int8 (H*W,) the level at which each post is a midpoint (-1 at block corners).
    rows, cols: the unpadded grid's shape.
    """

    shape: tuple[int, int]
    tile: int
    heights: np.ndarray
    valid: np.ndarray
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
        0 at block corners and at posts of levels >= depth.
        """
        depth = self.levels if depth is None else int(depth)
        if depth not in self._errors:
            errors = np.zeros(self.shape[0] * self.shape[1])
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
    heights: float64 (V,) mesh height at each vertex (metres; never NaN): the grid's height,
        except at clip points on the last row or column, where it is the clipped triangle's
        plane (within ``max_error`` of the grid's height there).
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


def _roots(tile: int, nr: int, nc: int, dt=np.int32):
    """The two root triangles of each (tile + 1)² block of an nr x nc layout, as Martini orders
    them within a block; blocks row by row."""
    t = tile
    b = np.arange(nr * nc, dtype=dt)
    oy = (b // nc) * t
    ox = (b % nc) * t

    def pair(first, second):
        out = np.empty(2 * b.shape[0], dtype=dt)
        out[0::2] = first
        out[1::2] = second
        return out

    # Block triangle 0: a = (t, t), b = (0, 0), c = (0, t); triangle 1: a = (0, 0), b = (t, t), c = (t, 0).
    ax, ay = pair(ox + t, ox), pair(oy + t, oy)
    bx, by = pair(ox, ox + t), pair(oy, oy + t)
    cx, cy = pair(ox, ox + t), pair(oy + t, oy)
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


def _groups(width: int, ax, ay, bx, by, cx, cy):
    """Group triangles by shape: yields (indices, flat post offsets from c, wa, wb, wc)."""
    ux, uy, vx, vy = ax - cx, ay - cy, bx - cx, by - cy
    # Triangles of one level are congruent, so the signs of their legs name the orientation.
    key = (np.sign(ux) + 1) + 3 * (np.sign(uy) + 1) + 9 * (np.sign(vx) + 1) + 27 * (np.sign(vy) + 1)
    for g in np.flatnonzero(np.bincount(key, minlength=81)):
        sel = np.flatnonzero(key == g)
        i0 = sel[0]
        ox, oy, wa, wb, wc = _offsets(int(ux[i0]), int(uy[i0]), int(vx[i0]), int(vy[i0]))
        yield sel, oy * width + ox, wa, wb, wc


def _native():
    """The C++ kernel ``ingest._geo.rtin_errors`` (ingest/_geo/rtin.cpp), or None."""
    try:
        from ingest import _geo
    except ImportError:  # an unbuilt checkout: numpy does the same, ~25x slower
        return None
    return getattr(_geo, "rtin_errors", None)


def _level_errors(corner: np.ndarray, meas: np.ndarray, sat: np.ndarray, width: int,
                  ax, ay, bx, by, cx, cy, *, native: bool = True):
    """Exact error of each triangle and whether it holds no valid post (see ``_level_errors_numpy``),
    through the C++ kernel when it is built (``native=False``: numpy)."""
    kernel = _native() if native else None
    if kernel is None or corner.shape[0] >= 2**31:
        return _level_errors_numpy(corner, meas, sat, width, ax, ay, bx, by, cx, cy)
    # Coordinates are int32 whenever the grid has under 2^31 posts (build_hierarchy): no copies.
    i32 = [np.ascontiguousarray(v, dtype=np.int32) for v in (ax, ay, bx, by, cx, cy)]
    out = kernel(corner, meas, width, corner.shape[0] // width, *i32)
    # NaN: no valid post in the triangle (the kernel scans them all, so this is exact).
    void_only = np.isnan(out)
    out[void_only] = 0.0
    return out, void_only


def _level_errors_numpy(corner: np.ndarray, meas: np.ndarray, sat: np.ndarray, width: int,
                        ax, ay, bx, by, cx, cy):
    """Exact error of each triangle over its valid posts, and whether it holds no valid post.

    corner: flat corner heights (NaN void; padding extrapolated). meas: flat heights to measure,
    +inf at voids (any void inside gives inf), NaN in the padding (``fmax`` skips it).
    sat: (H + 1, W + 1) summed-area table of the valid posts.
    Returns (errors, void_only): errors = max |h(p) - plane(p)| over the valid posts p in the
    closed triangle (metres; inf when a void post or a void corner is in it; 0 with no valid
    post); void_only = no valid post in the triangle's bounding box (so none in it).
    """
    n = ax.shape[0]
    out = np.zeros(n)
    x0 = np.minimum(np.minimum(ax, bx), cx)
    x1 = np.maximum(np.maximum(ax, bx), cx) + 1
    y0 = np.minimum(np.minimum(ay, by), cy)
    y1 = np.maximum(np.maximum(ay, by), cy) + 1
    count = sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0]
    void_only = count == 0
    todo = np.flatnonzero(~void_only)
    if todo.shape[0] == 0:
        return out, void_only
    sub = [v[todo] for v in (ax, ay, bx, by, cx, cy)]
    sax, say, sbx, sby, scx, scy = sub
    for sel, off, wa, wb, wc in _groups(width, *sub):
        off = off.astype(ax.dtype)
        k_posts = off.shape[0]
        step = max(1, _CHUNK_POSTS // k_posts)
        for s in range(0, sel.shape[0], step):
            idx = sel[s:s + step]
            base = scy[idx] * width + scx[idx]
            ha = corner[say[idx] * width + sax[idx]]
            hb = corner[sby[idx] * width + sbx[idx]]
            hc = corner[base]
            if k_posts <= 32:
                # Many small triangles: one pass per post position, all triangles at once
                # (a short inner axis makes numpy's axis reductions slow).
                acc = np.full(idx.shape[0], np.nan)
                for k in range(k_posts):
                    d = meas[base + off[k]]
                    d -= ha * wa[k]
                    d -= hb * wb[k]
                    d -= hc * wc[k]
                    np.abs(d, out=d)
                    np.fmax(acc, d, out=acc)
                e = acc
            else:
                posts = meas[base[:, None] + off]
                posts -= ha[:, None] * wa
                posts -= hb[:, None] * wb
                posts -= hc[:, None] * wc
                np.abs(posts, out=posts)
                e = np.fmax.reduce(posts, axis=1)
            bad = np.isnan(ha) | np.isnan(hb) | np.isnan(hc)
            e[np.isnan(e)] = 0.0  # only padding posts in it
            e[bad] = np.inf
            out[todo[idx]] = e
    return out, void_only


def padded_shape(rows: int, cols: int) -> tuple[int, int, int]:
    """(H, W, tile): the block layout of a rows x cols grid, H = nr·tile + 1, W = nc·tile + 1.

    tile = 2^k is the largest whose padding adds at most ``_PAD_SLACK`` of the grid's posts (or
    keeps the whole under ``_SMALL_GRID`` posts): big blocks allow big triangles (few vertices
    on smooth terrain), small ones waste less work on padding.
    """
    rows, cols = max(int(rows), 2), max(int(cols), 2)
    kmax = max(1, int(np.ceil(np.log2(max(rows, cols) - 1))))
    allowed = max((1.0 + _PAD_SLACK) * rows * cols, _SMALL_GRID)
    best = None
    for k in range(1, kmax + 1):
        t = 1 << k
        h = -(-(rows - 1) // t) * t + 1
        w = -(-(cols - 1) // t) * t + 1
        if best is None or h * w <= allowed:
            best = (h, w, t)
    return best


def _extend(h: np.ndarray, rows: int, cols: int) -> None:
    """Fill h[rows:, :] and h[:, cols:] in place by point reflection about the last row/column.

    h(C + j) = 2 h(C) - h(max(C - j, 0)): keeps planes planar and slopes continuous at the edge;
    beyond the grid's width it continues the slope over the whole grid.
    """
    H, W = h.shape
    c = cols - 1
    if W > cols:
        j = np.arange(1, W - c)
        h[:rows, cols:] = 2.0 * h[:rows, c:c + 1] - h[:rows, np.maximum(c - j, 0)]
    r = rows - 1
    if H > rows:
        j = np.arange(1, H - r)
        h[rows:, :] = 2.0 * h[r:r + 1, :] - h[np.maximum(r - j, 0), :]


def build_hierarchy(heights: np.ndarray) -> Hierarchy:
    """Exact RTIN errors for a height grid (metres, NaN void), padded to a block layout.

    The grid sits at the padded grid's origin (row 0, column 0), so only the last rows and
    columns are padding.
    """
    heights = np.asarray(heights)
    if heights.ndim != 2 or min(heights.shape) < 2:
        raise DecimationError(f"need a 2-D grid of at least 2 x 2 posts, got shape {heights.shape}")
    rows, cols = heights.shape
    H, W, tile = padded_shape(rows, cols)
    h = np.empty((H, W))
    h[:rows, :cols] = heights
    _extend(h, rows, cols)
    ok = np.zeros((H, W), dtype=bool)
    ok[:rows, :cols] = np.isfinite(h[:rows, :cols])
    meas = np.full((H, W), np.nan)
    meas[:rows, :cols] = np.where(ok[:rows, :cols], h[:rows, :cols], np.inf)
    sat = np.zeros((H + 1, W + 1), dtype=np.int64 if H * W >= 2**31 else np.int32)
    np.cumsum(np.cumsum(ok, axis=0, dtype=sat.dtype), axis=1, out=sat[1:, 1:])
    dt = np.int32 if H * W < 2**31 else np.int64
    # Levels 0 .. 2k-1 have a post at their hypotenuse midpoint; level 2k (one-post legs) does not.
    levels = 2 * int(np.log2(tile))
    tris = _roots(tile, (H - 1) // tile, (W - 1) // tile, dt)
    corner = h.ravel()
    meas = meas.ravel()
    level_errors, level_void, mids = [], [], []
    level_of = np.full(H * W, -1, dtype=np.int8)
    for lvl in range(levels):
        ax, ay, bx, by, cx, cy = tris
        err, void_only = _level_errors(corner, meas, sat, W, *tris)
        level_errors.append(err)
        level_void.append(void_only)
        mids.append(((ay + by) >> 1) * W + ((ax + bx) >> 1))
        level_of[mids[-1]] = lvl
        if lvl + 1 < levels:  # the one-post triangles of level 2k are never measured
            tris = _children(*tris)
    return Hierarchy(shape=(H, W), tile=tile, heights=h, valid=ok.ravel(), level_errors=level_errors,
                     level_void=level_void, level_mids=mids, level_of=level_of, rows=rows, cols=cols)


def _budget_errors(hier: Hierarchy, depth: int) -> np.ndarray:
    """Split errors of the valid non-corner posts above ``depth``, largest first."""
    mask = hier.valid & (hier.level_of >= 0) & (hier.level_of < depth)
    return np.sort(hier.errors(depth)[mask])[::-1]


def _valid_corners(hier: Hierarchy) -> int:
    """Block corners that are valid posts of the grid (vertices of every mesh)."""
    t = hier.tile
    return int(hier.valid.reshape(hier.shape)[::t, ::t].sum())


def threshold_for_budget(hier: Hierarchy, max_vertices: int) -> tuple[float, int]:
    """The finest (threshold metres, depth) whose mesh should have at most ``max_vertices`` vertices.

    The count is the valid block corners and every valid post of a level above ``depth`` with
    error > t (void posts never become vertices; posts whose triangles are all dropped still
    count, so it over-counts there; clip points on the last row/column are not counted, so
    ``simplify`` checks the mesh and raises t while it is over). Cutting voids out at full
    resolution can need more vertices than the budget: then the depth is reduced, level by
    level, until the void edges fit — triangles of the last level that hold a void are dropped
    whole, so the holes grow by up to that level's triangle size.
    """
    if max_vertices < 3:
        raise DecimationError(f"max_vertices={max_vertices} is below the 3 vertices of a triangle")
    corners = _valid_corners(hier)
    room = max_vertices - corners
    if room < 0:
        raise DecimationError(f"max_vertices={max_vertices} is below the {corners} corners of the mesh")
    for depth in range(hier.levels, 0, -1):
        errs = _budget_errors(hier, depth)
        if room >= errs.shape[0]:
            return 0.0, depth
        t = float(errs[room])  # at most `room` errors are strictly greater than this
        if np.isfinite(t):
            return t, depth
    raise DecimationError(f"max_vertices={max_vertices} is too small for this grid's voids")


def extract(hier: Hierarchy, threshold: float, depth: int | None = None, *,
            count_dropped: bool = True) -> Simplified:
    """The RTIN mesh at ``threshold`` (metres): triangles split while their error exceeds it.

    depth: the last level that may split is ``depth - 1`` (default: all, down to one-post
    triangles). Kept triangles that hold a void are dropped; those reaching into the padding
    are clipped to the grid's rectangle. count_dropped=False skips counting the valid posts no
    triangle covers (``dropped_posts`` is then -1): for trial meshes.
    """
    if not threshold >= 0.0:
        raise DecimationError(f"threshold must be >= 0 metres, got {threshold}")
    H, W = hier.shape
    flat = hier.heights.ravel()
    levels = hier.levels if depth is None else int(depth)
    errors = hier.errors(levels)
    tris = _roots(hier.tile, (H - 1) // hier.tile, (W - 1) // hier.tile, hier.level_mids[0].dtype)
    idx = np.arange(tris[0].shape[0])
    kept = []
    achieved = 0.0
    for lvl in range(levels + 1):
        ax, ay, bx, by, cx, cy = tris
        if lvl < hier.levels:
            # A triangle with no valid post is a hole (or padding) as a whole: no need to split it.
            live = ~hier.level_void[lvl][idx]
            if not live.all():
                tris = tuple(v[live] for v in tris)
                ax, ay, bx, by, cx, cy = tris
                idx = idx[live]
        if lvl < levels:
            mid = ((ay + by) >> 1) * W + ((ax + bx) >> 1)
            split = errors[mid] > threshold
        else:
            split = np.zeros(ax.shape[0], dtype=bool)
        keep = ~split
        if lvl < hier.levels:
            # A triangle's exact error is inf when it holds a void anywhere: drop it.
            e = hier.level_errors[lvl][idx[keep]]
            ok = np.isfinite(e)
            if ok.any():
                achieved = max(achieved, float(e[ok].max()))
        else:
            # One-post triangles: a void can only be at a corner.
            ka, kb, kc = ay[keep] * W + ax[keep], by[keep] * W + bx[keep], cy[keep] * W + cx[keep]
            ok = ~(np.isnan(flat[ka]) | np.isnan(flat[kb]) | np.isnan(flat[kc]))
        kept.append(tuple(v[keep][ok] for v in tris))
        if not split.any():
            break
        tris = _children(ax[split], ay[split], bx[split], by[split], cx[split], cy[split])
        parents = idx[split]
        idx = np.empty(2 * parents.shape[0], dtype=np.int64)
        idx[0::2] = 2 * parents
        idx[1::2] = 2 * parents + 1
    ax, ay, bx, by, cx, cy = (np.concatenate([k[i] for k in kept]).astype(np.int64) for i in range(6))
    C, R = hier.cols - 1, hier.rows - 1
    inside = (np.maximum(np.maximum(ax, bx), cx) <= C) & (np.maximum(np.maximum(ay, by), cy) <= R)
    pa, pb, pc = ay * W + ax, by * W + bx, cy * W + cx
    tri_posts = np.stack([pa[inside], pb[inside], pc[inside]], axis=1)
    post_z = flat[tri_posts]
    out = np.flatnonzero(~inside)
    if out.shape[0]:
        cp, cz = _clip(ax[out], ay[out], bx[out], by[out], cx[out], cy[out], flat, W, C, R)
        tri_posts = np.concatenate([tri_posts, cp])
        post_z = np.concatenate([post_z, cz])
    used, first, inverse = np.unique(tri_posts.ravel(), return_index=True, return_inverse=True)
    triangles = inverse.reshape(-1, 3).astype(np.int32)
    vr = (used // W).astype(np.int32)
    vc = (used % W).astype(np.int32)
    triangles = _counter_clockwise(triangles, vc, vr)
    dropped = int(hier.valid.sum()) - _covered_posts(hier, kept) if count_dropped else -1
    return Simplified(rows=vr, cols=vc, heights=post_z.ravel()[first], triangles=triangles,
                      max_error=achieved, threshold=float(threshold),
                      dropped_posts=dropped, depth=levels, levels=hier.levels)


def _clip(ax, ay, bx, by, cx, cy, flat, width, C, R):
    """Clip triangles (posts, int64 arrays) to x <= C, y <= R (Sutherland-Hodgman), fan the rest.

    Triangle edges run at multiples of 45°, so each clip point is a post on x = C or y = R; its
    height is the linear interpolation along the clipped edge (the triangle's plane). Returns
    (posts (T, 3) flat indices, heights (T, 3) metres); slivers of zero area are left out.
    """
    tris_out, z_out = [], []
    for t in range(ax.shape[0]):
        poly = [(int(ax[t]), int(ay[t])), (int(bx[t]), int(by[t])), (int(cx[t]), int(cy[t]))]
        poly = [(x, y, float(flat[y * width + x])) for x, y in poly]
        for axis, limit in ((0, C), (1, R)):
            res = []
            n = len(poly)
            for i in range(n):
                p, q = poly[i], poly[(i + 1) % n]
                pin, qin = p[axis] <= limit, q[axis] <= limit
                if pin:
                    res.append(p)
                if pin != qin:
                    f = (limit - p[axis]) / (q[axis] - p[axis])
                    res.append((int(round(p[0] + f * (q[0] - p[0]))), int(round(p[1] + f * (q[1] - p[1]))),
                                p[2] + f * (q[2] - p[2])))
            poly = res
            if len(poly) < 3:
                break
        dedup = []
        for v in poly:
            if not dedup or (v[0], v[1]) != (dedup[-1][0], dedup[-1][1]):
                dedup.append(v)
        if len(dedup) > 1 and (dedup[0][0], dedup[0][1]) == (dedup[-1][0], dedup[-1][1]):
            dedup.pop()
        for i in range(1, len(dedup) - 1):
            p0, p1, p2 = dedup[0], dedup[i], dedup[i + 1]
            if (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]) == 0:
                continue
            tris_out.append([p0[1] * width + p0[0], p1[1] * width + p1[0], p2[1] * width + p2[0]])
            z_out.append([p0[2], p1[2], p2[2]])
    if not tris_out:
        return np.empty((0, 3), np.int64), np.empty((0, 3))
    return np.asarray(tris_out, np.int64), np.asarray(z_out, np.float64)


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
    W = hier.shape[1]
    covered = np.zeros(hier.shape[0] * W, dtype=bool)
    for ax, ay, bx, by, cx, cy in kept:
        for sel, off, _wa, _wb, _wc in _groups(W, ax, ay, bx, by, cx, cy):
            step = max(1, _CHUNK_POSTS // off.shape[0])
            for i in range(0, sel.shape[0], step):
                idx = sel[i:i + step]
                covered[(cy[idx] * W + cx[idx])[:, None] + off] = True
    return int((covered & hier.valid).sum())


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
    if max_vertices is None:
        mesh = extract(hier, t, depth)
    else:
        budget = int(max_vertices)
        tb, depth = threshold_for_budget(hier, budget)
        t = max(t, tb)
        mesh = extract(hier, t, depth)
        # Clip points on the last row/column are not in the estimate: raise t while over, asking
        # for the overshoot and a bit more each time (ties among the errors make steps uneven).
        room = budget - _valid_corners(hier)
        errs = None
        for attempt in range(16):
            over = mesh.vertex_count - budget
            if over <= 0:
                break
            if errs is None:
                errs = _budget_errors(hier, depth)
            room -= over + max(1, over // 4) * (attempt + 1) // 2 + budget // 200
            if room < 0:
                raise DecimationError(
                    f"max_vertices={max_vertices} is too small: the coarsest mesh of this grid "
                    f"needs {mesh.vertex_count} vertices")
            t = max(t, float(errs[room]) if room < errs.shape[0] else t)
            if not np.isfinite(t):
                raise DecimationError(
                    f"max_vertices={max_vertices} is too small for this grid's voids and edges")
            mesh = extract(hier, t, depth, count_dropped=False)
        else:
            raise DecimationError(f"max_vertices={max_vertices}: no threshold found that fits it")
        if mesh.dropped_posts < 0:  # a trial mesh fitted: count its dropped posts
            mesh = extract(hier, t, depth)
    if mesh.triangles.shape[0] == 0 and max_vertices is not None and depth < hier.levels:
        raise DecimationError(
            f"max_vertices={max_vertices} is too small: cutting this grid's voids out "
            f"within it leaves no triangle")
    if max_error is not None and mesh.max_error > max_error:
        raise DecimationError(
            f"max_vertices={max_vertices} needs an error of {mesh.max_error:.3f} m, over "
            f"max_error={max_error} m")
    return mesh
