"""server/headless/sun.py: NOAA's solar position against NREL SPA's published table, Meeus's worked
example, and the TypeScript twin (web/src/sun.ts) on the same random inputs."""
from __future__ import annotations

import json
import math
from datetime import datetime, timedelta, timezone

import pytest

from server.headless import sun as S
from tests.helpers import REPO, run_vitest

TABLE = REPO / "tests" / "web" / "fixtures" / "sun_spa_reference.csv"


def _rows():
    for line in TABLE.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            when, lat, lon, az, zen = line.split(",")
            yield S.parse_instant(when), float(lat), float(lon), float(az), float(zen)


def _angle(a: float, b: float) -> float:
    return abs((a - b + 540.0) % 360.0 - 180.0)


def test_sun_position_matches_nrel_spa_table_within_a_tenth_of_a_degree():
    rows = list(_rows())
    assert len(rows) >= 60
    for when, lat, lon, az, zen in rows:
        s = S.sun_position(lon, lat, when)
        assert _angle(s.azimuth, az) <= 0.1, (when, lat, lon, s.azimuth, az)
        assert abs(s.elevation - (90.0 - zen)) <= 0.1, (when, lat, lon, s.elevation, 90.0 - zen)


def test_solar_coordinates_give_meeus_example_25a_and_28b():
    # Meeus, Astronomical Algorithms (2nd ed.), Example 25.a, 1992 October 13.0 TD: apparent
    # longitude 199.90895, obliquity 23.43999, declination -7.78507 degrees; Example 28.b: E = +13m42.7s
    dec, eot, lam, eps = S.solar_coordinates(2448908.5)
    assert abs(lam - 199.90895) < 2e-4
    assert abs(eps - 23.43999) < 2e-5
    assert abs(dec - -7.78507) < 2e-4
    assert abs(eot - (13 + 42.7 / 60)) < 0.01


def test_sun_direction_points_the_renderer_at_the_bearing():
    east = S.sun_direction(90.0, 0.0)
    assert east == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    south_high = S.sun_direction(180.0, 60.0)
    assert south_high == pytest.approx([0.0, -0.5, math.sqrt(3) / 2], abs=1e-12)


def test_parse_instant_reads_offsets_and_names_bad_text():
    assert S.parse_instant("2026-06-21T12:30:00-05:00") == datetime(2026, 6, 21, 17, 30, tzinfo=timezone.utc)
    assert S.parse_instant("2026-06-21T17:30") == datetime(2026, 6, 21, 17, 30, tzinfo=timezone.utc)
    with pytest.raises(ValueError, match="noon"):
        S.parse_instant("noon")
    with pytest.raises(ValueError, match="91"):
        S.sun_position(0.0, 91.0, datetime(2026, 1, 1))


def test_python_and_typescript_give_the_same_sun(tmp_path):
    out = tmp_path / "sun.json"
    run_vitest("tests/web/sun.test.ts", {"HEIGHTCAST_SUN_DUMP": str(out)})
    cases = json.loads(out.read_text(encoding="utf-8"))
    assert len(cases) == 500
    for c in cases:
        s = S.sun_position(c["lon"], c["lat"], c["ms"])
        assert _angle(s.azimuth, c["azimuth"]) < 1e-9, c
        assert abs(s.elevation - c["elevation"]) < 1e-9, c
        assert abs(s.true_elevation - c["trueElevation"]) < 1e-9, c
        assert abs(s.equation_of_time - c["equationOfTime"]) < 1e-9, c
    # the datetime path and the millisecond path agree
    when = datetime(1970, 1, 1, tzinfo=timezone.utc) + timedelta(milliseconds=cases[0]["ms"])
    assert S.sun_position(cases[0]["lon"], cases[0]["lat"], when).azimuth == pytest.approx(cases[0]["azimuth"], abs=1e-9)
