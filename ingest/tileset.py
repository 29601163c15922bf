"""A tile set folder: writing it atomically, and reading it back.

Layout::

    NAME/
      tilejson.json              TileJSON 3.0.0 (relative tile URL templates)
      metadata.json              what was ingested (source, CRS, datum, spacing, min/max, voids, time)
      height/{z}/{x}/{y}.png     Terrarium, 256 x 256: RGB, or RGBA where the tile has voids
                                 (alpha 0 = void, see ingest.tiles)
      color/{z}/{x}/{y}.png      colour, 256 x 256: RGB, or RGBA where the tile has voids (alpha 0)
      ranges.json                subtree height ranges (sets written before it have none)

``ranges.json``: ``{"format": "heightcast-subtree-ranges", "version": 1, "units": "metre",
"ranges": {"z/x/y": [min, max], ...}}``: for every tile with data in its subtree, the min and max
of the heights that the tile **and all its descendants** decode to (metres, exact multiples of
1/256 m; ``ingest.pyramid.subtree_ranges``). A 2 x 2-mean parent's own maximum is below its
children's, so only these bound a subtree; the streaming viewer passes them to
``Residency.landed``. A tile whose subtree is all void has no entry. ``TileSet.subtree_range``
reads them (None for a set without the file).

Every tile of the inclusive tile range of ``bounds`` exists at every zoom from ``minzoom`` to
``maxzoom`` (a tile with no data is written fully transparent), so a client never meets a 404
inside the bounds; colour tiles likewise up to ``color_maxzoom`` (>= ``maxzoom``: a colour image
finer than the heights has colour-only zooms maxzoom+1..color_maxzoom, docs/imagery.md).

TileJSON keys beyond the 3.0.0 core: ``encoding`` ("terrarium", as MapLibre's ``raster-dem``
source reads it), ``tileSize`` (256), ``color_tiles`` (the colour templates), ``color_maxzoom``
(the colour tiles' max zoom; absent in older sets: = ``maxzoom``) and ``wrap`` (the data set is
tileable: the renderer may repeat it).

Atomicity: a writer fills ``.NAME.staging-*`` beside the target and renames it into place when
complete; a failed write removes its staging folder. (``run_ingest`` uses the fixed work folder
``.NAME.staging`` instead, so that a killed run can be resumed: ``ingest.journal``.) Replacing an existing set renames the old
one aside first (two renames, no reader ever sees a half set).
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Sequence

import numpy as np

from . import png as _png
from .errors import IngestError
from .grid import Grid
from .tiles import TILE_SIZE, decode_terrarium, tile_bounds, tile_range

PNG_COMPRESSION = _png.LEVEL  # deflate level of tile PNGs (see ingest.png)
PNG_FILTER = f"up-{_png.DEFLATE}"  # every row filtered "Up"; the deflate library (part of sample cache keys)
HEIGHT_DIR = "height"
COLOR_DIR = "color"
RANGES_FILE = "ranges.json"
RANGES_FORMAT = "heightcast-subtree-ranges"


class TileSetError(IngestError):
    """A tile set folder that is missing, incomplete or unreadable (the message names the path)."""


# ---------------------------------------------------------------------------------------------
# PNG: written by ingest.png, read through OpenImageIO

def write_png(path: Path | str, pixels: np.ndarray) -> None:
    """Write uint8 (H, W, C) pixels as a lossless PNG (``ingest.png``; RGBA with **unassociated**
    alpha, as PNG stores it: the colour under alpha 0 is kept)."""
    try:
        data = _png.encode_png(np.asarray(pixels, dtype=np.uint8))  # strided views are fine
    except ValueError as exc:
        raise TileSetError(f"cannot write {path}: {exc}") from None
    try:
        with open(path, "wb") as fh:
            fh.write(data)
    except OSError as exc:
        raise TileSetError(f"cannot write {path}: {exc.strerror}") from None


def read_png(path: Path | str) -> np.ndarray:
    """Read a PNG as uint8 (H, W, C), keeping unassociated alpha as stored."""
    import OpenImageIO as oiio  # here, not at import: writing a tile set never needs it (~60 ms)

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise TileSetError(f"cannot read {path}: {oiio.geterror()}")
    try:
        pixels = inp.read_image("uint8")
    finally:
        inp.close()
    if pixels is None:
        raise TileSetError(f"cannot read {path}")
    return pixels if pixels.ndim == 3 else pixels[..., None]


def tile_path(root: Path, layer: str, z: int, x: int, y: int) -> Path:
    """``root/layer/z/x/y.png``."""
    return root / layer / str(z) / str(x) / f"{y}.png"


def write_tile(root: Path, layer: str, z: int, x: int, y: int, pixels: np.ndarray) -> Path:
    """Write one tile PNG under ``root`` (creating its folders)."""
    p = tile_path(root, layer, z, x, y)
    p.parent.mkdir(parents=True, exist_ok=True)
    write_png(p, pixels)
    return p


# ---------------------------------------------------------------------------------------------
# Writing a set

def make_tilejson(name: str, bounds: tuple[float, float, float, float], minzoom: int, maxzoom: int,
                  *, description: str = "", wrap: bool = False, color_maxzoom: int | None = None) -> dict:
    """TileJSON 3.0.0 for a heightcast tile set; ``bounds`` (w, s, e, n) WGS84 degrees; ``maxzoom``
    the height tiles', ``color_maxzoom`` the colour tiles' (>= maxzoom; None: = maxzoom)."""
    w, s, e, n = bounds
    centre_zoom = min(maxzoom, minzoom + 1)
    return {
        "tilejson": "3.0.0",
        "name": name,
        "description": description,
        "version": "1.0.0",
        "scheme": "xyz",
        "tiles": [f"{HEIGHT_DIR}/{{z}}/{{x}}/{{y}}.png"],
        "color_tiles": [f"{COLOR_DIR}/{{z}}/{{x}}/{{y}}.png"],
        "encoding": "terrarium",
        "tileSize": TILE_SIZE,
        "bounds": [w, s, e, n],
        "center": [(w + e) / 2.0, (s + n) / 2.0, centre_zoom],
        "minzoom": minzoom,
        "maxzoom": maxzoom,
        "color_maxzoom": maxzoom if color_maxzoom is None else int(color_maxzoom),
        "wrap": bool(wrap),
    }


def source_name(grid: Grid) -> str:
    """The file name a grid came from (``<grid>`` for one built in memory)."""
    return Path(grid.source).name if grid.source else "<grid>"


def _crs_dict(grid: Grid) -> dict:
    c = grid.crs
    return {"system": c.system, "zone": c.zone, "datum": c.datum, "units": c.units, "epsg": c.epsg}


def make_metadata(name: str, grids: Sequence[Grid], *, spacing_m: float, lo: float, hi: float, voids: int,
                  bounds: tuple[float, float, float, float], minzoom: int, maxzoom: int, tile_count: int,
                  ramp: str, color: Path | str | None, hillshade: bool, wrap: bool, time_s: float,
                  color_maxzoom: int | None = None) -> dict:
    """metadata.json of a tile set: what was ingested from ``grids`` (the first one's CRS, datum and
    spacing; every one's CRS and shape), the heights' range ``lo``..``hi`` metres and void count,
    ``spacing_m`` ground metres per post, ``bounds`` (w, s, e, n) degrees, the zooms, the colour
    source (``ramp`` or the ``color`` image, hillshaded or not, and its max zoom ``color_maxzoom``,
    None: = maxzoom), ``time_s`` seconds taken, and the UTC time now. ``tile_count``: tile
    positions written (colour-only ones above maxzoom included)."""
    g0 = grids[0]
    return {
        "name": name,
        "source": [source_name(g) for g in grids],
        "crs": _crs_dict(g0),
        "crs_all": [_crs_dict(g) for g in grids],
        "datum": g0.crs.datum,
        "datum_shift": "NAD27/WGS72 -> WGS84 by a 3-parameter geocentric shift (about +-5 m); "
                       "NAD83 taken as WGS84",
        "vertical_units": "metre",
        "spacing": list(g0.spacing),
        "spacing_units": g0.crs.units,
        "spacing_m": spacing_m,
        "shape": [list(g.shape) for g in grids],
        "pixel_is_point": g0.pixel_is_point,
        "min": lo,
        "max": hi,
        "void_count": voids,
        "bounds": list(bounds),
        "minzoom": minzoom,
        "maxzoom": maxzoom,
        "tile_count": tile_count,
        "encoding": "terrarium",
        "void_encoding": "RGBA alpha 0 with RGB (0,0,0) (-32768 m without alpha); unassociated alpha",
        "colour": {"ramp": None if color is not None else ramp, "image": str(color) if color else None,
                   "hillshade": bool(hillshade and color is None),
                   "shading": ("baked: Horn hillshade, sun 315 deg at 45 deg" if hillshade and color is None else
                               "none: the colour tiles are albedo, lit live by the renderer; a 2D map shades "
                               "the Terrarium height tiles itself (MapLibre hillshade layer)"),
                   "maxzoom": maxzoom if color_maxzoom is None else int(color_maxzoom)},
        "wrap": bool(wrap),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "time_s": round(time_s, 3),
    }


@contextmanager
def staging(out: Path):
    """Yield a fresh staging folder beside ``out``; on success rename it to ``out``.

    On an exception the staging folder is removed and ``out`` is left as it was.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    stage = out.parent / f".{out.name}.staging-{tag}"
    stage.mkdir()
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    publish(stage, out)


def publish(stage: Path, out: Path) -> None:
    """Rename the complete folder ``stage`` to ``out`` (same file system). An existing ``out`` is
    renamed aside first and removed after: two renames, no reader ever sees a half set."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        os.rename(out, old)
    os.rename(stage, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, obj: dict) -> None:
    """Write JSON (UTF-8, indented)."""
    Path(path).write_text(json.dumps(obj, indent=1, sort_keys=False) + "\n", encoding="utf-8")


def ranges_document(ranges: dict[tuple[int, int, int], tuple[float, float]]) -> dict:
    """The ranges.json document of {(z, x, y): (min, max) metres}, coarsest zoom first."""
    keys = sorted(ranges, key=lambda k: (k[0], k[2], k[1]))
    return {"format": RANGES_FORMAT, "version": 1, "units": "metre",
            "ranges": {f"{z}/{x}/{y}": [float(ranges[(z, x, y)][0]), float(ranges[(z, x, y)][1])] for z, x, y in keys}}


def write_ranges(root: Path, ranges: dict[tuple[int, int, int], tuple[float, float]]) -> None:
    """Write ``root/ranges.json`` (compact JSON: one entry per tile)."""
    Path(root, RANGES_FILE).write_text(json.dumps(ranges_document(ranges), separators=(",", ":")) + "\n",
                                       encoding="utf-8")


def parse_ranges(doc, where: str) -> dict[str, tuple[float, float]]:
    """{"z/x/y": (min, max)} from a ranges.json document; TileSetError naming ``where`` if malformed."""
    if not (isinstance(doc, dict) and doc.get("format") == RANGES_FORMAT and isinstance(doc.get("ranges"), dict)):
        raise TileSetError(f"{where}: not a {RANGES_FORMAT} document")
    out = {}
    for k, r in doc["ranges"].items():
        if not (isinstance(r, list) and len(r) == 2 and all(isinstance(v, (int, float)) for v in r) and r[0] <= r[1]):
            raise TileSetError(f"{where}: range of {k} must be [min, max] metres, got {r!r}")
        out[k] = (float(r[0]), float(r[1]))
    return out


# ---------------------------------------------------------------------------------------------
# Reading a set

class TileSet:
    """A finished tile set folder, read-only.

    tilejson / metadata: the two JSON documents; minzoom / maxzoom / bounds (degrees) from the
    TileJSON. ``maxzoom`` is the height tiles' max zoom Zh; ``color_maxzoom`` the colour tiles'
    (Zc >= Zh: an image finer than the heights, ``heightcast ingest --image``; = maxzoom for sets
    without the key). ``height_tile(z, x, y)`` reads zooms minzoom..maxzoom; ``colour_tile(z, x, y)``
    reads zooms minzoom..color_maxzoom (a refinement colour tile above maxzoom is read the same way,
    by its own z/x/y); both give a void / transparent tile where the set has none.
    """

    def __init__(self, folder: Path | str):
        self.folder = Path(folder)
        tj = self.folder / "tilejson.json"
        md = self.folder / "metadata.json"
        for p in (tj, md):
            if not p.is_file():
                raise TileSetError(f"not a tile set: {p} is missing")
        try:
            self.tilejson = json.loads(tj.read_text(encoding="utf-8"))
            self.metadata = json.loads(md.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise TileSetError(f"unreadable JSON in {self.folder}: {exc}") from None

    def ranges(self) -> dict[str, tuple[float, float]] | None:
        """The subtree height ranges {"z/x/y": (min, max) metres} of ranges.json, or None for a set
        written without them (read once)."""
        cached = self.__dict__.get("_ranges", False)  # False: not read yet (subclasses skip __init__)
        if cached is False:
            cached = self._ranges = self._read_ranges()
        return cached

    def _read_ranges(self) -> dict[str, tuple[float, float]] | None:
        p = self.folder / RANGES_FILE
        if not p.is_file():
            return None
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise TileSetError(f"unreadable JSON in {p}: {exc}") from None
        return parse_ranges(doc, str(p))

    def subtree_range(self, z: int, x: int, y: int) -> tuple[float, float] | None:
        """(min, max) metres over tile (z, x, y) and all its descendants; None where the set has no
        ranges file or the subtree no data."""
        r = self.ranges()
        return None if r is None else r.get(f"{z}/{x}/{y}")

    @property
    def minzoom(self) -> int:
        return int(self.tilejson["minzoom"])

    @property
    def maxzoom(self) -> int:
        return int(self.tilejson["maxzoom"])

    @property
    def color_maxzoom(self) -> int:
        """The colour tiles' max zoom Zc (TileJSON ``color_maxzoom``; absent: ``maxzoom``)."""
        return int(self.tilejson.get("color_maxzoom", self.tilejson["maxzoom"]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) WGS84 degrees."""
        return tuple(self.tilejson["bounds"])  # type: ignore[return-value]

    def tile_range(self, zoom: int) -> tuple[int, int, int, int]:
        """Inclusive (x0, y0, x1, y1) tiles of the set at ``zoom``."""
        return tile_range(self.bounds, zoom)

    def height_tile(self, z: int, x: int, y: int) -> np.ndarray:
        """Decoded float32 metres (256, 256), NaN void (a missing tile is all void)."""
        p = tile_path(self.folder, HEIGHT_DIR, z, x, y)
        if not p.is_file():
            return np.full((TILE_SIZE, TILE_SIZE), np.nan, np.float32)
        return decode_terrarium(read_png(p))

    def colour_tile(self, z: int, x: int, y: int) -> np.ndarray:
        """uint8 (256, 256, 4) RGBA, row 0 north, unassociated alpha, of colour tile (z, x, y) at any
        zoom minzoom..color_maxzoom (a missing tile is transparent)."""
        p = tile_path(self.folder, COLOR_DIR, z, x, y)
        if not p.is_file():
            return np.zeros((TILE_SIZE, TILE_SIZE, 4), np.uint8)
        c = read_png(p)
        if c.shape[2] == 3:
            c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
        return c

    def mosaic(self, zoom: int):
        """All tiles of ``zoom`` as one raster.

        Returns (heights float32 metres rows x cols north-up NaN void,
        colour uint8 rows x cols x 4, bounds_mercator (xmin, ymin, xmax, ymax) metres).
        """
        if not (self.minzoom <= zoom <= self.maxzoom):
            raise TileSetError(f"zoom {zoom} outside {self.minzoom}..{self.maxzoom} in {self.folder}")
        x0, y0, x1, y1 = self.tile_range(zoom)
        nx, ny = x1 - x0 + 1, y1 - y0 + 1
        s = TILE_SIZE
        heights = np.empty((ny * s, nx * s), np.float32)
        colour = np.empty((ny * s, nx * s, 4), np.uint8)
        for ty in range(y0, y1 + 1):
            for tx in range(x0, x1 + 1):
                r, c = (ty - y0) * s, (tx - x0) * s
                heights[r:r + s, c:c + s] = self.height_tile(zoom, tx, ty)
                colour[r:r + s, c:c + s] = self.colour_tile(zoom, tx, ty)
        nw = tile_bounds(zoom, x0, y0)
        se = tile_bounds(zoom, x1, y1)
        return heights, colour, (nw.xmin, se.ymin, se.xmax, nw.ymax)
