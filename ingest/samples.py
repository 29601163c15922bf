"""The two sample data sets a fresh machine can make without a network: ``write_samples``.

- ``fractal``: a 1024 x 1024 tileable spectral fractal (``ingest.fractal``, seed 1). It has no
  georeference of its own; we place it in a documented synthetic frame: **Web Mercator (EPSG:3857,
  WGS84), exactly on XYZ tile z=10, x=512, y=511**, i.e. the 0..0.3516 degree square north-east of
  (0 E, 0 N) in the Gulf of Guinea, so that its pixels coincide with zoom-12 tile pixels (4 x 4
  tiles; 38.2 m per pixel). Because the grid is laid on the tile grid the max-zoom mosaic is the
  fractal itself and stays tileable: its tile set says ``"wrap": true``.
- ``jacksboro``: matplotlib's ``jacksboro_fault_dem.npz`` (USGS 3-arc-second DEM of the Jacksboro
  Fault, Tennessee; int16 metres). Its fields: ``dx = dy = 1/1200`` degree (3"), ``xmin``/``xmax``
  the west/east, and ``ymin`` the **northern** edge and ``ymax`` the southern one (ymin > ymax in
  the file: the names follow the array's row order, row 0 north). ``xmin`` and ``ymin`` are taken as
  the **centre** of the north-west post, so GDAL's area geotransform is
  ``(xmin - dx/2, dx, 0, ymin + dy/2, 0, -dy)`` — the same georeference as
  ``jacksboro_geo.dem`` in the shared test data (GDAL's USGSDEM writer output of this grid). The
  npz names no datum; like that file we take NAD27 (EPSG:4267), which the reprojection shifts to
  WGS84 (a few metres; irrelevant at 3").

Both go through ``run_ingest``, as uploaded data does. Idempotent: a tile set whose metadata.json
carries the same ``sample_key`` is kept as it is.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .crs import SourceCRS
from .fractal import spectral_terrain
from .grid import Grid
from .pipeline import run_ingest
from .tiles import TILE_SIZE, tile_bounds
from .tileset import PNG_COMPRESSION, PNG_FILTER

SAMPLES_VERSION = 5  # bump when a sample's content or the tile format changes
FRACTAL_SIZE = 1024
FRACTAL_SEED = 1
FRACTAL_TILE = (10, 512, 511)  # (z, x, y) the fractal covers exactly


def fractal_grid(size: int = FRACTAL_SIZE, seed: int = FRACTAL_SEED,
                 tile: tuple[int, int, int] = FRACTAL_TILE) -> Grid:
    """The fractal sample as a Grid in Web Mercator metres covering exactly XYZ ``tile``."""
    z, x, y = tile
    if size % TILE_SIZE:
        raise ValueError(f"fractal size must be a multiple of {TILE_SIZE}, got {size}")
    h = spectral_terrain(size, seed=seed, beta=1.8, relief=1500.0, base=20.0)
    b = tile_bounds(z, x, y)
    res = (b.xmax - b.xmin) / size
    crs = SourceCRS(system="webmercator", datum="WGS84", units="metre", epsg=3857)
    header = {"generator": "ingest.fractal.spectral_terrain", "size": size, "seed": seed,
              "placed_on_tile": list(tile)}
    return Grid(h, (b.xmin, res, 0.0, b.ymax, 0.0, -res), crs, pixel_is_point=False,
                source=f"fractal-{size}-seed{seed}", header=header)


def jacksboro_grid() -> Grid:
    """matplotlib's Jacksboro Fault DEM as a Grid in NAD27 geographic degrees (see module doc)."""
    # Here: matplotlib is a dev extra (the Jacksboro sample DEM ships in its sample data); only this
    # sample needs it.
    from matplotlib import cbook

    d = cbook.get_sample_data("jacksboro_fault_dem.npz")
    try:
        elev = np.asarray(d["elevation"]).astype(np.float32)
        dx, dy = float(d["dx"]), float(d["dy"])
        west_centre, north_centre = float(d["xmin"]), float(d["ymin"])
    finally:
        if hasattr(d, "close"):
            d.close()
    gt = (west_centre - dx / 2.0, dx, 0.0, north_centre + dy / 2.0, 0.0, -dy)
    crs = SourceCRS(system="geographic", datum="NAD27", units="degree", epsg=4267)
    return Grid(elev, gt, crs, pixel_is_point=True, source="jacksboro_fault_dem.npz",
                header={"origin": "matplotlib.cbook.get_sample_data('jacksboro_fault_dem.npz')"})


def _key(name: str) -> str:
    extra = f"fractal{FRACTAL_SIZE}-{FRACTAL_SEED}-{FRACTAL_TILE}" if name == "fractal" else "npz"
    return f"{name}-v{SAMPLES_VERSION}-{extra}-png{PNG_COMPRESSION}f{PNG_FILTER}"


def _up_to_date(folder: Path, key: str) -> bool:
    try:
        meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return meta.get("sample_key") == key and (folder / "tilejson.json").is_file()


def write_samples(data_dir: Path | str, *, executor=None, force: bool = False,
                  progress=None) -> dict[str, Path]:
    """Ingest the ``fractal`` and ``jacksboro`` samples into ``data_dir/samples/NAME``.

    Returns {name: tile set folder}. Skips a sample whose tile set is up to date (same
    ``sample_key`` in its metadata.json) unless ``force``. executor: as for ``run_ingest``
    (default ``"threads"``: two small sets do not repay starting processes).
    """
    root = Path(data_dir) / "samples"
    made: dict[str, Path] = {}
    specs = [
        ("fractal", fractal_grid, dict(ramp="earth", wrap=True,
                                        description="tileable spectral fractal, synthetic frame")),
        ("jacksboro", jacksboro_grid, dict(ramp="terrain", wrap=False,
                                            description="Jacksboro Fault, Tennessee (USGS 3\" DEM)")),
    ]
    for name, make, opts in specs:
        folder = root / name
        key = _key(name)
        if not force and _up_to_date(folder, key):
            made[name] = folder
            continue
        run_ingest([make()], folder, name=name, ramp=opts["ramp"], wrap=opts["wrap"],
                   executor=executor or "threads", progress=progress,
                   extra_metadata={"sample_key": key, "sample": True,
                                   "description": opts["description"]})
        made[name] = folder
    return made
