"""warp_tile against GDAL's own warper on real USGS DEMs: San Francisco North (NAD27 / UTM 10,
30 m) and Jacksboro (NAD27 geographic, 3 arc-seconds).

gdalwarp is pinned to the same 3-parameter datum shift and run with an exact transformer
(``-et 0``), so the difference measures our reprojection and sampling, not a choice of datum
transformation or GDAL's approximate transformer.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import require
from ingest import reproject as rp

from tests.python._sfnorth import reader_grid, reference_grid

pytestmark = pytest.mark.gdal

DEBIAN_PY = "/usr/bin/python3"
SRC_SRS = {
    "San_Fran_North.dem": "+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176 +units=m +no_defs",
    "jacksboro_geo.dem": "+proj=longlat +ellps=clrk66 +towgs84=-8,160,176 +no_defs",
}
MAX_ZOOM = {"San_Fran_North.dem": 13, "jacksboro_geo.dem": 11}  # first zoom with pixels <= the post spacing


def _gdal_available() -> bool:
    if shutil.which("gdalwarp") is None:
        return False
    r = subprocess.run([DEBIAN_PY, "-c", "from osgeo import gdal"], capture_output=True)
    return r.returncode == 0


_WARPED: dict[tuple, np.ndarray] = {}


def _gdalwarp_tile(src: Path, z: int, x: int, y: int, size: int, tmp: Path) -> np.ndarray:
    """gdalwarp's tile, computed once per (file, tile) in a test session."""
    key = (str(src), z, x, y, size)
    if key not in _WARPED:
        _WARPED[key] = _run_gdalwarp(src, z, x, y, size, tmp)
    return _WARPED[key]


def _run_gdalwarp(src: Path, z: int, x: int, y: int, size: int, tmp: Path) -> np.ndarray:
    xmin, ymin, xmax, ymax = rp.tile_bounds_mercator(z, x, y)
    out = tmp / f"gdal_{z}_{x}_{y}.tif"
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-s_srs", SRC_SRS[src.name], "-t_srs", "EPSG:3857",
                    "-te", repr(xmin), repr(ymin), repr(xmax), repr(ymax), "-ts", str(size), str(size),
                    "-r", "bilinear", "-et", "0", "-ot", "Float32", "-dstnodata", "nan", str(src), str(out)],
                   check=True, capture_output=True)
    npy = tmp / f"gdal_{z}_{x}_{y}.npy"
    code = ("import sys, numpy; from osgeo import gdal; d = gdal.Open(sys.argv[1]); "
            "numpy.save(sys.argv[2], d.GetRasterBand(1).ReadAsArray().astype('float32'))")
    subprocess.run([DEBIAN_PY, "-c", code, str(out), str(npy)], check=True, capture_output=True)
    return np.load(npy)


def _tile_of(lon: float, lat: float, z: int) -> tuple[int, int]:
    n = 2 ** z
    return int((lon + 180) / 360 * n), int((1 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2 * n)


@pytest.mark.parametrize("name", ["San_Fran_North.dem", "jacksboro_geo.dem"])
@pytest.mark.parametrize("source", ["gdal_reading", "our_reader"])
@pytest.mark.parametrize("where", ["centre", "corner"])
def test_warp_tile_matches_gdalwarp_on_real_dems(usgsdem_dir, tmp_path, name, source, where):
    require(_gdal_available(), "gdalwarp and Debian's python3-gdal are needed (apt-get install gdal-bin python3-gdal)")
    src = usgsdem_dir / name
    grid = reference_grid(usgsdem_dir, name) if source == "gdal_reading" else reader_grid(usgsdem_dir, name)
    w, s, e, n = rp.grid_bounds_lonlat(grid)
    z = MAX_ZOOM[name]
    lon, lat = ((w + e) / 2, (s + n) / 2) if where == "centre" else (w + 0.002, n - 0.002)  # NW: edge, collar
    x, y = _tile_of(lon, lat, z)
    ours = rp.warp_tile([grid], z, x, y, size=256)
    gdal = _gdalwarp_tile(src, z, x, y, 256, tmp_path)
    both = ~np.isnan(ours) & ~np.isnan(gdal)
    assert both.sum() > 5_000
    # the same pixels are void: GDAL's rule that a void source pixel's area stays void
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(gdal))
    # and the same heights: float32 rounding apart (measured: max 2e-6 m)
    diff = np.abs(ours[both] - gdal[both])
    assert diff.max() < 1e-3, np.percentile(diff, [50, 95, 100])
