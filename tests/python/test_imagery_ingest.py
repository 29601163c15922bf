"""Imagery at its own resolution, ingest side (docs/imagery.md "Tile set", issue 15 item 2).

A 64 x 48 elevation GeoTIFF (16 m posts, UTM 10N / WGS84, near 37 N) and an RGB orthophoto of the
same area at 4 m pixels (4x finer: a sharp checkerboard of 3-pixel squares over a smooth gradient),
both written by GDAL (Debian's python3-gdal, a subprocess: the venv has no GDAL). At 37 N the Web
Mercator ground pixel is 15.3 m at z13 and 3.8 m at z15, so the heights' max zoom Zh is 13 and the
image's Zc is 15 = Zh + 2. Checked: the zooms; the colour-only tiles at Zh+1..Zc; each Zc colour tile
against gdalwarp of the image to EPSG:3857 on that tile's 256 x 256 grid (bilinear, exact
transform); every colour tile at z < Zc as the exact 2 x 2 mean of its children
(``ingest.pyramid.downsample_colour``'s rounding); tilejson/metadata; ``--image-maxzoom`` bounds;
the PMTiles colour archive's max zoom; the server over HTTP; memory that does not follow the
4^(Zc - Zh) tile count.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import DEBIAN_PYTHON, REPO, require

from ingest import pyramid as _pyr
from ingest.pipeline import run_ingest
from ingest.tileset import TileSet, tile_path
from ingest.tiles import ground_resolution, tile_bounds

pytestmark = pytest.mark.gdal

EPSG = 32610  # UTM 10N on WGS84: no datum shift between ours and GDAL's
ORIGIN = (585_279.0, 4_094_043.0)  # north-west corner (m), about 37.0 N, 122.04 W: the data straddles
# the corner of z13 tiles 1318..1319 x 3188..3189, inside one z12 tile (so Zh has 2 x 2 tiles and a
# zoom below, built by the pyramid)
DEM_SHAPE, DEM_PIXEL = (48, 64), 16.0
IMG_SHAPE, IMG_PIXEL = (192, 256), 4.0
ZH, ZC = 13, 15

_WRITE = r"""
import json, sys
import numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
spec = json.loads(sys.argv[1])
a = np.load(spec["npy"])
bands = 1 if a.ndim == 2 else a.shape[2]
kind = gdal.GDT_Float32 if a.dtype == np.float32 else gdal.GDT_Byte
ds = gdal.GetDriverByName("GTiff").Create(spec["out"], a.shape[1], a.shape[0], bands, kind)
ds.SetGeoTransform(spec["gt"])
srs = osr.SpatialReference(); srs.ImportFromEPSG(spec["epsg"])
ds.SetProjection(srs.ExportToWkt())
for b in range(bands):
    ds.GetRasterBand(b + 1).WriteArray(a if a.ndim == 2 else a[..., b])
if bands == 3:
    for b, c in enumerate((gdal.GCI_RedBand, gdal.GCI_GreenBand, gdal.GCI_BlueBand)):
        ds.GetRasterBand(b + 1).SetColorInterpretation(c)
ds.FlushCache()
"""


def _gdal_ready() -> bool:
    if shutil.which("gdalwarp") is None:
        return False
    return subprocess.run([DEBIAN_PYTHON, "-c", "from osgeo import gdal"], capture_output=True).returncode == 0


def _write_geotiff(path: Path, a: np.ndarray, pixel: float) -> Path:
    np.save(path.with_suffix(".npy"), a)
    gt = [ORIGIN[0], pixel, 0.0, ORIGIN[1], 0.0, -pixel]
    subprocess.run([DEBIAN_PYTHON, "-c", _WRITE, json.dumps({"npy": str(path.with_suffix(".npy")), "out": str(path),
                                                              "gt": gt, "epsg": EPSG})], check=True)
    return path


def orthophoto() -> np.ndarray:
    """uint8 (192, 256, 3): a checkerboard of 3 x 3-pixel squares (0 / 255 in red), a west-east
    ramp in green, a north-south ramp in blue: detail at the image's own pixel."""
    r, c = np.mgrid[0:IMG_SHAPE[0], 0:IMG_SHAPE[1]]
    img = np.zeros(IMG_SHAPE + (3,), np.uint8)
    img[..., 0] = np.where(((r // 3) + (c // 3)) % 2 == 0, 255, 0)
    img[..., 1] = (c * 255 // (IMG_SHAPE[1] - 1)).astype(np.uint8)
    img[..., 2] = (r * 255 // (IMG_SHAPE[0] - 1)).astype(np.uint8)
    return img


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    require(_gdal_ready(), "Debian's gdal-bin and python3-gdal are not installed")
    tmp = tmp_path_factory.mktemp("imagery")
    y, x = np.mgrid[0:DEM_SHAPE[0], 0:DEM_SHAPE[1]].astype(np.float32)
    dem = (200 + 30 * np.sin(x / 9.0) * np.cos(y / 7.0)).astype(np.float32)
    return _write_geotiff(tmp / "dem.tif", dem, DEM_PIXEL), _write_geotiff(tmp / "ortho.tif", orthophoto(), IMG_PIXEL)


@pytest.fixture(scope="module")
def tileset(files, tmp_path_factory):
    dem, ortho = files
    out = tmp_path_factory.mktemp("imagery_set") / "set"
    proc = subprocess.run([sys.executable, "-m", "server.cli", "ingest", str(dem), "--image", str(ortho),
                           "--out", str(out), "--executor", "serial"], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return TileSet(out)


def _tiles(ts: TileSet, layer: str) -> set[tuple[int, int, int]]:
    root = ts.folder / layer
    return {(int(p.parts[-3]), int(p.parts[-2]), int(p.stem)) for p in root.glob("*/*/*.png")}


def test_the_image_zoom_is_its_own_and_finer_zooms_are_colour_only(tileset):
    ts = tileset
    assert (ts.maxzoom, ts.color_maxzoom) == (ZH, ZC)
    assert ts.tile_range(ZH) == (1318, 3188, 1319, 3189) and ts.minzoom == ZH - 1
    assert ts.tilejson["color_maxzoom"] == ZC and ts.metadata["colour"]["maxzoom"] == ZC
    assert ts.metadata["colour"]["image"].endswith("ortho.tif")
    heights, colours = _tiles(ts, "height"), _tiles(ts, "color")
    assert max(z for z, _, _ in heights) == ZH and max(z for z, _, _ in colours) == ZC
    for z in range(ts.minzoom, ZC + 1):  # every tile of the range at each zoom, colour to Zc
        x0, y0, x1, y1 = ts.tile_range(z)
        want = {(z, x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)}
        assert {t for t in colours if t[0] == z} == want, z
        assert {t for t in heights if t[0] == z} == (want if z <= ZH else set()), z
    assert ts.metadata["tile_count"] == len(colours)


def _gdalwarp_tile(src: Path, z: int, x: int, y: int, tmp: Path) -> np.ndarray:
    """gdalwarp of the RGB image to tile (z, x, y): float32 (256, 256, 3), NaN outside the image."""
    b = tile_bounds(z, x, y)
    out = tmp / f"gdal_{z}_{x}_{y}.bin"
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-t_srs", "EPSG:3857", "-r", "bilinear", "-et", "0",
                    "-te", repr(b.xmin), repr(b.ymin), repr(b.xmax), repr(b.ymax), "-ts", "256", "256",
                    "-ot", "Float32", "-dstnodata", "-99999", "-of", "ENVI", "-co", "INTERLEAVE=BIP",
                    str(src), str(out)], check=True)
    a = np.fromfile(out, dtype=np.float32).reshape(256, 256, 3)
    a[a == -99999] = np.nan
    return a


def test_finest_colour_tiles_match_gdalwarp(tileset, files, tmp_path):
    """Each Zc tile's opaque pixels against GDAL's bilinear warp of the image (float, 0..255):
    measured mean |diff| 0.21, 99th percentile 0.49, max 0.50 over 53,513 pixels (4 tiles), about
    the rounding of our uint8 alone; tolerance mean < 0.3, p99 < 0.75."""
    ts, (_, ortho) = tileset, files
    x0, y0, x1, y1 = ts.tile_range(ZC)
    diffs = []
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            ours = ts.colour_tile(ZC, x, y)
            ref = _gdalwarp_tile(ortho, ZC, x, y, tmp_path)
            both = (ours[..., 3] == 255) & np.isfinite(ref).all(axis=-1)
            # pixels a half pixel inside GDAL's coverage: edges are decided by the heights' mask
            diffs.append(np.abs(ours[..., :3][both].astype(np.float64) - ref[both]).ravel())
    d = np.concatenate(diffs)
    mean, p99 = float(d.mean()), float(np.percentile(d, 99))
    print(f"Zc={ZC} tiles {(x1 - x0 + 1) * (y1 - y0 + 1)}, {d.size // 3} px: mean |diff| {mean:.3f}, "
          f"p99 {p99:.3f}, max {d.max():.3f}")
    # nearly all of the image's area was compared (its ground area in Zc ground pixels)
    lat = (ts.bounds[1] + ts.bounds[3]) / 2
    area_px = IMG_SHAPE[0] * IMG_SHAPE[1] * (IMG_PIXEL / ground_resolution(ZC, lat)) ** 2
    assert d.size // 3 > 0.97 * area_px, (d.size // 3, area_px)
    assert mean < 0.3 and p99 < 0.75
    # the checkerboard survives at Zc (3-pixel squares of 4 m at 3.8 m pixels): red has both extremes
    red = np.concatenate([ts.colour_tile(ZC, x, y)[..., 0][ts.colour_tile(ZC, x, y)[..., 3] == 255]
                          for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)])
    assert (red < 30).mean() > 0.2 and (red > 225).mean() > 0.2


def test_each_colour_tile_below_zc_is_the_mean_of_its_children(tileset):
    """Exact: downsample_colour (alpha-weighted colour, mean alpha, rounded to nearest) of the four
    children as stored (a child outside the range is transparent), at every zoom minzoom..Zc-1."""
    ts = tileset
    for z in range(ts.minzoom, ZC):
        x0, y0, x1, y1 = ts.tile_range(z)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                kids = {(dx, dy): ts.colour_tile(z + 1, 2 * x + dx, 2 * y + dy) for dy in (0, 1) for dx in (0, 1)}
                want = _pyr.downsample_colour(_pyr.assemble(kids, 256, 0))
                np.testing.assert_array_equal(ts.colour_tile(z, x, y), want, err_msg=f"{z}/{x}/{y}")
    # and the Zh colour is 0 where the heights are void, opaque where they and the image are valid
    x0, y0, x1, y1 = ts.tile_range(ZH)
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            h, c = ts.height_tile(ZH, x, y), ts.colour_tile(ZH, x, y)
            assert (c[..., 3][np.isnan(h)] == 0).all()
            assert (c[..., 3][np.isfinite(h)] > 0).mean() > 0.95


def _box_mean_float64(c: np.ndarray) -> np.ndarray:
    """The 2 x 2 alpha-weighted mean in float64 (the formula ``downsample_colour`` had before its
    integer version): the reference for it."""
    h2, w2, _ = c.shape
    b = c.reshape(h2 // 2, 2, w2 // 2, 2, 4).astype(np.float64)
    a = b[..., 3]
    wsum = a.sum(axis=(1, 3))
    rgb = (b[..., :3] * a[..., None]).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        rgb = np.where(wsum[..., None] > 0, rgb / wsum[..., None], 0.0)
    out = np.empty((h2 // 2, w2 // 2, 4), dtype=np.uint8)
    out[..., :3] = np.clip(np.rint(rgb), 0, 255)
    out[..., 3] = np.clip(np.rint(wsum / 4.0), 0, 255)
    return out


@pytest.mark.parametrize("alpha", ["opaque", "binary", "any", "clear"])
def test_box_mean_equals_the_float64_formula(alpha):
    rng = np.random.default_rng(len(alpha))
    for _ in range(4):
        c = rng.integers(0, 256, (256, 256, 4), dtype=np.uint8)
        if alpha == "opaque":
            c[..., 3] = 255
            c[:8, :8, :3] = [[1], [2], [3], [6], [10], [254], [255], [0]]  # ties: sums 4q + 2
        elif alpha == "binary":
            c[..., 3] = np.where(rng.random((256, 256)) < 0.3, 0, 255)
        elif alpha == "clear":
            c[..., 3] = 0
        np.testing.assert_array_equal(_pyr.downsample_colour(c), _box_mean_float64(c))


def test_image_maxzoom_override_and_its_bounds(files, tmp_path):
    dem, ortho = files
    ts = TileSet(run_ingest([dem], tmp_path / "one", color=ortho, image_maxzoom=ZH + 1, executor="serial"))
    assert (ts.maxzoom, ts.color_maxzoom) == (ZH, ZH + 1)
    assert max(z for z, _, _ in _tiles(ts, "color")) == ZH + 1
    for bad in (ZH - 1, ZH + 7):
        proc = subprocess.run([sys.executable, "-m", "server.cli", "ingest", str(dem), "--image", str(ortho),
                               "--image-maxzoom", str(bad), "--out", str(tmp_path / "bad")],
                              cwd=REPO, capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr
        err = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("[")]  # "[  0.02s ...]": progress
        assert len(err) == 1 and err[0].startswith("heightcast ingest: --image-maxzoom ") and f"{bad} " in err[0] \
            and f"{ZH}..{ZH + 6}" in err[0], proc.stderr
    assert not (tmp_path / "bad").exists()
    # without an image: refused; a coarser image than the heights: today's set (Zc = Zh)
    proc = subprocess.run([sys.executable, "-m", "server.cli", "ingest", str(dem), "--image-maxzoom", "14",
                           "--out", str(tmp_path / "bad")], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 2 and "needs --image" in proc.stderr
    from ingest.tileset import write_png

    write_png(tmp_path / "coarse.png", orthophoto()[::8, ::8])  # 32 x 24 px over the DEM: 32 m pixels
    ts = TileSet(run_ingest([dem], tmp_path / "coarse", color=tmp_path / "coarse.png", executor="serial"))
    assert ts.color_maxzoom == ts.maxzoom == ZH and ts.metadata["colour"]["maxzoom"] == ZH


def test_pmtiles_colour_archive_holds_the_image_zooms(tileset, tmp_path):
    from ingest import pmtiles as P
    from ingest.pmtiles_tileset import archives_to_folder, folder_to_archives, open_tileset

    h, c = folder_to_archives(tileset.folder, tmp_path / "s.pmtiles")
    hr, cr = P.Reader(h), P.Reader(c)
    try:
        assert (hr.header.max_zoom, cr.header.max_zoom) == (ZH, ZC)
        assert cr.metadata["maxzoom"] == ZC and hr.metadata["maxzoom"] == ZH
    finally:
        hr.close()
        cr.close()
    with open_tileset(h) as ts:
        assert ts.color_maxzoom == ZC
        x, y = ts.tile_range(ZC)[:2]
        np.testing.assert_array_equal(ts.colour_tile(ZC, x, y), tileset.colour_tile(ZC, x, y))
    back = archives_to_folder(h, tmp_path / "back")
    for layer in ("height", "color"):
        assert _tiles(TileSet(back), layer) == _tiles(tileset, layer)


def test_the_server_serves_colour_to_zc_and_heights_to_zh(tileset, tmp_path):
    from tests.python.server_harness import ServerProcess

    data = tmp_path / "data"
    shutil.copytree(tileset.folder, data / "samples" / "imagery")
    with ServerProcess(data) as srv, srv.client() as client:
        listing = client.get("/api/datasets").json()
        found = [d for d in listing if d["name"] in ("imagery", tileset.metadata["name"])]
        assert len(found) == 1, listing
        ds = found[0]
        tj = client.get(ds["tilejson_url"]).json()
        assert (tj["maxzoom"], tj["color_maxzoom"]) == (ZH, ZC)
        base = f"/api/datasets/{ds['id']}"
        x, y = tileset.tile_range(ZC)[:2]
        r = client.get(f"{base}/color/{ZC}/{x}/{y}.png")
        assert r.status_code == 200 and r.content == tile_path(tileset.folder, "color", ZC, x, y).read_bytes()
        r = client.get(f"{base}/color/{ZC + 1}/{2 * x}/{2 * y}.png")
        assert r.status_code == 404 and f"stop at zoom {ZC}" in r.json()["detail"]
        hx, hy = tileset.tile_range(ZH + 1)[:2]
        r = client.get(f"{base}/height/{ZH + 1}/{hx}/{hy}.png")
        assert r.status_code == 404 and f"stop at zoom {ZH}" in r.json()["detail"]
        assert client.get(f"{base}/height/{ZH}/{x >> 2}/{y >> 2}.png").status_code == 200


def test_resume_checks_the_refinement_tiles_and_the_option(files, tmp_path):
    """A run interrupted after its blocks (before the pyramid below them) resumes without redoing
    them; a lost Zc colour tile makes its block (one Zh tile here) run again; a changed
    --image-maxzoom is refused naming it."""
    from ingest.journal import ResumeError, work_folder

    dem, ortho = files
    out = tmp_path / "set"

    def stop_at_pyramid(fraction, message):
        if message.startswith("pyramid:"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_ingest([dem], out, color=ortho, executor="serial", progress=stop_at_pyramid)
    work = work_folder(out)
    assert not out.exists() and work.is_dir()
    with pytest.raises(ResumeError, match=r"--image-maxzoom was None, now 14"):
        run_ingest([dem], out, color=ortho, executor="serial", resume=True, image_maxzoom=14)
    lost = next((work / "color" / str(ZC)).glob("*/*.png"))
    lost.unlink()
    log: list[str] = []
    run_ingest([dem], out, color=ortho, executor="serial", resume=True, progress=lambda f, m: log.append(m))
    assert any(m.startswith("resume: 3/4 blocks") and "1 journaled block(s) lost files and run again" in m
               for m in log), log
    assert (out / lost.relative_to(work)).is_file()
    assert TileSet(out).color_maxzoom == ZC


def _peak_mb(dem: Path, ortho: Path, out: Path, zc: int) -> tuple[float, int]:
    tracemalloc.start()
    try:
        ts = TileSet(run_ingest([dem], out, color=ortho, image_maxzoom=zc, executor="serial"))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak / 1e6, len(_tiles(ts, "color"))


def test_memory_does_not_follow_the_zoom_difference(files, tmp_path):
    """Peak traced memory (tracemalloc: numpy's buffers included) of a serial ingest with the
    colour to Zh, Zh+2 and Zh+5. The colour tiles written grow (measured 5 / 13 / 125: the data is
    small against a Zh tile) while the peak stays flat (measured 9.8-10.8 / 10.9 / 11.0 MB): the
    recursion holds at most four child tiles and a mask a zoom. Holding the Zc tiles at once
    would add 256 KB a tile (29 MB for the 112 more at Zh+5 than at Zh+2)."""
    dem, ortho = files
    runs = {zc: _peak_mb(dem, ortho, tmp_path / f"m{zc}", zc) for zc in (ZH, ZH + 2, ZH + 5)}
    print({zc: f"{mb:.1f} MB, {n} colour tiles" for zc, (mb, n) in runs.items()})
    (p0, n0), (p2, n2), (p5, n5) = runs[ZH], runs[ZH + 2], runs[ZH + 5]
    assert n0 < n2 and n5 > 5 * n2
    assert p5 - p0 < 5 * 1.0, runs  # at most ~1 MB a zoom of the recursion (four tiles and a mask)
    assert p5 - p2 < 0.1 * (n5 - n2) * 0.262, runs  # a tenth of the extra tiles' bytes
