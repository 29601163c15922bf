"""Zoom choice and NaN-aware downsampling."""
from __future__ import annotations

import numpy as np
import pytest

from ingest import pyramid as P
from ingest.tiles import TILE_SIZE, ground_resolution, tile_bounds_lonlat
from ingest.tileset import TileSet, make_tilejson, write_json


def test_max_zoom_is_first_whose_ground_pixel_fits_the_spacing():
    # San Francisco North: 30 m at 37.8 N -> z12 is 30.2 m (too coarse), z13 is 15.1 m.
    assert ground_resolution(12, 37.8) > 30.0 >= ground_resolution(13, 37.8)
    assert P.choose_max_zoom(30.0, 37.8) == 13
    # 3 arc-seconds at 36.6 N: the finer (east-west) spacing is ~74.4 m -> z11 (61 m).
    sp = P.spacing_metres("arcsecond", "geographic", (3.0, 3.0), 36.6)
    assert sp == pytest.approx(74.4, abs=0.3)
    assert P.choose_max_zoom(sp, 36.6) == 11


def test_spacing_units():
    assert P.spacing_metres("foot", "stateplane", (10.0, 10.0), 40.0) == pytest.approx(3.048)
    ns = P.spacing_metres("degree", "geographic", (10.0, 1.0), 45.0)
    assert ns == pytest.approx(111132.95, rel=1e-4)  # metres per degree of latitude at 45 N


def test_grid_on_the_tile_grid_gets_that_zoom():
    lat = 0.17
    assert P.choose_max_zoom(ground_resolution(12, lat), lat) == 12


def test_min_zoom_fits_one_tile():
    b = tuple(tile_bounds_lonlat(10, 512, 511))
    assert P.choose_min_zoom(b, 12) == 10
    straddle = (-0.01, 0.01, 0.01, 0.02)  # across the prime meridian: only z0 holds it
    assert P.choose_min_zoom(straddle, 12) == 0


def _tileset(tmp_path, bounds, minzoom, maxzoom) -> TileSet:
    """A real tile set folder with its two JSON documents (the zoom choice reads no tiles)."""
    write_json(tmp_path / "tilejson.json", make_tilejson("t", bounds, minzoom, maxzoom))
    write_json(tmp_path / "metadata.json", {})
    return TileSet(tmp_path)


def _mosaic_texels(ts, z):
    x0, y0, x1, y1 = ts.tile_range(z)
    return (x1 - x0 + 1) * TILE_SIZE, (y1 - y0 + 1) * TILE_SIZE


@pytest.mark.parametrize("max_side", [256, 512, 1024, 4096])
def test_finest_zoom_that_fits_is_the_last_whose_mosaic_fits(tmp_path, max_side):
    ts = _tileset(tmp_path, (-122.52, 37.70, -122.35, 37.83), 9, 16)  # San Francisco North
    z = P.finest_zoom_that_fits(ts, max_side)
    cols, rows = _mosaic_texels(ts, z)
    assert max(cols, rows) <= max_side or z == ts.minzoom
    for finer in range(z + 1, ts.maxzoom + 1):
        assert max(_mosaic_texels(ts, finer)) > max_side
    assert P.finest_zoom_that_fits(ts, None) == ts.maxzoom


def test_finest_zoom_that_fits_a_texel_budget(tmp_path):
    ts = _tileset(tmp_path, (-122.52, 37.70, -122.35, 37.83), 9, 16)
    z = P.finest_zoom_that_fits(ts, 4096)
    cols, rows = _mosaic_texels(ts, z)
    assert P.finest_zoom_that_fits(ts, None, max_texels=cols * rows) == z
    assert P.finest_zoom_that_fits(ts, None, max_texels=cols * rows - 1) < z
    assert P.finest_zoom_that_fits(ts, 1, max_texels=1) == ts.minzoom  # nothing fits: the coarsest


def test_lower_zooms_average_the_four_children_and_void_where_none_is():
    # A set of 2 x 2 tiles at z2 (x 1..2, y 1..2): z1 has the 2 x 2 tiles x 0..1, y 0..1, each with
    # one child from z2; z0 the single tile of all four.
    bounds = (tile_bounds_lonlat(2, 1, 2)[0], tile_bounds_lonlat(2, 1, 2)[1],
              tile_bounds_lonlat(2, 2, 1)[2], tile_bounds_lonlat(2, 2, 1)[3])
    rng = np.random.default_rng(3)
    level = {(x, y): (rng.normal(100, 10, (TILE_SIZE, TILE_SIZE)).astype(np.float32),
                      rng.integers(0, 256, (TILE_SIZE, TILE_SIZE, 4), dtype=np.uint8))
             for x in (1, 2) for y in (1, 2)}
    out = {(z, x, y): (h, c) for z, x, y, h, c in P.lower_zooms(level, bounds, 1, 0, colour=True)}
    assert sorted(out) == [(0, 0, 0), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)]
    # z1 tile (0, 0) has only child (1, 1), its south-east quarter.
    h, c = out[(1, 0, 0)]
    half = TILE_SIZE // 2
    np.testing.assert_array_equal(h[half:, half:], P.downsample_heights(level[(1, 1)][0]))
    assert np.isnan(h[:half]).all() and np.isnan(h[:, :half]).all()
    np.testing.assert_array_equal(c[half:, half:], P.downsample_colour(level[(1, 1)][1]))
    assert (c[:half, ..., 3] == 0).all()
    # z0 from z1, built in the same pass.
    z1 = {(x, y): out[(1, x, y)] for x in (0, 1) for y in (0, 1)}
    full_h = P.assemble({(x, y): v[0] for (x, y), v in z1.items()}, TILE_SIZE, np.nan)
    np.testing.assert_array_equal(out[(0, 0, 0)][0], P.downsample_heights(full_h))
    no_colour = list(P.lower_zooms(level, bounds, 1, 1, colour=False))
    assert len(no_colour) == 4 and all(c is None for *_, c in no_colour)


def test_downsample_heights_is_nan_aware_mean():
    a = np.array([[1, 3, np.nan, np.nan], [5, 7, np.nan, 4]], np.float32)
    d = P.downsample_heights(a)
    np.testing.assert_array_equal(d, [[4.0, 4.0]])
    assert np.isnan(P.downsample_heights(np.full((2, 2), np.nan, np.float32))).all()


def test_downsample_colour_ignores_transparent_children():
    c = np.zeros((2, 2, 4), np.uint8)
    c[0, 0] = (200, 100, 50, 255)
    c[1, 1] = (100, 100, 150, 255)
    d = P.downsample_colour(c)
    assert tuple(d[0, 0]) == (150, 100, 100, 128)


def test_assemble_places_children():
    kids = {(1, 0): np.ones((2, 2), np.float32), (0, 1): 2 * np.ones((2, 2), np.float32)}
    a = P.assemble(kids, 2, np.nan)
    assert np.isnan(a[:2, :2]).all() and (a[:2, 2:] == 1).all() and (a[2:, :2] == 2).all()
