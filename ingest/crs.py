"""Source coordinate reference systems: what a reader knows about the frame of its grid.

A ``SourceCRS`` is plain data. The reprojection module (``ingest.reproject``) turns it into
forward/inverse functions through the GeographicLib binding; readers only describe.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Datum = Literal["NAD27", "NAD83", "WGS84", "WGS72", "OLD_HAWAIIAN", "PUERTO_RICO", "UNKNOWN"]
System = Literal["geographic", "utm", "stateplane", "webmercator", "local"]
Units = Literal["radian", "foot", "us_foot", "metre", "arcsecond", "degree"]


@dataclass(frozen=True)
class SourceCRS:
    """The frame a grid's geotransform is written in.

    system: ``geographic`` (lon/lat), ``utm``, ``stateplane``, ``webmercator`` or ``local``
        (no georeference: a heightmap image with an extent given in metres).
    zone: UTM zone (1..60, negative for the southern hemisphere) or State Plane zone code
        (USGS/FIPS numbering as in the DEM A record); ``None`` otherwise.
    datum: horizontal datum; picks the ellipsoid and the shift to WGS84.
    units: ground units of the geotransform (``arcsecond`` and ``degree`` for geographic).
    epsg: the EPSG code where one exists (26710 for NAD27 / UTM 10N, 4267 for NAD27 geographic).
    params: the 15 USGS projection parameters when the file gives them (State Plane, others).
    """

    system: System
    datum: Datum = "WGS84"
    units: Units = "metre"
    zone: int | None = None
    epsg: int | None = None
    params: tuple[float, ...] = ()
