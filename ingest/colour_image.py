"""A colour image draped over the elevation (``heightcast ingest --color``): its channels as Grids.

``colour_grids(path, grid)`` reads the image through OpenImageIO and returns one ``Grid`` per
colour channel (0..255 float, NaN where the image's alpha is 0, pixel-is-area), which the
pipeline warps to Web Mercator tiles exactly as it warps heights.

Georeference: a GeoTIFF's own (``ingest.geotiff.read`` of its first band gives the geotransform
and CRS); any other image is taken to cover exactly ``grid``'s extent, in ``grid``'s CRS.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .colour import ColourError
from .geotiff import read as read_geotiff
from .grid import Grid
from .sources import sniff


def colour_grids(path: Path | str, grid: Grid) -> list[Grid]:
    """A colour image -> one Grid per channel (1 for grey, else 3), 0..255 float, NaN where its
    alpha is 0; ``header["georeferenced"]`` says whether the image placed itself (a GeoTIFF)."""
    p = Path(path)
    if not p.is_file():
        raise ColourError(f"colour image not found: {p}")
    inp = oiio.ImageInput.open(str(p))
    if inp is None:
        raise ColourError(f"cannot read colour image {p}: {oiio.geterror()}")
    try:
        spec = inp.spec()
        pix = inp.read_image("float")
    finally:
        inp.close()
    if pix is None or pix.ndim != 3:
        raise ColourError(f"cannot read colour image {p}")
    pix = pix.astype(np.float32) * 255.0
    nch = spec.nchannels
    if nch not in (1, 2, 3, 4):
        raise ColourError(f"colour image {p} has {nch} channels; need 1 (grey), 3 or 4")
    alpha = pix[..., -1] if nch in (2, 4) else None
    colour_ch = [pix[..., c] for c in range(1 if nch <= 2 else 3)]
    if alpha is not None:
        colour_ch = [np.where(alpha > 0, c, np.nan).astype(np.float32) for c in colour_ch]
    with open(p, "rb") as fh:
        kind = sniff(fh.read(4096))
    h, w = pix.shape[:2]
    if kind == "geotiff":
        ref = read_geotiff(p)
        if ref.shape != (h, w):
            raise ColourError(f"colour GeoTIFF {p}: band 1 is {ref.shape}, pixels {(h, w)}")
        cgt, crs, own = ref.geotransform, ref.crs, True
    else:
        gt = grid.geotransform
        rows, cols = grid.shape
        cgt, crs, own = (gt[0], gt[1] * cols / w, 0.0, gt[3], 0.0, gt[5] * rows / h), grid.crs, False
    return [Grid(np.ascontiguousarray(c), cgt, crs, False, str(p), {"georeferenced": own}) for c in colour_ch]
