"""The C++ extension builds, imports and round-trips points through UTM (issue 2's proof of build)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from ingest import _geo

WGS84 = (6378137.0, 1 / 298.257223563)


def test_extension_reports_geographiclib_version():
    major = int(_geo.geographiclib_version.split(".")[0])
    assert major >= 2


def test_utm_round_trip_is_sub_nanometre_across_a_zone():
    rng = np.random.default_rng(3)
    lon = rng.uniform(-126.0, -120.0, 20_000)  # UTM 10, a little past its edges
    lat = rng.uniform(0.0, 80.0, 20_000)
    e, n = _geo.utm_forward(10, True, *WGS84, lon, lat)
    assert np.all((e > 100_000) & (e < 900_000)), "eastings outside the zone's plausible range"
    lon2, lat2 = _geo.utm_reverse(10, True, *WGS84, e, n)
    np.testing.assert_allclose(lon2, lon, rtol=0, atol=1e-11)
    np.testing.assert_allclose(lat2, lat, rtol=0, atol=1e-11)


def test_utm_known_point_matches_the_definition():
    # On the central meridian at the equator: easting is the false easting, northing 0.
    e, n = _geo.utm_forward(31, True, *WGS84, np.array([3.0]), np.array([0.0]))
    assert e[0] == 500_000.0 and abs(n[0]) < 1e-9
    e, n = _geo.utm_forward(31, False, *WGS84, np.array([3.0]), np.array([0.0]))
    assert n[0] == 10_000_000.0


def test_mismatched_lengths_raise_naming_both():
    with pytest.raises(ValueError, match="3 vs 4"):
        _geo.utm_forward(10, True, *WGS84, np.zeros(3), np.zeros(4))


def test_bad_utm_zone_is_refused_with_the_value():
    with pytest.raises(ValueError, match="61"):
        _geo.utm_forward(61, True, *WGS84, np.zeros(1), np.zeros(1))


def test_threaded_results_equal_single_threaded_and_env_caps_threads():
    rng = np.random.default_rng(5)
    lon = rng.uniform(-126.0, -120.0, 100_000)
    lat = rng.uniform(0.0, 80.0, 100_000)
    try:
        _geo.set_threads(1)
        one = _geo.utm_forward(10, True, *WGS84, lon, lat)
        _geo.set_threads(2)
        two = _geo.utm_forward(10, True, *WGS84, lon, lat)
    finally:
        _geo.set_threads(0)
    np.testing.assert_array_equal(one[0], two[0])
    np.testing.assert_array_equal(one[1], two[1])
    out = subprocess.run([sys.executable, "-c", "from ingest import _geo; print(_geo.get_threads())"],
                         env={**os.environ, "HEIGHTCAST_GEO_THREADS": "1"}, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"
