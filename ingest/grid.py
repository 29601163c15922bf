"""``Grid``: what every reader returns — one elevation raster and its georeference."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .crs import SourceCRS


@dataclass(frozen=True)
class Grid:
    """An elevation raster in its source frame.

    elevation: float32, rows x cols, north-up (row 0 is the northern row), NaN for void,
        **metres** (readers convert feet).
    geotransform: GDAL's six numbers in source-CRS ground units, as GDAL places them
        (x = gt[0] + col*gt[1] + row*gt[2], y = gt[3] + col*gt[4] + row*gt[5] give the
        *corner* of pixel (row, col), pixel-is-area convention).
    crs: the source frame.
    pixel_is_point: True when each value is a point sample at the pixel centre (USGS DEM posts,
        GeoTIFF RasterPixelIsPoint); GDAL still reports the area-convention geotransform above.
    source: the file it came from (for metadata), or a description.
    header: format-specific fields (JSON-serialisable), for ``heightcast info`` and metadata.
    """

    elevation: np.ndarray
    geotransform: tuple[float, float, float, float, float, float]
    crs: SourceCRS
    pixel_is_point: bool = True
    source: str = ""
    header: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) in pixels."""
        return self.elevation.shape  # type: ignore[return-value]

    @property
    def spacing(self) -> tuple[float, float]:
        """(x, y) ground units per pixel, both positive, for a north-up grid."""
        return abs(self.geotransform[1]), abs(self.geotransform[5])
