"""usdexport.decimate: the exact-error RTIN keeps every post within the bound, carves voids out as
holes, is a conforming tiling, and beats plain subsampling at the same vertex count.

The referee for "height of the mesh at a post" is matplotlib's own triangulation interpolator
(``matplotlib.tri.LinearTriInterpolator``), not our code.
"""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from matplotlib.tri import LinearTriInterpolator, Triangulation

from ingest.errors import IngestError
from tests.helpers import require
from usdexport import decimate


def _sf_heights(usgsdem_dir):
    return np.load(usgsdem_dir / "reference" / "San_Fran_North.dem.npy").astype(np.float64)


def _mesh_at_posts(mesh: decimate.Simplified, shape):
    """The mesh's height at every post (NaN where no triangle covers it), by matplotlib."""
    tri = Triangulation(mesh.cols.astype(float), mesh.rows.astype(float), mesh.triangles)
    interp = LinearTriInterpolator(tri, mesh.heights)
    rr, cc = np.mgrid[0:shape[0], 0:shape[1]]
    z = interp(cc.ravel().astype(float), rr.ravel().astype(float))
    return np.ma.filled(z, np.nan).reshape(shape)


def _edge_counts(tris: np.ndarray) -> dict[tuple[int, int], int]:
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    return uniq, counts


@pytest.mark.slow
def test_every_post_lies_within_the_bound_and_the_reported_error_is_exact(usgsdem_dir):
    h = _sf_heights(usgsdem_dir)
    for bound in (1.0, 5.0, 20.0):
        mesh = decimate.simplify(h, max_error=bound)
        z = _mesh_at_posts(mesh, h.shape)
        covered = np.isfinite(z) & np.isfinite(h)
        err = np.abs(z - h)[covered]
        assert err.max() <= bound + 1e-6, (bound, err.max())
        # The reported maximum is the measured one (exact, not an estimate or the threshold).
        assert mesh.max_error == pytest.approx(err.max(), abs=1e-6)
        # Every valid post is covered or counted as dropped next to a void.
        assert int((np.isfinite(h) & ~np.isfinite(z)).sum()) == mesh.dropped_posts
        assert mesh.vertex_count < np.isfinite(h).sum()


@pytest.mark.slow
def test_vertex_budget_is_met_and_error_falls_as_the_budget_grows(usgsdem_dir):
    h = _sf_heights(usgsdem_dir)
    errors = []
    for budget in (2_000, 10_000, 40_000):
        mesh = decimate.simplify(h, max_vertices=budget)
        assert mesh.vertex_count <= budget
        assert mesh.vertex_count > 0.8 * budget  # the budget is used, not wasted
        errors.append(mesh.max_error)
    assert errors[0] > errors[1] > errors[2]


def test_keeps_shape_better_than_plain_subsampling_at_the_same_vertex_count(usgsdem_dir):
    h = _sf_heights(usgsdem_dir)
    # A void-free window of real terrain (the hills of the quad), 257 x 257 posts.
    win = h[100:357, 60:317]
    assert np.isfinite(win).all()
    mesh = decimate.simplify(win, max_vertices=2_000)
    z = _mesh_at_posts(mesh, win.shape)
    rtin = np.nanmax(np.abs(z - win))
    # Plain subsampling with at least as many vertices: every step-th post, bilinear in between.
    step = max(s for s in range(1, 64) if (256 // s + 1) ** 2 >= mesh.vertex_count and 256 % s == 0)
    sub = win[::step, ::step]
    assert sub.size >= mesh.vertex_count
    rr = np.arange(win.shape[0]) / step
    cc = np.arange(win.shape[1]) / step
    r0 = np.minimum(np.floor(rr).astype(int), sub.shape[0] - 2)
    c0 = np.minimum(np.floor(cc).astype(int), sub.shape[1] - 2)
    fr = (rr - r0)[:, None]
    fc = (cc - c0)[None, :]
    s00 = sub[r0][:, c0]
    s01 = sub[r0][:, c0 + 1]
    s10 = sub[r0 + 1][:, c0]
    s11 = sub[r0 + 1][:, c0 + 1]
    bil = (1 - fr) * ((1 - fc) * s00 + fc * s01) + fr * ((1 - fc) * s10 + fc * s11)
    inside = (rr <= (sub.shape[0] - 1))[:, None] & (cc <= (sub.shape[1] - 1))[None, :]
    subsampled = np.abs(bil - win)[inside].max()
    assert rtin < 0.5 * subsampled, (rtin, subsampled, step)


def test_voids_become_holes_and_no_triangle_touches_a_void():
    rng = np.random.default_rng(7)
    rows, cols = 90, 70
    yy, xx = np.mgrid[0:rows, 0:cols]
    h = 1000.0 + 40.0 * np.sin(xx / 9.0) * np.cos(yy / 13.0) + rng.normal(0, 0.5, (rows, cols))
    void = (xx - 35) ** 2 + (yy - 45) ** 2 < 12 ** 2
    void |= (xx < 5) & (yy > 80)  # a void at a corner
    h[void] = np.nan
    mesh = decimate.simplify(h, max_error=2.0)
    # No vertex sits on a void post and no height is filled in (no spike to zero).
    assert np.isfinite(mesh.heights).all()
    assert not void[mesh.rows, mesh.cols].any()
    assert mesh.heights.min() > 900.0
    # Every void post lies in the hole: no triangle covers it.
    z = _mesh_at_posts(mesh, h.shape)
    assert np.isnan(z[void]).all()
    # Valid posts away from the void are covered, within the bound.
    ok = np.isfinite(z)
    assert np.abs(z - h)[ok].max() <= 2.0 + 1e-9
    assert ok.sum() + mesh.dropped_posts == np.isfinite(h).sum()


def test_mesh_is_a_conforming_tiling_of_a_void_free_grid():
    rng = np.random.default_rng(3)
    for rows, cols in ((33, 33), (40, 27)):
        h = np.cumsum(np.cumsum(rng.normal(0, 1, (rows, cols)), 0), 1)
        mesh = decimate.simplify(h, max_error=3.0)
        x = mesh.cols.astype(np.int64)
        y = -mesh.rows.astype(np.int64)  # north up
        t = mesh.triangles
        cross = (x[t[:, 1]] - x[t[:, 0]]) * (y[t[:, 2]] - y[t[:, 0]]) - \
                (y[t[:, 1]] - y[t[:, 0]]) * (x[t[:, 2]] - x[t[:, 0]])
        assert (cross > 0).all()  # counter-clockwise seen from above, none degenerate
        # Areas add up to the grid's rectangle: together with conformity, a tiling without overlap.
        assert cross.sum() / 2 == (rows - 1) * (cols - 1)
        # Crack-free: an edge used by one triangle only lies on the outer boundary (no T-junctions).
        edges, counts = _edge_counts(t)
        once = edges[counts == 1]
        r, c = mesh.rows[once], mesh.cols[once]
        on_boundary = ((r[:, 0] == r[:, 1]) & ((r[:, 0] == 0) | (r[:, 0] == rows - 1))) | \
                      ((c[:, 0] == c[:, 1]) & ((c[:, 0] == 0) | (c[:, 0] == cols - 1)))
        assert on_boundary.all()
        assert counts.max() == 2


def test_a_plane_needs_only_its_corners():
    yy, xx = np.mgrid[0:65, 0:65]
    mesh = decimate.simplify(3.0 * xx - 2.0 * yy + 10.0, max_error=0.0)
    assert mesh.vertex_count == 4
    assert mesh.triangles.shape == (2, 3)
    assert mesh.max_error == pytest.approx(0.0, abs=1e-9)


def test_bad_requests_name_the_offending_value(usgsdem_dir):
    h = _sf_heights(usgsdem_dir)
    with pytest.raises(IngestError, match="-1"):
        decimate.simplify(h, max_error=-1.0)
    with pytest.raises(IngestError, match="max_vertices=2"):
        decimate.simplify(h, max_vertices=2)
    with pytest.raises(IngestError, match="max_error=0.5"):
        decimate.simplify(h, max_vertices=3_000, max_error=0.5)
    with pytest.raises(IngestError, match=r"\(5,\)"):
        decimate.simplify(np.zeros(5))


@pytest.mark.slow
def test_splits_at_least_where_mapbox_martini_does(usgsdem_dir):
    """Our per-triangle error is exact, Martini's a lower estimate of it: at one threshold our
    mesh holds every vertex of pymartini's (an independent port of Mapbox's Martini), and
    pymartini's mesh can exceed the threshold where ours never does."""
    require(importlib.util.find_spec("pymartini") is not None, "pymartini not installed (pip install pymartini)")
    from pymartini import Martini  # here: a dev extra, checked by the require above

    win = _sf_heights(usgsdem_dir)[100:357, 60:317].astype(np.float32)
    tile = Martini(257).create_tile(win)
    over = []
    for t in (1.0, 5.0, 20.0):
        verts, tris = tile.get_mesh(t)
        verts = verts.reshape(-1, 2).astype(np.int64)  # (x = column, y = row)
        mesh = decimate.simplify(win, max_error=t)
        ours = set(zip(mesh.cols.tolist(), mesh.rows.tolist()))
        theirs = set(zip(verts[:, 0].tolist(), verts[:, 1].tolist()))
        assert theirs <= ours
        peer = decimate.Simplified(rows=verts[:, 1].astype(np.int32), cols=verts[:, 0].astype(np.int32),
                                   heights=win[verts[:, 1], verts[:, 0]].astype(np.float64),
                                   triangles=tris.reshape(-1, 3).astype(np.int32), max_error=0.0,
                                   threshold=t, dropped_posts=0, depth=0, levels=0)
        z = _mesh_at_posts(peer, win.shape)
        over.append(np.nanmax(np.abs(z - win)) / t)
        ours_z = _mesh_at_posts(mesh, win.shape)
        assert np.nanmax(np.abs(ours_z - win)) <= t + 1e-6
    print("pymartini measured error / threshold:", over)
    assert max(over) > 1.0  # Martini's estimate is exceeded somewhere: why ours is exact


def test_any_budget_is_met_or_refused_in_one_line():
    rng = np.random.default_rng(11)
    for shape in ((2, 2), (3, 3), (17, 17), (18, 3), (40, 27)):
        h = rng.normal(0, 5, shape)
        if shape == (40, 27):
            h[10:14, 5:9] = np.nan
        for budget in (3, 4, 5, 9, 50, 400, 10_000):
            try:
                mesh = decimate.simplify(h, max_vertices=budget)
            except IngestError as exc:
                assert f"max_vertices={budget}" in str(exc) and "\n" not in str(exc)
                continue
            assert 3 <= mesh.vertex_count <= budget, (shape, budget, mesh.vertex_count)
            assert mesh.triangles.shape[0] > 0
            assert np.isfinite(mesh.heights).all()


@pytest.mark.slow
def test_mesh_is_a_conforming_tiling_across_blocks_and_clipped_edges():
    """Grids of several (2^k + 1)² blocks with padding beyond the last row and column: the mesh
    still tiles the rectangle exactly, crack-free across block borders and along the clip."""
    rng = np.random.default_rng(5)
    for rows, cols in ((150, 300), (1201, 2), (5, 90), (97, 161)):
        h_, w_, tile = decimate.padded_shape(rows, cols)
        assert (h_ - 1) % tile == 0 and (w_ - 1) % tile == 0 and h_ >= rows and w_ >= cols
        h = np.cumsum(np.cumsum(rng.normal(0, 1, (rows, cols)), 0), 1)
        mesh = decimate.simplify(h, max_error=2.0)
        x = mesh.cols.astype(np.int64)
        y = -mesh.rows.astype(np.int64)
        t = mesh.triangles
        cross = (x[t[:, 1]] - x[t[:, 0]]) * (y[t[:, 2]] - y[t[:, 0]]) - \
                (y[t[:, 1]] - y[t[:, 0]]) * (x[t[:, 2]] - x[t[:, 0]])
        assert (cross > 0).all()
        assert cross.sum() / 2 == (rows - 1) * (cols - 1), (rows, cols)
        assert mesh.rows.max() == rows - 1 and mesh.cols.max() == cols - 1
        edges, counts = _edge_counts(t)
        once = edges[counts == 1]
        r, c = mesh.rows[once], mesh.cols[once]
        on_boundary = ((r[:, 0] == r[:, 1]) & ((r[:, 0] == 0) | (r[:, 0] == rows - 1))) | \
                      ((c[:, 0] == c[:, 1]) & ((c[:, 0] == 0) | (c[:, 0] == cols - 1)))
        assert on_boundary.all() and counts.max() == 2
        z = _mesh_at_posts(mesh, h.shape)
        assert np.isfinite(z).all()
        assert np.abs(z - h).max() <= 2.0 + 1e-6
        assert mesh.max_error == pytest.approx(np.abs(z - h).max(), abs=1e-6)
        # Vertices off the far edges sit on the grid; clip points within the error of it.
        d = np.abs(mesh.heights - h[mesh.rows, mesh.cols])
        inner = (mesh.rows < rows - 1) & (mesh.cols < cols - 1)
        assert d[inner].max() == 0.0 and d.max() <= mesh.max_error + 1e-9


def test_padding_stays_small_for_long_thin_and_odd_grids():
    # Before: one (2^k + 1)² square, 2049² posts for a 1201 x 2 profile pair, 4097² for 3000².
    h_, w_, _ = decimate.padded_shape(1201, 2)
    assert h_ * w_ <= 65536
    h_, w_, _ = decimate.padded_shape(3000, 3000)
    assert (h_, w_) == (3073, 3073)
    for rows, cols in ((466, 370), (2117, 3), (1223, 1217), (17, 17)):
        h_, w_, _ = decimate.padded_shape(rows, cols)
        assert h_ * w_ <= max(1.3 * rows * cols, 65536)


def test_far_edges_cost_little_more_than_on_a_power_of_two_grid():
    """Padding is "don't care": a 300² crop of a smooth surface needs about the vertices its
    257² corner does, scaled by area (one-post cuts along the far edges cost 4.3x before)."""
    yy, xx = np.mgrid[0:300, 0:300]
    h = 300.0 * np.sin(xx / 60.0) * np.cos(yy / 45.0) + 0.002 * (xx - 150) ** 2
    small = decimate.simplify(h[:257, :257], max_error=5.0).vertex_count
    big = decimate.simplify(h, max_error=5.0).vertex_count
    assert big < 1.7 * small, (small, big)


def test_native_kernel_matches_numpy():
    """ingest._geo.rtin_errors (C++) gives numpy's exact triangle errors, voids and padding too."""
    require(decimate._native() is not None, "ingest._geo lacks rtin_errors: rebuild with pip install -e .")
    rng = np.random.default_rng(5)
    for shape in ((40, 27), (129, 129), (300, 211), (5, 90)):
        h = np.cumsum(np.cumsum(rng.normal(0, 1, shape), 0), 1)
        h[rng.random(shape) < 0.02] = np.nan
        h[3:9, 2:7] = np.nan
        hier = decimate.build_hierarchy(h)
        H, W = hier.shape
        corner = hier.heights.ravel()
        ok = hier.valid.reshape(H, W)
        meas = np.where(hier.valid, corner, np.nan)
        meas[~hier.valid & np.isnan(corner) & (np.arange(H * W) % W < shape[1])
             & (np.arange(H * W) // W < shape[0])] = np.inf
        sat = np.zeros((H + 1, W + 1), np.int32)
        sat[1:, 1:] = np.cumsum(np.cumsum(ok, 0), 1)
        tris = decimate._roots(hier.tile, (H - 1) // hier.tile, (W - 1) // hier.tile)
        for _lvl in range(hier.levels):
            a, va = decimate._level_errors(corner, meas, sat, W, *tris)
            b, vb = decimate._level_errors(corner, meas, sat, W, *tris, native=False)
            # numpy's void test is the bounding box's (conservative), the kernel's exact.
            assert not (vb & ~va).any()
            both = ~va
            assert (np.isinf(a[both]) == np.isinf(b[both])).all()
            f = both & np.isfinite(a)
            np.testing.assert_allclose(a[f], b[f], rtol=0, atol=1e-9)
            tris = decimate._children(*tris)
