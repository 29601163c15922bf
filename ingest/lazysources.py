"""``open_lazy``: ``sources.open_grid``'s windowed twin -- any elevation file as an
``ingest.lazygrid.LazyGrid``, the reader chosen by content the same way.

(A module of its own: the readers import ``ingest.lazygrid`` for the base class, so the function
that imports the readers cannot live there without an import circle.)
"""
from __future__ import annotations

import os
from pathlib import Path

from . import geotiff, images, usgsdem
from .crs import SourceCRS
from .errors import UnsupportedInputError
from .lazygrid import LazyGrid
from .sources import read_head, sniff


def open_lazy(path: str | os.PathLike, *, extent: tuple[float, float, float, float] | None = None,
              height_scale: float | None = None, crs: SourceCRS | int | None = None) -> LazyGrid:
    """A lazy grid of any elevation file ingest reads, chosen by content as ``sources.open_grid``
    does (same arguments): a GeoTIFF reads by block (``geotiff.GeoTiffLazyGrid``), a USGS DEM
    parses the window's profiles (``usgsdem.UsgsDemLazyGrid``), a heightmap image reads the
    window's scanlines or tiles (``images.ImageLazyGrid``; extent, height_scale and crs place it)."""
    path = Path(path)
    head = read_head(path)
    kind = sniff(head)
    if kind == "usgsdem":
        return usgsdem.UsgsDemLazyGrid(path)
    if kind == "geotiff":
        try:
            return geotiff.GeoTiffLazyGrid(path)
        except geotiff.GeoTiffError as exc:
            if "without GeoTIFF keys" not in str(exc):
                raise
            kind = "image"  # a plain TIFF heightmap
    if kind == "image":
        return images.ImageLazyGrid(path, extent=extent, crs=crs,
                                    height_scale=1.0 if height_scale is None else height_scale)
    raise UnsupportedInputError(f"{path}: not a USGS DEM, GeoTIFF or heightmap image (PNG, PPM/PGM, TIFF, EXR); "
                                f"starts with {head[:16]!r}")
