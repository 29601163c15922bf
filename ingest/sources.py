"""Which reader a file needs, by its content (never its name), and one entry to open any of them.

``sniff(head)`` looks at the first bytes (the server passes the first 4096 of an upload) and
answers ``"usgsdem"``, ``"geotiff"``, ``"image"`` or ``None``; ``open_grid(path)`` dispatches to
``ingest.usgsdem``, ``ingest.geotiff`` or ``ingest.images`` and returns a ``Grid``.
"""
from __future__ import annotations

import io
import logging
import os
import re
from pathlib import Path

import tifffile

from . import geotiff, images, usgsdem
from .crs import SourceCRS
from .errors import IngestError, UnsupportedInputError
from .grid import Grid

max_posts: int = 400_000_000
"""Largest grid (rows x cols) any reader allocates: a header declaring more is refused first."""

HEAD_BYTES = 4096

_PNG = b"\x89PNG\r\n\x1a\n"
_EXR = b"\x76\x2f\x31\x01"
_TIFF = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_PNM = re.compile(rb"^P([1-6]|[fF])\s")
_DEM_PATTERN = (b"     1", b"     4")
_DEM_SYSTEM = (b"     0", b"     1", b"     2", b"     3", b" -9999")
_TEXT = bytes(range(32, 127)) + bytes(range(128, 256)) + b"\r\n\t"  # Latin-1 names occur (CDED)


def sniff(head: bytes) -> str | None:
    """The kind of file these leading bytes start: ``usgsdem``, ``geotiff``, ``image`` or None.

    A TIFF whose first IFD lies in ``head`` and has no GeoTIFF keys is an ``image``; a TIFF whose
    IFD lies further on is reported as ``geotiff`` (``open_grid`` then checks its keys).
    """
    head = bytes(head[:HEAD_BYTES])
    if head.startswith(_PNG) or head.startswith(_EXR) or _PNM.match(head):
        return "image"
    if head[:4] in _TIFF:
        return _sniff_tiff(head)
    # GDAL's test for a USGS DEM A record, plus: the A record is text (no control bytes)
    if len(head) >= 162 and head[150:156] in _DEM_PATTERN and head[156:162] in _DEM_SYSTEM:
        if not head[:1024].translate(None, _TEXT):
            return "usgsdem"
    return None


def _sniff_tiff(head: bytes) -> str:
    """"geotiff" or "image" for a TIFF, from its first bytes only.

    A large GeoTIFF keeps its tag *values* (strip offsets, GeoKeys) past the head, where tifffile
    cannot read them; it logs each tag it drops. When it dropped any, the head cannot tell a GeoTIFF
    from a plain TIFF, so the answer is "geotiff" and ``open_grid`` decides on the whole file (a TIFF
    without GeoTIFF keys is then read as a heightmap image).
    """
    dropped: list[logging.LogRecord] = []
    collector = logging.Handler(logging.WARNING)
    collector.emit = dropped.append  # type: ignore[method-assign]
    log = tifffile.logger()
    log.addHandler(collector)
    propagate, log.propagate = log.propagate, False  # the head's missing tags are expected, not news
    try:
        with tifffile.TiffFile(io.BytesIO(head)) as tf:
            tags = tf.pages[0].tags
            geo = any(t in tags for t in (33550, 33922, 34264, 34735))
    except Exception:  # noqa: BLE001 - IFD beyond the head, or damaged: let open_grid decide
        return "geotiff"
    finally:
        log.removeHandler(collector)
        log.propagate = propagate
    return "geotiff" if geo or dropped else "image"


def read_head(path: str | os.PathLike) -> bytes:
    """The file's first ``HEAD_BYTES`` (what ``sniff`` looks at); IngestError naming the path when
    it cannot be read."""
    try:
        with open(path, "rb") as f:
            return f.read(HEAD_BYTES)
    except OSError as e:
        raise IngestError(f"{path}: cannot read: {e.strerror}") from None


def open_grid(path: str | os.PathLike, *, extent: tuple[float, float, float, float] | None = None,
              height_scale: float | None = None, crs: SourceCRS | int | None = None) -> Grid:
    """Open any supported elevation file as a Grid (float32 metres, north-up, NaN void).

    extent (west, south, east, north) and height_scale (metres per unit, default 1) are needed
    for heightmap images only; crs places an image's extent (None: a local frame in metres).
    Raises IngestError (UnsupportedInputError for an unknown format, DemFormatError, ...).
    """
    path = str(path)
    head = read_head(path)
    kind = sniff(head)
    if kind == "usgsdem":
        return usgsdem.read(path, max_posts=max_posts).to_grid()
    if kind == "geotiff":
        try:
            return geotiff.read(path, max_posts=max_posts)
        except geotiff.GeoTiffError as e:
            if "without GeoTIFF keys" not in str(e):
                raise
            kind = "image"  # a plain TIFF heightmap
    if kind == "image":
        return images.read(path, extent=extent, height_scale=1.0 if height_scale is None else height_scale,
                           crs=crs, max_posts=max_posts)
    raise UnsupportedInputError(
        f"{path}: not a USGS DEM, GeoTIFF or heightmap image (PNG, PPM/PGM, TIFF, EXR); "
        f"starts with {head[:16]!r}")


def describe(path: str | os.PathLike) -> str | None:
    """``sniff`` on a file's first bytes."""
    with open(Path(path), "rb") as f:
        return sniff(f.read(HEAD_BYTES))
