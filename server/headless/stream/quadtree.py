"""The tile pyramid as a sparse quadtree (pure geometry), a port of ``web/src/stream/quadtree.ts``
and of the tile maths it uses from ``web/src/tiles.ts``.

The streaming frame (``docs/streaming.md``): the set laid out at its **max zoom**, x = columns
east from the west edge of the max-zoom texel window, y = rows north from its south edge, z up,
all in max-zoom texels (heights: metres / ``metres_per_texel``). Node (z, x, y) is the XYZ tile
(z, x, y) (y from the north); its texels are 2^(maxzoom - z) frame units wide; its rectangle is
the tile's footprint clipped to the window. Same arithmetic, same order as the TypeScript, so
both give the same floats (up to the last bit of the platform's tan/log/cos).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS = 6378137.0
ORIGIN_SHIFT = math.pi * EARTH_RADIUS
MAX_COLOUR_ZOOMS = 6  # colour tiles reach at most maxzoom + 6 (docs/imagery.md "Tile set")


@dataclass(frozen=True)
class TexelWindow:
    """Global pixels at ``zoom``: column ``px0`` (west edge), row ``py0`` (north edge), size."""

    zoom: int
    tile_size: int
    px0: int
    py0: int
    width: int
    height: int


@dataclass(frozen=True)
class Rect:
    """A rectangle in the streaming frame (frame units; x east, y north), x0 <= x1, y0 <= y1."""

    x0: float
    x1: float
    y0: float
    y1: float


@dataclass(frozen=True)
class Pyramid:
    """minzoom..maxzoom; ``win`` the max-zoom texel window (the frame); ``colour``: pages carry a
    colour layer; ``metres_per_texel``: ground metres per frame unit at the window's central
    latitude; ``ranges[z - minzoom]``: inclusive (x0, y0, x1, y1) tiles of zoom z (heights);
    ``color_maxzoom``: the colour tiles' max zoom Zc >= maxzoom (TileJSON ``color_maxzoom``,
    docs/imagery.md; None: = maxzoom, every older set)."""

    minzoom: int
    maxzoom: int
    tile_size: int
    win: TexelWindow
    colour: bool
    metres_per_texel: float
    ranges: tuple[tuple[int, int, int, int], ...]
    color_maxzoom: int | None = None

    @property
    def colour_maxzoom(self) -> int:
        """Zc: the colour's max zoom (maxzoom where the set has no finer colour)."""
        return self.maxzoom if self.color_maxzoom is None else self.color_maxzoom

    # the functions below as methods, for the headless renderer and its tests (stream_render)
    def exists(self, z: int, x: int, y: int) -> bool:
        return exists(self, z, x, y)

    def texel(self, z: int) -> float:
        """Frame units per texel of zoom z (``texel_size``)."""
        return texel_size(self, z)

    def rect(self, z: int, x: int, y: int) -> tuple[float, float, float, float]:
        """``node_rect`` as (x0, y0, x1, y1) frame units (the node table's field 0 order)."""
        r = node_rect(self, z, x, y)
        return r.x0, r.y0, r.x1, r.y1

    def origin(self, z: int, x: int, y: int) -> tuple[float, float]:
        """``node_origin``: the tile's unclipped south-west corner, frame units."""
        return node_origin(self, z, x, y)


def resolution(zoom: int, tile_size: int = 256) -> float:
    """Web Mercator metres per global pixel at ``zoom`` (at the equator)."""
    return (2 * ORIGIN_SHIFT) / (tile_size * 2.0 ** zoom)


def lonlat_to_mercator(lon: float, lat: float) -> tuple[float, float]:
    return (lon * ORIGIN_SHIFT) / 180, EARTH_RADIUS * math.log(math.tan(math.pi / 4 + (lat * math.pi) / 360))


def mercator_to_lonlat(x: float, y: float) -> tuple[float, float]:
    return (x / ORIGIN_SHIFT) * 180, (2 * math.atan(math.exp(y / EARTH_RADIUS)) - math.pi / 2) * (180 / math.pi)


def window_for_bounds(bounds, zoom: int, tile_size: int = 256) -> TexelWindow:
    """The texel window covering (w, s, e, n) degrees at ``zoom`` (tiles.ts ``windowForBounds``)."""
    w, s, e, n = bounds
    res = resolution(zoom, tile_size)
    xw, yn = lonlat_to_mercator(w, n)
    xe, ys = lonlat_to_mercator(e, s)
    eps = 1e-6 * tile_size
    px0 = math.floor((xw + ORIGIN_SHIFT) / res + eps)
    px1 = math.ceil((xe + ORIGIN_SHIFT) / res - eps)
    py0 = math.floor((ORIGIN_SHIFT - yn) / res + eps)
    py1 = math.ceil((ORIGIN_SHIFT - ys) / res - eps)
    return TexelWindow(zoom, tile_size, px0, py0, max(1, px1 - px0), max(1, py1 - py0))


def texel_to_lonlat(win: TexelWindow, x: float, y: float) -> tuple[float, float]:
    res = resolution(win.zoom, win.tile_size)
    gx = win.px0 + x
    gy = win.py0 + (win.height - y)
    return mercator_to_lonlat(gx * res - ORIGIN_SHIFT, ORIGIN_SHIFT - gy * res)


def lonlat_to_texel(win: TexelWindow, lon: float, lat: float) -> tuple[float, float]:
    res = resolution(win.zoom, win.tile_size)
    mx, my = lonlat_to_mercator(lon, lat)
    gx = (mx + ORIGIN_SHIFT) / res
    gy = (ORIGIN_SHIFT - my) / res
    return gx - win.px0, win.height - (gy - win.py0)


def ground_metres_per_texel(win: TexelWindow) -> float:
    """Ground metres per texel at the window's central latitude."""
    _, lat = texel_to_lonlat(win, win.width / 2, win.height / 2)
    return resolution(win.zoom, win.tile_size) * math.cos((lat * math.pi) / 180)


def pyramid_from_tilejson(tj: dict) -> Pyramid:
    """The pyramid of a TileJSON (``bounds``, ``minzoom``, ``maxzoom``, optional ``tileSize``,
    ``color_tiles`` and ``color_maxzoom``). Raises ValueError naming the offending value, as the TypeScript does."""
    b = tj.get("bounds")
    if not (isinstance(b, (list, tuple)) and len(b) == 4 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in b)
            and b[0] < b[2] and b[1] < b[3]):
        raise ValueError(f"TileJSON bounds must be [west, south, east, north] degrees, got {b!r}")
    minzoom, maxzoom = tj.get("minzoom"), tj.get("maxzoom")
    for name, z in (("minzoom", minzoom), ("maxzoom", maxzoom)):
        if not (isinstance(z, int) and not isinstance(z, bool) and 0 <= z <= 30):
            raise ValueError(f"TileJSON {name} must be an integer 0..30, got {z!r}")
    if minzoom > maxzoom:
        raise ValueError(f"TileJSON minzoom {minzoom} is above maxzoom {maxzoom}")
    ts = tj.get("tileSize", 256)
    if not (isinstance(ts, int) and ts >= 1 and ts & (ts - 1) == 0):
        raise ValueError(f"TileJSON tileSize must be a power of two, got {ts!r}")
    ranges = []
    for z in range(minzoom, maxzoom + 1):
        w = window_for_bounds(b, z, ts)
        ranges.append((w.px0 // ts, w.py0 // ts, (w.px0 + w.width - 1) // ts, (w.py0 + w.height - 1) // ts))
    win = window_for_bounds(b, maxzoom, ts)
    ct = tj.get("color_tiles")
    colour = isinstance(ct, list) and len(ct) > 0
    zc = tj.get("color_maxzoom", maxzoom)
    if not (isinstance(zc, int) and not isinstance(zc, bool) and maxzoom <= zc <= maxzoom + MAX_COLOUR_ZOOMS):
        raise ValueError(f"TileJSON color_maxzoom must be an integer {maxzoom}..{maxzoom + MAX_COLOUR_ZOOMS} "
                         f"(maxzoom..maxzoom + {MAX_COLOUR_ZOOMS}), got {zc!r}")
    return Pyramid(minzoom, maxzoom, ts, win, colour, ground_metres_per_texel(win), tuple(ranges),
                   zc if colour else maxzoom)


def node_key(z: int, x: int, y: int) -> str:
    """"z/x/y": the key of a node (and of its page)."""
    return f"{z}/{x}/{y}"


def parse_key(key: str) -> tuple[int, int, int]:
    try:
        z, x, y = (int(v) for v in key.split("/"))
    except ValueError:
        raise ValueError(f"not a node key: {key!r}") from None
    return z, x, y


def exists(p: Pyramid, z: int, x: int, y: int) -> bool:
    if z < p.minzoom or z > p.maxzoom:
        return False
    x0, y0, x1, y1 = p.ranges[z - p.minzoom]
    return x0 <= x <= x1 and y0 <= y <= y1


def roots(p: Pyramid) -> list[tuple[int, int, int]]:
    """Every tile of minzoom, row by row from the north."""
    x0, y0, x1, y1 = p.ranges[0]
    return [(p.minzoom, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]


def children(p: Pyramid, z: int, x: int, y: int) -> list[tuple[int, int, int]]:
    """The existing children (none at maxzoom), north row first, west first."""
    if z >= p.maxzoom:
        return []
    return [(z + 1, 2 * x + dx, 2 * y + dy) for dy in (0, 1) for dx in (0, 1) if exists(p, z + 1, 2 * x + dx, 2 * y + dy)]


def parent_key(p: Pyramid, z: int, x: int, y: int) -> str | None:
    return node_key(z - 1, x >> 1, y >> 1) if z > p.minzoom else None


def texel_size(p: Pyramid, z: int) -> float:
    """Frame units per texel of zoom z: 2^(maxzoom - z)."""
    return 2.0 ** (p.maxzoom - z)


def node_rect(p: Pyramid, z: int, x: int, y: int) -> Rect:
    """The node's footprint in the frame, clipped to the window (may be empty)."""
    span = p.tile_size * texel_size(p, z)
    w = p.win

    def cx(v: float) -> float:
        return min(w.width, max(0, v))

    def cy(v: float) -> float:
        return min(w.height, max(0, v))

    gx0, gy0 = x * span, y * span
    return Rect(cx(gx0 - w.px0), cx(gx0 + span - w.px0), cy(w.height - (gy0 + span - w.py0)), cy(w.height - (gy0 - w.py0)))


def node_origin(p: Pyramid, z: int, x: int, y: int) -> tuple[float, float]:
    """The tile's unclipped south-west corner in the frame (frame units): where its page's
    sample (0, 0) cell starts (row 0 of a page is its south row)."""
    span = p.tile_size * texel_size(p, z)
    return x * span - p.win.px0, p.win.height - ((y + 1) * span - p.win.py0)


def metres_to_frame(p: Pyramid, metres: float) -> float:
    """Heights in metres -> frame units (the window's central-latitude ground scale)."""
    return metres / p.metres_per_texel
