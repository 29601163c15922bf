"""Plain heightmap images: PPM/PGM (8- and 16-bit, binary or ASCII), PNG (8/16-bit), TIFF, EXR.

Pixels come through OpenImageIO in their native sample type. An image carries no georeference,
so the caller gives it:

- ``extent`` = (west, south, east, north) of the image's outer pixel edges: metres in a local
  frame (``crs=None``), or the CRS's units (degrees for a geographic EPSG code);
- ``height_scale``: metres per stored unit (a 16-bit PNG of centimetres: 0.01).

Height = sample x height_scale (float32 metres). Colour images: the mean of R, G, B (a grey
heightmap saved as RGB reads as its grey). An alpha channel of 0 marks void (NaN).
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
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    return arr if alpha < 0 else np.concatenate([arr[:, :, :alpha], arr[:, :, alpha + 1 :], arr[:, :, alpha : alpha + 1]], axis=2)


def read(path: str | os.PathLike, *, extent: tuple[float, float, float, float] | None = None,
         height_scale: float = 1.0, crs: SourceCRS | int | None = None, max_posts: int | None = None) -> Grid:
    """A heightmap image as a Grid. See the module docstring for extent, height_scale and crs.

    crs: None for a local frame in metres, an EPSG code (4326, 32610, ...) or a SourceCRS.
    """
    path = str(path)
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
    frame = _frame(crs, path)
    _check_size(path, usgsdem.max_posts if max_posts is None else max_posts)
    arr = read_samples(path)
    rows, cols, nch = arr.shape
    has_alpha = nch in (2, 4)
    colour = arr[:, :, : nch - 1] if has_alpha else arr
    if colour.shape[2] == 1:
        h = colour[:, :, 0].astype(np.float64)
    else:
        h = colour[:, :, :3].astype(np.float64).mean(axis=2)
    elev = (h * scale).astype(np.float32)
    if has_alpha:
        elev[arr[:, :, -1] == 0] = np.nan
    gt = (west, (east - west) / cols, 0.0, north, 0.0, -(north - south) / rows)
    header = {"format": "image", "rows": rows, "cols": cols, "channels": nch, "dtype": str(arr.dtype),
              "extent": [west, south, east, north], "height_scale": scale, "epsg": frame.epsg,
              "geotransform": list(gt)}
    return Grid(elev, gt, frame, pixel_is_point=False, source=path, header=header)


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
