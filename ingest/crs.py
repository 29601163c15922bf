"""Source coordinate reference systems: what a reader knows about the frame of its grid.

A ``SourceCRS`` is plain data. The reprojection module (``ingest.reproject``) turns it into
forward/inverse functions through the GeographicLib binding; readers only describe.

This module also holds the numbers behind the names: ellipsoids (``ELLIPSOIDS``), horizontal
datums with their shift to WGS84 (``DATUMS``), ground units (``UNIT_METRES``), and the EPSG
mapping (``epsg_of``, ``from_epsg``). State Plane zones live in ``ingest.stateplane``.

Datum shifts — read this before trusting a tile to better than a few metres
----------------------------------------------------------------------------
GeographicLib has no grid shifts (NADCON, NTv2), so every datum other than WGS84 reaches WGS84
through one *geocentric 3-parameter translation* (dX, dY, dZ metres, applied to ECEF coordinates,
heights 0 on the source ellipsoid; PROJ's ``+towgs84=dX,dY,dZ``):

- **NAD27** (Clarke 1866): the NIMA TR8350.2 CONUS mean, dX −8, dY +160, dZ +176 m (EPSG:1173,
  "NAD27 to WGS 84 (4)"). Good to
  about ±5 m in the conterminous US; NADCON differs from it by more in Alaska, Hawaii and the
  edges of CONUS. A 30 m DEM post is 30 m, so this is below a pixel.
- **WGS72** (WGS 72 ellipsoid): dX 0, dY 0, dZ +4.5 m only. The standard WGS72 -> WGS84
  transformations (EPSG:1237 and 1238) add a rotation of 0.554" about Z and a scale change of
  +0.2263 / +0.219 ppm; we ignore both, which leaves points off by up to 17 m, mostly in
  longitude (0.554" of arc at the distance from the Earth's axis: 17 m at the equator, 14 m at
  35° N; measured against PROJ's EPSG:1237 in tests/python/test_crs.py).
- **NAD83** (GRS80) is taken as WGS84 (no shift): they differ by about 1–2 m.
- **Old Hawaiian** (Clarke 1866): dX +61, dY −285, dZ −181 m (TR8350.2 mean, ±25 m; EPSG:15824).
- **Puerto Rico** (Clarke 1866): dX +11, dY +72, dZ −101 m (TR8350.2, ±3 m; EPSG:1893).
- **UNKNOWN** is refused (``ProjectionError``): guessing a datum silently moves a map by 100+ m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from .errors import ProjectionError
from .stateplane import ZONES
from .units import LINEAR_UNIT_METRES, WGS84_A_M, WGS84_F

Datum = Literal["NAD27", "NAD83", "WGS84", "WGS72", "OLD_HAWAIIAN", "PUERTO_RICO", "UNKNOWN"]
System = Literal["geographic", "utm", "stateplane", "webmercator", "local"]
Units = Literal["radian", "foot", "us_foot", "metre", "arcsecond", "degree"]


@dataclass(frozen=True)
class SourceCRS:
    """The frame a grid's geotransform is written in.

    system: ``geographic`` (lon/lat), ``utm``, ``stateplane``, ``webmercator`` or ``local``
        (no georeference: a heightmap image with an extent given in metres; reprojection puts it
        on a Transverse Mercator plane, scale 1, centred on (lat0, lon0) = ``params[:2]`` or (0, 0)).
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

    @property
    def ellipsoid(self) -> "Ellipsoid":
        """The datum's ellipsoid."""
        return datum_info(self.datum).ellipsoid


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid of revolution: a equatorial radius in metres, f flattening."""

    name: str
    a: float
    f: float


ELLIPSOIDS: dict[str, Ellipsoid] = {
    # Defining constants as in the EPSG dataset (7008, 7019, 7030, 7043).
    "clarke1866": Ellipsoid("Clarke 1866", 6378206.4, 1 / 294.978698213898),
    "grs80": Ellipsoid("GRS 1980", 6378137.0, 1 / 298.257222101),
    "wgs84": Ellipsoid("WGS 84", WGS84_A_M, WGS84_F),
    "wgs72": Ellipsoid("WGS 72", 6378135.0, 1 / 298.26),
}


@dataclass(frozen=True)
class DatumInfo:
    """A horizontal datum: its ellipsoid and the geocentric translation to WGS84 in metres.

    towgs84: (dX, dY, dZ) added to source ECEF coordinates to give WGS84 ECEF (see module doc).
    """

    name: str
    ellipsoid: Ellipsoid
    towgs84: tuple[float, float, float]
    epsg_geographic: int | None


DATUMS: dict[str, DatumInfo] = {
    "NAD27": DatumInfo("NAD27", ELLIPSOIDS["clarke1866"], (-8.0, 160.0, 176.0), 4267),
    # NAD83 is taken as WGS84 (no shift) but keeps its own ellipsoid: GRS80 and WGS84 differ in f
    # by 1e-11, 0.1 mm in position.
    "NAD83": DatumInfo("NAD83", ELLIPSOIDS["grs80"], (0.0, 0.0, 0.0), 4269),
    "WGS84": DatumInfo("WGS84", ELLIPSOIDS["wgs84"], (0.0, 0.0, 0.0), 4326),
    "WGS72": DatumInfo("WGS72", ELLIPSOIDS["wgs72"], (0.0, 0.0, 4.5), 4322),
    "OLD_HAWAIIAN": DatumInfo("Old Hawaiian", ELLIPSOIDS["clarke1866"], (61.0, -285.0, -181.0), 4135),
    "PUERTO_RICO": DatumInfo("Puerto Rico", ELLIPSOIDS["clarke1866"], (11.0, 72.0, -101.0), 4139),
}


def datum_info(datum: str) -> DatumInfo:
    """The DatumInfo for a datum name; ProjectionError for UNKNOWN or anything unlisted."""
    try:
        return DATUMS[datum]
    except KeyError:
        raise ProjectionError(
            f"horizontal datum {datum!r} is not supported (supported: {', '.join(DATUMS)})"
        ) from None


UNIT_METRES: dict[str, float] = LINEAR_UNIT_METRES
"""Metres per ground unit, projected systems (``ingest.units.LINEAR_UNIT_METRES``)."""

UNIT_DEGREES: dict[str, float] = {
    "degree": 1.0,
    "arcsecond": 1.0 / 3600.0,
    "radian": 180.0 / math.pi,
}
"""Degrees per ground unit, geographic systems."""

# EPSG projected-CRS code bases for UTM: code = base + zone.
_UTM_EPSG = {("NAD27", True): 26700, ("NAD83", True): 26900, ("WGS84", True): 32600,
             ("WGS84", False): 32700, ("WGS72", True): 32200, ("WGS72", False): 32300}
_UTM_ZONES_NAD27 = range(3, 23)  # EPSG defines NAD27 / UTM 3N..22N
_UTM_ZONES_NAD83 = range(1, 24)  # NAD83 / UTM 1N..23N


def epsg_of(crs: SourceCRS) -> int | None:
    """The EPSG code of a SourceCRS where one exists (its ``epsg`` field wins when set)."""
    if crs.epsg is not None:
        return crs.epsg
    if crs.system == "geographic":
        info = DATUMS.get(crs.datum)
        return info.epsg_geographic if info else None
    if crs.system == "webmercator":
        return 3857
    if crs.system == "utm" and crs.zone:
        north = crs.zone > 0
        z = abs(crs.zone)
        base = _UTM_EPSG.get((crs.datum, north))
        if base is None:
            return None
        if crs.datum == "NAD27" and z not in _UTM_ZONES_NAD27:
            return None
        if crs.datum == "NAD83" and z not in _UTM_ZONES_NAD83:
            return None
        return base + z
    if crs.system == "stateplane" and crs.zone is not None:
        z = ZONES.get((crs.datum, crs.zone))
        if z is not None and z.epsg is not None:
            # The EPSG CRS is in its native unit; it names the frame only when the units agree.
            native = "us_foot" if crs.datum == "NAD27" else "metre"
            return z.epsg if crs.units == native else None
    return None


def from_epsg(code: int) -> SourceCRS:
    """A SourceCRS for an EPSG code we can reproject (geographic, UTM, our State Plane zones, 3857).

    Raises ProjectionError naming the code otherwise.
    """
    code = int(code)
    for name, info in DATUMS.items():
        if info.epsg_geographic == code:
            return SourceCRS("geographic", datum=name, units="degree", epsg=code)  # type: ignore[arg-type]
    if code == 3857:
        return SourceCRS("webmercator", datum="WGS84", units="metre", epsg=code)
    for (datum, north), base in _UTM_EPSG.items():
        z = code - base
        if 1 <= z <= 60:
            if datum == "NAD27" and z not in _UTM_ZONES_NAD27:
                continue
            if datum == "NAD83" and z not in _UTM_ZONES_NAD83:
                continue
            return SourceCRS("utm", datum=datum, units="metre", zone=z if north else -z,  # type: ignore[arg-type]
                             epsg=code)
    for (datum, fips), z in ZONES.items():
        if z.epsg == code:
            units = "us_foot" if datum == "NAD27" else "metre"
            return SourceCRS("stateplane", datum=datum, units=units, zone=fips, epsg=code)  # type: ignore[arg-type]
    raise ProjectionError(f"EPSG:{code} is not a CRS ingest can reproject")
