"""The sun from the clock, for headless renders: the Python twin of web/src/sun.ts.

NOAA's solar calculator (the low-accuracy formulas of Meeus, "Astronomical Algorithms", 2nd ed.,
ch. 25 and 28; https://gml.noaa.gov/grad/solcalc/calcdetails.html): within 0.1 degrees of NREL's
SPA for the sun a few degrees up (tests/python/test_sun.py, tests/web/sun.test.ts; the table is
tests/web/fixtures/sun_spa_reference.csv).

Frames and units: lon east and lat north in degrees (WGS84); the azimuth is a bearing, degrees
clockwise from true north in [0, 360) (the viewer's ``Settings.sunAzimuth``); elevations in degrees
above the horizon; time is UTC. ``sun_direction`` gives the renderer's unit vector towards the sun in
heightfield space (x east, y north, z up), as web/src/gl/renderer.ts ``Renderer.sunDirection`` does.
Standard library only.
"""
from __future__ import annotations

import math
from datetime import datetime, timezone
from typing import NamedTuple

DEG = math.pi / 180.0
_EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)


class SunPosition(NamedTuple):
    """Where the sun stands (degrees), and two intermediate values of the method."""

    azimuth: float          # bearing, degrees clockwise from true north, [0, 360)
    elevation: float        # apparent elevation above the horizon (NOAA's refraction), degrees
    true_elevation: float   # geometric elevation (no refraction), degrees
    declination: float      # apparent declination, degrees
    equation_of_time: float  # apparent minus mean solar time, minutes


def julian_day(ms: float) -> float:
    """Julian day (UT) of an instant given as milliseconds since the Unix epoch."""
    return ms / 86400000.0 + 2440587.5


def solar_coordinates(jd: float) -> tuple[float, float, float, float]:
    """(apparent declination deg, equation of time min, apparent longitude deg, obliquity deg)
    of the sun at Julian day ``jd`` (web/src/sun.ts ``solarCoordinates``)."""
    t = (jd - 2451545.0) / 36525.0
    l0 = (280.46646 + t * (36000.76983 + t * 0.0003032)) % 360.0
    m = 357.52911 + t * (35999.05029 - 0.0001537 * t)
    e = 0.016708634 - t * (0.000042037 + 0.0000001267 * t)
    c = (math.sin(m * DEG) * (1.914602 - t * (0.004817 + 0.000014 * t))
         + math.sin(2 * m * DEG) * (0.019993 - 0.000101 * t)
         + math.sin(3 * m * DEG) * 0.000289)
    omega = 125.04 - 1934.136 * t
    lam = l0 + c - 0.00569 - 0.00478 * math.sin(omega * DEG)
    eps0 = 23.0 + (26.0 + (21.448 - t * (46.815 + t * (0.00059 - t * 0.001813))) / 60.0) / 60.0
    eps = eps0 + 0.00256 * math.cos(omega * DEG)
    dec = math.asin(math.sin(eps * DEG) * math.sin(lam * DEG)) / DEG
    y = math.tan(eps / 2 * DEG) ** 2
    lr, mr = l0 * DEG, m * DEG
    eot = (y * math.sin(2 * lr) - 2 * e * math.sin(mr) + 4 * e * y * math.sin(mr) * math.cos(2 * lr)
           - 0.5 * y * y * math.sin(4 * lr) - 1.25 * e * e * math.sin(2 * mr))
    return dec, 4.0 * eot / DEG, lam % 360.0, eps


def refraction(e: float) -> float:
    """NOAA's refraction correction (degrees) for a geometric elevation ``e`` (degrees)."""
    if e > 85.0:
        return 0.0
    te = math.tan(e * DEG)
    if e > 5.0:
        arcsec = 58.1 / te - 0.07 / te ** 3 + 0.000086 / te ** 5
    elif e > -0.575:
        arcsec = 1735.0 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711)))
    else:
        arcsec = -20.774 / te
    return arcsec / 3600.0


def to_ms(when: datetime) -> float:
    """Milliseconds since the Unix epoch of an aware datetime (a naive one is taken as UTC)."""
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return (when - _EPOCH).total_seconds() * 1000.0


def sun_position(lon: float, lat: float, when: datetime | float) -> SunPosition:
    """The sun seen from (lon, lat) degrees at ``when``: a datetime (naive = UTC) or milliseconds
    since the Unix epoch. ValueError naming the value for a latitude outside +-90 degrees."""
    if not math.isfinite(lon):
        raise ValueError(f"longitude must be a finite number of degrees, got {lon}")
    if not abs(lat) <= 90.0:
        raise ValueError(f"latitude must be within +-90 degrees, got {lat}")
    ms = to_ms(when) if isinstance(when, datetime) else float(when)
    if not math.isfinite(ms):
        raise ValueError(f"the instant must be a finite time, got {when}")
    dec, eot, _, _ = solar_coordinates(julian_day(ms))
    day_minutes = (ms % 86400000.0) / 60000.0
    ha = ((day_minutes + eot + 4.0 * lon) / 4.0) % 360.0 - 180.0   # hour angle, [-180, 180)
    phi, d, h = lat * DEG, dec * DEG, ha * DEG
    sin_el = math.sin(phi) * math.sin(d) + math.cos(phi) * math.cos(d) * math.cos(h)
    true_el = math.asin(max(-1.0, min(1.0, sin_el))) / DEG
    az = math.atan2(math.sin(h), math.cos(h) * math.sin(phi) - math.tan(d) * math.cos(phi)) / DEG
    return SunPosition((az + 180.0) % 360.0, true_el + refraction(true_el), true_el, dec, eot)


def parse_instant(text: str) -> datetime:
    """An ISO 8601 date-time (``2026-06-21T17:30:00Z``, ``...-05:00``; no offset = UTC) as an
    aware UTC datetime; ValueError naming the text otherwise."""
    try:
        when = datetime.fromisoformat(text.strip())
    except ValueError:
        raise ValueError(f"{text!r} is not an ISO 8601 date-time (e.g. 2026-06-21T17:30:00Z)") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.astimezone(timezone.utc)


def sun_direction(azimuth: float, elevation: float) -> list[float]:
    """Unit vector towards the sun in heightfield space (x east, y north, z up) for a bearing and
    an elevation in degrees: web/src/gl/renderer.ts ``Renderer.sunDirection``."""
    a, e = azimuth * DEG, elevation * DEG
    return [math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)]
