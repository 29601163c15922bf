"""CPU twin of the bilinear surface's smooth shading normal (normalAt() in
web/shaders/_stream_surface.glsl, issue 15 item 1), float64. Used only by the tests (tests/render).

The rule (one for the streamed cut and the single texture): the hit stays the exact bilinear one;
its shading normal is n = normalize(-gx, -gy, 1), g the bilinear interpolation, at the hit's
fraction (fx, fy) of its cell, of the height gradients at the cell's four samples. A sample's
gradient, per axis, is the central difference of its two neighbours on that axis,
(h[+1] - h[-1]) / (2 ts); beside a hole or a missing neighbour the one-sided difference to the
neighbour that exists, (h[+1] - h[0]) / ts or (h[0] - h[-1]) / ts; 0 where neither exists.

Which samples exist:
- streamed cut (``smooth_normal``): samples at texel centres; beyond the page the drawn same-zoom
  neighbour's (the node table's neighbour fields, ``CutCaster._sample``'s rule); a sample beyond the
  page with no drawn neighbour is MISSING (``_sample`` would clamp it to the border sample, whose
  copy would halve a central difference). A cell corner that is missing is the clamped own sample
  for the patch, and so takes that sample's gradient.
- single texture (``grid_normals``, frame of tests/render/reference.py: samples at integer grid
  points): beyond the array a sample is missing (wrap: taken modulo the size).

A sample's gradient depends on the sample only, so n is continuous across cell edges and across
page borders at one zoom; at a level border each node uses its own zoom's samples (n jumps there,
as the surface itself does).

``patch_normal`` keeps the old rule (the patch's own gradient, broken across cell edges) for the
tests that show the difference.
"""
from __future__ import annotations

import math

import numpy as np

OK, HOLE, MISSING = 0, 1, 2


def _axis(lo, ok_lo, c, hi, ok_hi, ts):
    if ok_lo and ok_hi:
        return (hi - lo) / (2 * ts)
    if ok_hi:
        return (hi - c) / ts
    if ok_lo:
        return (c - lo) / ts
    return 0.0


def _normal(get, j: int, q: int, fx: float, fy: float, ts: float, clamp) -> np.ndarray:
    """The smooth normal in cell (j, q) at fraction (fx, fy): get(J, Q) -> (height, state);
    clamp(J, Q) -> the own sample a missing corner stands for."""
    grads = []
    for cx, cy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        J, Q = j + cx, q + cy
        c, s = get(J, Q)
        if s == MISSING:
            J, Q = clamp(J, Q)
            c, s = get(J, Q)
        if s != OK:
            grads.append((0.0, 0.0))
            continue
        (l, sl), (r, sr) = get(J - 1, Q), get(J + 1, Q)
        (d, sd), (u, su) = get(J, Q - 1), get(J, Q + 1)
        grads.append((_axis(l, sl == OK, c, r, sr == OK, ts), _axis(d, sd == OK, c, u, su == OK, ts)))
    g = np.array(grads)
    gx = (g[0] * (1 - fx) + g[1] * fx) * (1 - fy) + (g[2] * (1 - fx) + g[3] * fx) * fy
    v = np.array([-gx[0], -gx[1], 1.0])
    return v / np.linalg.norm(v)


def cut_sample(caster, n, j: int, q: int) -> tuple[float, int]:
    """Sample (j, q) (q from the south) of drawn node n of a ``stream_reference.CutCaster``: its own,
    the drawn same-zoom neighbour's beyond the page, else MISSING; a hole is HOLE."""
    T = caster.p.tile_size
    if 0 <= j < T and 0 <= q < T:
        v = n.page[q][j]
    else:
        dx = -1 if j < 0 else (1 if j >= T else 0)
        dq = -1 if q < 0 else (1 if q >= T else 0)
        z, x, y = n.key
        nb = caster.drawn_at.get((z, x + dx, y - dq))      # north is y - 1
        if nb is None:
            return 0.0, MISSING
        v = nb.page[q - dq * T][j - dx * T]
    return v, (OK if v == v else HOLE)


def _cell_and_fraction(caster, hit):
    n, j, q, ts, (ox, oy), (x, y, _) = caster.hit_cell(hit)   # in the hit's period copy, as normalAt
    fx = min(1.0, max(0.0, (x - ox - ts / 2) / ts - j))
    fy = min(1.0, max(0.0, (y - oy - ts / 2) / ts - q))
    return n, j, q, fx, fy, ts


def smooth_normal(caster, hit) -> np.ndarray:
    """normalAt() of the stream program on the bilinear surface at a ``CutHit`` of ``caster`` (a
    ``stream_reference.CutCaster``): the unit normal (x east, y north, z up)."""
    n, j, q, fx, fy, ts = _cell_and_fraction(caster, hit)
    T = caster.p.tile_size
    return _normal(lambda J, Q: cut_sample(caster, n, J, Q), j, q, fx, fy, ts,
                   lambda J, Q: (min(T - 1, max(0, J)), min(T - 1, max(0, Q))))


def patch_normal(caster, hit) -> np.ndarray:
    """The OLD bilinear normal (before issue 15): the patch's own gradient at the hit (continuous
    inside a cell, broken across its edges); corners beyond the page as ``CutCaster._sample``."""
    n, j, q, fx, fy, ts = _cell_and_fraction(caster, hit)
    h00, h10 = caster._sample(n, j, q), caster._sample(n, j + 1, q)
    h01, h11 = caster._sample(n, j, q + 1), caster._sample(n, j + 1, q + 1)
    e = h00 - h10 - h01 + h11
    dx, dy = ((h10 - h00) + e * fy) / ts, ((h01 - h00) + e * fx) / ts
    v = np.array([-dx, -dy, 1.0])
    return v / np.linalg.norm(v)


def grid_normals(heights: np.ndarray, wrap: bool, p: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """The smooth normal on a single texture (tests/render/reference.py's frame: samples at integer
    points x = column, y = row from the south, cell (j, i) = [j, j+1] x [i, i+1], texel 1) at hit
    points p (N, 3) in cells (N, 2); a corner beyond the array is the clamped sample (its
    gradient), neighbours beyond the array are missing (wrap: modulo the size)."""
    h = np.asarray(heights, np.float64)
    rows, cols = h.shape

    def get(J, Q):
        if wrap:
            J, Q = J % cols, Q % rows
        elif not (0 <= J < cols and 0 <= Q < rows):
            return 0.0, MISSING
        v = h[Q, J]
        return v, (OK if math.isfinite(v) else HOLE)

    def clamp(J, Q):
        return min(cols - 1, max(0, J)), min(rows - 1, max(0, Q))

    p = np.asarray(p, np.float64).reshape(-1, 3)
    cell = np.asarray(cell).reshape(-1, 2)
    out = np.empty((p.shape[0], 3))
    for i in range(p.shape[0]):
        j, q = int(cell[i, 0]), int(cell[i, 1])
        fx = min(1.0, max(0.0, p[i, 0] - j))
        fy = min(1.0, max(0.0, p[i, 1] - q))
        out[i] = _normal(get, j, q, fx, fy, 1.0, clamp)
    return out
