"""A private stand-in reader for tests: San Francisco North as GDAL read it (reference .npy + .json).

Used until ``ingest.usgsdem.read`` exists; then the tests switch to the real reader.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ingest.crs import SourceCRS
from ingest.grid import Grid


def reference_grid(usgsdem_dir: Path, name: str = "San_Fran_North.dem") -> Grid:
    """GDAL's reading of a UTM NAD27 metre DEM as a Grid (its geotransform, its array, NaN void)."""
    meta = json.loads((usgsdem_dir / "reference" / f"{name}.json").read_text())
    z = np.load(usgsdem_dir / "reference" / f"{name}.npy").astype(np.float32)
    assert meta["units"] in ("m", ""), meta["units"]
    assert "1927" in meta["datum"], meta["datum"]
    crs = SourceCRS("utm", datum="NAD27", units="metre", zone=int(meta["utm_zone"]))
    return Grid(elevation=z, geotransform=tuple(meta["geotransform"]), crs=crs, pixel_is_point=True,
                source=str(usgsdem_dir / name))
