"""GeoTIFF elevation files (what USGS 3DEP ships: 1" and 1/3" NAD83 geographic tiles, 1 m UTM
tiles, often Cloud-Optimized).

Pixels come through OpenImageIO (native sample type, first band); the georeference comes from
the GeoTIFF keys through tifffile (``TiffFile.geotiff_metadata``): ModelPixelScale +
ModelTiepoint or ModelTransformation, GTRasterTypeGeoKey (PixelIsPoint), ProjectedCSTypeGeoKey /
GeographicTypeGeoKey (EPSG), VerticalUnitsGeoKey, and the GDAL_NODATA tag (42113).

The geotransform is GDAL's: for PixelIsPoint rasters GDAL moves the origin half a pixel up and
left so that the six numbers still give pixel *corners*; we do the same and set
``Grid.pixel_is_point``. Geographic grids are in degrees, projected ones in their linear unit.
Elevations are float32 metres (vertical feet converted), NaN for nodata.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio
import tifffile

from . import crs as crs_mod
from . import usgsdem
from .crs import SourceCRS
from .errors import IngestError
from .grid import Grid
from .units import INTERNATIONAL_FOOT_M, US_SURVEY_FOOT_M

FEET = {9002: INTERNATIONAL_FOOT_M, 9003: US_SURVEY_FOOT_M}  # EPSG linear unit codes -> metres
LINEAR_UNITS = {9001: "metre", 9002: "foot", 9003: "us_foot"}
# Vertical CRSs in feet that GDAL writes as VerticalCSTypeGeoKey alone (no VerticalUnitsGeoKey):
# EPSG 6360 NAVD88 height (ftUS), 8228 NAVD88 height (ft), 6359 NGVD29 height (ftUS).
VERTICAL_CS_UNIT = {6360: 9003, 8228: 9002, 6359: 9003}


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, bool)) or v is None:
        return v
    if isinstance(v, int):
        return int(v)  # IntEnum -> int
    if isinstance(v, float):
        return v
    try:
        return np.asarray(v, dtype=np.float64).tolist()
    except (TypeError, ValueError):
        return str(v)


class GeoTiffError(IngestError):
    """A GeoTIFF that cannot be read or georeferenced (the message names the key and value)."""


def _int(v: Any) -> int | None:
    if v is None:
        return None
    try:
        return int(v)  # tifffile gives IntEnums
    except (TypeError, ValueError):
        return None


def _crs_from_keys(keys: dict[str, Any], path: str) -> SourceCRS:
    model = _int(keys.get("GTModelTypeGeoKey"))
    pcs = _int(keys.get("ProjectedCSTypeGeoKey"))
    gcs = _int(keys.get("GeographicTypeGeoKey"))
    code = None
    if model == 1 or (model is None and pcs):
        if pcs and pcs != 32767:
            code = pcs
        else:
            # user-defined projected CRS: UTM by ProjectionGeoKey (16001..16060 north, 16101..16160 south)
            proj = _int(keys.get("ProjectionGeoKey"))
            if proj and gcs in (4267, 4269, 4326, 4322) and (16001 <= proj <= 16060 or 16101 <= proj <= 16160):
                zone = proj - 16000 if proj < 16100 else -(proj - 16100)
                base = {4267: 26700, 4269: 26900, 4326: 32600, 4322: 32200}[gcs]
                if zone < 0:
                    base += 100
                code = base + abs(zone)
            else:
                raise GeoTiffError(f"{path}: user-defined projected CRS (ProjectedCSTypeGeoKey {pcs}, "
                                   f"ProjectionGeoKey {proj}) is not supported; use an EPSG-coded GeoTIFF")
    elif model == 2 or (model is None and gcs):
        code = gcs
        if code is None or code == 32767:
            raise GeoTiffError(f"{path}: geographic GeoTIFF without an EPSG GeographicTypeGeoKey ({gcs})")
    else:
        raise GeoTiffError(f"{path}: GTModelTypeGeoKey {model}: not a projected or geographic GeoTIFF")
    return _from_epsg(code, path)


def _from_epsg(code: int, path: str) -> SourceCRS:
    try:
        return crs_mod.from_epsg(code)  # ingest.crs's table: what ingest can reproject
    except IngestError as e:
        raise GeoTiffError(f"{path}: EPSG:{code} is not supported ({e})") from None


def _geotransform(keys: dict[str, Any], width: int, height: int, path: str) -> tuple[tuple[float, ...], bool]:
    point = _int(keys.get("GTRasterTypeGeoKey")) == 2
    if "ModelTransformation" in keys:
        m = np.asarray(keys["ModelTransformation"], dtype=np.float64).reshape(-1)
        if m.size != 16:
            raise GeoTiffError(f"{path}: ModelTransformation has {m.size} values, expected 16")
        gt = [m[3], m[0], m[1], m[7], m[4], m[5]]
    elif "ModelPixelScale" in keys and "ModelTiepoint" in keys:
        sx, sy = (float(v) for v in np.asarray(keys["ModelPixelScale"], dtype=np.float64)[:2])
        tie = np.asarray(keys["ModelTiepoint"], dtype=np.float64).reshape(-1)
        if tie.size < 6:
            raise GeoTiffError(f"{path}: ModelTiepoint has {tie.size} values, expected 6")
        i, j, x, y = tie[0], tie[1], tie[3], tie[4]
        gt = [x - i * sx, sx, 0.0, y + j * sy, 0.0, -sy]
    else:
        raise GeoTiffError(f"{path}: no ModelPixelScale/ModelTiepoint or ModelTransformation tag")
    if point:
        # GDAL (GTIFF_POINT_GEO_IGNORE=FALSE): origin half a pixel up-left, corner convention
        gt[0] -= 0.5 * gt[1] + 0.5 * gt[2]
        gt[3] -= 0.5 * gt[4] + 0.5 * gt[5]
    gt = [float(v) for v in gt]
    if not all(np.isfinite(gt)) or gt[1] == 0 or gt[5] == 0:
        raise GeoTiffError(f"{path}: degenerate geotransform {gt}")
    return tuple(gt), point  # type: ignore[return-value]


def georeference(path: str | os.PathLike) -> dict[str, Any]:
    """The GeoTIFF keys of the first image, its nodata value and size, through tifffile."""
    path = str(path)
    try:
        with tifffile.TiffFile(path) as tf:
            page = tf.pages[0]
            keys = dict(tf.geotiff_metadata or {})
            nodata = page.tags.get(42113)
            return {"keys": keys, "nodata": None if nodata is None else nodata.value,
                    "width": int(page.imagewidth), "height": int(page.imagelength),
                    "samples": int(page.samplesperpixel)}
    except (tifffile.TiffFileError, ValueError, KeyError, IndexError, OSError, struct.error, TypeError,
            OverflowError, AttributeError, RuntimeError) as e:  # damaged files raise any of these
        raise GeoTiffError(f"{path}: not a readable TIFF ({type(e).__name__}: {e})") from None


def read_pixels(path: str) -> np.ndarray:
    """First band of the first image through OpenImageIO, native sample type, (rows, cols)."""
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise GeoTiffError(f"{path}: OpenImageIO cannot open it ({oiio.geterror()})")
    try:
        arr = inp.read_image(0, 0, 0, 1, "unknown")
        if arr is None:
            raise GeoTiffError(f"{path}: OpenImageIO cannot read the pixels ({inp.geterror()})")
    finally:
        inp.close()
    arr = np.asarray(arr)
    return arr.reshape(arr.shape[0], arr.shape[1])


def read(path: str | os.PathLike, *, max_posts: int | None = None) -> Grid:
    """Read a GeoTIFF elevation raster: float32 metres north-up, NaN nodata, GDAL's geotransform.

    max_posts: refuse rasters with more pixels (default ``ingest.usgsdem.max_posts``).
    """
    path = str(path)
    if not Path(path).is_file():
        raise IngestError(f"{path}: no such file")
    geo = georeference(path)
    keys = geo["keys"]
    if not keys:
        raise GeoTiffError(f"{path}: a TIFF without GeoTIFF keys; read it as a heightmap image with an extent")
    limit = usgsdem.max_posts if max_posts is None else max_posts
    if geo["width"] * geo["height"] > limit:
        raise GeoTiffError(f"{path}: {geo['width']} x {geo['height']} pixels exceeds the limit of {limit}")
    crs = _crs_from_keys(keys, path)
    gt, point = _geotransform(keys, geo["width"], geo["height"], path)
    raw = read_pixels(path)
    if raw.shape != (geo["height"], geo["width"]):
        raise GeoTiffError(f"{path}: OpenImageIO read {raw.shape}, the TIFF says {(geo['height'], geo['width'])}")
    elev = raw.astype(np.float32)
    nodata = geo["nodata"]
    if nodata is not None:
        try:
            nd = float(str(nodata).strip().rstrip("\x00"))
        except ValueError:
            raise GeoTiffError(f"{path}: GDAL_NODATA tag {nodata!r} is not a number") from None
        if not np.isnan(nd):  # NaN nodata is NaN already
            elev[raw == nd] = np.nan
    vunit = _int(keys.get("VerticalUnitsGeoKey")) or VERTICAL_CS_UNIT.get(_int(keys.get("VerticalCSTypeGeoKey")) or 0)
    if vunit in FEET:
        elev *= np.float32(FEET[vunit])
    header = {
        "format": "geotiff",
        "epsg": crs.epsg,
        "rows": int(elev.shape[0]),
        "cols": int(elev.shape[1]),
        "geotransform": list(gt),
        "pixel_is_point": point,
        "nodata": None if nodata is None else str(nodata),
        "dtype": str(raw.dtype),
        "vertical_units": {9001: "metre", **{k: LINEAR_UNITS[k] for k in FEET}}.get(vunit or 9001, str(vunit)),
        "geokeys": {k: _jsonable(v) for k, v in keys.items()},
    }
    return Grid(elev, gt, crs, pixel_is_point=point, source=path, header=header)
