"""A colour image draped over the elevation (``heightcast ingest --color``): its channels as lazy grids.

``colour_grids(path, grid)`` opens the image through OpenImageIO (its header only) and returns one
``ColourChannelGrid`` per colour channel (0..255 float, NaN where the image's alpha is 0,
pixel-is-area): a ``LazyGrid`` whose ``read_window`` reads only the window's tiles (a tiled image:
a tiled GeoTIFF, a COG) or scanlines (rows r0:r1, all columns; a PNG or JPEG is still decoded from
its top to r1, as those formats have no random access), so the pipeline's block tasks read the
colour by window exactly as they read heights and memory goes with the window, not the image.

Georeference: a GeoTIFF's own (``ingest.geotiff.GeoTiffLazyGrid``: its header, no samples, gives
the geotransform and CRS); any other image (or a TIFF without GeoTIFF keys) is taken to cover
exactly ``grid``'s extent, in ``grid``'s CRS.

Values are those of reading the whole image as float (OpenImageIO's conversion, 0..1) times 255,
per pixel, so a windowed read equals the same window of the whole image.
"""
from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .colour import ColourError
from .crs import SourceCRS
from .geotiff import GeoTiffError, GeoTiffLazyGrid
from .grid import Grid
from .lazygrid import LazyGrid
from .sources import read_head, sniff


def _open(path: str):
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise ColourError(f"cannot read colour image {path}: {oiio.geterror().strip()}")
    return inp


class ColourChannelGrid(LazyGrid):
    """Channel ``channel`` (0..2; 0 of a grey image) of a colour image as a ``LazyGrid`` of 0..255
    float, NaN where the image's alpha (its last channel, when it has 2 or 4) is 0.

    geotransform / crs: where the image lies (see the module doc); header: ``{"format":
    "colour", "channels": n, "georeferenced": bool, ...}``. Pickles as its path, channel and
    placement; a worker re-opens the image's header. Safe across threads (one ImageInput per read)."""

    def __init__(self, path: str, channel: int, geotransform: tuple[float, ...], crs: SourceCRS,
                 georeferenced: bool):
        self.path = self.source = str(path)
        self.channel = int(channel)
        self.crs = crs
        self.geotransform = tuple(float(v) for v in geotransform)  # type: ignore[assignment]
        self.georeferenced = bool(georeferenced)
        inp = _open(self.path)
        try:
            spec = inp.spec()
            self._nch = spec.nchannels
            self._tile = (spec.tile_height, spec.tile_width) if spec.tile_width > 0 else None
            self.shape = (spec.height, spec.width)
        finally:
            inp.close()
        if self._nch not in (1, 2, 3, 4):
            raise ColourError(f"colour image {self.path} has {self._nch} channels; need 1 (grey), 3 or 4")
        self.block_shape = self._tile or (1, self.shape[1])
        self.pixel_is_point = False
        self.nodata = None  # void is alpha 0
        self.header = {"format": "colour", "rows": self.shape[0], "cols": self.shape[1], "channels": self._nch,
                       "channel": self.channel, "georeferenced": self.georeferenced,
                       "geotransform": list(self.geotransform)}

    def __getstate__(self):
        return {"path": self.path, "channel": self.channel, "geotransform": self.geotransform, "crs": self.crs,
                "georeferenced": self.georeferenced}

    def __setstate__(self, state):
        self.__init__(state["path"], state["channel"], state["geotransform"], state["crs"], state["georeferenced"])

    def _pixels(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """float32 (rows, cols, channels) 0..255 of the window, all channels (one read per window:
        the other channels of the same window come from ``_LAST``)."""
        key = (self.path, r0, r1, c0, c1)
        last = getattr(_LAST, "entry", None)
        if last is not None and last[0] == key:
            return last[1]
        inp = _open(self.path)
        try:
            if self._tile is None:
                arr = inp.read_scanlines(0, 0, r0, r1, 0, 0, self._nch, "float")
                if arr is not None:
                    arr = np.asarray(arr).reshape(r1 - r0, self.shape[1], self._nch)[:, c0:c1]
            else:  # read_tiles wants a box on tile boundaries (or the image edge)
                th, tw = self._tile
                y0, x0 = (r0 // th) * th, (c0 // tw) * tw
                y1, x1 = min(-(-r1 // th) * th, self.shape[0]), min(-(-c1 // tw) * tw, self.shape[1])
                arr = inp.read_tiles(0, 0, x0, x1, y0, y1, 0, 1, 0, self._nch, "float")
                if arr is not None:
                    arr = np.asarray(arr).reshape(y1 - y0, x1 - x0, self._nch)[r0 - y0:r1 - y0, c0 - x0:c1 - x0]
            if arr is None:
                raise ColourError(f"cannot read rows {r0}:{r1} of colour image {self.path}: "
                                  f"{inp.geterror().strip()}")
        finally:
            inp.close()
        pix = np.ascontiguousarray(arr, dtype=np.float32) * np.float32(255.0)
        _LAST.entry = (key, pix)
        return pix

    def _read_raw(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        pix = self._pixels(r0, r1, c0, c1)
        c = pix[..., self.channel]
        if self._nch in (2, 4):
            c = np.where(pix[..., -1] > 0, c, np.nan)
        if self.channel == (0 if self._nch <= 2 else 2):
            _LAST.entry = None  # the window's last channel: let the window go
        return np.ascontiguousarray(c, dtype=np.float32)

    def _to_metres(self, raw: np.ndarray) -> np.ndarray:
        return raw  # 0..255 colour values, not heights


_LAST = threading.local()
"""Per thread, the last window read of a colour image (all channels), for its other channels."""


def colour_grids(path: Path | str, grid: Grid | LazyGrid) -> list[ColourChannelGrid]:
    """A colour image -> one lazy grid per channel (1 for grey, else 3), 0..255 float, NaN where
    its alpha is 0; ``header["georeferenced"]`` says whether the image placed itself (a GeoTIFF).
    Reads headers only."""
    p = Path(path)
    if not p.is_file():
        raise ColourError(f"colour image not found: {p}")
    inp = _open(str(p))
    try:
        spec = inp.spec()
        nch, h, w = spec.nchannels, spec.height, spec.width
    finally:
        inp.close()
    if nch not in (1, 2, 3, 4):
        raise ColourError(f"colour image {p} has {nch} channels; need 1 (grey), 3 or 4")
    ref = None
    if sniff(read_head(p)) == "geotiff":
        try:
            ref = GeoTiffLazyGrid(p)
        except GeoTiffError as exc:
            if "without GeoTIFF keys" not in str(exc):
                raise
    if ref is not None:
        try:
            if ref.shape != (h, w):
                raise ColourError(f"colour GeoTIFF {p}: band 1 is {ref.shape}, pixels {(h, w)}")
            cgt, crs, own = ref.geotransform, ref.crs, True
        finally:
            ref.close()
    else:
        gt = grid.geotransform
        rows, cols = grid.shape
        cgt, crs, own = (gt[0], gt[1] * cols / w, 0.0, gt[3], 0.0, gt[5] * rows / h), grid.crs, False
    return [ColourChannelGrid(str(p), c, cgt, crs, own) for c in range(1 if nch <= 2 else 3)]
