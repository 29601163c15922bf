"""Plain heightmap images: PPM/PGM (8- and 16-bit, binary or ASCII), PNG (8/16-bit), TIFF, EXR.

Pixels come through OpenImageIO in their native sample type. An image carries no georeference,
so the caller gives it:

- ``extent`` = (west, south, east, north) of the image's outer pixel edges: metres in a local
  frame (``crs=None``), or the CRS's units (degrees for a geographic EPSG code);
- ``height_scale``: metres per stored unit (a 16-bit PNG of centimetres: 0.01).

Height = sample x height_scale (float32 metres). Colour images: the mean of R, G, B (a grey
heightmap saved as RGB reads as its grey). An alpha channel of 0 marks void (NaN).

``read`` reads the whole image; ``ImageLazyGrid`` reads windows (their scanlines or tiles).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from . import crs as crs_mod
from . import usgsdem
from .crs import SourceCRS
from .errors import IngestError, UnsupportedInputError
from .grid import Grid
from .lazygrid import LazyGrid


class ImageError(IngestError):
    """A heightmap image that cannot be read or placed (the message names what is wrong)."""


def read_samples(path: str) -> np.ndarray:
    """All channels of the first image, native type, (rows, cols, channels), via OpenImageIO."""
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise UnsupportedInputError(f"{path}: not an image OpenImageIO can read ({oiio.geterror().strip()})")
    try:
        spec = inp.spec()
        if spec.depth > 1:
            raise ImageError(f"{path}: volume images (depth {spec.depth}) are not heightmaps")
        arr = inp.read_image(0, 0, 0, spec.nchannels, "unknown")
        if arr is None:
            raise ImageError(f"{path}: OpenImageIO cannot read the pixels ({inp.geterror().strip()})")
        alpha = spec.alpha_channel
    finally:
        inp.close()
    return _alpha_last(np.asarray(arr), alpha)


def read(path: str | os.PathLike, *, extent: tuple[float, float, float, float] | None = None,
         height_scale: float = 1.0, crs: SourceCRS | int | None = None, max_posts: int | None = None) -> Grid:
    """A heightmap image as a Grid. See the module docstring for extent, height_scale and crs.

    crs: None for a local frame in metres, an EPSG code (4326, 32610, ...) or a SourceCRS.
    """
    path = str(path)
    west, south, east, north, scale, frame = _placement(path, extent, height_scale, crs)
    _check_size(path, usgsdem.max_posts if max_posts is None else max_posts)
    arr = read_samples(path)
    rows, cols, nch = arr.shape
    gt = _image_geotransform((west, south, east, north), rows, cols)
    return Grid(_elevation(arr, scale), gt, frame, pixel_is_point=False, source=path,
                header=_image_header(rows, cols, nch, arr.dtype, (west, south, east, north), scale, frame, gt))


def _placement(path: str, extent, height_scale, crs) -> tuple[float, float, float, float, float, SourceCRS]:
    """The checked extent (west, south, east, north), height scale and frame of an image."""
    if extent is None:
        raise ImageError(f"{path}: a heightmap image needs an extent (west, south, east, north); "
                         "give --extent W S E N")
    try:
        west, south, east, north = (float(v) for v in extent)
    except (TypeError, ValueError):
        raise ImageError(f"{path}: extent must be four numbers (west, south, east, north), got {extent!r}") from None
    if not (np.isfinite([west, south, east, north]).all() and east > west and north > south):
        raise ImageError(f"{path}: extent {extent!r} must have east > west and north > south")
    try:
        scale = float(height_scale)
    except (TypeError, ValueError):
        raise ImageError(f"{path}: height_scale {height_scale!r} is not a number") from None
    if not np.isfinite(scale) or scale == 0:
        raise ImageError(f"{path}: height_scale {height_scale!r} must be a finite non-zero number")
    if not Path(path).is_file():
        raise IngestError(f"{path}: no such file")
    return west, south, east, north, scale, _frame(crs, path)


def _alpha_last(arr: np.ndarray, alpha: int) -> np.ndarray:
    """(rows, cols, channels) with the alpha channel (index ``alpha``, -1 for none) moved last."""
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if alpha < 0:
        return arr
    return np.concatenate([arr[:, :, :alpha], arr[:, :, alpha + 1 :], arr[:, :, alpha : alpha + 1]], axis=2)


def _elevation(arr: np.ndarray, scale: float) -> np.ndarray:
    """(rows, cols, channels) samples, alpha last if any -> float32 metres, NaN where alpha is 0
    (one channel: its value; colour: the mean of R, G, B; times ``scale``)."""
    nch = arr.shape[2]
    has_alpha = nch in (2, 4)
    colour = arr[:, :, : nch - 1] if has_alpha else arr
    if colour.shape[2] == 1:
        h = colour[:, :, 0].astype(np.float64)
    else:
        h = colour[:, :, :3].astype(np.float64).mean(axis=2)
    elev = (h * scale).astype(np.float32)
    if has_alpha:
        elev[arr[:, :, -1] == 0] = np.nan
    return elev


def _image_geotransform(extent, rows: int, cols: int) -> tuple[float, ...]:
    west, south, east, north = extent
    return (west, (east - west) / cols, 0.0, north, 0.0, -(north - south) / rows)


def _image_header(rows, cols, nch, dtype, extent, scale, frame, gt) -> dict:
    return {"format": "image", "rows": rows, "cols": cols, "channels": nch, "dtype": str(dtype),
            "extent": list(extent), "height_scale": scale, "epsg": frame.epsg, "geotransform": list(gt)}


class ImageLazyGrid(LazyGrid):
    """A heightmap image as a ``LazyGrid`` (``ingest.lazygrid``): the placement is checked and the
    header read on opening; ``read_window`` reads only the window's scanlines (all columns of rows
    r0:r1) or, for a tiled image, its tiles, through OpenImageIO -- memory goes with the window's
    rows times the image width, never the whole image (a PNG is still decoded from its top to
    r1: PNG has no random access). Same values as ``read``. Pickles as its path and placement."""

    def __init__(self, path: str | os.PathLike, *, extent: tuple[float, float, float, float] | None = None,
                 height_scale: float = 1.0, crs: SourceCRS | int | None = None):
        self.path = self.source = str(path)
        self._options = {"extent": extent, "height_scale": height_scale, "crs": crs}
        west, south, east, north, self._scale, self.crs = _placement(self.path, extent, height_scale, crs)
        inp = self._input()
        try:
            spec = inp.spec()
            if spec.depth > 1:
                raise ImageError(f"{self.path}: volume images (depth {spec.depth}) are not heightmaps")
            self._nch, self._alpha = spec.nchannels, spec.alpha_channel
            self._tile = (spec.tile_height, spec.tile_width) if spec.tile_width > 0 else None
            rows, cols = spec.height, spec.width
            first = self._pixels(inp, 0, 1, 0, cols) if self._tile is None else None
        finally:
            inp.close()
        if first is None:  # tiled: the first tile tells the sample type
            first = self._read_samples(0, 1, 0, 1)
        self.shape = (rows, cols)
        self.block_shape = self._tile or (1, cols)
        self.geotransform = _image_geotransform((west, south, east, north), rows, cols)  # type: ignore[assignment]
        self.pixel_is_point = False
        self.nodata = None  # void is alpha 0
        self.header = _image_header(rows, cols, self._nch, first.dtype, (west, south, east, north), self._scale,
                                    self.crs, self.geotransform)

    def __getstate__(self):
        return {"path": self.path, "options": self._options}

    def __setstate__(self, state):
        self.__init__(state["path"], **state["options"])

    def _input(self):
        inp = oiio.ImageInput.open(self.path)
        if inp is None:
            raise UnsupportedInputError(f"{self.path}: not an image OpenImageIO can read ({oiio.geterror().strip()})")
        return inp

    def _pixels(self, inp, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Native samples of rows r0:r1, cols c0:c1, all channels, alpha last."""
        if self._tile is None:
            arr = inp.read_scanlines(0, 0, r0, r1, 0, 0, self._nch, "unknown")
            if arr is not None:
                arr = np.asarray(arr)
                arr = arr.reshape(arr.shape[0], arr.shape[1], -1)[:, c0:c1]
        else:  # read_tiles wants a box on tile boundaries (or the image edge)
            th, tw = self._tile
            spec = inp.spec()
            y0, x0 = (r0 // th) * th, (c0 // tw) * tw
            y1, x1 = min(-(-r1 // th) * th, spec.height), min(-(-c1 // tw) * tw, spec.width)
            arr = inp.read_tiles(0, 0, x0, x1, y0, y1, 0, 1, 0, self._nch, "unknown")
            if arr is not None:
                arr = np.asarray(arr)
                arr = arr.reshape(y1 - y0, x1 - x0, -1)[r0 - y0:r1 - y0, c0 - x0:c1 - x0]
        if arr is None:
            raise ImageError(f"{self.path}: OpenImageIO cannot read rows {r0}:{r1} ({inp.geterror().strip()})")
        return _alpha_last(arr, self._alpha)

    def _read_samples(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        inp = self._input()  # one ImageInput per read: safe across threads
        try:
            return self._pixels(inp, r0, r1, c0, c1)
        finally:
            inp.close()

    def _read_raw(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        return self._read_samples(r0, r1, c0, c1)

    def _to_metres(self, raw: np.ndarray) -> np.ndarray:
        return _elevation(raw, self._scale)


def _frame(crs: SourceCRS | int | None, path: str) -> SourceCRS:
    if crs is None:
        return SourceCRS("local", datum="WGS84", units="metre")
    if isinstance(crs, SourceCRS):
        return crs
    try:
        return crs_mod.from_epsg(int(crs))
    except IngestError as e:
        raise ImageError(f"{path}: {e}") from None


def _check_size(path: str, limit: int) -> None:
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise UnsupportedInputError(f"{path}: not an image OpenImageIO can read ({oiio.geterror().strip()})")
    try:
        spec = inp.spec()
        if spec.width * spec.height > limit:
            raise ImageError(f"{path}: {spec.width} x {spec.height} pixels exceeds the limit of {limit}")
    finally:
        inp.close()
