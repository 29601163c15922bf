"""Which zooms a tile set has, and how a lower zoom is built from the level below.

- Max zoom: the first zoom whose ground pixel size at the data set's centre latitude is no larger
  than the source spacing (ground metres per post, the finer of x and y).
- Min zoom: the largest zoom (<= max zoom) at which the data set's bounds fit in one tile.
- The zoom that fits (for readers of a finished set): ``finest_zoom_that_fits``, the finest zoom
  whose mosaic fits a side (and optionally a total) in texels.
- Lower zooms average 2 x 2 blocks of the level below, NaN-aware: a parent pixel is the mean of
  its valid children and void only when all four are void (heights "averaged for display"; the
  renderer builds its own max levels).
- Subtree height ranges: per tile, the min and max height over the tile **and every descendant**
  (``terrarium_range`` of each tile as written, folded up by ``subtree_ranges``). A 2 x 2 mean
  lowers maxima and raises minima, so a tile's own range does not bound its children; the
  streaming viewer culls a node's subtree with this range (``ingest.tileset`` writes them to
  ``ranges.json``).
"""
from __future__ import annotations

import math
from typing import Iterator

import numpy as np

from .tiles import TERRARIUM_OFFSET, TILE_SIZE, ground_resolution, tile_range
from .units import LINEAR_UNIT_METRES, WGS84_A_M, WGS84_F

MAX_ZOOM_LIMIT = 24


def metres_per_degree(lat: float) -> tuple[float, float]:
    """(east-west, north-south) ground metres per degree at latitude ``lat`` on WGS84."""
    e2 = WGS84_F * (2 - WGS84_F)
    s = math.sin(math.radians(lat))
    w = math.sqrt(1 - e2 * s * s)
    n_radius = WGS84_A_M / w  # prime vertical
    m_radius = WGS84_A_M * (1 - e2) / w**3  # meridian
    return (math.radians(1) * n_radius * math.cos(math.radians(lat)), math.radians(1) * m_radius)


def spacing_metres(units: str, system: str, spacing: tuple[float, float], centre_lat: float) -> float:
    """Ground metres per post (the finer of x and y) from a grid's spacing in its own units.

    units/system: as in ``ingest.crs.SourceCRS``; spacing: (x, y) in those units;
    centre_lat: degrees, used for geographic grids and the Web Mercator scale factor.
    """
    sx, sy = spacing
    if units in ("arcsecond", "degree", "radian"):
        per = {"arcsecond": 1 / 3600.0, "degree": 1.0, "radian": math.degrees(1.0)}[units]
        mx, my = metres_per_degree(centre_lat)
        return min(sx * per * mx, sy * per * my)
    scale = LINEAR_UNIT_METRES.get(units)
    if scale is None:
        raise ValueError(f"unknown ground units {units!r}")
    s = min(sx, sy) * scale
    if system == "webmercator":  # mercator metres are ground metres / cos(lat)
        s *= math.cos(math.radians(centre_lat))
    return s


def choose_max_zoom(spacing_m: float, centre_lat: float) -> int:
    """The first zoom whose ground pixel size at ``centre_lat`` (degrees) is <= ``spacing_m``."""
    if not (spacing_m > 0 and math.isfinite(spacing_m)):
        raise ValueError(f"source spacing must be positive metres, got {spacing_m!r}")
    for z in range(MAX_ZOOM_LIMIT + 1):
        # A relative tolerance keeps a grid laid exactly on a zoom's pixels at that zoom.
        if ground_resolution(z, centre_lat) <= spacing_m * (1 + 1e-9):
            return z
    return MAX_ZOOM_LIMIT


def choose_min_zoom(bounds_lonlat: tuple[float, float, float, float], max_zoom: int) -> int:
    """The largest zoom <= ``max_zoom`` at which (w, s, e, n) degrees fit in one tile."""
    for z in range(max_zoom, -1, -1):
        x0, y0, x1, y1 = tile_range(bounds_lonlat, z)
        if x0 == x1 and y0 == y1:
            return z
    return 0


def finest_zoom_that_fits(tileset, max_side_texels: int | None, *, max_texels: int | None = None) -> int:
    """The finest zoom of a tile set whose mosaic fits: at most ``max_side_texels`` texels on each
    side (None: no limit on a side) and, when given, at most ``max_texels`` texels in all.

    tileset: anything with ``minzoom``, ``maxzoom`` and ``tile_range(z)`` (an ``ingest.tileset.TileSet``);
    a mosaic at zoom z is the set's whole tiles there, ``TILE_SIZE`` texels a side each. When no
    zoom fits, the coarsest (``minzoom``). The one rule for "the zoom that fits" (the renderer's
    4096^2 texture, USD export's post budget).
    """
    best = tileset.minzoom
    for z in range(tileset.minzoom, tileset.maxzoom + 1):
        x0, y0, x1, y1 = tileset.tile_range(z)
        cols, rows = (x1 - x0 + 1) * TILE_SIZE, (y1 - y0 + 1) * TILE_SIZE
        if max_side_texels is not None and max(cols, rows) > max_side_texels:
            continue
        if max_texels is not None and cols * rows > max_texels:
            continue
        best = z
    return best


def terrarium_range(h: np.ndarray) -> tuple[float, float] | None:
    """(min, max) metres of the heights a tile's PNG decodes to (``ingest.tiles.encode_terrarium``
    rounds to 1/256 m and clamps; rounding is monotone, so the decoded extremes are the rounded
    float extremes, exactly); None for an all-void tile."""
    a = np.asarray(h, dtype=np.float32)
    if not np.isfinite(a).any():
        return None
    lo, hi = (float(v) for v in (np.nanmin(a), np.nanmax(a)))

    def q(v: float) -> float:
        n = min(max(float(np.rint((v + TERRARIUM_OFFSET) * 256.0)), 0.0), float((1 << 24) - 1))
        return (n - TERRARIUM_OFFSET * 256.0) / 256.0  # exact: an integer over 256

    return q(lo), q(hi)


def subtree_ranges(own: dict[tuple[int, int, int], tuple[float, float]], minzoom: int
                   ) -> dict[tuple[int, int, int], tuple[float, float]]:
    """Fold per-tile ranges up the quadtree: {(z, x, y): (min, max)} of each tile's own heights
    (tiles without data left out) -> the min/max over the tile and all its descendants, for
    every tile with data in its subtree, down to ``minzoom`` (an ancestor whose own heights are
    missing still gets its descendants' range)."""
    out = dict(own)
    for z in range(max((k[0] for k in own), default=minzoom), minzoom, -1):
        for (kz, x, y), (lo, hi) in [(k, r) for k, r in out.items() if k[0] == z]:
            pk = (z - 1, x >> 1, y >> 1)
            p = out.get(pk)
            out[pk] = (lo, hi) if p is None else (min(p[0], lo), max(p[1], hi))
    return out


def tileset_ranges(tileset, progress=None) -> dict[tuple[int, int, int], tuple[float, float]]:
    """Subtree ranges of a finished set from its tiles (for a set written before ranges.json):
    every height tile of every zoom read and decoded (``tileset``: an ``ingest.tileset.TileSet``;
    missing tiles count as void), each tile's (min, max) folded up by ``subtree_ranges``.
    ``progress(done, total)`` is called per zoom."""
    own: dict[tuple[int, int, int], tuple[float, float]] = {}
    zooms = range(tileset.minzoom, tileset.maxzoom + 1)
    total = sum((r[2] - r[0] + 1) * (r[3] - r[1] + 1) for r in (tileset.tile_range(z) for z in zooms))
    done = 0
    for z in zooms:
        x0, y0, x1, y1 = tileset.tile_range(z)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                h = tileset.height_tile(z, x, y)
                if np.isfinite(h).any():
                    own[(z, x, y)] = (float(np.nanmin(h)), float(np.nanmax(h)))
        done += (x1 - x0 + 1) * (y1 - y0 + 1)
        if progress:
            progress(done, total)
    return subtree_ranges(own, tileset.minzoom)


def downsample_heights(a: np.ndarray) -> np.ndarray:
    """(2H, 2W) float32 metres -> (H, W): NaN-aware mean of each 2 x 2 block."""
    valid = np.isfinite(a)
    z = np.where(valid, a, np.float32(0.0)).astype(np.float32, copy=False)
    s = z[0::2, 0::2] + z[1::2, 0::2]
    s += z[0::2, 1::2]
    s += z[1::2, 1::2]
    v = valid.view(np.uint8)
    n = v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2]
    with np.errstate(invalid="ignore", divide="ignore"):
        s /= n
    return s  # 0 / 0 is NaN: all four children void


def downsample_colour(c: np.ndarray) -> np.ndarray:
    """(2H, 2W, 4) uint8 RGBA (unassociated alpha) -> (H, W, 4): alpha-weighted mean colour,
    mean alpha (a void child contributes no colour); each rounded to nearest, ties to even
    (``np.rint``); colour 0 where all four are transparent.

    Integer sums (exact), one float32 division: the quotient sum(c a) / sum(a) is at least
    1 / (2 sum(a)) >= 1/2040 from a tie unless it is one, far above float32's rounding there, so
    the result is that of exact arithmetic (the float64 formula it replaced, 3-4x slower)."""
    h2, w2, _ = c.shape
    if (c[..., 3] == 255).all():  # opaque (most tiles inside the data): the plain mean, in uint16
        s = c[0::2, 0::2].astype(np.uint16)
        s += c[1::2, 0::2]
        s += c[0::2, 1::2]
        s += c[1::2, 1::2]
        return ((s + 1 + ((s >> 2) & 1)) >> 2).astype(np.uint8)  # s / 4 rounded, ties to even
    a = c[..., 3].astype(np.uint32)
    p = c[..., :3].astype(np.uint32) * a[..., None]
    num = p[0::2, 0::2] + p[1::2, 0::2]
    num += p[0::2, 1::2]
    num += p[1::2, 1::2]
    del p
    wsum = a[0::2, 0::2] + a[1::2, 0::2]
    wsum += a[0::2, 1::2]
    wsum += a[1::2, 1::2]
    w = wsum.astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = num.astype(np.float32) / w[..., None]
    q[wsum == 0] = 0.0
    out = np.empty((h2 // 2, w2 // 2, 4), dtype=np.uint8)
    out[..., :3] = np.rint(q)
    out[..., 3] = np.rint(w * np.float32(0.25))
    return out


def lower_zooms(level: dict[tuple[int, int], tuple[np.ndarray, np.ndarray | None]],
                bounds_lonlat: tuple[float, float, float, float], top: int, bottom: int, *,
                colour: bool) -> Iterator[tuple[int, int, int, np.ndarray, np.ndarray | None]]:
    """Build zooms ``top`` down to ``bottom`` (inclusive) from the tiles of zoom ``top + 1``.

    level: {(x, y): (heights float32 (256, 256) metres NaN void, colour uint8 (256, 256, 4) or
    None)} for the tiles of zoom ``top + 1``; bounds_lonlat: (w, s, e, n) degrees of the set.
    Yields (z, x, y, heights, colour) for every tile of the set's range at each zoom (in the order
    of ``lower_zooms_from``): heights the NaN-aware mean of its four children (all void where a
    child is missing), colour their alpha-weighted mean when ``colour`` (the children carry
    colour), else None.
    """
    return lower_zooms_from(lambda x, y: level.get((x, y)), bounds_lonlat, top, bottom, colour=colour)


def lower_zooms_from(load, bounds_lonlat: tuple[float, float, float, float], top: int, bottom: int, *,
                     colour: bool) -> Iterator[tuple[int, int, int, np.ndarray, np.ndarray | None]]:
    """``lower_zooms`` with the tiles of zoom ``top + 1`` fetched on demand: ``load(x, y)`` gives
    (heights, colour) of one of them or None where there is none.

    Depth first: each tile is yielded right after its four children, and each zoom-``top + 1``
    tile is loaded once, when its parent is built. Memory is at most four tiles per zoom level
    between ``top + 1`` and ``bottom`` (a few MB), whatever the size of the set -- never a whole zoom.
    """
    ranges = {z: tile_range(bounds_lonlat, z) for z in range(bottom, top + 1)}

    def build(z: int, tx: int, ty: int):
        kids: dict[tuple[int, int], tuple[np.ndarray, np.ndarray | None]] = {}
        for dy in (0, 1):
            for dx in (0, 1):
                cx, cy = 2 * tx + dx, 2 * ty + dy
                if z + 1 > top:
                    v = load(cx, cy)
                else:
                    r = ranges[z + 1]
                    if not (r[0] <= cx <= r[2] and r[1] <= cy <= r[3]):
                        continue
                    v = yield from build(z + 1, cx, cy)
                if v is not None:
                    kids[(dx, dy)] = v
        hh = assemble({q: v[0] for q, v in kids.items()}, TILE_SIZE, np.nan) if kids else \
            np.full((2 * TILE_SIZE,) * 2, np.nan, np.float32)
        h = downsample_heights(hh)
        del hh
        c = None
        if colour:
            cc = assemble({q: v[1] for q, v in kids.items()}, TILE_SIZE, 0) if kids else \
                np.zeros((2 * TILE_SIZE,) * 2 + (4,), np.uint8)
            c = downsample_colour(cc)
        del kids
        yield z, tx, ty, h, c
        return h, c

    if top < bottom:
        return
    zr = ranges[bottom]
    for ty in range(zr[1], zr[3] + 1):
        for tx in range(zr[0], zr[2] + 1):
            yield from build(bottom, tx, ty)


def assemble(children: dict[tuple[int, int], np.ndarray], size: int, fill) -> np.ndarray:
    """Place up to four child arrays keyed by (dx, dy) in {0,1}^2 (dx east, dy south) into one
    (2*size, 2*size, ...) array; missing children are ``fill``."""
    first = next(iter(children.values()))
    out = np.full((2 * size, 2 * size) + first.shape[2:], fill, dtype=first.dtype)
    for (dx, dy), arr in children.items():
        out[dy * size:(dy + 1) * size, dx * size:(dx + 1) * size] = arr
    return out
