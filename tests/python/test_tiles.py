"""XYZ tile math and Terrarium encoding, checked against independent references (pyproj for
Web Mercator, mercantile's published tile numbers, the Terrarium formula itself)."""
from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from ingest import tiles as T


def test_tile_bounds_match_pyproj_web_mercator():
    to_merc = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    for z, x, y in [(0, 0, 0), (5, 3, 7), (13, 1309, 3165), (18, 41000, 99000)]:
        b = T.tile_bounds(z, x, y)
        ll = T.tile_bounds_lonlat(z, x, y)
        mx, my = to_merc.transform([ll.xmin, ll.xmax], [ll.ymin, ll.ymax])
        assert mx[0] == pytest.approx(b.xmin, abs=1e-6) and mx[1] == pytest.approx(b.xmax, abs=1e-6)
        assert my[0] == pytest.approx(b.ymin, abs=1e-6) and my[1] == pytest.approx(b.ymax, abs=1e-6)


def test_y_counts_from_the_north():
    top = T.tile_bounds(3, 0, 0)
    below = T.tile_bounds(3, 0, 1)
    assert top.ymax == pytest.approx(T.ORIGIN_SHIFT)
    assert below.ymax == pytest.approx(top.ymin)


def test_tile_for_lonlat_matches_known_tiles():
    # San Francisco at z13 (slippy-map formula, as mercantile.tile(-122.42, 37.77, 13) gives).
    assert T.tile_for_lonlat(-122.42, 37.77, 13) == T.Tile(13, 1310, 3166)
    assert T.tile_for_lonlat(0.0001, 0.0001, 1) == T.Tile(1, 1, 0)
    assert T.tile_for_lonlat(-0.0001, -0.0001, 1) == T.Tile(1, 0, 1)


def test_tile_range_edges_do_not_pull_in_neighbours():
    ll = T.tile_bounds_lonlat(10, 512, 511)
    assert T.tile_range(tuple(ll), 10) == (512, 511, 512, 511)
    assert T.tile_range(tuple(ll), 12) == (2048, 2044, 2051, 2047)
    nudged = (ll.xmin, ll.ymin, ll.xmax + 1e-4, ll.ymax)
    assert T.tile_range(nudged, 10) == (512, 511, 513, 511)


def test_resolution_halves_per_zoom():
    assert T.tile_resolution(0) == pytest.approx(156543.03392804097)
    assert T.ground_resolution(13, 60.0) == pytest.approx(T.tile_resolution(13) / 2)


def test_terrarium_formula_and_round_trip():
    h = np.array([[-32768.0, -11034.5, -0.00390625, 0.0], [0.5, 1.0 / 256, 8848.86, 32767.99609375]],
                 np.float32)
    rgb = T.encode_terrarium(h)
    c = rgb.astype(np.float64)
    formula = c[..., 0] * 256 + c[..., 1] + c[..., 2] / 256 - 32768
    np.testing.assert_allclose(formula, np.round(h.astype(np.float64) * 256) / 256, atol=0)
    assert (rgb[..., 3] == 255).all()
    np.testing.assert_array_equal(T.decode_terrarium(rgb), (np.round(h.astype(np.float64) * 256) / 256).astype(np.float32))
    assert tuple(rgb[0, 3, :3]) == (128, 0, 0)  # sea level


def test_terrarium_precision_is_half_of_1_256_metre():
    rng = np.random.default_rng(3)
    h = rng.uniform(-500, 9000, (64, 64)).astype(np.float32)
    err = np.abs(T.decode_terrarium(T.encode_terrarium(h)) - h)
    assert err.max() <= 1 / 512 + 1e-3


def test_voids_are_alpha_zero_and_never_sea_level():
    h = np.array([[np.nan, 0.0]], np.float32)
    rgb = T.encode_terrarium(h)
    assert tuple(rgb[0, 0]) == (0, 0, 0, 0)
    assert tuple(rgb[0, 1]) == (128, 0, 0, 255)
    d = T.decode_terrarium(rgb)
    assert np.isnan(d[0, 0]) and d[0, 1] == 0.0
    assert T.decode_terrarium(rgb[..., :3])[0, 0] == -32768.0  # alpha dropped: an impossible depth


def test_decode_rejects_wrong_shape():
    with pytest.raises(ValueError, match="shape"):
        T.decode_terrarium(np.zeros((4, 4), np.uint8))
