"""The one home of physical constants and units: feet, ellipsoid constants, the Web Mercator sphere.

Every module that needs a foot, an ellipsoid's axes or the Web Mercator radius imports it from here,
so each fact is written once. All lengths are metres.
"""
from __future__ import annotations

INTERNATIONAL_FOOT_M = 0.3048
"""Metres per international foot (USGS DEM elevations in feet, EPSG 9002)."""

US_SURVEY_FOOT_M = 1200.0 / 3937.0
"""Metres per US survey foot, exactly 1200/3937 (SPCS 27 coordinates, EPSG 9003)."""

WGS84_A_M = 6378137.0
"""WGS 84 equatorial radius, metres (EPSG 7030)."""

WGS84_F = 1.0 / 298.257223563
"""WGS 84 flattening (EPSG 7030)."""

WEB_MERCATOR_RADIUS_M = WGS84_A_M
"""Radius of the Web Mercator sphere (EPSG 3857), metres: WGS 84's equatorial radius."""

LINEAR_UNIT_METRES: dict[str, float] = {
    "metre": 1.0,
    "foot": INTERNATIONAL_FOOT_M,
    "us_foot": US_SURVEY_FOOT_M,
}
"""Metres per named linear unit (the names ``ingest.crs.SourceCRS`` uses)."""
