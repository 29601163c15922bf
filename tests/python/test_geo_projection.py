"""The binding's projections against PROJ (pyproj): UTM, geocentric, LocalCartesian, LCC, datum shift.

Every comparison is in metres on the ground and must hold to 1 mm.
"""
from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from ingest import _geo
from ingest.crs import ELLIPSOIDS

MM = 1e-3
ELLPS = {"clarke1866": "clrk66", "grs80": "GRS80", "wgs84": "WGS84", "wgs72": "WGS72"}


def _ground_error_m(lon1, lat1, lon2, lat2) -> np.ndarray:
    """Distance in metres between two lon/lat sets (small differences; sphere of 6371 km is plenty)."""
    r = 6_371_000.0
    dlat = np.radians(lat2 - lat1)
    dlon = np.radians(lon2 - lon1) * np.cos(np.radians(lat1))
    return r * np.hypot(dlat, dlon)


def _zone_points(zone: int, south: bool, n: int = 40_000, seed: int = 0):
    """Points filling a whole UTM zone (its 6 degrees of longitude, 0..84 degrees of latitude)."""
    rng = np.random.default_rng(seed)
    lon0 = 6.0 * zone - 183.0
    lon = rng.uniform(lon0 - 3.0, lon0 + 3.0, n)
    lat = rng.uniform(0.0, 84.0, n)
    # and the zone's corners and edges, where TM approximations are worst
    edge_lat = np.linspace(0, 84, 85)
    lon = np.concatenate([lon, np.full(85, lon0 - 3.0), np.full(85, lon0 + 3.0)])
    lat = np.concatenate([lat, edge_lat, edge_lat])
    if south:
        lat = -lat
    return lon, lat


@pytest.mark.parametrize("ellipsoid", ["clarke1866", "grs80", "wgs84"])
@pytest.mark.parametrize("zone,south", [(10, False), (17, False), (33, True)])
def test_utm_matches_proj_within_a_millimetre_across_a_zone(ellipsoid, zone, south):
    e = ELLIPSOIDS[ellipsoid]
    proj = f"+proj=utm +zone={zone} {'+south ' if south else ''}+ellps={ELLPS[ellipsoid]} +units=m"
    t = Transformer.from_crs(f"+proj=longlat +ellps={ELLPS[ellipsoid]}", proj, always_xy=True)
    lon, lat = _zone_points(zone, south)
    x, y = _geo.utm_forward(zone, not south, e.a, e.f, lon, lat)
    px, py = t.transform(lon, lat)
    assert np.max(np.hypot(x - px, y - py)) < MM
    # reverse on PROJ's own grid coordinates
    lon2, lat2 = _geo.utm_reverse(zone, not south, e.a, e.f, px, py)
    plon, plat = t.transform(px, py, direction="INVERSE")
    assert np.max(_ground_error_m(plon, plat, lon2, lat2)) < MM


@pytest.mark.parametrize("ellipsoid", ["clarke1866", "wgs84", "wgs72"])
def test_geocentric_matches_proj_cart(ellipsoid):
    e = ELLIPSOIDS[ellipsoid]
    rng = np.random.default_rng(1)
    n = 20_000
    lon = rng.uniform(-180, 180, n)
    lat = rng.uniform(-90, 90, n)
    h = rng.uniform(-500, 9000, n)
    t = Transformer.from_pipeline(f"+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                                  f"+step +proj=cart +ellps={ELLPS[ellipsoid]}")
    X, Y, Z = _geo.geocentric_forward(e.a, e.f, lat, lon, h)
    PX, PY, PZ = t.transform(lon, lat, h)
    assert np.max(np.abs(np.stack([X - PX, Y - PY, Z - PZ]))) < MM
    lat2, lon2, h2 = _geo.geocentric_reverse(e.a, e.f, PX, PY, PZ)
    plon, plat, ph = t.transform(PX, PY, PZ, direction="INVERSE")
    assert np.max(_ground_error_m(plon, plat, lon2, lat2)) < MM
    assert np.max(np.abs(h2 - ph)) < MM


def test_local_cartesian_matches_proj_topocentric():
    e = ELLIPSOIDS["wgs84"]
    lat0, lon0, h0 = 37.77, -122.45, 120.0
    rng = np.random.default_rng(2)
    n = 20_000
    lat = lat0 + rng.uniform(-0.5, 0.5, n)
    lon = lon0 + rng.uniform(-0.5, 0.5, n)
    h = rng.uniform(-50, 1500, n)
    t = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0} +lon_0={lon0} +h_0={h0}")
    E, N, U = _geo.local_cartesian_forward(lat0, lon0, h0, lat, lon, h, e.a, e.f)
    PE, PN, PU = t.transform(lon, lat, h)
    assert np.max(np.abs(np.stack([E - PE, N - PN, U - PU]))) < MM
    # the origin is the origin, and up is up
    o = _geo.local_cartesian_forward(lat0, lon0, h0, np.array([lat0]), np.array([lon0]), np.array([h0 + 10.0]),
                                     e.a, e.f)
    np.testing.assert_allclose([o[0][0], o[1][0], o[2][0]], [0.0, 0.0, 10.0], atol=1e-9)
    lat2, lon2, h2 = _geo.local_cartesian_reverse(lat0, lon0, h0, PE, PN, PU, e.a, e.f)
    assert np.max(_ground_error_m(lon, lat, lon2, lat2)) < MM
    assert np.max(np.abs(h2 - h)) < MM


@pytest.mark.parametrize("stdlat2", [None, 36.0])
def test_lcc_one_and_two_parallels_match_proj(stdlat2):
    e = ELLIPSOIDS["clarke1866"]
    lat0, lon0, fe, fn = 33.5, -118.0, 600_000.0, 100_000.0
    if stdlat2 is None:  # 1SP: the standard parallel is the latitude of origin, scale k0 on it
        stdlat1, k0 = lat0, 0.9999
        proj = f"+proj=lcc +lat_1={lat0} +lat_0={lat0} +k_0={k0} +lon_0={lon0} +x_0={fe} +y_0={fn} +ellps=clrk66"
        s2 = float("nan")
    else:
        stdlat1, k0, s2 = 34.0, 1.0, stdlat2
        proj = (f"+proj=lcc +lat_1={stdlat1} +lat_2={stdlat2} +lat_0={lat0} +lon_0={lon0} +x_0={fe} +y_0={fn} "
                "+ellps=clrk66")
    t = Transformer.from_crs("+proj=longlat +ellps=clrk66", proj, always_xy=True)
    rng = np.random.default_rng(4)
    lon = lon0 + rng.uniform(-6, 6, 20_000)
    lat = rng.uniform(25, 45, 20_000)
    x, y = _geo.lcc_forward(e.a, e.f, stdlat1, s2, k0, lat0, lon0, fe, fn, lon, lat)
    px, py = t.transform(lon, lat)
    assert np.max(np.hypot(x - px, y - py)) < MM
    lon2, lat2 = _geo.lcc_reverse(e.a, e.f, stdlat1, s2, k0, lat0, lon0, fe, fn, px, py)
    assert np.max(_ground_error_m(lon, lat, lon2, lat2)) < MM


def test_tm_with_latitude_of_origin_matches_proj():
    e = ELLIPSOIDS["grs80"]
    t = Transformer.from_crs("+proj=longlat +ellps=GRS80",
                             "+proj=tmerc +lat_0=31 +lon_0=-110.1666666667 +k=0.9999 +x_0=213360 +y_0=0 +ellps=GRS80",
                             always_xy=True)
    rng = np.random.default_rng(5)
    lon = -110.1666666667 + rng.uniform(-2, 2, 10_000)
    lat = rng.uniform(31, 37.5, 10_000)
    x, y = _geo.tm_forward(e.a, e.f, 0.9999, -110.1666666667, 213360.0, 0.0, lon, lat, lat0=31.0)
    px, py = t.transform(lon, lat)
    assert np.max(np.hypot(x - px, y - py)) < MM
    lon2, lat2 = _geo.tm_reverse(e.a, e.f, 0.9999, -110.1666666667, 213360.0, 0.0, px, py, lat0=31.0)
    assert np.max(_ground_error_m(lon, lat, lon2, lat2)) < MM


@pytest.mark.parametrize("ellps,towgs84,a,f", [
    ("clrk66", (-8.0, 160.0, 176.0), ELLIPSOIDS["clarke1866"].a, ELLIPSOIDS["clarke1866"].f),
    ("WGS72", (0.0, 0.0, 4.5), ELLIPSOIDS["wgs72"].a, ELLIPSOIDS["wgs72"].f),
])
def test_three_parameter_shift_matches_proj_towgs84(ellps, towgs84, a, f):
    w = ELLIPSOIDS["wgs84"]
    rng = np.random.default_rng(6)
    lon = rng.uniform(-125, -66, 20_000)
    lat = rng.uniform(24, 50, 20_000)
    tw = ",".join(str(v) for v in towgs84)
    t = Transformer.from_crs(f"+proj=longlat +ellps={ellps} +towgs84={tw}", "+proj=longlat +datum=WGS84",
                             always_xy=True)
    lon2, lat2 = _geo.datum_shift_3(a, f, w.a, w.f, *towgs84, lon, lat)
    plon, plat = t.transform(lon, lat)
    assert np.max(_ground_error_m(plon, plat, lon2, lat2)) < MM
    # the shift is real: tens of metres for NAD27, metres for WGS72
    assert np.median(_ground_error_m(lon, lat, lon2, lat2)) > 1.0


def test_inlined_series_equals_geographiclib_class_everywhere():
    # The fast path (krueger.hpp) against GeographicLib::TransverseMercator over the whole sphere,
    # including where the fast path hands over to the library (|dlon| > 60, poles).
    e = ELLIPSOIDS["clarke1866"]
    rng = np.random.default_rng(11)
    lon = np.concatenate([rng.uniform(-180, 180, 50_000), [-123.0, -123.0, -63.0, -183.0 + 0.5]])
    lat = np.concatenate([rng.uniform(-90, 90, 50_000), [90.0, -90.0, 0.0, 10.0]])
    fx, fy = _geo.tm_forward(e.a, e.f, 0.9996, -123.0, 500_000.0, 0.0, lon, lat)
    rx, ry = _geo.tm_forward(e.a, e.f, 0.9996, -123.0, 500_000.0, 0.0, lon, lat, reference=True)
    near = np.abs(((lon + 123.0 + 180.0) % 360.0) - 180.0) < 80  # the series' nm-accurate region
    assert np.max(np.hypot(fx - rx, fy - ry)[near]) < 1e-8
    np.testing.assert_allclose(fx, rx, rtol=1e-12, atol=1e-6)
    lon2, lat2 = _geo.tm_reverse(e.a, e.f, 0.9996, -123.0, 500_000.0, 0.0, rx[near], ry[near])
    rlon2, rlat2 = _geo.tm_reverse(e.a, e.f, 0.9996, -123.0, 500_000.0, 0.0, rx[near], ry[near], reference=True)
    assert np.max(_ground_error_m(rlon2, rlat2, lon2, lat2)) < 1e-8


@pytest.mark.parametrize("stdlats", [(34.0, 36.0), (33.5, float("nan")), (-36.0, -34.0), (40.0, 41.6666666667)])
def test_inlined_lcc_equals_geographiclib_class(stdlats):
    e = ELLIPSOIDS["grs80"]
    s1, s2 = stdlats
    lat0 = s1 if np.isnan(s2) else (s1 + s2) / 2 - 1
    args = (e.a, e.f, s1, s2, 0.9999 if np.isnan(s2) else 1.0, lat0, -118.0, 2_000_000.0, 500_000.0)
    rng = np.random.default_rng(12)
    hemi = np.sign(s1)
    # the cone's hemisphere out to 100 degrees of longitude (the fast path hands over past 90), and its pole
    lon = np.concatenate([-118.0 + rng.uniform(-100, 100, 40_000), [-118.0]])
    lat = np.concatenate([rng.uniform(0.0, 89.9, 40_000), [90.0]]) * hemi
    fx, fy = _geo.lcc_forward(*args, lon, lat)
    rx, ry = _geo.lcc_forward(*args, lon, lat, reference=True)
    both = np.isfinite(rx) & np.isfinite(ry)
    assert both.sum() > 39_000
    assert np.max(np.hypot(fx - rx, fy - ry)[both]) < 1e-7  # coordinates up to 1e7 m: rounding
    lon2, lat2 = _geo.lcc_reverse(*args, rx[both], ry[both])
    rlon2, rlat2 = _geo.lcc_reverse(*args, rx[both], ry[both], reference=True)
    assert np.max(_ground_error_m(rlon2, rlat2, lon2, lat2)) < 1e-7
