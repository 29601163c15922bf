"""State Plane Coordinate System zones that reprojection supports, with their defining constants.

Zones are keyed by datum ("NAD27" for SPCS 27, "NAD83" for SPCS 83) and the USGS/FIPS zone code
that a USGS DEM A record carries (0401 = California I). Angles are decimal degrees, false
origins **metres** (SPCS 27 defines them in US survey feet: 1 ft = 1200/3937 m exactly; the
conversion is written out next to each value).

Sources of the constants:
- SPCS 27: USGS Professional Paper 1395 (Snyder, *Map Projections — A Working Manual*, 1987),
  Table 8 "State plane coordinate zone parameters", and Mitchell & Simmons, *The State
  Coordinate Systems*, USC&GS Special Publication 235 (1945).
- SPCS 83: NOAA Manual NOS NGS 5 (Stem, *State Plane Coordinate System of 1983*, 1989), Table 1.
- Each row names the EPSG projected CRS with the same definition; tests/python/test_crs.py checks
  every row against PROJ's copy of the EPSG dataset (pyproj) to 1 mm.

Any zone not listed raises ``ProjectionError`` naming it: better no tile set than one that is
hundreds of metres off.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .errors import ProjectionError
from .units import US_SURVEY_FOOT_M

US_FOOT = US_SURVEY_FOOT_M
"""Metres per US survey foot (exact, the SPCS 27 unit; ``ingest.units``)."""


@dataclass(frozen=True)
class StatePlaneZone:
    """One SPCS zone.

    fips: USGS/FIPS zone code (e.g. 401 for California I).
    datum: "NAD27" or "NAD83".
    projection: "lcc" (Lambert Conformal Conic, two standard parallels, scale 1 on them) or
        "tm" (Transverse Mercator with scale k0 on the central meridian).
    lat0, lon0: latitude and longitude of the false origin, degrees.
    stdlat1, stdlat2: standard parallels, degrees (LCC only).
    k0: central-meridian scale (TM only; 1 for LCC).
    false_easting, false_northing: metres.
    epsg: the EPSG projected CRS with this definition (in its native unit).
    """

    fips: int
    datum: str
    name: str
    projection: Literal["lcc", "tm"]
    lat0: float
    lon0: float
    false_easting: float
    false_northing: float
    stdlat1: float = float("nan")
    stdlat2: float = float("nan")
    k0: float = 1.0
    epsg: int | None = None


def _dms(d: float, m: float = 0.0, s: float = 0.0) -> float:
    """Degrees, minutes, seconds -> decimal degrees (sign taken from d)."""
    sign = -1.0 if d < 0 else 1.0
    return sign * (abs(d) + m / 60.0 + s / 3600.0)


_ZONES: tuple[StatePlaneZone, ...] = (
    # --- SPCS 27, California (PP 1395 Table 8): LCC, Clarke 1866, x0 = 2,000,000 ft except zone VII.
    StatePlaneZone(401, "NAD27", "California I", "lcc", _dms(39, 20), _dms(-122), 2_000_000 * US_FOOT, 0.0,
                   _dms(40), _dms(41, 40), epsg=26741),
    StatePlaneZone(402, "NAD27", "California II", "lcc", _dms(37, 40), _dms(-122), 2_000_000 * US_FOOT, 0.0,
                   _dms(38, 20), _dms(39, 50), epsg=26742),
    StatePlaneZone(403, "NAD27", "California III", "lcc", _dms(36, 30), _dms(-120, 30), 2_000_000 * US_FOOT, 0.0,
                   _dms(37, 4), _dms(38, 26), epsg=26743),
    StatePlaneZone(404, "NAD27", "California IV", "lcc", _dms(35, 20), _dms(-119), 2_000_000 * US_FOOT, 0.0,
                   _dms(36), _dms(37, 15), epsg=26744),
    StatePlaneZone(405, "NAD27", "California V", "lcc", _dms(33, 30), _dms(-118), 2_000_000 * US_FOOT, 0.0,
                   _dms(34, 2), _dms(35, 28), epsg=26745),
    StatePlaneZone(406, "NAD27", "California VI", "lcc", _dms(32, 10), _dms(-116, 15), 2_000_000 * US_FOOT, 0.0,
                   _dms(32, 47), _dms(33, 53), epsg=26746),
    StatePlaneZone(407, "NAD27", "California VII", "lcc", _dms(34, 8), _dms(-118, 20),
                   4_186_692.58 * US_FOOT, 416_926.74 * US_FOOT, _dms(33, 52), _dms(34, 25), epsg=26747),
    # --- SPCS 83, California (NOS NGS 5 Table 1): same cones, x0 = 2,000,000 m, y0 = 500,000 m; no zone VII.
    StatePlaneZone(401, "NAD83", "California 1", "lcc", _dms(39, 20), _dms(-122), 2_000_000.0, 500_000.0,
                   _dms(40), _dms(41, 40), epsg=26941),
    StatePlaneZone(402, "NAD83", "California 2", "lcc", _dms(37, 40), _dms(-122), 2_000_000.0, 500_000.0,
                   _dms(38, 20), _dms(39, 50), epsg=26942),
    StatePlaneZone(403, "NAD83", "California 3", "lcc", _dms(36, 30), _dms(-120, 30), 2_000_000.0, 500_000.0,
                   _dms(37, 4), _dms(38, 26), epsg=26943),
    StatePlaneZone(404, "NAD83", "California 4", "lcc", _dms(35, 20), _dms(-119), 2_000_000.0, 500_000.0,
                   _dms(36), _dms(37, 15), epsg=26944),
    StatePlaneZone(405, "NAD83", "California 5", "lcc", _dms(33, 30), _dms(-118), 2_000_000.0, 500_000.0,
                   _dms(34, 2), _dms(35, 28), epsg=26945),
    StatePlaneZone(406, "NAD83", "California 6", "lcc", _dms(32, 10), _dms(-116, 15), 2_000_000.0, 500_000.0,
                   _dms(32, 47), _dms(33, 53), epsg=26946),
    # --- Arizona (TM): SPCS 27 x0 = 500,000 ft (PP 1395 Table 8); SPCS 83 x0 = 213,360 m (NOS NGS 5).
    StatePlaneZone(201, "NAD27", "Arizona East", "tm", _dms(31), _dms(-110, 10), 500_000 * US_FOOT, 0.0,
                   k0=1 - 1 / 10_000, epsg=26748),
    StatePlaneZone(202, "NAD27", "Arizona Central", "tm", _dms(31), _dms(-111, 55), 500_000 * US_FOOT, 0.0,
                   k0=1 - 1 / 10_000, epsg=26749),
    StatePlaneZone(203, "NAD27", "Arizona West", "tm", _dms(31), _dms(-113, 45), 500_000 * US_FOOT, 0.0,
                   k0=1 - 1 / 15_000, epsg=26750),
    StatePlaneZone(201, "NAD83", "Arizona East", "tm", _dms(31), _dms(-110, 10), 213_360.0, 0.0,
                   k0=1 - 1 / 10_000, epsg=26948),
    StatePlaneZone(202, "NAD83", "Arizona Central", "tm", _dms(31), _dms(-111, 55), 213_360.0, 0.0,
                   k0=1 - 1 / 10_000, epsg=26949),
    StatePlaneZone(203, "NAD83", "Arizona West", "tm", _dms(31), _dms(-113, 45), 213_360.0, 0.0,
                   k0=1 - 1 / 15_000, epsg=26950),
    # --- Tennessee (LCC; the Jacksboro sample lies in it).
    StatePlaneZone(4100, "NAD27", "Tennessee", "lcc", _dms(34, 40), _dms(-86), 2_000_000 * US_FOOT,
                   100_000 * US_FOOT, _dms(35, 15), _dms(36, 25), epsg=2204),
    StatePlaneZone(4100, "NAD83", "Tennessee", "lcc", _dms(34, 20), _dms(-86), 600_000.0, 0.0,
                   _dms(35, 15), _dms(36, 25), epsg=32136),
)

ZONES: dict[tuple[str, int], StatePlaneZone] = {(z.datum, z.fips): z for z in _ZONES}
"""(datum, fips) -> zone, for every supported zone."""


def zone(datum: str, fips: int) -> StatePlaneZone:
    """The zone for a datum ("NAD27"/"NAD83") and USGS/FIPS code; ProjectionError when unsupported."""
    try:
        return ZONES[(datum, int(fips))]
    except KeyError:
        supported = ", ".join(f"{d} {f:04d}" for d, f in sorted(ZONES))
        raise ProjectionError(
            f"State Plane zone {int(fips):04d} on datum {datum} is not supported (supported: {supported})"
        ) from None
