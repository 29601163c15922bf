"""ingest.reproject: point transforms with datum shifts against PROJ, GDAL's bilinear rules, tiles."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Transformer

from ingest import reproject as rp
from ingest import _geo
from ingest.crs import SourceCRS
from ingest.errors import ProjectionError
from ingest.grid import Grid
from ingest.samples import jacksboro_grid
from ingest.usgsdem import read

MM = 1e-3
WGS84 = "+proj=longlat +datum=WGS84"


def _ground_error_m(lon1, lat1, lon2, lat2):
    dlat = np.radians(np.asarray(lat2) - lat1)
    dlon = np.radians(np.asarray(lon2) - lon1) * np.cos(np.radians(lat1))
    return 6_371_000.0 * np.hypot(dlat, dlon)


CASES = [
    # (SourceCRS, PROJ string of the same frame with an explicit 3-parameter shift, sample lon/lat box)
    (SourceCRS("utm", datum="NAD27", zone=10), "+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176 +units=m",
     (-124.0, 36.0, -120.5, 40.0)),
    (SourceCRS("utm", datum="WGS72", zone=17), "+proj=utm +zone=17 +ellps=WGS72 +towgs84=0,0,4.5 +units=m",
     (-83.0, 38.0, -79.5, 41.0)),
    (SourceCRS("utm", datum="NAD83", zone=-19), "+proj=utm +zone=19 +south +ellps=GRS80 +towgs84=0,0,0 +units=m",
     (-71.0, -40.0, -67.0, -30.0)),
    (SourceCRS("geographic", datum="NAD27", units="arcsecond"),
     "+proj=longlat +ellps=clrk66 +towgs84=-8,160,176", (-85.0, 36.0, -84.0, 37.0)),
    (SourceCRS("geographic", datum="NAD27", units="degree"), "+proj=longlat +ellps=clrk66 +towgs84=-8,160,176",
     (-85.0, 36.0, -84.0, 37.0)),
    (SourceCRS("stateplane", datum="NAD27", units="us_foot", zone=403),
     "+proj=lcc +lat_0=36.5 +lon_0=-120.5 +lat_1=38.4333333333333 +lat_2=37.0666666666667 +x_0=609601.219202438 "
     "+y_0=0 +ellps=clrk66 +towgs84=-8,160,176 +units=us-ft", (-122.0, 36.5, -119.0, 38.5)),
    (SourceCRS("stateplane", datum="NAD83", units="metre", zone=202),
     "+proj=tmerc +lat_0=31 +lon_0=-111.916666666667 +k=0.9999 +x_0=213360 +y_0=0 +ellps=GRS80 +towgs84=0,0,0 "
     "+units=m", (-113.0, 31.5, -111.0, 37.0)),
    (SourceCRS("webmercator", datum="WGS84"), "EPSG:3857", (-10.0, -60.0, 40.0, 70.0)),
]


@pytest.mark.parametrize("crs,proj,box", CASES, ids=lambda v: getattr(v, "system", None) and
                         f"{v.system}-{v.datum}-{v.units}")
def test_point_transforms_match_proj_with_explicit_towgs84(crs, proj, box):
    rng = np.random.default_rng(7)
    lon = rng.uniform(box[0], box[2], 5_000)
    lat = rng.uniform(box[1], box[3], 5_000)
    t = Transformer.from_crs(WGS84, proj, always_xy=True)
    x, y = rp.lonlat_to_source(crs, lon, lat)
    px, py = t.transform(lon, lat)
    if crs.system == "geographic":
        scale = 1 / 3600 if crs.units == "arcsecond" else 1.0  # degrees per ground unit
        assert np.max(_ground_error_m(px, py, x * scale, y * scale)) < MM
        lon2, lat2 = rp.source_to_lonlat(crs, x, y)
        plon, plat = t.transform(x * scale, y * scale, direction="INVERSE")
        assert np.max(_ground_error_m(plon, plat, lon2, lat2)) < MM
        return
    unit = 1200 / 3937 if crs.units == "us_foot" else 1.0
    assert np.max(np.hypot(x - px, y - py)) * unit < MM
    lon2, lat2 = rp.source_to_lonlat(crs, x, y)
    plon, plat = t.transform(x, y, direction="INVERSE")
    assert np.max(_ground_error_m(plon, plat, lon2, lat2)) < MM


def test_nad27_shift_is_applied_not_dropped():
    # Leaving out the datum shift moves San Francisco by about 100 m; our chain must not.
    crs = SourceCRS("utm", datum="NAD27", zone=10)
    lon, lat = rp.source_to_lonlat(crs, np.array([550_000.0]), np.array([4_180_000.0]))
    no_shift = Transformer.from_crs("+proj=utm +zone=10 +ellps=clrk66 +units=m", "+proj=longlat +ellps=clrk66",
                                    always_xy=True).transform(550_000.0, 4_180_000.0)
    assert _ground_error_m(no_shift[0], no_shift[1], lon, lat)[0] > 50.0


def test_transforms_keep_array_shape():
    crs = SourceCRS("utm", datum="NAD27", zone=10)
    x = np.full((3, 4), 550_000.0)
    y = np.full((3, 4), 4_180_000.0)
    lon, lat = rp.source_to_lonlat(crs, x, y)
    assert lon.shape == (3, 4) and lat.shape == (3, 4)


# ---------------------------------------------------------------- bilinear sampling (GDAL's rules)

def _plane_grid(rows=40, cols=50, gt=(500_000.0, 30.0, 0.0, 4_200_000.0, 0.0, -30.0), crs=None, a=0.01, b=-0.02,
                c=100.0):
    """A grid holding the plane h = a*x + b*y' + c at each pixel centre (x, y' = y - gt3 in metres)."""
    cx = gt[0] + (np.arange(cols) + 0.5) * gt[1]
    cy = gt[3] + (np.arange(rows) + 0.5) * gt[5]
    h = a * cx[None, :] + b * (cy[:, None] - gt[3]) + c
    crs = crs or SourceCRS("utm", datum="NAD27", zone=10)
    plane = lambda x, y: a * x + b * (y - gt[3]) + c  # noqa: E731
    return Grid(elevation=h.astype(np.float32), geotransform=gt, crs=crs), plane


def test_bilinear_is_exact_on_a_plane_inside_the_centre_hull():
    g, plane = _plane_grid()
    rng = np.random.default_rng(8)
    gt = g.geotransform
    x = gt[0] + rng.uniform(0.5, 49.5, 5_000) * gt[1]
    y = gt[3] + rng.uniform(0.5, 39.5, 5_000) * gt[5]
    h = rp.sample_bilinear(g, x, y)
    assert h.dtype == np.float32
    np.testing.assert_allclose(h, plane(x, y), atol=1e-3)


def test_pixel_centres_return_the_stored_value():
    # GDAL's area convention: value [r, c] sits at gt0 + (c + 0.5) gt1.
    z = np.arange(12, dtype=np.float32).reshape(3, 4)
    g = Grid(z, (0.0, 10.0, 0.0, 30.0, 0.0, -10.0), SourceCRS("utm", zone=10))
    cols, rows = np.meshgrid(np.arange(4), np.arange(3))
    h = rp.sample_bilinear(g, 5.0 + 10 * cols, 25.0 - 10 * rows)
    np.testing.assert_array_equal(h, z)
    # halfway between two centres: the mean
    assert rp.sample_bilinear(g, np.array([10.0]), np.array([25.0]))[0] == pytest.approx(0.5)


def test_edge_half_pixel_takes_the_edge_value_and_outside_is_void():
    z = np.array([[1.0, 2.0], [3.0, 4.0]], dtype=np.float32)
    g = Grid(z, (0.0, 10.0, 0.0, 20.0, 0.0, -10.0), SourceCRS("utm", zone=10))
    # inside the area extent but outside the hull of pixel centres: GDAL keeps the in-grid neighbours
    h = rp.sample_bilinear(g, np.array([1.0, 19.0, 1.0]), np.array([19.0, 19.0, 1.0]))
    np.testing.assert_allclose(h, [1.0, 2.0, 3.0])
    out = rp.sample_bilinear(g, np.array([-0.001, 20.0, 5.0, 5.0, np.nan]),
                             np.array([15.0, 15.0, 20.001, 0.0, 15.0]))
    assert np.isnan(out).all()


def test_void_neighbour_renormalises_over_the_valid_ones():
    z = np.array([[10.0, np.nan], [30.0, 40.0]], dtype=np.float32)
    g = Grid(z, (0.0, 1.0, 0.0, 2.0, 0.0, -1.0), SourceCRS("utm", zone=10))
    # px = 0.75, py = 0.75 -> kernel at (0.25, 0.25): weights .5625, .1875 (void), .1875, .0625
    h = rp.sample_bilinear(g, np.array([0.75]), np.array([2 - 0.75]))
    expect = (0.5625 * 10 + 0.1875 * 30 + 0.0625 * 40) / (0.5625 + 0.1875 + 0.0625)
    assert h[0] == pytest.approx(expect, rel=1e-6)


def test_all_four_void_gives_void():
    z = np.full((2, 2), np.nan, dtype=np.float32)
    g = Grid(z, (0.0, 1.0, 0.0, 2.0, 0.0, -1.0), SourceCRS("utm", zone=10))
    assert np.isnan(rp.sample_bilinear(g, np.array([1.0]), np.array([1.0]))[0])


def test_point_inside_a_void_pixel_is_void_even_with_valid_neighbours():
    # GDAL's warper checks the containing pixel first: the void pixel's area stays void.
    z = np.array([[np.nan, 20.0], [30.0, 40.0]], dtype=np.float32)
    g = Grid(z, (0.0, 1.0, 0.0, 2.0, 0.0, -1.0), SourceCRS("utm", zone=10))
    h = rp.sample_bilinear(g, np.array([0.9, 1.1]), np.array([2 - 0.9, 2 - 0.9]))
    assert np.isnan(h[0])  # in pixel (0, 0): void although three of four neighbours are valid
    # in pixel (0, 1): kernel at (0.6, 0.4): weights .24 (void), .36, .16, .24 -> renormalised
    expect = (0.36 * 20 + 0.16 * 30 + 0.24 * 40) / 0.76
    assert h[1] == pytest.approx(expect, rel=1e-6)


# ---------------------------------------------------------------- tiles

def _lonlat_tile(z, x, y, size):
    """Tile pixel centres through PROJ (EPSG:3857 -> 4326): an independent referee for tile_lonlat."""
    n = 2 ** z
    half = math.pi * 6378137.0
    span = 2 * half / n
    j = (np.arange(size) + 0.5) / size
    mx = -half + (x + j) * span
    my = half - (y + j) * span
    MX, MY = np.meshgrid(mx, my)
    t = Transformer.from_crs("EPSG:3857", "EPSG:4326", always_xy=True)
    return t.transform(MX, MY)


def _tile_containing(lon, lat, z):
    n = 2 ** z
    x = int((lon + 180) / 360 * n)
    y = int((1 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2 * n)
    return x, y


def test_tile_lonlat_matches_proj():
    lon, lat = rp.tile_lonlat(13, 1309, 3165, 64)
    plon, plat = _lonlat_tile(13, 1309, 3165, 64)
    np.testing.assert_allclose(lon, plon, atol=1e-10)
    np.testing.assert_allclose(lat, plat, atol=1e-10)


def test_warp_tile_on_a_plane_matches_direct_evaluation():
    # A 30 m plane in NAD27 / UTM 10 near San Francisco; expected heights from PROJ's coordinates.
    g, plane = _plane_grid(rows=300, cols=300, gt=(540_000.0, 30.0, 0.0, 4_190_000.0, 0.0, -30.0))
    z = 13
    x, y = _tile_containing(-122.5, 37.8, z)  # inside the grid (-122.54..-122.44)
    h = rp.warp_tile([g], z, x, y, size=256)
    assert h.shape == (256, 256) and h.dtype == np.float32
    lon, lat = _lonlat_tile(z, x, y, 256)
    t = Transformer.from_crs(WGS84, "+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176 +units=m", always_xy=True)
    sx, sy = t.transform(lon, lat)
    gt = g.geotransform
    px, py = (sx - gt[0]) / gt[1], (sy - gt[3]) / gt[5]
    inner = (px > 0.5) & (px < 299.5) & (py > 0.5) & (py < 299.5)
    outside = (px < 0) | (px >= 300) | (py < 0) | (py >= 300)
    assert inner.sum() > 10_000, "tile barely overlaps the grid: test set up wrong"
    # 1 mm in position on a slope of 0.02 is 2e-5 m; float32 at ~5500 m is 5e-4 m
    np.testing.assert_allclose(h[inner], plane(sx, sy)[inner], atol=2e-3)
    assert np.isnan(h[outside]).all()


def test_warp_tile_mosaics_adjacent_grids_first_valid_wins():
    full, plane = _plane_grid(rows=300, cols=300, gt=(540_000.0, 30.0, 0.0, 4_190_000.0, 0.0, -30.0))
    west = Grid(full.elevation[:, :150].copy(), full.geotransform, full.crs)
    east_gt = (540_000.0 + 150 * 30.0, 30.0, 0.0, 4_190_000.0, 0.0, -30.0)
    east = Grid(full.elevation[:, 150:].copy(), east_gt, full.crs)
    z = 13
    x, y = _tile_containing(-122.5, 37.8, z)
    whole = rp.warp_tile([full], z, x, y)
    parts = rp.warp_tile([west, east], z, x, y)
    both = ~np.isnan(whole)
    # away from the seam (one pixel each side) the mosaic is the single grid
    lon, lat = _lonlat_tile(z, x, y, 256)
    sx, _ = Transformer.from_crs(WGS84, "+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176",
                                 always_xy=True).transform(lon, lat)
    away = both & (np.abs(sx - east_gt[0]) > 45.0)
    np.testing.assert_array_equal(parts[away], whole[away])
    assert np.isnan(parts).sum() <= np.isnan(whole).sum() + 256 * 4
    # overlapping grids: the first valid one wins; a void in the first falls through to the second
    a = Grid(np.full((300, 300), 1.0, np.float32), full.geotransform, full.crs)
    zb = np.full((300, 300), 2.0, np.float32)
    b = Grid(zb, full.geotransform, full.crs)
    za = a.elevation.copy()
    za[100:200, 100:200] = np.nan
    a_holed = Grid(za, full.geotransform, full.crs)
    h = rp.warp_tile([a_holed, b], z, x, y)
    vals = set(np.unique(h[~np.isnan(h)]).tolist())
    assert vals <= {1.0, 2.0} and 2.0 in vals and 1.0 in vals
    assert set(np.unique(rp.warp_tile([a, b], z, x, y)[both]).tolist()) == {1.0}


def test_warp_tile_far_from_the_grid_is_all_void():
    g, _ = _plane_grid()
    h = rp.warp_tile([g], 10, 0, 0)
    assert np.isnan(h).all()


def test_grid_bounds_match_proj_transform_bounds():
    g, _ = _plane_grid(rows=466, cols=370, gt=(543_975.0, 30.0, 0.0, 4_191_945.0, 0.0, -30.0))
    w, s, e, n = rp.grid_bounds_lonlat(g)
    t = Transformer.from_crs("+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176 +units=m", WGS84, always_xy=True)
    pb = t.transform_bounds(543_975.0, 4_191_945.0 - 466 * 30, 543_975.0 + 370 * 30, 4_191_945.0, densify_pts=64)
    np.testing.assert_allclose([w, s, e, n], pb, atol=1e-8)


# ---------------------------------------------------------------- refusals

def test_unsupported_inputs_are_refused_by_name():
    g, _ = _plane_grid()
    with pytest.raises(ProjectionError, match="0.5"):
        rp.grid_bounds_lonlat(Grid(g.elevation, (0.0, 1.0, 0.5, 0.0, 0.0, -1.0), g.crs))
    with pytest.raises(ProjectionError, match="UNKNOWN"):
        rp.source_to_lonlat(SourceCRS("utm", datum="UNKNOWN", zone=10), [0.0], [0.0])
    with pytest.raises(ProjectionError, match="0999"):
        rp.source_to_lonlat(SourceCRS("stateplane", datum="NAD27", units="us_foot", zone=999), [0.0], [0.0])
    with pytest.raises(ProjectionError, match="61"):
        rp.source_to_lonlat(SourceCRS("utm", zone=61), [0.0], [0.0])
    with pytest.raises(ProjectionError, match="radian"):
        rp.source_to_lonlat(SourceCRS("utm", zone=10, units="radian"), [0.0], [0.0])
    with pytest.raises(ValueError, match="out of range|outside"):
        rp.warp_tile([g], 3, 8, 0)


@pytest.mark.parametrize("z", [13, 7])
def test_interpolated_datum_shift_equals_the_exact_shift_per_pixel(z):
    # Heights equal to the source easting (a slope-1 plane) turn a position error into a height error.
    lon, lat = -122.5, 37.8
    x, y = _tile_containing(lon, lat, z)
    xmin, ymin, xmax, ymax = rp.tile_bounds_mercator(z, x, y)
    crs = SourceCRS("utm", datum="NAD27", zone=10)
    # a grid covering the tile, spacing ~ the tile's pixel size
    (x0, x1), (y0, y1) = [
        (float(v.min()), float(v.max())) for v in rp.lonlat_to_source(crs, *rp.tile_lonlat(z, x, y, 8))]
    step = (xmax - xmin) / 256
    cols, rows = int((x1 - x0) / step) + 40, int((y1 - y0) / step) + 40
    gt = (x0 - 20 * step, step, 0.0, y1 + 20 * step, 0.0, -step)
    xc = gt[0] + cols * step / 2
    cx = gt[0] + (np.arange(cols) + 0.5) * step
    g = Grid(np.broadcast_to((cx - xc)[None, :], (rows, cols)).astype(np.float32).copy(), gt, crs)
    fast = rp.warp_tile([g], z, x, y)
    exact = _geo.warp_mercator(rp.frame_of(crs), g.elevation, gt, xmin, ymax, (xmax - xmin) / 256, 256, 256,
                               exact_shift=True)
    assert np.isnan(fast).sum() == 0 and np.isnan(exact).sum() == 0
    ulp = np.spacing(np.float32(np.abs(exact).max()))
    assert np.max(np.abs(fast - exact)) <= 4 * ulp + 2e-5, (np.max(np.abs(fast - exact)), ulp)


def test_global_geographic_grid_bounds_and_low_zoom_tiles_are_whole():
    g = Grid(np.ones((180, 360), np.float32), (-180.0, 1.0, 0.0, 90.0, 0.0, -1.0),
             SourceCRS("geographic", datum="NAD27", units="degree"))
    w, s, e, n = rp.grid_bounds_lonlat(g)
    assert (w, e) == (-180.0, 180.0) and s < -89.99 and n > 89.99
    for z, x, y in [(0, 0, 0), (3, 0, 0), (3, 7, 7)]:
        assert not np.isnan(rp.warp_tile([g], z, x, y)).any(), (z, x, y)


def test_grid_ending_on_the_antimeridian_keeps_its_own_bounds():
    g = Grid(np.ones((10, 10), np.float32), (179.0, 0.1, 0.0, 60.0, 0.0, -0.1),
             SourceCRS("geographic", datum="WGS84", units="degree"))
    assert rp.grid_bounds_lonlat(g) == pytest.approx((179.0, 59.0, 180.0, 60.0))


@pytest.mark.parametrize("which,lon,lat,zooms", [
    ("sfnorth", -122.45, 37.78, (10, 12, 13, 15)),
    ("jacksboro", -84.2, 36.6, (5, 8, 11)),
])
def test_approximate_warp_equals_exact_warp_and_keeps_the_void_mask(usgsdem_dir, which, lon, lat, zooms):
    """warp_tile(approx=True) (exact transform on a 16-pixel lattice, bilinear between) gives the
    exact warp to well under the Terrarium step, with the same voids (GDAL's containing-pixel
    rule), and really uses the lattice at the max zooms (else this would test the fallback)."""
    g = read(usgsdem_dir / "San_Fran_North.dem").to_grid() if which == "sfnorth" else jacksboro_grid()
    for z in zooms:
        x, y = _tile_containing(lon, lat, z)
        exact = rp.warp_tile([g], z, x, y)
        approx, used = rp._warp_tile([g], z, x, y, 256, True, rp.APPROX_TOLERANCE, rp.APPROX_STEP)
        if z == zooms[-1]:
            assert used == [True], z
        np.testing.assert_array_equal(np.isnan(exact), np.isnan(approx))
        assert np.isfinite(exact).any()
        # 0.002 source pixels of position error on slopes of up to ~45 degrees (30 m posts).
        assert np.nanmax(np.abs(exact - approx)) < 0.1, z


def test_approximate_warp_falls_back_to_exact_where_the_lattice_misses(usgsdem_dir):
    """A tolerance no lattice can meet: the check refuses it and the tile is the exact warp, bit
    for bit; a lattice that passes differs from exact (so the fallback is really taken)."""
    g = read(usgsdem_dir / "San_Fran_North.dem").to_grid()
    z = 13
    x, y = _tile_containing(-122.45, 37.78, z)
    exact = rp.warp_tile([g], z, x, y)
    strict, used = rp._warp_tile([g], z, x, y, 256, True, 1e-12, 16)
    assert used == [False]
    np.testing.assert_array_equal(strict, exact)
    loose, used = rp._warp_tile([g], z, x, y, 256, True, 0.002, 16)
    assert used == [True] and not np.array_equal(loose, exact)
    with pytest.raises(ValueError, match="step"):
        rp.warp_tile([g], z, x, y, approx=True, step=0)
