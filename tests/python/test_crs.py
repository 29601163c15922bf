"""ingest.crs and ingest.stateplane: the numbers behind the names, checked against the EPSG dataset."""
from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest
from pyproj import CRS, Transformer
from pyproj.transformer import TransformerGroup

from ingest import reproject as rp
from ingest import stateplane
from ingest.crs import DATUMS, ELLIPSOIDS, SourceCRS, datum_info, epsg_of, from_epsg
from ingest.errors import ProjectionError

WGS84 = "+proj=longlat +datum=WGS84"
MM = 1e-3
PROJ_ELLPS = {"clarke1866": "clrk66", "grs80": "GRS80", "wgs84": "WGS84", "wgs72": "WGS72"}


def _pinned(epsg: int) -> str:
    """EPSG's definition of a projected CRS, with our 3-parameter shift in place of its datum."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "you will likely lose information": not here
        p = CRS.from_epsg(epsg).to_proj4().replace("+type=crs", "")
    p = p.replace("+datum=NAD27", "+ellps=clrk66 +towgs84=-8,160,176")
    p = p.replace("+datum=NAD83", "+ellps=GRS80 +towgs84=0,0,0")
    return p


@pytest.mark.parametrize("key", sorted(stateplane.ZONES), ids=lambda k: f"{k[0]}-{k[1]:04d}")
def test_every_state_plane_zone_matches_its_epsg_definition(key):
    z = stateplane.ZONES[key]
    units = "us_foot" if z.datum == "NAD27" else "metre"
    crs = SourceCRS("stateplane", datum=z.datum, units=units, zone=z.fips)  # type: ignore[arg-type]
    assert epsg_of(crs) == z.epsg
    t = Transformer.from_crs(WGS84, _pinned(z.epsg), always_xy=True)
    rng = np.random.default_rng(z.fips)
    lon = z.lon0 + rng.uniform(-2.5, 2.5, 4_000)
    lat = z.lat0 + rng.uniform(0.0, 3.0, 4_000)
    x, y = rp.lonlat_to_source(crs, lon, lat)
    px, py = t.transform(lon, lat)
    unit_m = 1200 / 3937 if units == "us_foot" else 1.0
    assert np.max(np.hypot(x - px, y - py)) * unit_m < MM
    lon2, lat2 = rp.source_to_lonlat(crs, px, py)
    np.testing.assert_allclose(lon2, lon, atol=1e-8)  # 1e-8 degree is about 1 mm
    np.testing.assert_allclose(lat2, lat, atol=1e-8)


def test_state_plane_origin_has_the_false_origin():
    z = stateplane.zone("NAD83", 403)
    crs = SourceCRS("stateplane", datum="NAD83", units="metre", zone=403)
    x, y = rp.lonlat_to_source(crs, [z.lon0], [z.lat0])
    assert x[0] == pytest.approx(2_000_000.0, abs=1e-6) and y[0] == pytest.approx(500_000.0, abs=1e-6)


def test_unsupported_state_plane_zone_is_refused_by_name():
    with pytest.raises(ProjectionError, match=r"3301.*NAD27"):
        stateplane.zone("NAD27", 3301)
    with pytest.raises(ProjectionError, match=r"0407.*NAD83"):  # California VII exists only in SPCS 27
        stateplane.zone("NAD83", 407)
    with pytest.raises(ProjectionError, match="WGS84"):
        rp.lonlat_to_source(SourceCRS("stateplane", datum="WGS84", zone=401), [-120.0], [37.0])


def test_ellipsoids_match_epsg():
    for name, code in [("clarke1866", 7008), ("grs80", 7019), ("wgs84", 7030), ("wgs72", 7043)]:
        e = CRS.from_user_input(f"+proj=longlat +ellps={PROJ_ELLPS[name]}").ellipsoid
        assert ELLIPSOIDS[name].a == pytest.approx(e.semi_major_metre, abs=1e-6), code
        assert 1 / ELLIPSOIDS[name].f == pytest.approx(e.inverse_flattening, abs=1e-9), code


def test_datums_pick_the_right_ellipsoid():
    assert datum_info("NAD27").ellipsoid.name == "Clarke 1866"
    assert datum_info("NAD83").ellipsoid.name == "GRS 1980"
    assert datum_info("WGS72").ellipsoid.name == "WGS 72"
    assert datum_info("WGS84").ellipsoid.name == "WGS 84"
    with pytest.raises(ProjectionError, match="UNKNOWN"):
        datum_info("UNKNOWN")


@pytest.mark.parametrize("code", [4267, 4269, 4326, 4322, 26710, 26910, 32610, 32733, 32217, 26741, 26949, 3857])
def test_epsg_round_trip_and_same_frame_as_proj(code):
    crs = from_epsg(code)
    assert epsg_of(crs) == code
    assert epsg_of(SourceCRS(crs.system, crs.datum, crs.units, crs.zone)) == code  # without the epsg field
    # the same frame as PROJ's EPSG definition (projection and ellipsoid; datum shift pinned)
    src = CRS.from_epsg(code)
    if src.is_projected:
        t = Transformer.from_crs(src.geodetic_crs, src, always_xy=True)
        lon0 = src.coordinate_operation.params[1].value if crs.system != "utm" else 6.0 * abs(crs.zone) - 183.0
        lon = np.array([lon0 - 0.5, lon0 + 0.7])
        lat = np.array([-20.0, -10.0]) if (crs.zone or 0) < 0 else np.array([33.0, 36.0])
        px, py = t.transform(lon, lat)
        # our chain with the datum shift, compared after PROJ's geodetic -> WGS84 with the same shift
        info = DATUMS[crs.datum]
        tw = ",".join(str(v) for v in info.towgs84)
        ell = PROJ_ELLPS[next(k for k, v in ELLIPSOIDS.items() if v == info.ellipsoid)]
        wlon, wlat = Transformer.from_crs(f"+proj=longlat +ellps={ell} +towgs84={tw}", WGS84,
                                          always_xy=True).transform(lon, lat)
        x, y = rp.lonlat_to_source(crs, wlon, wlat)
        unit_m = src.axis_info[0].unit_conversion_factor
        assert np.max(np.hypot(x - px, y - py)) * unit_m < 2 * MM


def test_unknown_epsg_is_refused_by_code():
    with pytest.raises(ProjectionError, match="EPSG:2062"):
        from_epsg(2062)


def test_wgs72_translation_only_error_is_as_documented():
    # crs.py says: ignoring EPSG:1237's rotation and scale leaves WGS72 points off by up to 17 m.
    rng = np.random.default_rng(9)
    lon = rng.uniform(-180, 180, 2_000)
    lat = rng.uniform(-80, 80, 2_000)
    full = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=cart +ellps=WGS72 "
        "+step +proj=helmert +x=0 +y=0 +z=4.5 +rx=0 +ry=0 +rz=0.554 +s=0.2263 +convention=position_vector "
        "+step +inv +proj=cart +ellps=WGS84 +step +proj=unitconvert +xy_in=rad +xy_out=deg")
    flon, flat = full.transform(lon, lat)
    crs = SourceCRS("geographic", datum="WGS72", units="degree")
    olon, olat = rp.source_to_lonlat(crs, lon, lat)
    err = 6_371_000 * np.hypot(np.radians(olat - flat), np.radians(olon - flon) * np.cos(np.radians(lat)))
    assert err.max() < 18.0
    assert err.max() > 10.0  # the doc would be wrong the other way too


@pytest.mark.parametrize("datum,code", [("NAD27", 1173), ("OLD_HAWAIIAN", 15824), ("PUERTO_RICO", 1893),
                                        ("WGS72", 1237)])
def test_datum_translations_are_the_cited_epsg_transformations(datum, code):
    info = DATUMS[datum]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        group = TransformerGroup(f"EPSG:{info.epsg_geographic}", "EPSG:4326", allow_ballpark=False)
    (t,) = [t for t in group.transformers if json.loads(t.to_json()).get("id", {}).get("code") == code]
    m = re.search(r"helmert x=(\S+) y=(\S+) z=(\S+)", t.definition)
    assert m, t.definition
    assert tuple(float(v) for v in m.groups()) == info.towgs84
