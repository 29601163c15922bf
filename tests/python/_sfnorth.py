"""Real DEMs as Grids for the reprojection tests, two ways.

``reference_grid``: GDAL's own reading (the reference .npy + .json geotransform), so a test of
the reprojection does not depend on our reader. ``reader_grid``: ``ingest.usgsdem.read`` end to
end. Tests run on both.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ingest.crs import SourceCRS
from ingest.grid import Grid
from ingest.usgsdem import read


def reference_grid(usgsdem_dir: Path, name: str = "San_Fran_North.dem") -> Grid:
    """GDAL's reading of a NAD27 metre DEM (UTM or geographic) as a Grid: its geotransform, its array."""
    meta = json.loads((usgsdem_dir / "reference" / f"{name}.json").read_text())
    z = np.load(usgsdem_dir / "reference" / f"{name}.npy").astype(np.float32)
    assert meta["units"] in ("m", ""), meta["units"]
    assert "1927" in meta["datum"], meta["datum"]
    if meta["utm_zone"]:
        crs = SourceCRS("utm", datum="NAD27", units="metre", zone=int(meta["utm_zone"]))
    else:
        crs = SourceCRS("geographic", datum="NAD27", units="degree")
    return Grid(elevation=z, geotransform=tuple(meta["geotransform"]), crs=crs, pixel_is_point=True,
                source=str(usgsdem_dir / name))


def reader_grid(usgsdem_dir: Path, name: str = "San_Fran_North.dem") -> Grid:
    """The same file through ingest.usgsdem.read."""
    return read(usgsdem_dir / name).to_grid()


def sf_grid_named(usgsdem_dir: Path) -> Grid:
    """GDAL's reading of San Francisco North, named by its EPSG code (26710) and file name (the USD
    export tests' input)."""
    ref = usgsdem_dir / "reference" / "San_Fran_North.dem"
    meta = json.loads(ref.with_name(ref.name + ".json").read_text())
    h = np.load(ref.with_name(ref.name + ".npy"))
    return Grid(elevation=h, geotransform=tuple(meta["geotransform"]),
                crs=SourceCRS(system="utm", zone=10, datum="NAD27", epsg=26710),
                pixel_is_point=True, source="San_Fran_North.dem")
