"""Windowed GeoTIFF reading (ingest.geotiff.GeoTiffLazyGrid) on generated 3DEP-like GeoTIFFs:
float32 (and int16) rasters written by tifffile with real GeoKeys, tiled 256 / 512 or striped,
uncompressed / LZW / Deflate / ZSTD, predictors 2 and 3, classic and BigTIFF, chunky and planar.
Every window equals the eager reader's (OpenImageIO) and GDAL's reading of the same pixels, at
random windows and at the edges; one 256 x 256 window of a 10,012^2 float32 file reads a few
tiles, not the image."""
from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import REPO, require
from ingest import geotiff
from ingest.errors import IngestError
from ingest.geotiff import GeoTiffError, GeoTiffLazyGrid
from ingest.lazysources import open_lazy

SYSTEM_PYTHON = "/usr/bin/python3"
NODATA = -999999.0  # what 3DEP writes
THIRD_ARC_SECOND = 1.0 / 10800.0

GDAL_WINDOWS = r"""
import json, sys
import numpy as np
from osgeo import gdal
gdal.UseExceptions()
ds = gdal.Open(sys.argv[1])
b = ds.GetRasterBand(1)
out = {}
for i, (r0, r1, c0, c1) in enumerate(json.loads(sys.argv[2])):
    out[f"w{i}"] = b.ReadAsArray(c0, r0, c1 - c0, r1 - r0)
np.savez(sys.argv[3], **out)
print(json.dumps({"gt": list(ds.GetGeoTransform()), "nodata": b.GetNoDataValue(),
                  "block": b.GetBlockSize(), "size": [ds.RasterYSize, ds.RasterXSize]}))
"""


def _geokeys(epsg: int, *, feet: bool = False, point: bool = False) -> list[int]:
    """A GeoKeyDirectory: geographic (EPSG 4269 / 4326) or projected (UTM) as 3DEP writes it."""
    keys = [(1024, 2 if epsg in (4269, 4326) else 1), (1025, 2 if point else 1)]
    if epsg in (4269, 4326):
        keys += [(2048, epsg), (2054, 9102)]
    else:
        keys += [(3072, epsg), (3076, 9001)]
    if feet:
        keys.append((4099, 9003))  # VerticalUnitsGeoKey: US survey feet
    out = [1, 1, 0, len(keys)]
    for k, v in keys:
        out += [k, 0, 1, v]
    return out


def write_3dep(path: Path, data, *, shape=None, dtype=None, epsg: int = 4269, nodata: float | None = NODATA,
               feet: bool = False, **tiff) -> Path:
    """A 3DEP-like GeoTIFF: 1/3" NAD83 geographic (or 1 m UTM) GeoKeys, GDAL_NODATA, ``tiff``
    options to tifffile (tile, rowsperstrip, compression, predictor, bigtiff, planarconfig)."""
    bigtiff = tiff.pop("bigtiff", False)
    if epsg in (4269, 4326):
        scale, tie = (THIRD_ARC_SECOND, THIRD_ARC_SECOND, 0.0), (0.0, 0.0, 0.0, -123.0016667, 38.0016667, 0.0)
    else:
        scale, tie = (1.0, 1.0, 0.0), (0.0, 0.0, 0.0, 540000.0, 4190000.0, 0.0)
    gk = _geokeys(epsg, feet=feet)
    extratags = [(33550, "d", 3, scale, True), (33922, "d", 6, tie, True), (34735, "H", len(gk), gk, True)]
    if nodata is not None:
        extratags.append((42113, "s", 0, repr(nodata) if nodata != int(nodata) else str(int(nodata)), True))
    tifffile.imwrite(path, data, shape=shape, dtype=dtype, bigtiff=bigtiff, extratags=extratags,
                     photometric="minisblack", metadata=None, **tiff)
    return path


def terrain(rows: int, cols: int, seed: int = 0, dtype=np.float32, voids: bool = True) -> np.ndarray:
    """Smooth hills with noise (as lidar is) and a few rectangular voids."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    z = 900 + 300 * np.sin(x / 97.0) * np.cos(y / 131.0) + 40 * np.sin((x + 2 * y) / 17.0)
    z += rng.normal(0, 0.3, z.shape)
    if np.dtype(dtype).kind == "i":
        z = np.round(z)
    z = z.astype(dtype)
    if voids:
        for _ in range(4):
            r, c = rng.integers(0, rows), rng.integers(0, cols)
            z[r:r + rng.integers(1, 60), c:c + rng.integers(1, 60)] = NODATA if np.dtype(dtype).kind == "f" else -32768
    return z


ROWS, COLS = 1000, 777  # not multiples of any block: partial edge tiles and a short last strip
CASES = {
    # name: (dtype, tifffile options)
    "tiled256_none": (np.float32, dict(tile=(256, 256))),
    "tiled256_lzw_p3": (np.float32, dict(tile=(256, 256), compression="lzw", predictor=3)),
    "tiled256_deflate_p3": (np.float32, dict(tile=(256, 256), compression="adobe_deflate", predictor=3)),
    "tiled256_deflate": (np.float32, dict(tile=(256, 256), compression="adobe_deflate")),
    "tiled256_zstd_p3": (np.float32, dict(tile=(256, 256), compression="zstd", predictor=3)),
    "tiled512_lzw_p3": (np.float32, dict(tile=(512, 512), compression="lzw", predictor=3)),
    "tiled512_zstd": (np.float32, dict(tile=(512, 512), compression="zstd")),
    "striped16_lzw": (np.float32, dict(rowsperstrip=16, compression="lzw")),
    "striped1_deflate_p3": (np.float32, dict(rowsperstrip=1, compression="adobe_deflate", predictor=3)),
    "onestrip_zstd_p3": (np.float32, dict(rowsperstrip=ROWS, compression="zstd", predictor=3)),
    "int16_tiled_lzw_p2": (np.int16, dict(tile=(256, 256), compression="lzw", predictor=2)),
    "int16_striped_deflate_p2": (np.int16, dict(rowsperstrip=64, compression="adobe_deflate", predictor=2)),
    "bigtiff_tiled_deflate_p3": (np.float32, dict(tile=(256, 256), compression="adobe_deflate", predictor=3,
                                                 bigtiff=True)),
    "bigtiff_striped_lzw": (np.float32, dict(rowsperstrip=32, compression="lzw", bigtiff=True)),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, tuple[Path, np.ndarray]]:
    d = tmp_path_factory.mktemp("gtw")
    out = {}
    for i, (name, (dtype, opts)) in enumerate(sorted(CASES.items())):
        a = terrain(ROWS, COLS, seed=i, dtype=dtype)
        nodata = NODATA if np.dtype(dtype).kind == "f" else -32768
        out[name] = (write_3dep(d / f"{name}.tif", a, nodata=nodata, **dict(opts)), a)
    return out


def windows(rows: int, cols: int, block: tuple[int, int], n: int, seed: int) -> list[tuple[int, int, int, int]]:
    """Random windows plus the edges: corners, the last row / column, single pixels, whole rows,
    block-aligned and block-straddling windows, the whole raster."""
    rng = np.random.default_rng(seed)
    br, bc = block
    w = [(0, rows, 0, cols), (0, 1, 0, 1), (rows - 1, rows, cols - 1, cols), (rows - 1, rows, 0, cols),
         (0, rows, cols - 1, cols), (0, min(br, rows), 0, min(bc, cols)),
         (min(max(br - 3, 0), rows - 1), min(br + 3, rows), min(max(bc - 5, 0), cols - 1), min(bc + 5, cols)),
         (rows - 300 if rows > 300 else 0, rows, cols - 256 if cols > 256 else 0, cols)]
    for _ in range(n):
        r0 = int(rng.integers(0, rows))
        c0 = int(rng.integers(0, cols))
        r1 = int(rng.integers(r0 + 1, min(rows, r0 + 600) + 1))
        c1 = int(rng.integers(c0 + 1, min(cols, c0 + 600) + 1))
        w.append((r0, r1, c0, c1))
    return w


def gdal_windows(path: Path, wins, tmp: Path) -> tuple[dict, list[np.ndarray]]:
    out = tmp / f"{path.stem}.npz"
    r = subprocess.run([SYSTEM_PYTHON, "-c", GDAL_WINDOWS, str(path), json.dumps(wins), str(out)], check=True,
                       capture_output=True, text=True)
    z = np.load(out)
    return json.loads(r.stdout), [z[f"w{i}"] for i in range(len(wins))]


def gdal_available() -> bool:
    return shutil.which("gdalinfo") is not None and Path(SYSTEM_PYTHON).exists()


def _metres(raw: np.ndarray, nodata: float) -> np.ndarray:
    want = raw.astype(np.float32)
    want[raw == nodata] = np.nan
    return want


@pytest.mark.parametrize("case", sorted(CASES))
def test_windows_equal_the_eager_read_and_the_written_samples(files, case):
    """Every window equals the samples tifffile was given, the eager ``geotiff.read`` and, where
    libtiff has the codec (not ZSTD in this OpenImageIO), OpenImageIO's pixels."""
    path, data = files[case]
    truth = _metres(data, data.min())  # the voids hold the nodata value, the minimum
    eager = geotiff.read(path)
    oiio = None if "zstd" in case else _metres(geotiff.read_pixels(str(path)), data.min())
    with GeoTiffLazyGrid(path) as g:
        assert g.shape == eager.shape == data.shape
        assert g.geotransform == eager.geotransform and g.crs == eager.crs
        assert g.crs.epsg == 4269 and g.geotransform[1] == THIRD_ARC_SECOND
        assert g.pixel_is_point == eager.pixel_is_point is False
        assert {k: v for k, v in g.header.items() if k in eager.header} == eager.header
        opts = CASES[case][1]
        assert g.tiled == ("tile" in opts)
        assert g.block_shape == (tuple(opts["tile"]) if "tile" in opts else (min(opts["rowsperstrip"], ROWS), COLS))
        assert g.header["bigtiff"] == bool(opts.get("bigtiff"))
        np.testing.assert_array_equal(eager.elevation, truth)
        if oiio is not None:
            np.testing.assert_array_equal(oiio, truth)
        for r0, r1, c0, c1 in windows(*g.shape, g.block_shape, 25, seed=len(case)):
            got = g.read_window((r0, r1), (c0, c1))
            assert got.dtype == np.float32 and got.shape == (r1 - r0, c1 - c0)
            np.testing.assert_array_equal(got, truth[r0:r1, c0:c1], err_msg=f"{case} {(r0, r1, c0, c1)}")
        assert np.isnan(g.read_window(slice(None), slice(None))).sum() == (data == data.min()).sum() > 0


@pytest.mark.gdal
@pytest.mark.parametrize("case", sorted(CASES))
def test_windows_equal_gdal(files, case, tmp_path):
    require(gdal_available(), "gdal-bin and python3-gdal")
    path, data = files[case]
    with GeoTiffLazyGrid(path) as g:
        wins = windows(*g.shape, g.block_shape, 20, seed=7 + len(case))
        info, ref = gdal_windows(path, wins, tmp_path)
        assert tuple(info["gt"]) == pytest.approx(g.geotransform, abs=1e-12)
        assert info["size"] == list(g.shape)
        assert tuple(info["block"][::-1]) == g.block_shape  # GDAL gives (x, y)
        for (r0, r1, c0, c1), raw in zip(wins, ref):
            want = raw.astype(np.float32)
            want[raw == info["nodata"]] = np.nan
            np.testing.assert_array_equal(g.read_window((r0, r1), (c0, c1)), want, err_msg=f"{case} {(r0, r1, c0, c1)}")


def test_planar_first_band_and_vertical_feet(tmp_path):
    """A two-band planar file reads band 1; VerticalUnitsGeoKey 9003 converts US survey feet."""
    a = terrain(300, 400, seed=3)
    b = np.full_like(a, 7.0)
    p = write_3dep(tmp_path / "planar.tif", np.stack([a, b]), tile=(256, 256), compression="adobe_deflate",
                   predictor=3, planarconfig="separate", feet=True, epsg=26910)
    with GeoTiffLazyGrid(p) as g:
        assert g.crs.epsg == 26910 and g.header["vertical_units"] == "us_foot"
        got = g.read_window((10, 290), (250, 400))
    want = a[10:290, 250:400].astype(np.float32)
    want[want == NODATA] = np.nan
    want *= np.float32(1200.0 / 3937.0)
    np.testing.assert_array_equal(got, want)


def test_sparse_blocks_read_as_nodata_like_gdal(tmp_path):
    """A COG-style sparse file (GDAL SPARSE_OK: blocks never written have no bytes) reads nodata there."""
    require(gdal_available() and shutil.which("gdal_create") is not None, "gdal-bin and python3-gdal")
    p = tmp_path / "sparse.tif"
    subprocess.run(["gdal_create", "-q", "-outsize", "600", "520", "-ot", "Float32", "-a_nodata", "-999999",
                    "-co", "TILED=YES", "-co", "SPARSE_OK=TRUE", "-co", "COMPRESS=DEFLATE",
                    "-a_srs", "EPSG:4269", "-a_ullr", "-123", "38", "-122.9", "37.9", str(p)], check=True)
    script = ("import sys, numpy as np; from osgeo import gdal; gdal.UseExceptions();"
              "ds = gdal.Open(sys.argv[1], gdal.GA_Update); ds.GetRasterBand(1).WriteArray("
              "np.full((100, 100), 12.5, np.float32), 300, 260); ds = None")
    subprocess.run([SYSTEM_PYTHON, "-c", script, str(p)], check=True)
    with tifffile.TiffFile(p) as tf:
        assert 0 in tf.pages[0].databytecounts  # the premise: some blocks are absent
    wins = [(0, 520, 0, 600), (250, 370, 290, 410)]
    info, ref = gdal_windows(p, wins, tmp_path)
    with GeoTiffLazyGrid(p) as g:
        for (r0, r1, c0, c1), raw in zip(wins, ref):
            want = raw.astype(np.float32)
            want[raw == info["nodata"]] = np.nan
            np.testing.assert_array_equal(g.read_window((r0, r1), (c0, c1)), want)
        assert np.nansum(g.read_window((0, 520), (0, 600))) == 12.5 * 100 * 100


def test_boundless_window_grid_blocks_and_pickle(files):
    path, _ = files["tiled256_lzw_p3"]
    eager = geotiff.read(path)
    with GeoTiffLazyGrid(path) as g:
        w = g.read_window((-5, 10), (770, 790), boundless=True)
        assert w.shape == (15, 20) and np.isnan(w[:5]).all() and np.isnan(w[:, 7:]).all()
        np.testing.assert_array_equal(w[5:, :7], eager.elevation[0:10, 770:777])
        sub = g.window_grid((100, 200), (300, 350))
        gt = g.geotransform
        assert sub.geotransform == pytest.approx((gt[0] + 300 * gt[1], gt[1], 0.0, gt[3] + 100 * gt[5], 0.0, gt[5]))
        np.testing.assert_array_equal(sub.elevation, eager.elevation[100:200, 300:350])
        blocks = g.blocks()
        assert len(blocks) == 4 * 4 and blocks[-1] == ((768, 1000), (768, 777))
        with GeoTiffLazyGrid(path, threads=3) as t:  # blocks decoded on threads: the same window
            np.testing.assert_array_equal(t.read_window((1, 999), (2, 777)), eager.elevation[1:999, 2:])
        clone = pickle.loads(pickle.dumps(g))  # a worker re-opens by path
        assert len(pickle.dumps(g)) < 1000
        np.testing.assert_array_equal(clone.read_window((0, 300), (0, 300)), eager.elevation[:300, :300])
        clone.close()
    assert isinstance(open_lazy(path), GeoTiffLazyGrid)


def test_bad_windows_and_files_one_line(files, tmp_path):
    path, _ = files["tiled256_none"]
    with GeoTiffLazyGrid(path) as g:
        for rows, cols, msg in (((0, 1001), (0, 5), "row window 0:1001 outside the raster's 0:1000"),
                                ((5, 5), (0, 5), "row window 5:5 is empty"),
                                ((0, 5), slice(0, 10, 2), "must have step 1"),
                                ((0, 5), "abc", "column window must be a slice or")):
            with pytest.raises(IngestError, match=msg.replace("(", r"\(")):
                g.read_window(rows, cols)
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, np.zeros((8, 8), np.float32))
    with pytest.raises(GeoTiffError, match="without GeoTIFF keys"):
        GeoTiffLazyGrid(plain)
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"II*\x00" + bytes(20))
    with pytest.raises(GeoTiffError, match="not a readable TIFF"):
        GeoTiffLazyGrid(junk)
    cut = tmp_path / "cut.tif"
    cut.write_bytes(path.read_bytes()[:-5000])  # the last tiles' bytes are gone
    with GeoTiffLazyGrid(cut) as g:
        with pytest.raises(IngestError, match="truncated|cannot decode") as ei:
            g.read_window((0, 1000), (0, 777))
        assert "\n" not in str(ei.value) and str(cut) in str(ei.value)


@pytest.mark.slow  # writes a 10,012^2 file (~5 s)
def test_one_window_of_a_10012_square_file_reads_a_few_tiles(tmp_path):
    """10,012^2 float32 (400 MB of samples), tiled 256, Deflate + predictor 3, written tile by
    tile. Opening it and reading one 256 x 256 window allocates (tracemalloc, and RSS) a few
    tiles' worth, not the image: bounds of 8 MiB traced and 16 MiB of peak-RSS growth in a fresh
    process, against 382 MiB of samples."""
    import tracemalloc

    n, t = 10012, 256
    across = -(-n // t)

    def tiles():
        y, x = np.mgrid[0:t, 0:t].astype(np.float32)
        for i in range(across * across):
            ty, tx = divmod(i, across)
            yield (500 + 0.01 * (x + tx * t) + 0.02 * (y + ty * t)).astype(np.float32)

    p = write_3dep(tmp_path / "big.tif", tiles(), shape=(n, n), dtype=np.float32, tile=(t, t),
                   compression="adobe_deflate", predictor=3, nodata=NODATA)
    tracemalloc.start()
    try:
        with GeoTiffLazyGrid(p) as g:
            assert g.shape == (n, n)
            w = g.read_window((5000, 5256), (7000, 7256))  # straddles 2 x 2 tiles
            _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # peak RSS in a fresh process: after the imports and opening, then after the window
    code = ("import resource, sys, numpy as np; from ingest.geotiff import GeoTiffLazyGrid\n"
            "g = GeoTiffLazyGrid(sys.argv[1]); before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "w = g.read_window((5000, 5256), (7000, 7256)); assert np.isfinite(w).all()\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)")
    r = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, check=True,
                       cwd=REPO)
    rss = int(r.stdout.split()[-1]) * 1024  # ru_maxrss is KiB on Linux
    yy, xx = np.mgrid[5000:5256, 7000:7256].astype(np.float64)
    want = 500 + 0.01 * xx + 0.02 * yy  # what the tiles hold, to float32 rounding
    np.testing.assert_allclose(w, want, rtol=0, atol=1e-3)
    print(f"one 256^2 window of {n}^2: traced peak {peak / 2**20:.2f} MiB, RSS delta {rss / 2**20:.1f} MiB")
    assert peak < 8 * 2**20
    assert rss < 16 * 2**20


IMAGE_CASES = {
    # name: (samples, writer): grey 16-bit PNG, RGBA 8-bit PNG (alpha voids), PGM, tiled TIFF, EXR
    "png16": (lambda: (terrain(300, 260, voids=False) - 500).astype(np.uint16), "png"),
    "png_rgba": (lambda: np.dstack([np.full((300, 260), v, np.uint8) for v in (10, 20, 30)]
                                   + [np.where(terrain(300, 260, seed=2) < 0, 0, 255).astype(np.uint8)]), "png"),
    "pgm16": (lambda: (terrain(300, 260, voids=False) - 400).astype(np.uint16), "pgm"),
    "tiff_tiled": (lambda: (terrain(300, 260, voids=False) - 400).astype(np.uint16), "tif"),
    "exr_float": (lambda: terrain(300, 260, voids=False), "exr"),
}


def _write_image(path: Path, a: np.ndarray, kind: str) -> Path:
    import imagecodecs
    import OpenImageIO as oiio

    if kind == "png":
        path.write_bytes(imagecodecs.png_encode(a))
    elif kind == "pgm":
        path.write_bytes(b"P5\n%d %d\n65535\n" % (a.shape[1], a.shape[0]) + a.astype(">u2").tobytes())
    elif kind == "tif":
        tifffile.imwrite(path, a, tile=(64, 64))
    else:
        out = oiio.ImageOutput.create(str(path))
        spec = oiio.ImageSpec(a.shape[1], a.shape[0], 1, "float")
        spec.tile_width = spec.tile_height = 32
        assert out.open(str(path), spec) and out.write_image(a) and out.close()
    return path


@pytest.mark.parametrize("case", sorted(IMAGE_CASES))
def test_image_windows_equal_the_eager_read(tmp_path, case):
    """Heightmap images read by window (scanlines, or tiles for tiled TIFF / EXR) give the eager
    read's values, and pickle as their path and placement, not their samples."""
    from ingest.images import ImageLazyGrid
    from ingest.sources import open_grid

    make, kind = IMAGE_CASES[case]
    p = _write_image(tmp_path / f"h.{kind}", make(), kind)
    place = dict(extent=(7.0, 46.0, 7.1, 46.1), crs=4326, height_scale=0.5)
    want = open_grid(p, **place)
    with open_lazy(p, **place) as img:
        assert isinstance(img, ImageLazyGrid)
        assert (img.crs, img.geotransform, img.header) == (want.crs, want.geotransform, want.header)
        assert img.block_shape == ((64, 64) if kind == "tif" else (32, 32) if kind == "exr" else (1, 260))
        for r0, r1, c0, c1 in windows(*img.shape, img.block_shape, 12, seed=len(case)):
            np.testing.assert_array_equal(img.read_window((r0, r1), (c0, c1)), want.elevation[r0:r1, c0:c1])
        blob = pickle.dumps(img)
        assert len(blob) < 2000
        np.testing.assert_array_equal(pickle.loads(blob).read_window((0, 5), (0, 5)), want.elevation[:5, :5])
    if case == "png_rgba":
        assert np.isnan(want.elevation).any()


@pytest.mark.slow  # a 6000^2 image and a fresh process
def test_image_window_memory_goes_with_the_rows(tmp_path):
    """A 256-row window of a 6000^2 16-bit PGM (69 MiB of samples) grows the peak RSS of a fresh
    process by the window's rows, not the image."""
    a = (np.add.outer(np.arange(6000), np.arange(6000)) % 60000).astype(np.uint16)
    p = _write_image(tmp_path / "big.pgm", a, "pgm")
    del a
    code = ("import resource, sys, numpy as np; from ingest.images import ImageLazyGrid\n"
            "g = ImageLazyGrid(sys.argv[1], extent=(0, 0, 6000, 6000)); before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "w = g.read_window((3000, 3256), (1000, 1256)); assert w[0, 0] == 4000.0, w[0, 0]\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)")
    r = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, check=True,
                       cwd=REPO)
    rss = int(r.stdout.split()[-1]) * 1024
    print(f"one 256-row window of a 6000^2 PGM: peak RSS growth {rss / 2**20:.1f} MiB")
    assert rss < 40 * 2**20


_SEEDS: dict[str, bytes] = {}


def _seed(kind: str, tmp: Path) -> bytes:
    if kind not in _SEEDS:
        opts = {"tiled_lzw_p3": dict(tile=(16, 16), compression="lzw", predictor=3),
                "striped_zstd": dict(rowsperstrip=5, compression="zstd"),
                "bigtiff_deflate_p2": dict(tile=(16, 32), compression="adobe_deflate", predictor=2, bigtiff=True)}[kind]
        dtype = np.int16 if kind.endswith("p2") else np.float32
        p = write_3dep(tmp / f"seed_{kind}.tif", terrain(40, 50, dtype=dtype), nodata=-32768 if dtype == np.int16 else NODATA,
                       **opts)
        _SEEDS[kind] = p.read_bytes()
    return _SEEDS[kind]


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(kind=st.sampled_from(["tiled_lzw_p3", "striped_zstd", "bigtiff_deflate_p2"]), cut=st.floats(0.05, 1.0),
       flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6))
def test_mutated_geotiffs_give_ingest_errors_only(tmp_path_factory, kind, cut, flips):
    """Truncated or byte-flipped files: opening and reading windows raise IngestError or give
    float32 windows of the asked shape, never another exception."""
    d = tmp_path_factory.mktemp("fz")
    data = _seed(kind, d)
    b = bytearray(data[: max(8, int(len(data) * cut))])
    for where, value in flips:
        b[min(len(b) - 1, int(where * len(b)))] = value
    f = d / "m.tif"
    f.write_bytes(bytes(b))
    try:
        with GeoTiffLazyGrid(f) as g:
            rows, cols = g.shape
            for win in (((0, rows), (0, cols)), ((rows // 3, rows), (cols // 2, cols))):
                a = g.read_window(*win)
                assert a.dtype == np.float32 and a.shape == (win[0][1] - win[0][0], win[1][1] - win[1][0])
    except IngestError as exc:
        assert "\n" not in str(exc).strip()


# ---------------------------------------------------------------------------------------------
# USGS DEMs: profiles indexed once, parsed by window

@pytest.mark.parametrize("name", ["San_Fran_North.dem", "San_Fran_North_unblocked.dem", "jacksboro_geo.dem",
                                  "record_1025_crlf.dem"])
@pytest.mark.parametrize("native", [None, False])
def test_usgsdem_windows_equal_the_eager_read(usgsdem_dir, name, native):
    from ingest import usgsdem
    from ingest.usgsdem import UsgsDemLazyGrid

    eager = usgsdem.read(usgsdem_dir / name, native=native)
    with UsgsDemLazyGrid(usgsdem_dir / name, native=native) as g:
        assert g.shape == eager.shape and g.geotransform == eager.geotransform
        assert g.crs == eager.source_crs and g.pixel_is_point
        assert g.header == usgsdem.header_dict(eager)
        assert g.block_shape == (eager.shape[0], 1)  # a profile is a column
        for r0, r1, c0, c1 in windows(*g.shape, (64, 64), 15, seed=len(name)):
            np.testing.assert_array_equal(g.read_window((r0, r1), (c0, c1)), eager.elevation[r0:r1, c0:c1])
        grid = g.read()
        np.testing.assert_array_equal(grid.elevation, eager.elevation)
        assert grid.header == eager.to_grid().header
        clone = pickle.loads(pickle.dumps(g))
        assert len(pickle.dumps(g)) < 1000
        np.testing.assert_array_equal(clone.read_window((0, min(9, g.shape[0])), (0, 9)), eager.elevation[:9, :9])
    assert isinstance(open_lazy(usgsdem_dir / name), UsgsDemLazyGrid)


def test_usgsdem_window_parses_only_its_profiles(usgsdem_dir, tmp_path):
    """A bad post in profile 300 fails the eager read; the lazy grid opens, reads windows of other
    profiles, and a window over profile 300 raises the same one-line error."""
    from ingest import usgsdem
    from ingest.usgsdem import DemFormatError, UsgsDemLazyGrid

    src = usgsdem_dir / "San_Fran_North.dem"
    data = bytearray(src.read_bytes())
    with UsgsDemLazyGrid(src) as g:
        k = int(g._plan.starts[299])
        off = int(g._plan.lay.offsets[k]) + 144 + 6 * 10  # profile 300, post 11
    data[off:off + 6] = b"  12x4"
    bad = tmp_path / "bad.dem"
    bad.write_bytes(bytes(data))
    with pytest.raises(DemFormatError) as eager_err:
        usgsdem.read(bad)
    assert "profile 300 elevation 11" in str(eager_err.value)
    good = usgsdem.read(src)
    with UsgsDemLazyGrid(bad) as g:
        np.testing.assert_array_equal(g.read_window((0, 466), (0, 299)), good.elevation[:, :299])
        np.testing.assert_array_equal(g.read_window((0, 466), (300, 370)), good.elevation[:, 300:])
        with pytest.raises(DemFormatError) as lazy_err:
            g.read_window((100, 120), (290, 310))
    assert str(lazy_err.value) == str(eager_err.value) and "\n" not in str(lazy_err.value)
