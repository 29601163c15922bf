"""Mosaics of several GeoTIFFs against gdalwarp's mosaic of the same files (issue 14, item 3).

The pieces are real data: the shared San Francisco North quad (NAD27 / UTM 10, 30 m) cut and
reprojected by Debian's GDAL (the system python's ``osgeo``) into float32 GeoTIFFs (tiled Deflate
with the float predictor, LZW strips, plain strips; nodata -999999; EPSG codes in the GeoKeys, as
3DEP files have them):

- ``adjacent``: west and east halves of the quad, cut on its own grid (a shared pixel edge);
- ``overlap``: two pieces sharing 70 columns, the second raised by 100 m, so the rule shows;
- ``two_utm_zones``: the west piece in UTM 10, its neighbour reprojected to UTM zone 11;
- ``nad27_nad83``: the west piece in NAD27 / UTM 10 (EPSG:26710), its neighbour in NAD83 / UTM 10
  (EPSG:26910); ``nad27_nad83_geographic``: the same in NAD27 and NAD83 degrees (4267, 4269, 1");
  ``utm_beside_geographic``: NAD27 / UTM 10 metres beside NAD83 degrees;
- ``voids``: a nodata hole punched in the first (winning) piece where the second (UTM 11, +100 m)
  covers it.

Each set is ingested (``run_ingest``) and its finest zoom decoded, and gdalwarp warps the same
files to EPSG:3857 on exactly that zoom's tile grid (``tests.helpers.gdalwarp_tile_grid``:
``-r bilinear -et 0``, each file's datum pinned to the shift ingest uses, as in
test_parity_gdalwarp). Ours: the first valid source wins; gdalwarp: the later file wins, so it is
given the files in reverse order. Pass: the void masks agree except within a pixel of a
void/coverage border (those disagreements counted and bounded), the heights agree within the
single-file parity tolerance (p95 of |dz| under 0.5 m) and almost no pixel is off by more than
1 m (a pixel taken from the wrong source is off by up to 100 m here), the overlap takes the first
piece, and every pixel of the hole is filled from the other piece.

The folder and glob inputs of ``heightcast ingest`` are checked on the same pieces: the folder's
files are taken in name order (the same tiles as ``run_ingest`` of the files in that order), and
a pattern that matches nothing is one line naming it, exit 2.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tifffile

from tests.helpers import DEBIAN_PYTHON, REPO, gdalwarp_tile_grid, pinned_srs, require
from ingest.pipeline import run_ingest
from ingest.tileset import TileSet

pytestmark = pytest.mark.gdal

NODATA = -999999.0
P95_TOLERANCE_M = 0.5  # test_parity_gdalwarp's single-file tolerance
OFF_TOLERANCE_M = 1.0
OFF_FRACTION = 1e-4  # of the pixels valid in both
RIM_FRACTION = 0.01  # of the pixels within a pixel of a void/coverage border
ROWS = (40, 360)  # the quad's rows used (keeps the run short; its own edge voids stay in)
DEFLATE = ["TILED=YES", "BLOCKXSIZE=128", "BLOCKYSIZE=128", "COMPRESS=DEFLATE", "PREDICTOR=3"]
LZW = ["COMPRESS=LZW", "PREDICTOR=2"]

# Each piece: a window of the quad (first column, columns), its EPSG code, and optionally a
# reprojection (resolution in the target's units), a height offset (metres) and a hole (columns
# and rows of the piece's own grid set to nodata).
ARC_SECOND = 1.0 / 3600.0
PIECES = {
    "adj_w": dict(cols=(0, 185), epsg=26710, co=DEFLATE),
    "adj_e": dict(cols=(185, 185), epsg=26710, co=LZW),
    "ovl_w": dict(cols=(0, 220), epsg=26710, co=DEFLATE),
    "ovl_e": dict(cols=(150, 220), epsg=26710, co=LZW, offset=100.0),
    "w10": dict(cols=(0, 190), epsg=26710, co=DEFLATE),
    "e11": dict(cols=(180, 190), epsg=26711, warp=30.0, co=LZW),
    "e83": dict(cols=(180, 190), epsg=26910, warp=30.0, co=[]),
    "w27geo": dict(cols=(0, 190), epsg=4267, warp=ARC_SECOND, co=DEFLATE),
    "e83geo": dict(cols=(180, 190), epsg=4269, warp=ARC_SECOND, co=LZW),
    "void_a": dict(cols=(0, 250), epsg=26710, co=DEFLATE, hole=(170, 240, 100, 240)),
    "void_a_whole": dict(cols=(0, 250), epsg=26710, co=DEFLATE),  # the same without its hole (reference only)
    "void_b": dict(cols=(120, 250), epsg=26711, warp=30.0, co=LZW, offset=100.0),
}
CASES = {
    "adjacent": ["adj_w", "adj_e"],
    "overlap": ["ovl_w", "ovl_e"],
    "two_utm_zones": ["w10", "e11"],
    "nad27_nad83": ["w10", "e83"],
    "nad27_nad83_geographic": ["w27geo", "e83geo"],
    "utm_beside_geographic": ["w10", "e83geo"],
    "voids": ["void_a", "void_b"],
}

# Runs in Debian's python with its GDAL: cut (and warp) the quad into the pieces of a JSON spec.
_BUILD = r"""
import json, sys
import numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
spec = json.loads(sys.argv[1])
src = gdal.Open(spec["src"])
src_nodata = src.GetRasterBand(1).GetNoDataValue()
for p in spec["pieces"]:
    cut = gdal.Translate("", src, format="VRT", srcWin=p["srcwin"], outputSRS=spec["src_srs"])
    if p["t_srs"]:
        ds = gdal.Warp("", cut, format="MEM", srcSRS=spec["src_srs"], dstSRS=p["t_srs"], xRes=p["res"],
                       yRes=p["res"], resampleAlg="bilinear", errorThreshold=0, outputType=gdal.GDT_Float32,
                       srcNodata=src_nodata, dstNodata=spec["nodata"])
        a = ds.GetRasterBand(1).ReadAsArray().astype(np.float32)
        gt = ds.GetGeoTransform()
    else:
        a = cut.GetRasterBand(1).ReadAsArray().astype(np.float32)
        a[a == src_nodata] = spec["nodata"]
        gt = cut.GetGeoTransform()
    a[a != spec["nodata"]] += p["offset"]
    if p["hole"]:
        c0, c1, r0, r1 = p["hole"]
        a[r0:r1, c0:c1] = spec["nodata"]
    out = gdal.GetDriverByName("GTiff").Create(p["out"], a.shape[1], a.shape[0], 1, gdal.GDT_Float32,
                                               options=p["co"])
    out.SetGeoTransform(gt)
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(p["epsg"])
    out.SetProjection(srs.ExportToWkt())
    out.SetMetadataItem("AREA_OR_POINT", "Area")
    band = out.GetRasterBand(1)
    band.SetNoDataValue(spec["nodata"])
    band.WriteArray(a)
    out = None
"""


def _gdal_ready() -> bool:
    if shutil.which("gdalwarp") is None or shutil.which("gdal_translate") is None:
        return False
    return subprocess.run([DEBIAN_PYTHON, "-c", "from osgeo import gdal"], capture_output=True).returncode == 0


@pytest.fixture(scope="module")
def pieces(usgsdem_dir, tmp_path_factory) -> dict[str, Path]:
    """Every piece of ``PIECES`` as a GeoTIFF made by GDAL from San Francisco North."""
    require(_gdal_ready(), "Debian's gdal-bin and python3-gdal are not installed")
    folder = tmp_path_factory.mktemp("pieces")
    r0, r1 = ROWS
    spec = {"src": str(usgsdem_dir / "San_Fran_North.dem"), "src_srs": pinned_srs(26710), "nodata": NODATA,
            "pieces": [{"out": str(folder / f"{name}.tif"), "srcwin": [p["cols"][0], r0, p["cols"][1], r1 - r0],
                        "t_srs": pinned_srs(p["epsg"]) if "warp" in p else None, "res": p.get("warp"),
                        "epsg": p["epsg"], "co": p["co"], "offset": p.get("offset", 0.0), "hole": p.get("hole")}
                       for name, p in PIECES.items()]}
    subprocess.run([DEBIAN_PYTHON, "-c", _BUILD, json.dumps(spec)], check=True)
    return {name: folder / f"{name}.tif" for name in PIECES}


def _gdal(pieces, names, ts: TileSet, tmp: Path) -> np.ndarray:
    """gdalwarp's mosaic of the named pieces, first wins (so given to gdalwarp last first), on the
    finest zoom's tile grid of ``ts``."""
    z = ts.maxzoom
    srcs = [(pieces[n], pinned_srs(PIECES[n]["epsg"])) for n in reversed(names)]
    return gdalwarp_tile_grid(srcs, z, ts.tile_range(z), tmp, srcnodata=NODATA)


def _near_border(valid: np.ndarray) -> np.ndarray:
    """Pixels within one pixel (8-neighbourhood) of a void/valid border of ``valid``."""
    def grow(m):
        p = np.pad(m, 1)
        h, w = m.shape
        return np.logical_or.reduce([p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    return grow(valid) & grow(~valid)


def _compare(ours: np.ndarray, ref: np.ndarray, label: str) -> dict:
    """Void masks and heights of ours against gdalwarp's; asserts the module's pass rule."""
    fo, fr = np.isfinite(ours), np.isfinite(ref)
    rim = _near_border(fr)
    differ = fo != fr
    both = fo & fr
    dz = np.abs(ours[both] - ref[both])
    stats = dict(valid_ours=int(fo.sum()), valid_gdal=int(fr.sum()), mask_differ_rim=int((differ & rim).sum()),
                 mask_differ_elsewhere=int((differ & ~rim).sum()), rim=int(rim.sum()),
                 p95=float(np.percentile(dz, 95)), max=float(dz.max()), mean=float(dz.mean()),
                 off=int((dz > OFF_TOLERANCE_M).sum()))
    print(f"{label}: {stats}")
    assert fr.sum() > 100_000, stats  # the mosaic is not (nearly) empty
    assert stats["mask_differ_elsewhere"] == 0, stats
    assert stats["mask_differ_rim"] <= RIM_FRACTION * stats["rim"], stats
    assert stats["p95"] < P95_TOLERANCE_M, stats
    assert stats["off"] <= OFF_FRACTION * both.sum(), stats
    return stats


def _ingest(files, out: Path) -> tuple[TileSet, np.ndarray]:
    ts = TileSet(run_ingest(list(files), out, executor="serial"))
    return ts, ts.mosaic(ts.maxzoom)[0]


@pytest.mark.parametrize("case", list(CASES))
def test_mosaic_matches_gdalwarp(pieces, tmp_path, case):
    names = CASES[case]
    ts, ours = _ingest([pieces[n] for n in names], tmp_path / "set")
    assert ts.maxzoom == 13  # 30 m posts at 37.8 N
    _compare(ours, _gdal(pieces, names, ts, tmp_path / "gdal"), case)


def test_overlap_takes_the_first_file(pieces, tmp_path):
    """Where the pieces overlap, the heights are the first piece's, not the second's (100 m higher)."""
    ts, ours = _ingest([pieces["ovl_w"], pieces["ovl_e"]], tmp_path / "set")
    first = _gdal(pieces, ["ovl_w"], ts, tmp_path / "w")
    second = _gdal(pieces, ["ovl_e"], ts, tmp_path / "e")
    both = np.isfinite(first) & np.isfinite(second)
    assert both.sum() > 20_000  # 70 columns of 30 m posts
    assert np.isfinite(ours[both]).all()
    assert np.percentile(np.abs(ours[both] - first[both]), 95) < P95_TOLERANCE_M
    assert (np.abs(ours[both] - second[both]) > 50.0).all()
    # the other order: the second piece wins there
    _, swapped = _ingest([pieces["ovl_e"], pieces["ovl_w"]], tmp_path / "swapped")
    assert (np.abs(swapped[both] - second[both]) < OFF_TOLERANCE_M).mean() > 0.999


def test_hole_is_filled_from_the_other_file(pieces, tmp_path):
    """Every pixel of the nodata hole in the first piece takes the second piece's height (UTM 11, +100 m)."""
    ts, ours = _ingest([pieces["void_a"], pieces["void_b"]], tmp_path / "set")
    holed = _gdal(pieces, ["void_a"], ts, tmp_path / "a")
    whole = _gdal(pieces, ["void_a_whole"], ts, tmp_path / "a_whole")
    other = _gdal(pieces, ["void_b"], ts, tmp_path / "b")
    hole = np.isfinite(whole) & ~np.isfinite(holed)
    assert hole.sum() > 30_000  # 70 x 140 posts of 30 m in 15 m pixels
    assert np.isfinite(other[hole]).all()  # the second piece covers the hole (the test's premise)
    assert np.isfinite(ours[hole]).all()
    dz = np.abs(ours[hole] - other[hole])
    assert np.percentile(dz, 95) < P95_TOLERANCE_M and (dz > OFF_TOLERANCE_M).mean() <= OFF_FRACTION
    # and outside the hole the first piece still wins over the second
    first = np.isfinite(holed) & np.isfinite(other) & ~_near_border(np.isfinite(holed))
    assert (np.abs(ours[first] - holed[first]) < OFF_TOLERANCE_M).all()


def _heightcast(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, cwd=REPO,
                          timeout=300)


def test_folder_and_glob_inputs_take_files_in_name_order(pieces, tmp_path):
    """``heightcast ingest DIR`` and ``heightcast ingest 'DIR/[ab]_*.tif'``: the folder's elevation
    files by name (other files, TIFFs without GeoTIFF keys and hidden files left out), the same
    tiles as the files given in that order."""
    folder = tmp_path / "quads"
    folder.mkdir()
    # names sort the second piece first: it must win the overlap
    shutil.copy(pieces["ovl_e"], folder / "a_east.tif")
    shutil.copy(pieces["ovl_w"], folder / "b_west.tif")
    (folder / "README.txt").write_text("not an elevation file\n")
    # TIFFs without GeoTIFF keys (an overview, a mask): one the file's head shows, one whose tags
    # lie past the head (one row a strip), so its keys must be read to leave it out
    tifffile.imwrite(folder / "b_west.tif.msk", np.zeros((64, 64), np.uint8))
    tifffile.imwrite(folder / "c_overview.tif", np.zeros((2000, 8), np.float32), rowsperstrip=1)
    (folder / ".hidden.tif").write_bytes(pieces["ovl_w"].read_bytes())
    _, expected = _ingest([folder / "a_east.tif", folder / "b_west.tif"], tmp_path / "expected")
    _, wrong_order = _ingest([folder / "b_west.tif", folder / "a_east.tif"], tmp_path / "wrong")
    assert not np.array_equal(expected, wrong_order, equal_nan=True)
    for i, arg in enumerate([str(folder), str(folder / "[ab]_*.tif")]):
        out = tmp_path / f"cli{i}"
        r = _heightcast("ingest", arg, "--out", str(out), "--executor", "serial")
        assert r.returncode == 0, r.stderr
        ts = TileSet(out)
        assert json.loads((out / "metadata.json").read_text())["source"] == ["a_east.tif", "b_west.tif"]
        np.testing.assert_array_equal(ts.mosaic(ts.maxzoom)[0], expected)


def test_glob_without_match_and_empty_folder_are_one_line_errors(tmp_path):
    pattern = str(tmp_path / "nowhere" / "*.tif")
    r = _heightcast("ingest", pattern, "--out", str(tmp_path / "x"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"heightcast ingest: no file matches {pattern!r}"]
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no elevations here\n")
    r = _heightcast("ingest", str(empty), "--out", str(tmp_path / "y"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"heightcast ingest: folder {empty} holds no USGS DEM or GeoTIFF file"]
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
