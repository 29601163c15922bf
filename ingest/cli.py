"""``heightcast ingest`` and ``heightcast info``: a thin front over ``ingest.pipeline`` and the readers.

On a terminal ``ingest`` shows a tqdm bar (tiles done of total, rate, time left); otherwise it logs
one line per step on stderr, and during the tiles step a line every ``_Reporter.every_s`` seconds
with tiles done of total, the rate and the time left. ``--resume`` continues a killed run
(``ingest.journal``). Bad input is an ``IngestError``: ``server.cli.main`` prints it as one
line and exits 2.
"""
from __future__ import annotations

import glob
import json
import re
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import usgsdem as U
from .cli_options import extent
from .colour import RAMPS
from .errors import IngestError
from .geotiff import GeoTiffError, georeference
from .pipeline import run_ingest
from .sources import open_grid, read_head, sniff

_TILES = re.compile(r"^tiles: (\d+)/(\d+)")


def add_parser(subparsers) -> None:
    """Register ``ingest`` and ``info`` on the heightcast subcommand registry."""
    p = subparsers.add_parser("ingest", help="elevation file(s) -> a tile set folder or PMTiles archives",
                              description="Read elevation files (USGS DEM, GeoTIFF, heightmap images), "
                              "reproject them to Web Mercator and write Terrarium height tiles, colour "
                              "tiles, tilejson.json and metadata.json into DIR. Several files of one "
                              "area mosaic into one tile set. Datums: NAD27 and WGS72 go to WGS84 by a "
                              "3-parameter geocentric shift (NAD27: the CONUS mean -8, +160, +176 m, good "
                              "to about 5 m; no grid shifts); NAD83 is taken as WGS84 (1-2 m). "
                              "metadata.json records the shift used. With --out NAME.pmtiles the set is "
                              "written as PMTiles v3 archives instead: height tiles in NAME.pmtiles, colour "
                              "tiles in NAME.color.pmtiles (see heightcast convert). "
                              "Mosaics: FILE may be a folder (its USGS DEMs and GeoTIFFs, by content, "
                              "sorted by name) or a quoted glob pattern ('tiles/*.tif', '**' recurses; "
                              "matches sorted); where sources overlap, each pixel takes the first "
                              "source, in that order, with a valid (non-void) height there, so a "
                              "void in one source is filled from the next that covers it. Sources "
                              "may differ in projection and datum.")
    p.add_argument("files", nargs="+", type=str, metavar="FILE|DIR|GLOB",
                   help="elevation file, folder of them, or quoted glob pattern (first valid wins)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR|NAME.pmtiles",
                   help="tile set folder to write, or NAME.pmtiles for a pair of PMTiles archives")
    p.add_argument("--name", help="data set name (default: the first file's stem)")
    p.add_argument("--ramp", default="terrain",
                   help=f"colour ramp: {', '.join(RAMPS)} (default terrain; stops in ingest/colour.py)")
    p.add_argument("--image", "--color", "--colour", dest="color", type=Path, metavar="IMAGE",
                   help="colour image (orthophoto, satellite GeoTIFF/JPEG/PNG) instead of a ramp: a GeoTIFF "
                   "with its own georeference, or any image covering exactly the (first) input's extent. "
                   "Its colour tiles go to the image's own max zoom (the first zoom whose ground pixel is "
                   "no larger than the image's, at most 6 above the heights'; tilejson.json color_maxzoom); "
                   "zooms above the heights' hold colour tiles only, each zoom the 2x2 mean of the one "
                   "below. --color/--colour are the same option")
    p.add_argument("--image-maxzoom", type=int, metavar="Z",
                   help="the colour tiles' max zoom instead of the image's own: from the heights' max zoom "
                   "Zh to Zh+6 (outside: an error naming the range)")
    p.add_argument("--hillshade", dest="hillshade", action="store_true", default=False,
                   help="bake a Horn hillshade into the ramp colours (a 2D look; the 3D viewer then lights twice). "
                        "Default: colour tiles hold albedo only, lit live by the viewer")
    p.add_argument("--no-hillshade", dest="hillshade", action="store_false", default=False,
                   help="albedo colour tiles (the default; kept for old scripts)")
    p.add_argument("--executor", default=None,
                   help="local (default: processes), processes:N, threads[:N], serial, or dask://HOST:PORT")
    p.add_argument("--extent", type=extent, metavar="W,S,E,N",
                   help="for plain heightmap images: the extent, in --extent-crs units (default: metres "
                   "of the image reader's local frame)")
    p.add_argument("--extent-crs", type=int, metavar="EPSG",
                   help="for plain heightmap images: EPSG code of --extent (4326 for degrees, 32610, ...)")
    p.add_argument("--height-scale", type=float, metavar="F",
                   help="for plain heightmap images: metres per pixel value")
    p.add_argument("--wrap", action="store_true", help="mark the set tileable (the renderer may repeat it)")
    p.add_argument("--resume", action="store_true",
                   help="continue an ingest into --out that was killed or interrupted: blocks it finished "
                   "are not redone; refused if the inputs or options changed (without --resume a "
                   "leftover work folder is replaced)")
    p.set_defaults(func=run_ingest_command)

    q = subparsers.add_parser("info", help="print a file's header fields as JSON",
                              description="Print the header fields of an elevation file as JSON. A USGS DEM "
                              "whose profiles cannot be read still prints its A record, with a 'note'.")
    q.add_argument("file", type=Path, metavar="FILE")
    q.set_defaults(func=run_info_command)


def _duration(seconds: float) -> str:
    """``1h02m``, ``3m05s`` or ``42s``."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class _Reporter:
    """progress(fraction, message) -> a tqdm bar on a terminal, else one log line per step.

    Off a terminal the tiles step (``"tiles: DONE/TOTAL"``) logs its first line, then one every
    ``every_s`` seconds and the last, each with the rate (tiles/s since the step began, tiles a
    resumed run found done not counted) and the time left at that rate."""

    def __init__(self, stream=None, every_s: float = 10.0):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every_s = every_s
        self.bar = None
        self.step = None
        self.t0 = time.perf_counter()
        self.tiles_t0 = self.tiles_n0 = self.last = 0.0

    def __call__(self, fraction: float, message: str) -> None:
        m = _TILES.match(message)
        step = message.split(":", 1)[0]
        if m and self.tty:
            done, total = int(m.group(1)), int(m.group(2))
            if self.bar is None:
                # A terminal that reports 0 x 0 (a fresh pty) makes tqdm hide the bar (no rows);
                # get_terminal_size falls back to 100 x 20 there. initial: a resumed run's tiles
                # (not counted in the rate).
                size = shutil.get_terminal_size((100, 20))
                self.bar = tqdm(total=total, initial=done, unit="tile", file=self.stream, ncols=size.columns,
                                nrows=max(size.lines, 2))
            self.bar.update(done - self.bar.n)
            return
        if self.bar is not None and step != "tiles":
            self.bar.close()
            self.bar = None
        now = time.perf_counter()
        if m:
            done, total = int(m.group(1)), int(m.group(2))
            if step != self.step:
                self.tiles_t0, self.tiles_n0 = now, done
            elif now - self.last < self.every_s and done < total:
                return  # not on a terminal: a line every every_s seconds
            elif now > self.tiles_t0 and done > self.tiles_n0:
                rate = (done - self.tiles_n0) / (now - self.tiles_t0)
                message += f", {rate:.1f} tiles/s, {_duration((total - done) / rate)} left"
            self.last = now
        self.step = step
        self.stream.write(f"[{now - self.t0:7.2f}s {fraction * 100:5.1f}%] {message}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run_ingest_command(args) -> int:
    rep = _Reporter()
    archive = args.out.name.endswith(".pmtiles")
    try:
        kw = dict(name=args.name, ramp=args.ramp, color=args.color, executor=args.executor, progress=rep,
                  extent=args.extent, height_scale=args.height_scale, hillshade=args.hillshade,
                  wrap=args.wrap, crs=args.extent_crs, resume=args.resume, image_maxzoom=args.image_maxzoom)
        files = expand_inputs(args.files)
        out = ingest_to_archives(files, args.out, **kw) if archive else run_ingest(files, args.out, **kw)
    finally:
        rep.close()
    print(out)
    return 0


MOSAIC_KINDS = ("usgsdem", "geotiff")
"""What a folder input contributes, by content (``sources.sniff``): georeferenced elevation files.
Plain images (PNG, a TIFF without GeoTIFF keys) are left out: they cannot be placed in a mosaic."""


def expand_inputs(items: list[str]) -> list[Path]:
    """The command line's inputs as files, in mosaic order (the first valid height wins).

    A folder: its non-hidden regular files whose content is a USGS DEM or GeoTIFF
    (``MOSAIC_KINDS``), sorted by name, not recursive. An argument that is not an existing path
    and has glob characters (``*?[``): the pattern expanded here (``glob``, ``**`` recursive;
    files only), sorted. Anything else stays as given (a missing file is ``run_ingest``'s error).
    A file named twice is kept at its first place. IngestError (one line, exit 2) for a folder
    with no elevation file or a pattern matching no file, naming it.
    """
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = [f for f in sorted(p.iterdir(), key=lambda f: f.name)
                     if not f.name.startswith(".") and f.is_file() and _is_mosaic_input(f)]
            if not found:
                raise IngestError(f"folder {item} holds no USGS DEM or GeoTIFF file")
            out += found
        elif not p.exists() and glob.has_magic(item):
            found = [Path(f) for f in sorted(glob.glob(item, recursive=True)) if Path(f).is_file()]
            if not found:
                raise IngestError(f"no file matches {item!r}")
            out += found
        else:
            out.append(p)
    seen: set[Path] = set()
    unique = []
    for f in out:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return unique


def _is_mosaic_input(path: Path) -> bool:
    """Whether a folder's file is one of ``MOSAIC_KINDS``: a USGS DEM, or a TIFF with GeoTIFF keys
    (a large TIFF's head cannot tell, so its keys are read: GDAL's ``.ovr`` overviews and ``.msk``
    masks are TIFFs without them). A TIFF too damaged to tell is kept, for the reader to name."""
    kind = sniff(read_head(path))
    if kind != "geotiff":
        return kind in MOSAIC_KINDS
    try:
        return bool(georeference(path)["keys"])
    except GeoTiffError:
        return True


def ingest_to_archives(files, out: Path, *, resume: bool = False, **ingest_options) -> Path:
    """``run_ingest`` into ``NAME.pmtiles`` + ``NAME.color.pmtiles`` (``ingest.pmtiles_tileset``).

    The set is ingested into ``set/`` of the work folder ``.NAME.pmtiles.ingest`` beside ``out``
    (same file system, so the archives' own temporary files and renames stay there), converted,
    and the work folder removed (kept after a kill or Ctrl-C, for ``resume``; removed on any other
    failure). Each archive is published by an atomic rename, colour first: on any failure no
    half-written archive appears and existing archives of that name stay as they were.
    resume: as ``run_ingest``'s (the ingest's own work folder is inside ours); a set that was
    complete when the run was killed (while packing) is packed again, not ingested again; refused
    (``ResumeError``) when the inputs or options changed. Returns ``out``.
    """
    from .journal import (FINGERPRINT, ResumeError, WorkLock, differences, fingerprint, read_fingerprint,
                          write_fingerprint)
    from .pmtiles_tileset import colour_archive_path, folder_to_archives

    out = Path(out)
    colour_archive_path(out)  # NAME.color.pmtiles is refused: it names the colour half
    for p in (out, colour_archive_path(out)):
        if p.is_dir():
            raise IngestError(f"output {p} is a folder; a PMTiles archive is one file")
    out.parent.mkdir(parents=True, exist_ok=True)
    progress = ingest_options.get("progress") or (lambda f, m: None)
    tmp = out.parent / f".{out.name}.ingest"
    lock = WorkLock(out.parent / f"{tmp.name}.lock", str(out))
    try:
        fp = fingerprint(files, **ingest_options)
        folder = tmp / "set"
        complete = read_fingerprint(tmp)  # written once set/ is a finished tile set
        if resume and complete is not None and (folder / "metadata.json").is_file():
            diffs = differences(complete, fp)
            if diffs:
                raise ResumeError(f"cannot resume into {out}: {'; '.join(diffs)} (run without --resume "
                                  f"to start afresh)")
            progress(0.05, f"resume: the tile set in {tmp.name} is complete; packing it")
        else:
            if tmp.exists() and not resume:
                progress(0.02, f"work: replacing a stale work folder {tmp.name} (--resume would have "
                               f"continued it)")
                shutil.rmtree(tmp)
            tmp.mkdir(exist_ok=True)
            (tmp / FINGERPRINT).unlink(missing_ok=True)
            run_ingest(files, folder, resume=resume, **ingest_options)
            write_fingerprint(tmp, fp)
        progress(1.0, f"archives: writing {out.name} and {colour_archive_path(out).name}")
        folder_to_archives(folder, out)
    except (KeyboardInterrupt, ResumeError):
        raise  # the work folder stays for --resume
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    finally:
        lock.release()
    return out


def run_info_command(args) -> int:
    path: Path = args.file
    if not path.is_file():
        raise IngestError(f"file not found: {path}")
    print(json.dumps(header_of(path), indent=1, default=_jsonable))
    return 0


def header_of(path: Path) -> dict:
    """Header fields of any file ingest reads: the reader's ``header_dict`` for USGS DEMs, else the
    Grid's header plus its georeference."""
    with open(path, "rb") as fh:
        kind = sniff(fh.read(4096))
    if kind == "usgsdem":
        try:
            return {"format": "usgsdem", **U.header_dict(U.read(path))}
        except IngestError as exc:  # damaged or missing profiles: the A record may still be good
            return _usgsdem_header_only(path, exc)
    grid = open_grid(path)
    c = grid.crs
    return {"format": kind, **grid.header, "rows": grid.shape[0], "cols": grid.shape[1],
            "geotransform": list(grid.geotransform), "pixel_is_point": grid.pixel_is_point,
            "crs": {"system": c.system, "zone": c.zone, "datum": c.datum, "units": c.units, "epsg": c.epsg}}


def _usgsdem_header_only(path: Path, data_error: IngestError) -> dict:
    """The A record of a USGS DEM whose profiles cannot be read (``usgsdem.read_header``), with a
    ``note`` naming why the data could not be read. Raises ``data_error`` (one line, exit 2) when
    even the A record is bad."""
    try:
        hdr = U.read_header(path)
    except IngestError:
        raise data_error from None
    h = asdict(hdr)
    h["corners"] = [list(c) for c in hdr.corners]
    h["projection_params"] = list(hdr.projection_params)
    h["resolution"] = list(hdr.resolution)
    h["planimetric_system_name"] = U.PLANIMETRIC.get(hdr.planimetric_system, "unknown")
    h["ground_units_name"] = U.GROUND_UNITS.get(hdr.ground_units, "unknown")
    h["elevation_units_name"] = U.ELEVATION_UNITS.get(hdr.elevation_units, "metre")
    h["vertical_datum_name"] = U.VERTICAL_DATUMS.get(hdr.vertical_datum or 0)
    try:  # the reader's own datum / EPSG rules (as header_dict uses them)
        crs, epsg = U._source_crs(hdr)
        h["horizontal_datum_name"], h["epsg"] = crs.datum, epsg
    except IngestError as exc:
        h["horizontal_datum_name"], h["epsg"] = None, None
        h["crs_error"] = str(exc)
    h["format"] = "usgsdem"
    h["note"] = f"header only: the elevation data could not be read ({data_error})"
    return {"format": "usgsdem", **h}


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (set, tuple)):
        return list(v)
    if isinstance(v, bytes):
        return v.decode("latin-1")
    return str(v)
