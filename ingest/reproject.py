"""Move grids between frames: source CRS <-> WGS84 lon/lat, and source grid -> Web Mercator tiles.

Every point transform and every tile runs through one C++ chain (``ingest._geo.Frame``, built on
GeographicLib): WGS84 lon/lat -> geocentric 3-parameter datum shift (GeographicLib::Geocentric)
-> the source datum's ellipsoid -> the source projection (UTM / Transverse Mercator, Lambert
Conformal Conic, geographic, Web Mercator) -> source ground units. The reverse runs the same
steps backwards. The TM and LCC run GeographicLib's series and Snyder's closed form inlined in the
loop (``_geo/krueger.hpp``, ``_geo/lcc.hpp``; within 1e-8 m of GeographicLib's classes, which
handle the points those fast paths do not). Agreement with PROJ: 1 mm, tested.

In a tile (``warp_tile``) the datum shift is interpolated from exact values on a 0.05-degree
lattice (error below 2e-5 m); point transforms shift every point exactly.

Datum shifts are approximations; ``ingest.crs`` says how good (NAD27: CONUS mean shift, about
±5 m; WGS72: translation only, up to ~17 m; NAD83 taken as WGS84, 1–2 m).

Grids without a georeference (``SourceCRS(system="local")``, metres) are placed on a Transverse
Mercator plane of scale 1 centred on (lat0, lon0) = ``crs.params[:2]``, or (0, 0).

Threads: each call uses one thread per core; set ``HEIGHTCAST_GEO_THREADS=1`` (or call
``ingest._geo.set_threads(1)``) in worker processes that already run one per core.

Sampling follows GDAL's warper with ``-r bilinear`` exactly where it matters for parity:
- the geotransform is GDAL's area convention (``Grid.geotransform``); a point sample stored at a
  pixel centre (USGS DEM posts, ``Grid.pixel_is_point``) is treated like an area pixel whose
  centre is the post, as GDAL does after it has shifted a point-convention georeference by half a
  pixel — so ``pixel_is_point`` does not change where we sample;
- source pixel coordinate ``px = (x - gt0) / gt1`` (likewise y); the bilinear kernel is centred
  at ``px - 0.5``; a point outside ``[0, cols) x [0, rows)`` is void;
- a point inside a void (NaN) pixel is void: GDAL's warper tests the pixel containing the point
  before it resamples, so a void pixel's whole area stays void;
- otherwise neighbours that are void or outside the grid are dropped and the remaining weights
  renormalised (void below a valid weight of 1e-4, GDAL's threshold — unreachable once the
  containing pixel is valid, as its weight is at least 1/4).

Web Mercator tiles are XYZ (y from the north), pixel-is-area: pixel (i, j) of tile (z, x, y)
is sampled at its centre.
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

from . import _geo
from .crs import UNIT_DEGREES, UNIT_METRES, SourceCRS, datum_info
from .errors import ProjectionError
from .grid import Grid
from .stateplane import zone as spcs_zone
from .tiles import tile_bounds
from .units import WEB_MERCATOR_RADIUS_M

WEB_MERCATOR_RADIUS = WEB_MERCATOR_RADIUS_M
"""Sphere radius of EPSG:3857, metres (``ingest.units``)."""

__all__ = [
    "frame_of", "source_to_lonlat", "lonlat_to_source", "grid_bounds_lonlat", "sample_bilinear",
    "tile_bounds_mercator", "tile_lonlat", "warp_tile", "WEB_MERCATOR_RADIUS", "APPROX_STEP", "APPROX_TOLERANCE",
]


@functools.lru_cache(maxsize=256)
def frame_of(crs: SourceCRS) -> "_geo.Frame":
    """The C++ transform chain for a SourceCRS; ProjectionError naming what is unsupported."""
    info = datum_info(crs.datum)
    ell = info.ellipsoid
    dx, dy, dz = info.towgs84
    common = dict(a=ell.a, f=ell.f, dx=dx, dy=dy, dz=dz)
    if crs.system == "geographic":
        if crs.units not in UNIT_DEGREES:
            raise ProjectionError(f"geographic grid in unsupported ground units {crs.units!r}")
        return _geo.Frame("geographic", unit=1.0 / UNIT_DEGREES[crs.units], **common)
    if crs.units not in UNIT_METRES:
        raise ProjectionError(f"{crs.system} grid in unsupported ground units {crs.units!r}")
    unit = 1.0 / UNIT_METRES[crs.units]  # ground units per metre
    if crs.system == "utm":
        zone = crs.zone
        if zone is None or not 1 <= abs(zone) <= 60:
            raise ProjectionError(f"UTM zone {zone!r} out of range 1..60 (negative: south)")
        return _geo.Frame("tm", unit=unit, k0=0.9996, lon0=6.0 * abs(zone) - 183.0, lat0=0.0,
                          false_easting=500_000.0, false_northing=0.0 if zone > 0 else 10_000_000.0, **common)
    if crs.system == "stateplane":
        if crs.zone is None:
            raise ProjectionError("State Plane grid without a zone code")
        z = spcs_zone(crs.datum, crs.zone)
        if z.projection == "lcc":
            return _geo.Frame("lcc", unit=unit, k0=1.0, lon0=z.lon0, lat0=z.lat0, false_easting=z.false_easting,
                              false_northing=z.false_northing, stdlat1=z.stdlat1, stdlat2=z.stdlat2, **common)
        return _geo.Frame("tm", unit=unit, k0=z.k0, lon0=z.lon0, lat0=z.lat0, false_easting=z.false_easting,
                          false_northing=z.false_northing, **common)
    if crs.system == "webmercator":
        if crs.datum != "WGS84":
            raise ProjectionError(f"Web Mercator on datum {crs.datum!r}: only WGS84 is defined")
        return _geo.Frame("webmercator", a=WEB_MERCATOR_RADIUS, f=0.0, unit=unit)
    if crs.system == "local":
        lat0, lon0 = (tuple(crs.params[:2]) + (0.0, 0.0))[:2] if crs.params else (0.0, 0.0)
        return _geo.Frame("tm", unit=unit, k0=1.0, lon0=float(lon0), lat0=float(lat0), **common)
    raise ProjectionError(f"coordinate system {crs.system!r} is not supported")


def _flat(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).ravel())


def _pointwise(transform, a, b) -> tuple[np.ndarray, np.ndarray]:
    """A C++ point transform of flat float64 arrays applied to any two broadcastable arrays."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    u, v = transform(_flat(a), _flat(b))
    return u.reshape(a.shape), v.reshape(a.shape)


def source_to_lonlat(crs: SourceCRS, x, y) -> tuple[np.ndarray, np.ndarray]:
    """Source CRS ground units -> WGS84 (lon, lat) degrees, datum shift included. Any array shape."""
    return _pointwise(frame_of(crs).to_wgs84, x, y)


def lonlat_to_source(crs: SourceCRS, lon, lat) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 (lon, lat) degrees -> source CRS ground units (x, y), datum shift included. Any array shape."""
    return _pointwise(frame_of(crs).from_wgs84, lon, lat)


def _north_up_geotransform(grid: Grid) -> tuple[float, ...]:
    gt = tuple(float(v) for v in grid.geotransform)
    if len(gt) != 6:
        raise ProjectionError(f"geotransform must have 6 numbers, got {len(gt)}")
    if gt[2] != 0 or gt[4] != 0:
        raise ProjectionError(f"rotated geotransform not supported (gt[2]={gt[2]}, gt[4]={gt[4]})")
    if gt[1] == 0 or gt[5] == 0:
        raise ProjectionError(f"geotransform with zero pixel size: {gt}")
    return gt


def grid_bounds_lonlat(grid: Grid, densify: int = 64) -> tuple[float, float, float, float]:
    """(west, south, east, north) WGS84 degrees of the grid's area extent, after the datum shift.

    The outline is densified (``densify`` points per edge) so curved edges of a projected grid are
    bounded, not just its corners. Longitudes are unwrapped around the grid's centre (so a grid
    whose edge sits on +-180 is not mistaken for one spanning the globe), points on a pole add no
    longitude, and the result is clamped to [-180, 180] x [-90, 90]: a grid that crosses the
    antimeridian is cut at it.
    """
    gt = _north_up_geotransform(grid)
    rows, cols = grid.shape
    t = np.linspace(0.0, 1.0, densify + 1)
    px = np.concatenate([t * cols, np.full_like(t, cols), t[::-1] * cols, np.zeros_like(t), [cols / 2]])
    py = np.concatenate([np.zeros_like(t), t * rows, np.full_like(t, rows), t[::-1] * rows, [rows / 2]])
    lon, lat = source_to_lonlat(grid.crs, gt[0] + px * gt[1], gt[3] + py * gt[5])
    ok = np.isfinite(lon) & np.isfinite(lat)
    if not ok.any():
        raise ProjectionError(f"grid extent maps to no finite WGS84 point (geotransform {gt})")
    centre = lon[-1] if ok[-1] else lon[ok][0]
    on_pole = np.abs(lat) > 90.0 - 1e-3
    use = ok & ~on_pole
    ulon = centre + np.remainder(lon[use] - centre + 180.0, 360.0) - 180.0 if use.any() else np.array([centre])
    # a grid that spans the globe in longitude (or reaches a pole) covers every longitude
    src_lon_span = abs(cols * gt[1]) * (_degrees_per_unit(grid.crs) or 0.0)
    if src_lon_span >= 360.0 - 1e-9 or on_pole[ok].any():
        west, east = -180.0, 180.0
    else:
        west, east = float(ulon.min()), float(ulon.max())
    south, north = float(lat[ok].min()), float(lat[ok].max())
    return max(west, -180.0), max(south, -90.0), min(east, 180.0), min(north, 90.0)


def _degrees_per_unit(crs: SourceCRS) -> float | None:
    """Degrees per ground unit for geographic grids, None otherwise."""
    return UNIT_DEGREES.get(crs.units) if crs.system == "geographic" else None


def _elevation(grid: Grid) -> np.ndarray:
    z = grid.elevation
    if z.ndim != 2:
        raise ProjectionError(f"elevation must be 2-D, got shape {z.shape}")
    return np.ascontiguousarray(z, dtype=np.float32)


def sample_bilinear(grid: Grid, x, y) -> np.ndarray:
    """Heights (float32 metres, NaN void) at source CRS coordinates (x, y); any array shape.

    GDAL's bilinear kernel and edge rules (see the module doc); void neighbours renormalised.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x, y = np.broadcast_arrays(x, y)
    h = _geo.sample_bilinear(_elevation(grid), _north_up_geotransform(grid), _flat(x), _flat(y))
    return h.reshape(x.shape)


def tile_bounds_mercator(z: int, x: int, y: int) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) Web Mercator metres of XYZ tile (z, x, y), y counted from the north."""
    _check_tile(z, x, y)
    return tuple(tile_bounds(int(z), int(x), int(y)))  # type: ignore[return-value]


def _check_tile(z: int, x: int, y: int) -> None:
    if not (isinstance(z, (int, np.integer)) and 0 <= z <= 30):
        raise ValueError(f"tile zoom {z!r} out of range 0..30")
    n = 1 << int(z)
    if not (0 <= x < n and 0 <= y < n):
        raise ValueError(f"tile ({z}, {x}, {y}) outside the zoom-{z} grid 0..{n - 1}")


def tile_lonlat(z: int, x: int, y: int, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 (lon, lat) degrees of the pixel centres of tile (z, x, y): two (size, size) arrays, row 0 north."""
    xmin, _, xmax, ymax = tile_bounds_mercator(z, x, y)
    res = (xmax - xmin) / size
    mx = xmin + (np.arange(size) + 0.5) * res
    my = ymax - (np.arange(size) + 0.5) * res
    lon = np.degrees(mx / WEB_MERCATOR_RADIUS)
    lat = np.degrees(np.arctan(np.sinh(my / WEB_MERCATOR_RADIUS)))
    return np.broadcast_to(lon[None, :], (size, size)).copy(), np.broadcast_to(lat[:, None], (size, size)).copy()


def _lonlat_to_mercator_bounds(b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    w, s, e, n = b
    clamp = 85.06
    s, n = max(min(s, clamp), -clamp), max(min(n, clamp), -clamp)
    r = WEB_MERCATOR_RADIUS
    return (math.radians(w) * r, r * math.log(math.tan(math.pi / 4 + math.radians(s) / 2)),
            math.radians(e) * r, r * math.log(math.tan(math.pi / 4 + math.radians(n) / 2)))


APPROX_STEP = 16
"""Pixels between exactly transformed lattice nodes in ``warp_tile(..., approx=True)``."""
APPROX_TOLERANCE = 0.002
"""Source pixels: the most the approximate lattice may miss the exact transform by (GDAL: 0.125)."""


def warp_tile(grids: Sequence[Grid], z: int, x: int, y: int, size: int = 256, *, approx: bool = False,
              tolerance: float = APPROX_TOLERANCE, step: int = APPROX_STEP) -> np.ndarray:
    """Tile (z, x, y) in Web Mercator: float32 (size, size) metres, NaN void, row 0 north.

    Several grids (adjacent or overlapping quads, in any projections and datums) mosaic: each
    pixel takes the first grid, in list order, that gives it a valid height (its containing
    source pixel valid, GDAL's kernel rules above), so a void of one grid is filled from the next
    grid that covers it; there is no blending across grids. gdalwarp's rule is the reverse (the
    later file wins): gdalwarp of the files in reverse order gives the same mosaic
    (tests/python/test_mosaic_gdalwarp.py). Grids whose extent misses the tile are not sampled.

    approx: GDAL's approximate-transformer strategy, in the same C++ pass: the exact WGS84 ->
    source transform (datum shift included) on a lattice of nodes every ``step`` pixels, source
    coordinates bilinear between them, sampled by the same GDAL kernel (containing-pixel void
    rule included). The lattice is checked first at the centre of each of its cells against the
    exact transform; for a grid where it misses by more than ``tolerance`` source pixels (or meets
    a non-finite point) that grid is warped exactly, per pixel.
    """
    return _warp_tile(grids, z, x, y, size, approx, tolerance, step)[0]


def _warp_tile(grids, z, x, y, size, approx, tolerance, step) -> tuple[np.ndarray, list[bool]]:
    """``warp_tile`` and, per grid sampled, whether its approximate lattice was used."""
    if isinstance(grids, Grid):
        grids = [grids]
    if size < 1:
        raise ValueError(f"tile size must be >= 1, got {size}")
    if approx and (step < 1 or not tolerance > 0):
        raise ValueError(f"approx warp needs step >= 1 and tolerance > 0, got step={step}, tolerance={tolerance}")
    xmin, ymin, xmax, ymax = tile_bounds_mercator(z, x, y)
    res = (xmax - xmin) / size
    out: np.ndarray | None = None
    used: list[bool] = []
    for grid in grids:
        gxmin, gymin, gxmax, gymax = _lonlat_to_mercator_bounds(grid_bounds_lonlat(grid, densify=16))
        pad = 2 * res
        if gxmax < xmin - pad or gxmin > xmax + pad or gymax < ymin - pad or gymin > ymax + pad:
            continue
        h, lattice = _geo.warp_mercator_lattice(frame_of(grid.crs), _elevation(grid), _north_up_geotransform(grid),
                                                xmin, ymax, res, size, size, approx_step=step if approx else 0,
                                                max_error=float(tolerance))
        used.append(bool(lattice))
        if out is None:
            out = h
        else:
            hole = np.isnan(out)
            if not hole.any():
                break
            out[hole] = h[hole]
    if out is None:
        out = np.full((size, size), np.nan, dtype=np.float32)
    return out, used
