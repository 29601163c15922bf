"""XYZ tile math in Web Mercator (EPSG:3857) and Terrarium height encoding.

Frames:
- lon/lat: WGS84 degrees (lon east, lat north).
- Web Mercator: metres on the sphere of radius ``ingest.units.WEB_MERCATOR_RADIUS_M`` (6378137 m;
  x east, y north).
- Tiles: XYZ scheme, 256 x 256 pixels, ``y`` counted from the **north**, pixel-is-area: pixel
  (row, col) of tile (z, x, y) covers the square whose north-west corner is
  ``tile_bounds(z, x, y).xmin + col * res, ymax - row * res`` (``res = tile_resolution(z)``).

Terrarium (Mapzen/AWS "terrarium", what MapLibre's ``raster-dem`` source with
``encoding: "terrarium"`` reads): ``h = R * 256 + G + B / 256 - 32768`` metres, i.e. heights are
stored in 1/256 m steps from -32768 m to +32767.996 m.

Voids: a height tile with voids is an RGBA PNG (a tile without any is plain RGB). A valid pixel
has alpha 255; a void has alpha 0 **and**
RGB (0, 0, 0), which decodes to -32768 m without the alpha channel: a reader that ignores alpha
sees an impossible depth, never sea level (0 m is (128, 0, 0)). ``decode_terrarium`` turns alpha 0
into NaN.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .units import WEB_MERCATOR_RADIUS_M

TILE_SIZE = 256  # pixels per tile side
EARTH_RADIUS = WEB_MERCATOR_RADIUS_M  # metres, the Web Mercator sphere
ORIGIN_SHIFT = math.pi * EARTH_RADIUS  # metres: half the mercator world width (20037508.34)
MAX_LAT = 85.0511287798066  # degrees: the latitude where the mercator square ends
TERRARIUM_OFFSET = 32768.0  # metres


class Tile(NamedTuple):
    """An XYZ tile: column ``x`` (from the west), row ``y`` (from the north), zoom ``z``."""

    z: int
    x: int
    y: int


class Bbox(NamedTuple):
    """Bounds in Web Mercator metres (or degrees, where a function says so)."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float


def tile_resolution(z: int, size: int = TILE_SIZE) -> float:
    """Web Mercator metres per pixel at zoom ``z`` (at the equator: 156543.03 m at z=0)."""
    return 2.0 * ORIGIN_SHIFT / (size * (1 << z))


def ground_resolution(z: int, lat: float, size: int = TILE_SIZE) -> float:
    """Ground metres per pixel at zoom ``z`` and latitude ``lat`` (degrees): mercator scale."""
    return tile_resolution(z, size) * math.cos(math.radians(lat))


def tile_bounds(z: int, x: int, y: int) -> Bbox:
    """Bounds of tile (z, x, y) in Web Mercator metres.

    >>> tile_bounds(0, 0, 0).xmax
    20037508.342789244
    """
    span = 2.0 * ORIGIN_SHIFT / (1 << z)
    xmin = -ORIGIN_SHIFT + x * span
    ymax = ORIGIN_SHIFT - y * span
    return Bbox(xmin, ymax - span, xmin + span, ymax)


def lonlat_to_mercator(lon, lat):
    """WGS84 degrees -> Web Mercator metres (numpy-friendly); latitude clamped to +-MAX_LAT."""
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.clip(np.asarray(lat, dtype=np.float64), -MAX_LAT, MAX_LAT)
    x = np.radians(lon) * EARTH_RADIUS
    y = np.log(np.tan(np.pi / 4.0 + np.radians(lat) / 2.0)) * EARTH_RADIUS
    return x, y


def mercator_to_lonlat(x, y):
    """Web Mercator metres -> WGS84 degrees (numpy-friendly)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    lon = np.degrees(x / EARTH_RADIUS)
    lat = np.degrees(2.0 * np.arctan(np.exp(y / EARTH_RADIUS)) - np.pi / 2.0)
    return lon, lat


def tile_bounds_lonlat(z: int, x: int, y: int) -> Bbox:
    """Bounds of tile (z, x, y) in WGS84 degrees (west, south, east, north)."""
    b = tile_bounds(z, x, y)
    w, s = mercator_to_lonlat(b.xmin, b.ymin)
    e, n = mercator_to_lonlat(b.xmax, b.ymax)
    return Bbox(float(w), float(s), float(e), float(n))


def tile_for_lonlat(lon: float, lat: float, z: int) -> Tile:
    """The tile at zoom ``z`` that contains the point (degrees); edges go east/south."""
    mx, my = lonlat_to_mercator(lon, lat)
    n = 1 << z
    span = 2.0 * ORIGIN_SHIFT / n
    tx = int(math.floor((float(mx) + ORIGIN_SHIFT) / span))
    ty = int(math.floor((ORIGIN_SHIFT - float(my)) / span))
    return Tile(z, min(max(tx, 0), n - 1), min(max(ty, 0), n - 1))


def _snap(u: float, tol: float = 1e-6) -> float:
    """A tile coordinate within ``tol`` tiles of an integer is that integer: bounds that went
    through degrees and back land a hair off a tile edge and must not pull in a neighbour."""
    r = round(u)
    return float(r) if abs(u - r) < tol else u


def tile_range(bounds_lonlat: tuple[float, float, float, float], z: int) -> tuple[int, int, int, int]:
    """Inclusive tile index range ``(x0, y0, x1, y1)`` at zoom ``z`` covering (w, s, e, n) degrees.

    A bound lying on a tile edge (to 1e-6 tile) does not pull in the neighbouring tile.
    """
    w, s, e, n = bounds_lonlat
    if not (w < e and s < n):
        raise ValueError(f"empty bounds {bounds_lonlat!r}")
    nt = 1 << z
    span = 2.0 * ORIGIN_SHIFT / nt
    (mw, me), (ms, mn) = lonlat_to_mercator([w, e], [s, n])
    x0 = int(math.floor(_snap((mw + ORIGIN_SHIFT) / span)))
    x1 = int(math.ceil(_snap((me + ORIGIN_SHIFT) / span))) - 1
    y0 = int(math.floor(_snap((ORIGIN_SHIFT - mn) / span)))
    y1 = int(math.ceil(_snap((ORIGIN_SHIFT - ms) / span))) - 1
    clamp = lambda v: min(max(v, 0), nt - 1)  # noqa: E731
    return clamp(x0), clamp(y0), max(clamp(x1), clamp(x0)), max(clamp(y1), clamp(y0))


def tiles_in_range(rng: tuple[int, int, int, int], z: int) -> list[Tile]:
    """Every tile of an inclusive range, row by row from the north."""
    x0, y0, x1, y1 = rng
    return [Tile(z, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]


def pixel_centres_mercator(z: int, x: int, y: int, size: int = TILE_SIZE):
    """(mx, my) 1-D arrays of pixel-centre coordinates (metres) along columns and rows."""
    b = tile_bounds(z, x, y)
    res = (b.xmax - b.xmin) / size
    cols = b.xmin + (np.arange(size) + 0.5) * res
    rows = b.ymax - (np.arange(size) + 0.5) * res
    return cols, rows


# ---------------------------------------------------------------------------------------------
# Terrarium

def encode_terrarium(h: np.ndarray, *, alpha: bool = True) -> np.ndarray:
    """Heights (metres, NaN void) -> uint8 (H, W, 4) Terrarium RGBA (or (H, W, 3) RGB).

    Heights are rounded to the nearest 1/256 m and clamped to [-32768, 32767.996]. With
    ``alpha`` voids get alpha 0 and RGB (0, 0, 0) (see the module docstring); without it voids
    are RGB (0, 0, 0) alone, i.e. -32768 m.
    """
    h = np.asarray(h, dtype=np.float32)
    void = ~np.isfinite(h)
    any_void = bool(void.any())
    v = h.astype(np.float64)
    v += TERRARIUM_OFFSET
    v *= 256.0
    np.rint(v, out=v)
    np.clip(v, 0, (1 << 24) - 1, out=v)
    if any_void:
        v[void] = 0.0
    # The 24-bit integer's big-endian bytes 1..3 are exactly (R, G, B).
    b = v.astype(">u4").view(np.uint8).reshape(h.shape + (4,))
    if not alpha:
        return np.ascontiguousarray(b[..., 1:])
    out = np.empty(h.shape + (4,), dtype=np.uint8)
    out[..., :3] = b[..., 1:]
    out[..., 3] = 255
    if any_void:
        out[void, 3] = 0
    return out


def decode_terrarium(rgb: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3|4) Terrarium -> float32 metres; alpha 0 (when present) -> NaN.

    Exact for every encodable value: float32 holds 24-bit integers over 256 exactly.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        raise ValueError(f"Terrarium needs (H, W, 3|4) pixels, got shape {rgb.shape}")
    c = rgb.astype(np.float64)
    h = (c[..., 0] * 256.0 + c[..., 1] + c[..., 2] / 256.0 - TERRARIUM_OFFSET).astype(np.float32)
    if rgb.shape[2] == 4:
        h[rgb[..., 3] == 0] = np.nan
    return h
