"""``heightcast convert``: a tile set folder <-> a pair of PMTiles v3 archives.

    heightcast convert DIR NAME.pmtiles     height tiles -> NAME.pmtiles, colour -> NAME.color.pmtiles
    heightcast convert NAME.pmtiles DIR     both archives -> a tile set folder

Tiles are copied byte for byte both ways; the folder's tilejson.json and metadata.json travel in
the archives' metadata, and ranges.json in the height archive's (``heightcast_ranges``;
``ingest.pmtiles_tileset``). Outputs are written beside their final name
and renamed into place (an existing output is replaced). Bad input is an ``IngestError``: one
line, exit 2.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from .errors import IngestError


def add_parser(subparsers) -> None:
    """Register ``convert`` on the heightcast subcommand registry."""
    p = subparsers.add_parser(
        "convert", help="tile set folder <-> PMTiles archives (NAME.pmtiles + NAME.color.pmtiles)",
        description="Convert a tile set folder (as `heightcast ingest` writes) into PMTiles v3 archives "
        "-- the height tiles in NAME.pmtiles, the colour tiles in NAME.color.pmtiles, each with the "
        "set's TileJSON fields and metadata.json in its metadata -- or two such archives back into a "
        "folder. Tiles are copied byte for byte; identical tiles are stored once in an archive.")
    p.add_argument("src", type=Path, metavar="SRC", help="a tile set folder, or NAME.pmtiles")
    p.add_argument("dst", type=Path, metavar="DST", help="NAME.pmtiles for a folder SRC, else a folder")
    p.set_defaults(func=run_convert_command)


def _size(path: Path) -> int:
    return path.stat().st_size


def run_convert_command(args) -> int:
    from . import pmtiles as P
    from .pmtiles_tileset import SUFFIX, archives_to_folder, folder_to_archives

    src, dst = Path(args.src), Path(args.dst)
    t0 = time.perf_counter()
    if src.is_dir():
        if not dst.name.endswith(SUFFIX):
            raise IngestError(f"converting the folder {src}: DST must be NAME{SUFFIX}, got {dst}")
        if dst.is_dir():
            raise IngestError(f"DST {dst} is a folder; a PMTiles archive is one file")
        height, colour = folder_to_archives(src, dst)
        for p in (height, colour):
            h = P.Reader(p)
            try:
                print(f"{p}: {h.header.addressed_tiles} tiles ({h.header.tile_contents} distinct), "
                      f"{_size(p)} bytes, zoom {h.header.min_zoom}-{h.header.max_zoom}", file=sys.stderr)
            finally:
                h.close()
        print(height)
    elif src.is_file():
        if not P.is_pmtiles(src):
            raise IngestError(f"SRC {src} is neither a tile set folder nor a PMTiles archive")
        if dst.name.endswith(SUFFIX) or dst.is_file():
            raise IngestError(f"converting the archive {src}: DST must be a folder, got {dst}")
        out = archives_to_folder(src, dst)
        print(out)
    else:
        raise IngestError(f"SRC not found: {src}")
    print(f"converted in {time.perf_counter() - t0:.2f} s", file=sys.stderr)
    return 0
