"""Tile sets as PMTiles archives: reading them through ``TileSet``'s interface, and converting
between a tile set folder and a pair of archives.

A set ``NAME.pmtiles`` is two PMTiles v3 archives side by side (see ``ingest.pmtiles``)::

    NAME.pmtiles          height tiles (Terrarium PNG, tile type png), header bounds/centre/zooms
    NAME.color.pmtiles    colour tiles (PNG), zooms minzoom..color_maxzoom (header max zoom and
                          metadata ``maxzoom``: the set's ``color_maxzoom``, >= the heights')

Each archive's JSON metadata holds the set's TileJSON fields (name, description, version, scheme,
bounds, center, minzoom, maxzoom, tileSize, wrap; ``encoding: "terrarium"`` on the height archive;
``format: "png"``, ``type: "baselayer"`` as MBTiles-style readers expect) -- all but the folder's
relative ``tiles`` / ``color_tiles`` URL templates, which mean nothing inside an archive -- and
under ``"heightcast"``: ``layer`` ("height" / "color"), ``tilejson`` (the folder's tilejson.json
as written) and ``metadata`` (its metadata.json), so ``archives -> folder`` gives the folder back
exactly, tiles byte for byte. The height archive's metadata also holds the folder's
``ranges.json`` document (subtree height ranges, one entry per tile) under ``"heightcast_ranges"``
(``RANGES_KEY``): ``PMTilesTileSet.ranges()`` reads it, the server's ranges.json route serves it,
and ``archives -> folder`` writes it back as ranges.json. Its cost: about 40 bytes a tile before
gzip (the metadata is gzip-compressed, roughly 4x), fetched by a client that asks for the
archive's metadata (MapLibre's ``pmtiles`` protocol does, once). An archive written without it
(before it existed) has ``ranges()`` None, and its ranges.json is rebuilt from the height tiles
on the way back (``ingest.pyramid.tileset_ranges``), the same document an ingest writes.

``open_tileset(path)`` opens a folder or an archive; both give the same methods (``TileSet``'s,
plus ``tile_bytes`` and ``tiles``). Writing a pair publishes the colour archive, then the height
archive (each by an atomic rename): a reader that finds ``NAME.pmtiles`` finds its colours.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Iterator

import numpy as np

from . import pmtiles as P
from .tiles import TILE_SIZE, decode_terrarium
from .pyramid import tileset_ranges
from .tileset import (COLOR_DIR, HEIGHT_DIR, RANGES_FILE, TileSet, TileSetError, parse_ranges, staging, tile_path,
                      write_json, write_ranges)

LAYERS = (HEIGHT_DIR, COLOR_DIR)
SUFFIX = ".pmtiles"
COLOR_SUFFIX = ".color.pmtiles"
_URL_KEYS = ("tiles", "color_tiles")  # folder-relative URL templates: not carried into archives
RANGES_KEY = "heightcast_ranges"  # the height archive's metadata key holding the ranges.json document


def colour_archive_path(path: Path | str) -> Path:
    """``NAME.pmtiles`` -> ``NAME.color.pmtiles`` (the colour archive beside the height archive)."""
    path = Path(path)
    if not path.name.endswith(SUFFIX) or path.name.endswith(COLOR_SUFFIX):
        raise TileSetError(f"a tile set archive is named NAME{SUFFIX} (not NAME{COLOR_SUFFIX}), got {path}")
    return path.with_name(path.name[: -len(SUFFIX)] + COLOR_SUFFIX)


def archive_metadata(tilejson: dict, metadata: dict, layer: str, ranges: dict | None = None) -> dict:
    """The JSON metadata of one archive of a set (see the module doc); ``ranges``: the set's
    ranges.json document, kept in the height archive's (under ``RANGES_KEY``)."""
    md = {k: v for k, v in tilejson.items() if k not in _URL_KEYS}
    if layer != HEIGHT_DIR:
        md.pop("encoding", None)
        md["maxzoom"] = layer_maxzoom(tilejson, layer)  # the colour archive holds zooms ..color_maxzoom
    md.setdefault("type", "baselayer")
    md["format"] = "png"
    md["heightcast"] = {"layer": layer, "tilejson": tilejson, "metadata": metadata}
    if ranges is not None and layer == HEIGHT_DIR:
        md[RANGES_KEY] = ranges
    return md


def layer_maxzoom(tilejson: dict, layer: str) -> int:
    """The max zoom of ``layer``'s tiles in a set: ``maxzoom`` for heights, ``color_maxzoom`` for
    colour (absent, in sets written before it: ``maxzoom``)."""
    if layer == COLOR_DIR:
        return int(tilejson.get("color_maxzoom", tilejson["maxzoom"]))
    return int(tilejson["maxzoom"])


def read_ranges_document(folder: Path) -> dict | None:
    """A folder's ranges.json document as stored (checked with ``parse_ranges``), or None."""
    p = Path(folder) / RANGES_FILE
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except ValueError as exc:
        raise TileSetError(f"unreadable JSON in {p}: {exc}") from None
    parse_ranges(doc, str(p))
    return doc


def _decode_png(data: bytes, where: str) -> np.ndarray:
    import imagecodecs

    try:
        a = imagecodecs.png_decode(data)
    except Exception as exc:  # imagecodecs raises its own PngError / DelayedImportError
        raise TileSetError(f"cannot decode tile {where}: {exc}") from None
    a = np.asarray(a)
    if a.dtype != np.uint8:
        raise TileSetError(f"tile {where} is {a.dtype}, not 8-bit")
    return a if a.ndim == 3 else a[..., None]


def _rgba(c: np.ndarray) -> np.ndarray:
    if c.shape[2] == 3:
        c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return c


class FolderTileSet(TileSet):
    """A tile set folder with the archive-backed set's extra methods (``tile_bytes``, ``tiles``)."""

    kind = "folder"

    def tile_bytes(self, layer: str, z: int, x: int, y: int) -> bytes | None:
        """The stored PNG of one tile (``layer`` "height" or "color"), or None where there is none."""
        _check_layer(layer)
        try:
            return tile_path(self.folder, layer, z, x, y).read_bytes()
        except (FileNotFoundError, NotADirectoryError):
            return None

    def tiles(self, layer: str) -> Iterator[tuple[tuple[int, int, int], bytes]]:
        """((z, x, y), PNG bytes) of every tile of ``layer``, in PMTiles tile-ID order."""
        for z, x, y in folder_tiles(self.folder, layer):
            yield (z, x, y), tile_path(self.folder, layer, z, x, y).read_bytes()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class PMTilesTileSet(TileSet):
    """A tile set stored as ``NAME.pmtiles`` + ``NAME.color.pmtiles``, with ``TileSet``'s methods.

    tilejson / metadata: the folder documents stored in the archive (``tilejson`` keeps the
    folder's relative URL templates); path / colour_path: the two archives; height / colour: their
    ``ingest.pmtiles.Reader`` (directories cached, thread-safe).
    """

    kind = "pmtiles"

    def __init__(self, path: Path | str):  # noqa: D107 - documented on the class
        self.path = Path(path)
        self.folder = self.path  # TileSet's messages name self.folder
        self.colour_path = colour_archive_path(self.path)
        if not self.path.is_file():
            raise TileSetError(f"not a tile set: {self.path} is missing")
        if not self.colour_path.is_file():
            raise TileSetError(f"not a tile set: its colour archive {self.colour_path} is missing")
        self.height = P.Reader(self.path)
        try:
            self.colour = P.Reader(self.colour_path)
        except BaseException:
            self.height.close()
            raise
        try:
            hc = self._heightcast(self.height, HEIGHT_DIR)
            self._heightcast(self.colour, COLOR_DIR)
        except BaseException:
            self.close()
            raise
        self.tilejson = hc["tilejson"]
        self.metadata = hc["metadata"]

    @staticmethod
    def _heightcast(r: P.Reader, layer: str) -> dict:
        if r.header.tile_type != P.TILE_PNG:
            raise TileSetError(f"{r.path}: tile type {P.TILE_TYPE_NAMES.get(r.header.tile_type, r.header.tile_type)}, "
                               f"a heightcast archive holds png tiles")
        hc = r.metadata.get("heightcast")
        if not isinstance(hc, dict) or not isinstance(hc.get("tilejson"), dict) \
                or not isinstance(hc.get("metadata"), dict):
            raise TileSetError(f"{r.path}: not a heightcast tile set archive (its metadata has no "
                               f"'heightcast' tilejson and metadata)")
        if hc.get("layer") != layer:
            raise TileSetError(f"{r.path}: holds the {hc.get('layer')!r} layer, expected {layer!r}")
        return hc

    def ranges_document(self) -> dict | None:
        """The ranges.json document kept in the height archive's metadata, or None (an archive
        written before it was kept)."""
        return self.height.metadata.get(RANGES_KEY)

    def _read_ranges(self) -> dict[str, tuple[float, float]] | None:
        doc = self.ranges_document()
        return None if doc is None else parse_ranges(doc, f"{self.path} metadata {RANGES_KEY}")

    def _reader(self, layer: str) -> P.Reader:
        _check_layer(layer)
        return self.height if layer == HEIGHT_DIR else self.colour

    def tile_bytes(self, layer: str, z: int, x: int, y: int) -> bytes | None:
        """The stored PNG of one tile (``layer`` "height" or "color"), or None where there is none."""
        return self._reader(layer).get(z, x, y)

    def tiles(self, layer: str) -> Iterator[tuple[tuple[int, int, int], bytes]]:
        """((z, x, y), PNG bytes) of every tile of ``layer``, in tile-ID order."""
        return self._reader(layer).tiles()

    def height_tile(self, z: int, x: int, y: int) -> np.ndarray:
        """Decoded float32 metres (256, 256), NaN void (a missing tile is all void)."""
        b = self.height.get(z, x, y)
        if b is None:
            return np.full((TILE_SIZE, TILE_SIZE), np.nan, np.float32)
        return decode_terrarium(_decode_png(b, f"{z}/{x}/{y} in {self.path}"))

    def colour_tile(self, z: int, x: int, y: int) -> np.ndarray:
        """uint8 (256, 256, 4) RGBA (a missing tile is transparent)."""
        b = self.colour.get(z, x, y)
        if b is None:
            return np.zeros((TILE_SIZE, TILE_SIZE, 4), np.uint8)
        return _rgba(_decode_png(b, f"{z}/{x}/{y} in {self.colour_path}"))

    def close(self) -> None:
        for r in (getattr(self, "height", None), getattr(self, "colour", None)):
            if r is not None:
                r.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_layer(layer: str) -> None:
    if layer not in LAYERS:
        raise TileSetError(f"layer must be one of {', '.join(LAYERS)}, got {layer!r}")


def open_tileset(path: Path | str) -> FolderTileSet | PMTilesTileSet:
    """A tile set folder or ``NAME.pmtiles`` archive, through one interface."""
    path = Path(path)
    if path.is_dir():
        return FolderTileSet(path)
    if path.is_file():
        if not P.is_pmtiles(path):
            raise TileSetError(f"not a tile set: {path} is neither a folder nor a PMTiles archive")
        return PMTilesTileSet(path)
    raise TileSetError(f"not a tile set: {path} is missing")


# ---------------------------------------------------------------------------------------------
# Folder -> archives

_INT = re.compile(r"^(0|[1-9][0-9]*)$")
_PNG = re.compile(r"^(0|[1-9][0-9]*)\.png$")


def folder_tiles(folder: Path, layer: str) -> Iterator[tuple[int, int, int]]:
    """(z, x, y) of every tile file under ``folder/layer`` in tile-ID order (the folder is listed
    before the first one comes). Dot files are skipped; any other name that is not ``z/x/y.png``
    (decimal, inside zoom z's range) raises."""
    root = Path(folder) / layer
    if not root.is_dir():
        raise TileSetError(f"not a tile set: {root} is missing")
    ids: list[np.ndarray] = []
    for zname in sorted(os.listdir(root)):
        if zname.startswith("."):
            continue
        zdir = root / zname
        if not _INT.match(zname) or not zdir.is_dir() or int(zname) > P.MAX_ZOOM:
            raise TileSetError(f"unexpected entry in a tile set: {zdir}")
        z = int(zname)
        for xname in os.listdir(zdir):
            if xname.startswith("."):
                continue
            xdir = zdir / xname
            if not _INT.match(xname) or not xdir.is_dir() or int(xname) >= 1 << z:
                raise TileSetError(f"unexpected entry in a tile set: {xdir}")
            ys = []
            for yname in os.listdir(xdir):
                if yname.startswith("."):
                    continue
                m = _PNG.match(yname)
                if not m or int(m.group(1)) >= 1 << z:
                    raise TileSetError(f"unexpected entry in a tile set: {xdir / yname}")
                ys.append(int(m.group(1)))
            if ys:
                ids.append(P.tileids(z, np.full(len(ys), int(xname)), np.array(ys)))
    if not ids:
        raise TileSetError(f"no tiles under {root}")
    for t in np.sort(np.concatenate(ids)):  # 8 bytes per tile while listing, not a tuple each
        yield P.tileid_to_zxy(int(t))


class ArchiveSetWriter:
    """Write a set as ``NAME.pmtiles`` + ``NAME.color.pmtiles``: ``add(layer, z, x, y, png)`` in any
    order, then ``finish(tilejson, metadata)`` (publishes both; colour first). On an exception
    inside ``with`` (or ``abort()``) nothing is published and existing archives stay."""

    def __init__(self, out: Path | str, **writer_options):
        self.path = Path(out)
        self.colour_path = colour_archive_path(self.path)
        self.writers = {HEIGHT_DIR: P.Writer(self.path, **writer_options)}
        try:
            self.writers[COLOR_DIR] = P.Writer(self.colour_path, **writer_options)
        except BaseException:
            self.writers[HEIGHT_DIR].abort()
            raise

    def add(self, layer: str, z: int, x: int, y: int, data: bytes) -> None:
        _check_layer(layer)
        self.writers[layer].add(z, x, y, data)

    def finish(self, tilejson: dict, metadata: dict, ranges: dict | None = None) -> dict[str, P.Header]:
        """Write and publish both archives (``ranges``: the ranges.json document, or None);
        returns each layer's header."""
        w, s, e, n = (float(v) for v in tilejson["bounds"])
        c = tilejson.get("center") or [(w + e) / 2, (s + n) / 2, tilejson["minzoom"]]
        headers = {}
        for layer in (COLOR_DIR, HEIGHT_DIR):
            headers[layer] = self.writers[layer].finish(
                archive_metadata(tilejson, metadata, layer, ranges), bounds=(w, s, e, n),
                center=(float(c[0]), float(c[1]), int(c[2])), min_zoom=int(tilejson["minzoom"]),
                max_zoom=layer_maxzoom(tilejson, layer), publish=False)
        for layer in (COLOR_DIR, HEIGHT_DIR):
            self.writers[layer].publish()
        return headers

    def abort(self) -> None:
        for wr in self.writers.values():
            wr.abort()

    def __enter__(self) -> "ArchiveSetWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        for wr in self.writers.values():
            if not wr._done:
                wr.abort()


def folder_to_archives(folder: Path | str, out: Path | str, **writer_options) -> tuple[Path, Path]:
    """Convert a tile set folder into ``out`` (``NAME.pmtiles``) and ``NAME.color.pmtiles``;
    tiles are copied byte for byte, ranges.json (if the folder has it) goes into the height
    archive's metadata. Returns the two archive paths."""
    ts = TileSet(folder)  # checks tilejson.json / metadata.json
    ranges = read_ranges_document(ts.folder)
    with ArchiveSetWriter(out, **writer_options) as wr:
        for layer in LAYERS:
            for z, x, y in folder_tiles(ts.folder, layer):
                wr.add(layer, z, x, y, tile_path(ts.folder, layer, z, x, y).read_bytes())
        wr.finish(ts.tilejson, ts.metadata, ranges)
    return wr.path, wr.colour_path


def archives_to_folder(archive: Path | str, out: Path | str) -> Path:
    """Convert ``NAME.pmtiles`` (+ ``NAME.color.pmtiles``) back into a tile set folder at ``out``
    (written atomically: a staging folder renamed into place). Returns ``out``."""
    with PMTilesTileSet(archive) as ts, staging(Path(out)) as stage:
        made: set[Path] = set()
        ranges = {z: ts.tile_range(z) for z in range(ts.minzoom, max(ts.maxzoom, ts.color_maxzoom) + 1)}
        for layer in LAYERS:
            top = layer_maxzoom(ts.tilejson, layer)
            for (z, x, y), data in ts.tiles(layer):
                r = ranges.get(z) if z <= top else None
                if r is None or not (r[0] <= x <= r[2] and r[1] <= y <= r[3]):
                    raise TileSetError(f"{ts._reader(layer).path}: {layer} tile {z}/{x}/{y} lies outside the "
                                       f"set's zooms {ts.minzoom}-{top} and bounds {list(ts.bounds)}")
                p = tile_path(stage, layer, z, x, y)
                if p.parent not in made:
                    p.parent.mkdir(parents=True, exist_ok=True)
                    made.add(p.parent)
                p.write_bytes(data)
        write_json(stage / "tilejson.json", ts.tilejson)
        write_json(stage / "metadata.json", ts.metadata)
        doc = ts.ranges_document()
        if doc is not None:  # the document as the folder had it
            ts.ranges()  # checked before it is written
            (stage / RANGES_FILE).write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
        else:  # an archive written before the ranges were kept: rebuilt from the height tiles
            write_ranges(stage, tileset_ranges(ts))
    return Path(out)
