"""The CPU reference itself, against brute force: dense sampling of the ray's height above the surface."""
from __future__ import annotations

import numpy as np

from tests.render import reference as ref


def _bilinear(h, x, y):
    j, i = np.floor(x).astype(int), np.floor(y).astype(int)
    j = np.clip(j, 0, h.shape[1] - 2)
    i = np.clip(i, 0, h.shape[0] - 2)
    u, v = x - j, y - i
    return (h[i, j] * (1 - u) * (1 - v) + h[i, j + 1] * u * (1 - v) + h[i + 1, j] * (1 - u) * v
            + h[i + 1, j + 1] * u * v)


def test_bilinear_reference_hits_match_dense_sampling():
    rng = np.random.default_rng(1)
    h = rng.uniform(0, 4, size=(9, 9))
    n = 400
    o = np.column_stack([rng.uniform(0.5, 7.5, n), rng.uniform(0.5, 7.5, n), rng.uniform(4.5, 6, n)])
    d = rng.normal(size=(n, 3))
    d[:, 2] = -np.abs(d[:, 2]) - 0.2
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t0, t1 = ref.box_interval([0, 0, -1], [8, 8, 6], o, d)
    tr = ref.trace(h, "bilinear", o, d, t0, t1)
    s = np.linspace(0, 1, 20001)
    checked = 0
    for k in range(n):
        ts = t0[k] + (t1[k] - t0[k]) * s
        p = o[k] + d[k] * ts[:, None]
        f = p[:, 2] - _bilinear(h, p[:, 0], p[:, 1])
        below = np.nonzero(f <= 0)[0]
        if abs(f.min()) < 1e-3:     # grazes the surface within the sampling's resolution: undecidable
            continue
        checked += 1
        assert tr.hit[k] == (below.size > 0), k
        if below.size:
            assert abs(tr.t[k] - ts[below[0]]) <= (t1[k] - t0[k]) / 20000 * 1.01, k
    assert checked > 0.9 * n


def test_voxel_reference_hits_match_dense_sampling():
    rng = np.random.default_rng(2)
    h = rng.uniform(0, 4, size=(8, 8))
    n = 400
    o = np.column_stack([rng.uniform(0.2, 7.8, n), rng.uniform(0.2, 7.8, n), rng.uniform(4.5, 6, n)])
    d = rng.normal(size=(n, 3))
    d[:, 2] = -np.abs(d[:, 2]) - 0.1
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t0, t1 = ref.box_interval([0, 0, -1], [8, 8, 6], o, d)
    tr = ref.trace(h, "voxel", o, d, t0, t1)
    s = np.linspace(0, 1, 40001)
    for k in range(n):
        ts = t0[k] + (t1[k] - t0[k]) * s
        p = o[k] + d[k] * ts[:, None]
        col = h[np.clip(np.floor(p[:, 1]).astype(int), 0, 7), np.clip(np.floor(p[:, 0]).astype(int), 0, 7)]
        below = np.nonzero(p[:, 2] <= col)[0]
        if tr.hit[k] != (below.size > 0):
            # only a grazing corner the sampling stepped over may differ
            assert tr.hit[k] and not below.size
            continue
        if below.size:
            assert abs(tr.t[k] - ts[below[0]]) <= (t1[k] - t0[k]) / 40000 * 1.01, k


def test_reference_skips_void_cells():
    h = np.full((4, 4), 2.0)
    h[1:3, 1:3] = np.nan
    o = np.array([[2.0, 2.0, 5.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    for surface in ("voxel", "bilinear"):
        tr = ref.trace(h, surface, o, d, np.array([0.0]), np.array([10.0]))
        assert not tr.hit[0], surface
