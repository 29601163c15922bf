"""GeoTIFF elevation files (what USGS 3DEP ships: 1" and 1/3" NAD83 geographic tiles, 1 m UTM
tiles, often Cloud-Optimized).

Pixels come through OpenImageIO (native sample type, first band; tifffile's block decoders where
libtiff lacks the codec); ``GeoTiffLazyGrid`` reads windows block by block without the whole
image (``ingest.lazygrid``). The georeference comes from the GeoTIFF keys through tifffile
(``TiffFile.geotiff_metadata``): ModelPixelScale +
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
from .lazygrid import LazyGrid, PositionalFile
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


def read_samples(path: str) -> np.ndarray:
    """First band of the first image, native sample type, (rows, cols): OpenImageIO (libtiff), or
    block by block through ``GeoTiffLazyGrid`` (tifffile + imagecodecs) where libtiff cannot
    decode it (ZSTD: this OpenImageIO's libtiff is built without it). Raises OpenImageIO's error
    when neither can."""
    try:
        return read_pixels(path)
    except GeoTiffError as libtiff_error:
        try:
            with GeoTiffLazyGrid(path) as g:
                return g._read_raw(0, g.shape[0], 0, g.shape[1])
        except IngestError:
            raise libtiff_error from None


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
    raw = read_samples(path)
    if raw.shape != (geo["height"], geo["width"]):
        raise GeoTiffError(f"{path}: read {raw.shape} pixels, the TIFF says {(geo['height'], geo['width'])}")
    nodata = geo["nodata"]
    vunit = _vertical_unit(keys)
    elev = _to_metres(raw, _nodata_number(nodata, path), vunit)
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


_TIFF_ERRORS = (tifffile.TiffFileError, ValueError, KeyError, IndexError, OSError, struct.error, TypeError,
                OverflowError, AttributeError, RuntimeError, NotImplementedError)


def _nodata_number(nodata: Any, path: str) -> float | None:
    """The GDAL_NODATA tag's value as a number (None without the tag)."""
    if nodata is None:
        return None
    try:
        return float(str(nodata).strip().rstrip("\x00"))
    except ValueError:
        raise GeoTiffError(f"{path}: GDAL_NODATA tag {nodata!r} is not a number") from None


def _vertical_unit(keys: dict[str, Any]) -> int | None:
    return _int(keys.get("VerticalUnitsGeoKey")) or VERTICAL_CS_UNIT.get(_int(keys.get("VerticalCSTypeGeoKey")) or 0)


def _to_metres(raw: np.ndarray, nodata: float | None, vunit: int | None) -> np.ndarray:
    """Native samples -> float32 metres, NaN where ``raw == nodata`` (the eager and windowed
    readers share it, so they give the same values)."""
    elev = raw.astype(np.float32)
    if nodata is not None and not np.isnan(nodata):  # NaN nodata is NaN already
        elev[raw == nodata] = np.nan
    if vunit in FEET:
        elev *= np.float32(FEET[vunit])
    return elev


class GeoTiffLazyGrid(LazyGrid):
    """A GeoTIFF's first image as a ``LazyGrid`` (``ingest.lazygrid``): header and georeference
    on opening; ``read_window`` reads and decodes only the tiles or strips that meet the window,
    straight from their byte ranges (tifffile's per-segment ``TiffPage.decode``: LZW, Deflate,
    ZSTD, LZMA, PackBits, JPEG..., predictors 2 and 3; tiled or striped; classic or BigTIFF;
    chunky or planar, first band). A block with no bytes (a sparse COG) reads as nodata, or 0
    without a nodata value, as GDAL reads it. No size limit: memory goes with the window.
    threads: decode a window's blocks on up to this many threads (the codecs release the GIL);
    1 for a worker that is one of a pool already.
    """

    def __init__(self, path: str | os.PathLike, *, threads: int = 1):
        self.path = self.source = str(path)
        self.threads = max(1, int(threads))
        if not Path(self.path).is_file():
            raise IngestError(f"{self.path}: no such file")
        try:
            self._tf = tifffile.TiffFile(self.path)
        except _TIFF_ERRORS as e:
            raise GeoTiffError(f"{self.path}: not a readable TIFF ({type(e).__name__}: {e})") from None
        try:
            self._open()
        finally:
            self._tf.close()  # the blocks are read by pread; decoding needs no file handle
        self._file = PositionalFile(self.path)

    def _open(self) -> None:
        path, tf = self.path, self._tf
        try:
            page = tf.pages[0]
            keys = dict(tf.geotiff_metadata or {})
            nodata_tag = page.tags.get(42113)
            nodata = None if nodata_tag is None else nodata_tag.value
            shaped = page.shaped  # (separate samples, depth, length, width, contig samples)
            offsets = np.asarray(page.dataoffsets, dtype=np.int64)
            counts = np.asarray(page.databytecounts, dtype=np.int64)
            dtype = page.dtype
            self._decode = page.decode
            self._jpegtables = page.jpegtables
        except _TIFF_ERRORS as e:
            raise GeoTiffError(f"{path}: not a readable TIFF ({type(e).__name__}: {e})") from None
        if not keys:
            raise GeoTiffError(f"{path}: a TIFF without GeoTIFF keys; read it as a heightmap image with an extent")
        if shaped[1] != 1:
            raise GeoTiffError(f"{path}: a volume TIFF (ImageDepth {shaped[1]}) is not an elevation raster")
        if dtype is None:
            raise GeoTiffError(f"{path}: sample format {page.sampleformat} / {page.bitspersample}-bit not supported")
        rows, cols = int(shaped[2]), int(shaped[3])
        self.shape = (rows, cols)
        self.crs = _crs_from_keys(keys, path)
        self.geotransform, self.pixel_is_point = _geotransform(keys, cols, rows, path)
        self.nodata = nodata
        self._nodata = _nodata_number(nodata, path)
        self._vunit = _vertical_unit(keys)
        self.dtype = np.dtype(dtype)
        self.tiled = bool(page.is_tiled)
        if self.tiled:
            self.block_shape = (int(page.tilelength), int(page.tilewidth))
            self._grid = (-(-rows // self.block_shape[0]), -(-cols // self.block_shape[1]))
        else:
            rps = int(page.rowsperstrip) if page.rowsperstrip else rows
            self.block_shape = (min(rps, rows), cols)
            self._grid = (-(-rows // self.block_shape[0]), 1)
        want = self._grid[0] * self._grid[1] * int(shaped[0])  # band 0 is the first plane's blocks
        if offsets.size < want or counts.size < want:
            raise GeoTiffError(f"{path}: {offsets.size} data offsets for {want} blocks")
        self._offsets, self._counts = offsets, counts
        self.compression = int(page.compression)
        self.predictor = int(page.predictor)
        self.header = {
            "format": "geotiff",
            "epsg": self.crs.epsg,
            "rows": rows,
            "cols": cols,
            "geotransform": list(self.geotransform),
            "pixel_is_point": self.pixel_is_point,
            "nodata": None if nodata is None else str(nodata),
            "dtype": str(self.dtype),
            "vertical_units": {9001: "metre", **{k: LINEAR_UNITS[k] for k in FEET}}.get(self._vunit or 9001, str(self._vunit)),
            "geokeys": {k: _jsonable(v) for k, v in keys.items()},
            "block": list(self.block_shape),
            "tiled": self.tiled,
            "compression": self.compression,
            "predictor": self.predictor,
            "bigtiff": bool(tf.is_bigtiff),
        }

    # pickles as its path: a worker re-opens the file
    def __getstate__(self):
        return {"path": self.path, "threads": self.threads}

    def __setstate__(self, state):
        self.__init__(state["path"], threads=state["threads"])

    def close(self) -> None:
        self._file.close()

    def _block(self, index: int) -> tuple[np.ndarray | None, int, int]:
        """Decoded block ``index`` as (rows, cols) of band 0 (None: no bytes), and its top-left pixel."""
        count = int(self._counts[index])
        data = self._file.pread(int(self._offsets[index]), count) if count > 0 else None
        try:
            arr, where, _shape = self._decode(data, index, jpegtables=self._jpegtables)
        except _TIFF_ERRORS as e:  # imagecodecs' codec errors are RuntimeError / ValueError subclasses
            raise GeoTiffError(f"{self.path}: cannot decode block {index} ({type(e).__name__}: {e})") from None
        if arr is not None:
            arr = np.asarray(arr)[0, :, :, 0]
        return arr, int(where[2]), int(where[3])

    def _read_raw(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        br, bc = self.block_shape
        out = np.empty((r1 - r0, c1 - c0), self.dtype)
        fill = self._nodata if self._nodata is not None else 0
        if np.isnan(fill) and self.dtype.kind != "f":
            fill = 0
        across = self._grid[1]
        index = [by * across + bx for by in range(r0 // br, (r1 - 1) // br + 1)
                 for bx in range(c0 // bc, (c1 - 1) // bc + 1)]

        def place(i: int) -> None:
            arr, top, left = self._block(i)
            # the block's part inside the window, in image pixels
            y0, y1 = max(r0, top), min(r1, top + br)
            x0, x1 = max(c0, left), min(c1, left + bc)
            dst = out[y0 - r0:y1 - r0, x0 - c0:x1 - c0]
            if arr is None:
                dst[...] = fill
            else:
                dst[...] = arr[y0 - top:y1 - top, x0 - left:x1 - left]

        threads = min(self.threads, len(index) // 4)
        if threads > 1:  # the codecs release the GIL: blocks decode in parallel
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(place, index))
        else:
            for i in index:
                place(i)
        return out

    def _to_metres(self, raw: np.ndarray) -> np.ndarray:
        return _to_metres(raw, self._nodata, self._vunit)
