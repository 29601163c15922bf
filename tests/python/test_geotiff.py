"""GeoTIFF reader against GDAL: GeoTIFFs made from the real DEMs with gdal_translate / gdalwarp
(in a temporary folder), read by us (OpenImageIO pixels + tifffile keys) and by GDAL's python3-gdal."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import tifffile

from tests.helpers import require
from ingest import geotiff

SYSTEM_PYTHON = "/usr/bin/python3"

GDAL_READ = r"""
import json, sys
import numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
ds = gdal.Open(sys.argv[1])
b = ds.GetRasterBand(1)
a = b.ReadAsArray().astype(np.float64)
nd = b.GetNoDataValue()
if nd is not None:
    a[a == nd] = np.nan
np.save(sys.argv[2], a.astype(np.float32))
srs = osr.SpatialReference(wkt=ds.GetProjection())
srs.AutoIdentifyEPSG()
print(json.dumps({"gt": list(ds.GetGeoTransform()), "epsg": int(srs.GetAuthorityCode(None) or 0)}))
"""


def gdal_available() -> bool:
    return shutil.which("gdal_translate") is not None and Path(SYSTEM_PYTHON).exists()


def gdal_read(path: Path, tmp: Path) -> tuple[dict, np.ndarray]:
    out = subprocess.run([SYSTEM_PYTHON, "-c", GDAL_READ, str(path), str(tmp / "g.npy")], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout), np.load(tmp / "g.npy")


CASES = {
    # name: (source DEM, command building the GeoTIFF from it)
    "utm_nad27_int16": ("San_Fran_North.dem", ["gdal_translate", "-q", "-of", "GTiff"]),
    "utm_nad27_area": ("San_Fran_North.dem", ["gdal_translate", "-q", "-mo", "AREA_OR_POINT=Area"]),
    "nad83_geographic_cog": ("San_Fran_North.dem", ["gdalwarp", "-q", "-t_srs", "EPSG:4269", "-ot", "Float32",
                                                     "-dstnodata", "-9999", "-of", "COG"]),
    "wgs84_geographic": ("San_Fran_North.dem", ["gdalwarp", "-q", "-t_srs", "EPSG:4326", "-ot", "Float32"]),
    "utm_nad83_1m_tiled": ("San_Fran_North.dem", ["gdalwarp", "-q", "-t_srs", "EPSG:26910", "-tr", "10", "10",
                                                   "-te", "545000", "4180000", "550000", "4185000", "-ot",
                                                   "Float32", "-co", "TILED=YES", "-co", "COMPRESS=DEFLATE"]),
    "utm_wgs84": ("San_Fran_North.dem", ["gdalwarp", "-q", "-t_srs", "EPSG:32610", "-ot", "Int16"]),
    "nad27_geographic_point": ("jacksboro_geo.dem", ["gdal_translate", "-q", "-co", "COMPRESS=LZW"]),
}
EXPECTED_EPSG = {"utm_nad27_int16": 26710, "utm_nad27_area": 26710, "nad83_geographic_cog": 4269,
                 "wgs84_geographic": 4326, "utm_nad83_1m_tiled": 26910, "utm_wgs84": 32610,
                 "nad27_geographic_point": 4267}


@pytest.mark.gdal
@pytest.mark.parametrize("case", sorted(CASES))
def test_geotiff_reads_like_gdal(usgsdem_dir, tmp_path, case):
    require(gdal_available(), "gdal-bin and python3-gdal")
    src, cmd = CASES[case]
    tif = tmp_path / f"{case}.tif"
    subprocess.run([*cmd, str(usgsdem_dir / src), str(tif)], check=True)
    ref, arr = gdal_read(tif, tmp_path)
    grid = geotiff.read(tif)
    assert grid.geotransform == pytest.approx(tuple(ref["gt"]), rel=0, abs=1e-9)
    assert grid.crs.epsg == ref["epsg"] == EXPECTED_EPSG[case]
    assert grid.elevation.dtype == np.float32 and grid.elevation.shape == arr.shape
    np.testing.assert_array_equal(grid.elevation, arr)  # NaN where GDAL has nodata
    if grid.crs.system == "geographic":
        assert grid.crs.units == "degree"
    else:
        assert grid.crs.system == "utm" and grid.crs.units == "metre"


@pytest.mark.gdal
def test_pixel_is_point_flag_follows_the_raster_type_key(usgsdem_dir, tmp_path):
    require(gdal_available(), "gdal-bin")
    point, area = tmp_path / "p.tif", tmp_path / "a.tif"
    subprocess.run(["gdal_translate", "-q", str(usgsdem_dir / "San_Fran_North.dem"), str(point)], check=True)
    subprocess.run(["gdal_translate", "-q", "-mo", "AREA_OR_POINT=Area", str(usgsdem_dir / "San_Fran_North.dem"),
                    str(area)], check=True)
    p, a = geotiff.read(point), geotiff.read(area)
    assert p.pixel_is_point and not a.pixel_is_point
    assert p.geotransform == a.geotransform  # GDAL's corner convention either way


def test_tiff_without_geokeys_is_refused_with_a_hint(tmp_path):
    f = tmp_path / "plain.tif"
    tifffile.imwrite(f, np.zeros((4, 5), dtype=np.uint16))
    with pytest.raises(geotiff.GeoTiffError, match="without GeoTIFF keys"):
        geotiff.read(f)


def test_not_a_tiff_is_a_geotiff_error(tmp_path):
    f = tmp_path / "x.tif"
    f.write_bytes(b"II*\x00" + b"\xff" * 60)
    with pytest.raises(geotiff.GeoTiffError):
        geotiff.read(f)


@pytest.mark.gdal
def test_oversized_geotiff_is_refused_before_reading_pixels(usgsdem_dir, tmp_path):
    require(gdal_available(), "gdal-bin")
    tif = tmp_path / "sf.tif"
    subprocess.run(["gdal_translate", "-q", str(usgsdem_dir / "San_Fran_North.dem"), str(tif)], check=True)
    with pytest.raises(geotiff.GeoTiffError, match="exceeds the limit of 1000"):
        geotiff.read(tif, max_posts=1000)


MAKE = r"""
import sys
import numpy as np
from osgeo import gdal, osr
path, srs, gt = sys.argv[1], sys.argv[2], [float(v) for v in sys.argv[3].split(",")]
ds = gdal.GetDriverByName("GTiff").Create(path, 40, 30, 1, gdal.GDT_Float32)
ds.SetGeoTransform(gt)
s = osr.SpatialReference(); s.SetFromUserInput(srs); ds.SetProjection(s.ExportToWkt())
ds.GetRasterBand(1).WriteArray(np.arange(1200, dtype=np.float32).reshape(30, 40) * 0.25)
ds = None
"""


def gdal_make(path: Path, srs: str, gt: str) -> None:
    subprocess.run([SYSTEM_PYTHON, "-c", MAKE, str(path), srs, gt], check=True)


@pytest.mark.gdal
def test_model_transformation_with_rotation_gives_gdal_geotransform(tmp_path):
    require(gdal_available(), "python3-gdal")
    tif = tmp_path / "rot.tif"
    gdal_make(tif, "EPSG:32610", "500000,10,2,4200000,1.5,-10")  # GDAL writes ModelTransformation
    ref, arr = gdal_read(tif, tmp_path)
    g = geotiff.read(tif)
    assert g.geotransform == tuple(ref["gt"]) and g.crs.epsg == 32610
    np.testing.assert_array_equal(g.elevation, arr)
    json.dumps(g.header)  # the 4x4 matrix is serialisable


@pytest.mark.gdal
def test_vertical_us_feet_are_converted_to_metres(tmp_path):
    require(gdal_available(), "python3-gdal")
    tif = tmp_path / "vft.tif"
    gdal_make(tif, "EPSG:26910+6360", "500000,10,0,4200000,0,-10")  # NAD83 / UTM 10N + NAVD88 (ftUS)
    ref, arr = gdal_read(tif, tmp_path)  # GDAL returns feet
    g = geotiff.read(tif)
    assert g.crs.epsg == 26910 and g.header["vertical_units"] == "us_foot"
    np.testing.assert_allclose(g.elevation, arr * (1200 / 3937), rtol=1e-6)
