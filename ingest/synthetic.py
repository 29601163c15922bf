"""Big synthetic tile sets written straight as tiles (issue 13, item 7): no source file at all.

The terrain is one continuous function of position, a sum of plane waves in octaves (random
directions and phases from ``seed``; amplitude ~ wavelength^hurst, an fBm-like spectrum from the
set's side down to 2 max-zoom pixels):

    h(u, v) = base + sum_t a_t cos(kx_t u + ky_t v + phi_t)          (metres)

with (u, v) the position in **max-zoom pixels** from the set's north-west corner (u east, v
south). A tile pixel at zoom z is the exact **area mean** of h over its footprint (a square of
s = 2^(maxzoom - z) max-zoom pixels): the mean of a cosine over a square is the cosine at the
centre times sinc(kx s / 2) sinc(ky s / 2). So every tile of every zoom is evaluated on its own
(any subset can be written, in any order, in parallel) and a parent pixel is *exactly* the mean
of its 2 x 2 children, as ``ingest.pyramid.downsample_heights`` builds lower zooms of real data
(up to float64 rounding and the 1/256 m Terrarium step). One evaluation is a complex matrix
product: rows x terms times terms x columns.

Geometry: the set is ``side / 256`` max-zoom tiles a side, aligned so that one tile of
``minzoom`` holds it; its bounds are those tiles' edges (WGS84 degrees). Colour: the ``terrain``
ramp with Horn hillshade (``ingest.colour.shaded_colour_tile``), computed with a one-pixel apron
from the same function, so colour has no seams at tile edges either. ``metadata.json`` has the
keys ``ingest.tileset.make_metadata`` writes; ``min``/``max`` are *bounds* of every post at
every zoom (sampled extremes widened by the most the function can move between samples).
``ranges.json`` (``ingest.tileset``) holds every tile's subtree range: the decoded min/max of the
tile and all its written descendants (in a ``--zooms``/``--bbox`` subset, of the tiles written).

A list of tiles (``tiles=``, ``--tiles``): exactly those tiles, e.g. the pages one view of the
full set needs (``server.headless.stream.select`` on ``virtual_set``, which has the full set's
TileJSON and metadata and no tiles) and their ancestors (``with_ancestors``), so a test can open
a 32,768^2 set in seconds. Its ``ranges.json`` gives every written tile the set's ``min``/``max``
bounds: conservative, not the exact extremes (those need every descendant, and the ranges of the
few tiles written would be tighter than the whole set's and change which pages a view selects),
so readers bound every subtree by the metadata's range, as they do for the virtual set.

Usage: ``python -m ingest.synthetic --side 32768 --out DIR [--seed N] [--maxzoom Z]
[--zooms 15,16] [--bbox W,S,E,N] [--tiles z/x/y,...|@FILE] [--executor processes]``.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import colour as _colour
from .executor import open_executor
from .pyramid import choose_min_zoom, subtree_ranges, terrarium_range
from .tiles import (TILE_SIZE, Tile, encode_terrarium, mercator_to_lonlat, tile_bounds,
                    tile_bounds_lonlat, tile_for_lonlat, tile_range, tile_resolution)
from .tileset import COLOR_DIR, HEIGHT_DIR, make_tilejson, staging, write_json, write_ranges, write_tile

HILLSHADE_STRENGTH = 0.6  # as ingest.pipeline shades real data
RAMP = "terrain"


@dataclass(frozen=True)
class Terrain:
    """The continuous function and where it lies.

    kx, ky: radians per max-zoom pixel (u east, v south); amp: metres; phase: radians;
    base: metres; maxzoom, x0, y0: the max-zoom tile at the set's north-west corner;
    tiles: max-zoom tiles per side.
    """

    kx: np.ndarray
    ky: np.ndarray
    amp: np.ndarray
    phase: np.ndarray
    base: float
    maxzoom: int
    x0: int
    y0: int
    tiles: int
    seed: int

    @property
    def side(self) -> int:
        """Max-zoom posts per side."""
        return self.tiles * TILE_SIZE

    @property
    def minzoom(self) -> int:
        return choose_min_zoom(self.bounds, self.maxzoom)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) WGS84 degrees: the max-zoom tiles' outer edges."""
        nw = tile_bounds_lonlat(self.maxzoom, self.x0, self.y0)
        se = tile_bounds_lonlat(self.maxzoom, self.x0 + self.tiles - 1, self.y0 + self.tiles - 1)
        return (nw.xmin, se.ymin, se.xmax, nw.ymax)

    def tile_range(self, z: int) -> tuple[int, int, int, int]:
        """Inclusive (x0, y0, x1, y1) tiles of the set at zoom ``z`` (exact: the set is aligned)."""
        s = self.maxzoom - z
        return (self.x0 >> s, self.y0 >> s, (self.x0 + self.tiles - 1) >> s, (self.y0 + self.tiles - 1) >> s)


def make_terrain(side: int = 32768, *, seed: int = 1, maxzoom: int = 17, centre: tuple[float, float] = (-122.0, 37.0),
                 relief: float = 1500.0, base: float = 100.0, hurst: float = 0.8, per_octave: int = 12) -> Terrain:
    """The terrain of a ``side`` x ``side``-post set at ``maxzoom`` near ``centre`` (lon, lat degrees).

    relief: about the max minus min height (six standard deviations of the wave sum), metres,
    whatever the side (so a small set is steep: its longest wave is the side); base: about the
    lowest height, metres; hurst: amplitude ~ wavelength^hurst; per_octave: waves per octave.
    Raises ValueError naming a bad value.
    """
    if not (isinstance(side, int) and side >= TILE_SIZE and side % TILE_SIZE == 0):
        raise ValueError(f"side must be a positive multiple of {TILE_SIZE} posts, got {side!r}")
    if not (isinstance(maxzoom, int) and 0 <= maxzoom <= 24):
        raise ValueError(f"maxzoom must be an integer 0..24, got {maxzoom!r}")
    tiles = side // TILE_SIZE
    align = 1 << max(0, (tiles - 1).bit_length())  # tiles of maxzoom under one tile of minzoom
    if align > (1 << maxzoom):
        raise ValueError(f"side {side} needs more than the {1 << maxzoom} tiles of zoom {maxzoom}")
    if not (relief > 0 and math.isfinite(relief)):
        raise ValueError(f"relief must be positive metres, got {relief!r}")
    if not (isinstance(per_octave, int) and per_octave >= 1):
        raise ValueError(f"per_octave must be an integer >= 1, got {per_octave!r}")
    t = tile_for_lonlat(centre[0], centre[1], maxzoom)
    n = 1 << maxzoom
    x0 = min(max(t.x - tiles // 2, 0), n - tiles) // align * align
    y0 = min(max(t.y - tiles // 2, 0), n - tiles) // align * align

    rng = np.random.default_rng(seed)
    octaves = max(1, int(math.log2(side)))  # wavelengths side, side/2, ..., 2 px
    lam = side / 2.0 ** np.repeat(np.arange(octaves), per_octave)
    lam = lam * 2.0 ** rng.uniform(-0.5, 0.5, lam.size)  # spread each octave over its band
    lam = np.maximum(lam, 2.0)
    theta = rng.uniform(0.0, 2 * math.pi, lam.size)
    k = 2 * math.pi / lam
    amp = (lam / side) ** hurst
    phase = rng.uniform(0.0, 2 * math.pi, lam.size)
    sigma = math.sqrt(float((amp ** 2).sum()) / 2.0)
    amp = amp * (relief / (6.0 * sigma))
    return Terrain(kx=k * np.cos(theta), ky=k * np.sin(theta), amp=amp, phase=phase,
                   base=base + relief / 2.0, maxzoom=maxzoom, x0=x0, y0=y0, tiles=tiles, seed=seed)


def window(terrain: Terrain, x0: int, y0: int, tiles: int) -> Terrain:
    """The same function over another square of ``tiles`` max-zoom tiles whose north-west tile is
    (x0, y0) (``maxzoom`` tiles; aligned to the next power of two of ``tiles``, as ``make_terrain``
    aligns a set): the phases absorb the moved origin, so a tile of the window equals that tile of
    ``terrain`` (float64 rounding). For sets of several sizes over one terrain. ValueError when
    the window is not aligned or leaves the zoom's grid."""
    align = 1 << max(0, (tiles - 1).bit_length())
    n = 1 << terrain.maxzoom
    if not (isinstance(tiles, int) and tiles >= 1 and x0 % align == 0 and y0 % align == 0 and 0 <= x0 and 0 <= y0
            and x0 + tiles <= n and y0 + tiles <= n):
        raise ValueError(f"window of {tiles} tiles at ({x0}, {y0}) must lie on the zoom-{terrain.maxzoom} grid "
                         f"at a multiple of {align}")
    du, dv = (x0 - terrain.x0) * TILE_SIZE, (y0 - terrain.y0) * TILE_SIZE
    return replace(terrain, x0=x0, y0=y0, tiles=tiles, phase=terrain.phase + terrain.kx * du + terrain.ky * dv)


def evaluate(terrain: Terrain, z: int, x: int, y: int, apron: int = 0) -> np.ndarray:
    """Tile (z, x, y)'s float64 heights (metres), north-up, (256 + 2 apron)^2: each pixel the area
    mean of the function over its footprint (``apron`` extra pixels of the neighbours around)."""
    s = float(1 << (terrain.maxzoom - z))
    idx = np.arange(-apron, TILE_SIZE + apron, dtype=np.float64)
    u = (x * TILE_SIZE + idx + 0.5) * s - terrain.x0 * TILE_SIZE
    v = (y * TILE_SIZE + idx + 0.5) * s - terrain.y0 * TILE_SIZE
    box = np.sinc(terrain.kx * s / (2 * math.pi)) * np.sinc(terrain.ky * s / (2 * math.pi))  # np.sinc(t) = sin(pi t)/(pi t)
    rows = (terrain.amp * box) * np.exp(1j * (terrain.phase[None, :] + v[:, None] * terrain.ky[None, :]))
    cols = np.exp(1j * (terrain.kx[:, None] * u[None, :]))
    return terrain.base + (rows @ cols).real


def height_bounds(terrain: Terrain, grid: int = 1024) -> tuple[float, float]:
    """(lo, hi) metres bounding the function everywhere (so every area mean at every zoom):
    extremes of point samples on a ``grid`` x ``grid`` lattice over the set, widened by the most
    the function can change within half a lattice diagonal (sum of |a| |k| g / sqrt 2)."""
    g = terrain.side / grid
    c = (np.arange(grid) + 0.5) * g
    rows = terrain.amp * np.exp(1j * (terrain.phase[None, :] + c[:, None] * terrain.ky[None, :]))
    h = terrain.base + (rows @ np.exp(1j * (terrain.kx[:, None] * c[None, :]))).real
    slack = float((np.abs(terrain.amp) * np.hypot(terrain.kx, terrain.ky)).sum()) * g / math.sqrt(2.0)
    slack = min(slack, float(np.abs(terrain.amp).sum()))
    return float(h.min()) - slack, float(h.max()) + slack


def _ground_dx(z: int, y: int, rows: int, apron: int) -> np.ndarray:
    """Ground metres per pixel for each row of tile row ``y`` at ``z``, apron rows included."""
    res = tile_resolution(z)
    my = tile_bounds(z, 0, y).ymax - (np.arange(-apron, rows - apron) + 0.5) * res
    _, lat = mercator_to_lonlat(np.zeros_like(my), my)
    return res * np.cos(np.radians(lat))


def render_tile(terrain: Terrain, z: int, x: int, y: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """(float32 heights (256, 256) metres, uint8 colour (256, 256, 4)) of tile (z, x, y)."""
    h = evaluate(terrain, z, x, y, apron=1).astype(np.float32)
    dx = _ground_dx(z, y, h.shape[0], 1)
    dy = tile_resolution(z) * math.cos(math.radians((terrain.bounds[1] + terrain.bounds[3]) / 2))  # one per zoom
    colour = _colour.shaded_colour_tile(h, RAMP, lo, hi, dx, dy, strength=HILLSHADE_STRENGTH)
    return h[1:-1, 1:-1], colour[1:-1, 1:-1]


def _write(root: Path, terrain: Terrain, lo: float, hi: float, tiles: Sequence[Tile]
           ) -> list[tuple[tuple[int, int, int], tuple[float, float]]]:
    """Write the tiles; returns each one's decoded (min, max) metres (``terrarium_range``)."""
    out = []
    for t in tiles:
        h, c = render_tile(terrain, t.z, t.x, t.y, lo, hi)
        write_tile(root, HEIGHT_DIR, t.z, t.x, t.y, encode_terrarium(h, alpha=False))  # no voids: RGB
        write_tile(root, COLOR_DIR, t.z, t.x, t.y, np.ascontiguousarray(c[..., :3]))
        out.append(((t.z, t.x, t.y), terrarium_range(h)))
    return out


def plan(terrain: Terrain, zooms: Iterable[int] | None = None,
         bbox: tuple[float, float, float, float] | None = None) -> list[Tile]:
    """The tiles to write: every tile of the set at each zoom of ``zooms`` (default all), only
    those meeting ``bbox`` (w, s, e, n degrees) when given."""
    zs = sorted(set(range(terrain.minzoom, terrain.maxzoom + 1) if zooms is None else zooms))
    for z in zs:
        if not terrain.minzoom <= z <= terrain.maxzoom:
            raise ValueError(f"zoom {z} outside the set's {terrain.minzoom}..{terrain.maxzoom}")
    out: list[Tile] = []
    for z in zs:
        x0, y0, x1, y1 = terrain.tile_range(z)
        if bbox is not None:
            bx0, by0, bx1, by1 = tile_range(bbox, z)
            x0, y0, x1, y1 = max(x0, bx0), max(y0, by0), min(x1, bx1), min(y1, by1)
        out.extend(Tile(z, tx, ty) for ty in range(y0, y1 + 1) for tx in range(x0, x1 + 1))
    return out


def check_tiles(terrain: Terrain, tiles: Iterable[Sequence[int]]) -> list[Tile]:
    """``tiles`` ((z, x, y) triples) as Tiles, sorted by (z, y, x) without repeats; ValueError
    naming the first one outside the set (a zoom outside minzoom..maxzoom or x, y outside the
    set's tile range at that zoom)."""
    out = set()
    for t in tiles:
        z, x, y = (int(v) for v in t)
        if not terrain.minzoom <= z <= terrain.maxzoom:
            raise ValueError(f"tile {z}/{x}/{y}: zoom outside the set's {terrain.minzoom}..{terrain.maxzoom}")
        x0, y0, x1, y1 = terrain.tile_range(z)
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise ValueError(f"tile {z}/{x}/{y} outside the set (zoom {z} has x {x0}..{x1}, y {y0}..{y1})")
        out.add(Tile(z, x, y))
    return sorted(out, key=lambda t: (t.z, t.y, t.x))


def with_ancestors(tiles: Iterable[Sequence[int]], minzoom: int) -> list[tuple[int, int, int]]:
    """``tiles`` ((z, x, y)) and every ancestor of each down to ``minzoom``, sorted by (z, y, x)."""
    out = set()
    for t in tiles:
        z, x, y = (int(v) for v in t)
        while z >= minzoom:
            out.add((z, x, y))
            z, x, y = z - 1, x >> 1, y >> 1
    return sorted(out, key=lambda t: (t[0], t[2], t[1]))


class VirtualSet:
    """The TileJSON and metadata of a synthetic set without its tiles: what
    ``server.headless.stream.select`` reads (no ``ranges()``: bounds from metadata min/max), to
    know which tiles a view of the full set needs before writing any."""

    def __init__(self, terrain: Terrain, name: str = "synthetic"):
        self.terrain = terrain
        lo, hi = height_bounds(terrain)
        self.tilejson, self.metadata = _describe(terrain, name, lo, hi, tile_count=_tile_count(terrain), partial=False)


def virtual_set(side: int = 32768, *, seed: int = 1, maxzoom: int = 17, centre: tuple[float, float] = (-122.0, 37.0),
                name: str = "synthetic") -> VirtualSet:
    """The full set ``write_synthetic(out, side, seed=..., ...)`` would write, described, not written."""
    return VirtualSet(make_terrain(side, seed=seed, maxzoom=maxzoom, centre=centre), name)


def _tile_count(terrain: Terrain) -> int:
    return sum((r[2] - r[0] + 1) * (r[3] - r[1] + 1)
               for r in (terrain.tile_range(z) for z in range(terrain.minzoom, terrain.maxzoom + 1)))


def _describe(terrain: Terrain, name: str, lo: float, hi: float, *, tile_count: int, partial: bool,
              time_s: float = 0.0) -> tuple[dict, dict]:
    """(tilejson, metadata) of the set: ingest.tileset's keys; min/max the bounds ``lo``, ``hi`` metres."""
    bounds, minzoom, maxzoom, seed = terrain.bounds, terrain.minzoom, terrain.maxzoom, terrain.seed
    tj = make_tilejson(name, bounds, minzoom, maxzoom,
                       description=f"heightcast synthetic terrain, seed {seed}, {terrain.side}^2 posts at z{maxzoom}")
    centre_lat = (bounds[1] + bounds[3]) / 2
    crs = {"system": "webmercator", "zone": None, "datum": "WGS84", "units": "metre", "epsg": 3857}
    metadata = {
        "name": name,
        "source": [f"synthetic (ingest.synthetic, seed {seed})"],
        "crs": crs,
        "crs_all": [crs],
        "datum": "WGS84",
        "datum_shift": "none (synthetic)",
        "vertical_units": "metre",
        "spacing": [tile_resolution(maxzoom)] * 2,
        "spacing_units": "metre",
        "spacing_m": tile_resolution(maxzoom) * math.cos(math.radians(centre_lat)),
        "shape": [[terrain.side, terrain.side]],
        "pixel_is_point": False,
        "min": lo,
        "max": hi,
        "void_count": 0,
        "bounds": list(bounds),
        "minzoom": minzoom,
        "maxzoom": maxzoom,
        "tile_count": tile_count,
        "encoding": "terrarium",
        "void_encoding": "RGBA alpha 0 with RGB (0,0,0) (-32768 m without alpha); unassociated alpha",
        "colour": {"ramp": RAMP, "image": None, "hillshade": True},
        "wrap": False,
        "synthetic": {"seed": seed, "side": terrain.side, "waves": int(terrain.amp.size),
                      "min_max": "bounds of every post at every zoom, not attained extremes"},
        "partial": partial,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "time_s": round(time_s, 3),
    }
    return tj, metadata


def write_synthetic(out: Path | str, side: int = 32768, *, seed: int = 1, maxzoom: int = 17,
                    centre: tuple[float, float] = (-122.0, 37.0), zooms: Iterable[int] | None = None,
                    bbox: tuple[float, float, float, float] | None = None,
                    tiles: Iterable[Sequence[int]] | None = None, executor=None,
                    batch: int = 64, progress=None, terrain: Terrain | None = None) -> dict:
    """Write a synthetic tile set folder at ``out`` (atomically, as ingest does) and return its
    metadata. zooms / bbox: write only those tiles (``plan``; the TileJSON still describes the
    whole set and metadata ``partial`` says so). tiles: write exactly these (z, x, y) tiles
    (``check_tiles``; not with zooms / bbox), each with the set's bounds in ``ranges.json``
    (module docstring).
    executor: an ``ingest.executor`` spec (None: the calling process; "processes" uses every CPU).
    terrain: write this one (e.g. a ``window``) instead of ``make_terrain(side, seed, maxzoom, centre)``."""
    t0 = time.perf_counter()
    if terrain is None:
        terrain = make_terrain(side, seed=seed, maxzoom=maxzoom, centre=centre)
    if tiles is not None and (zooms is not None or bbox is not None):
        raise ValueError("tiles names the tiles to write: give it without zooms or bbox")
    lo, hi = height_bounds(terrain)
    todo = plan(terrain, zooms, bbox) if tiles is None else check_tiles(terrain, tiles)
    minzoom = terrain.minzoom
    whole = len(todo) == _tile_count(terrain)
    report = progress or (lambda done, total: None)
    out = Path(out)
    with staging(out) as stage:
        chunks = [todo[i:i + batch] for i in range(0, len(todo), batch)]
        done = 0
        own: dict[tuple[int, int, int], tuple[float, float]] = {}
        if executor is None:
            for ch in chunks:
                own.update(_write(stage, terrain, lo, hi, ch))
                done += len(ch)
                report(done, len(todo))
        else:
            with open_executor(executor) as ex:
                for res in ex.map(_write, *zip(*[(stage, terrain, lo, hi, ch) for ch in chunks])):
                    own.update(res)
                    done += len(res)
                    report(done, len(todo))
        tj, metadata = _describe(terrain, out.name, lo, hi, tile_count=len(todo), partial=not whole,
                                 time_s=time.perf_counter() - t0)
        write_json(stage / "tilejson.json", tj)
        write_json(stage / "metadata.json", metadata)
        if tiles is None or whole:
            write_ranges(stage, subtree_ranges(own, minzoom))
        else:
            write_ranges(stage, {(t.z, t.x, t.y): (lo, hi) for t in todo})
    return metadata


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        v = tuple(float(p) for p in text.split(","))
    except ValueError:
        v = ()
    if len(v) != n:
        raise SystemExit(f"error: {what} must be {n} comma-separated numbers, got {text!r}")
    return v


def _tiles(text: str) -> list[tuple[int, int, int]]:
    """``--tiles``: z/x/y,z/x/y,... or @FILE (one z/x/y a line, or comma-separated)."""
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text(encoding="utf-8")
        except OSError as exc:
            raise SystemExit(f"error: --tiles {text}: {exc.strerror or exc}") from None
    out = []
    for part in text.replace("\n", ",").split(","):
        if not part.strip():
            continue
        try:
            z, x, y = (int(v) for v in part.strip().split("/"))
        except ValueError:
            raise SystemExit(f"error: --tiles: each tile must be z/x/y integers, got {part.strip()!r}") from None
        out.append((z, x, y))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ingest.synthetic", description=__doc__.split("\n")[0])
    ap.add_argument("--side", type=int, default=32768, help="max-zoom posts per side (multiple of 256)")
    ap.add_argument("--out", required=True, help="the tile set folder to write")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--maxzoom", type=int, default=17)
    ap.add_argument("--centre", default="-122,37", help="LON,LAT degrees near the set's centre")
    ap.add_argument("--zooms", default=None, help="comma-separated zooms to write (default all)")
    ap.add_argument("--bbox", default=None, help="W,S,E,N degrees: write only tiles meeting it")
    ap.add_argument("--tiles", default=None, help="z/x/y,... (or @FILE, one z/x/y a line): write exactly these tiles")
    ap.add_argument("--executor", default=None, help="ingest executor spec, e.g. processes or processes:4")
    a = ap.parse_args(argv)
    zooms = None
    if a.zooms:
        try:
            zooms = [int(z) for z in a.zooms.split(",")]
        except ValueError:
            raise SystemExit(f"error: --zooms must be comma-separated integers, got {a.zooms!r}") from None
    bbox = _floats(a.bbox, 4, "--bbox") if a.bbox else None
    tiles = _tiles(a.tiles) if a.tiles else None
    centre = _floats(a.centre, 2, "--centre")
    t0 = time.perf_counter()
    try:
        md = write_synthetic(a.out, a.side, seed=a.seed, maxzoom=a.maxzoom, centre=centre, zooms=zooms,  # type: ignore[arg-type]
                             bbox=bbox, tiles=tiles, executor=a.executor)  # type: ignore[arg-type]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    print(f"wrote {md['tile_count']} tiles (z{md['minzoom']}-{md['maxzoom']}, {md['shape'][0][0]}^2 posts) "
          f"to {a.out} in {dt:.1f} s ({1000 * dt / max(1, md['tile_count']):.1f} ms a tile)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
