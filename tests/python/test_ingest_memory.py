"""Peak memory of a real ``heightcast ingest`` does not grow with the input: 3DEP-like GeoTIFFs
(1/3 arc-second NAD83, 256 x 256 tiles, Deflate + floating-point predictor, GDAL_NODATA) of
4,000^2 and 8,000^2 float32 posts (64 MB and 256 MB of samples), written tile by tile so the
generator is bounded too; the resident set of the ingest process and all its workers is sampled
every 20 ms (psutil) while it runs.

A ``--color`` orthophoto is read by window too: an 8,000^2 RGB tiled GeoTIFF (192 MB of pixels,
768 MB as the float channels the old whole-image read made) draped over a 2,000^2 DEM (colour
tiles one zoom finer than the heights, ``--image-maxzoom``) adds little to the peak
(``test_a_big_colour_geotiff_is_read_by_window``), and the windowed colour reader gives the same
values as reading the image whole.

``python tests/python/test_ingest_memory.py SIDE...`` prints the peaks as JSON (the numbers in the
report come from it); ``... colour`` the colour measurement.
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

if __name__ == "__main__":  # run as a script from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.helpers import REPO
import tifffile

from tests.python.test_geotiff_window import NODATA, THIRD_ARC_SECOND, _geokeys

HEIGHTCAST = Path(sys.executable).with_name("heightcast")
TILE = 256
BOUND_BYTES = 1.5 * 2**30  # issue 14: under 1.5 GB with the default workers on these 2-core machines


def _tile(side: int, ty: int, tx: int, col0: int = 0) -> np.ndarray:
    """One 256 x 256 tile of smooth hills + noise (metres), with a void block in some tiles;
    col0: the file's first column in a row of adjacent files (the hills continue across)."""
    r0, c0 = ty * TILE, tx * TILE + col0
    y, x = np.mgrid[r0:r0 + TILE, c0:c0 + TILE].astype(np.float64)
    z = 900 + 300 * np.sin(x / 397.0) * np.cos(y / 531.0) + 40 * np.sin((x + 2 * y) / 67.0)
    z += np.random.default_rng(ty * 100_003 + tx).normal(0, 0.3, z.shape)
    z = z.astype(np.float32)
    if (ty * 7 + tx) % 23 == 0:
        z[40:90, 100:160] = NODATA
    z[y >= side] = NODATA  # the partial edge tiles' padding (never read)
    z[x >= side + col0] = NODATA
    return z


def write_large_3dep(path: Path, side: int, index: int = 0) -> Path:
    """A side x side float32 3DEP-like GeoTIFF (1/3 arc-second NAD83, north-west corner at
    -123 + index x side/10800 degrees, 38 N: file ``index`` of a west-to-east row of adjacent
    quads), written from a generator of tiles (memory: a tile)."""
    n = -(-side // TILE)
    col0 = index * side
    tiles = (_tile(side, ty, tx, col0) for ty in range(n) for tx in range(n))
    gk = _geokeys(4269)
    tie = (0.0, 0.0, 0.0, -123.0 + col0 * THIRD_ARC_SECOND, 38.0, 0.0)
    extratags = [(33550, "d", 3, (THIRD_ARC_SECOND, THIRD_ARC_SECOND, 0.0), True), (33922, "d", 6, tie, True),
                 (34735, "H", len(gk), gk, True), (42113, "s", 0, str(int(NODATA)), True)]
    tifffile.imwrite(path, tiles, shape=(side, side), dtype=np.float32, tile=(TILE, TILE), bigtiff=side > 16000,
                     compression="adobe_deflate", predictor=3, extratags=extratags, photometric="minisblack",
                     metadata=None)
    return path


COLOUR_SIDE = 8000
COLOUR_DEM_SIDE = 2000
COLOUR_MAXZOOM = 15
"""The 8,000^2 image's colour max zoom in the test: the DEM's (14) + 1 (its own would be 16)."""


def _colour_tile(ty: int, tx: int, side: int) -> np.ndarray:
    """One 256 x 256 RGB tile of the test orthophoto: red rises west to east, green north to
    south, blue a fine stripe pattern (so every image tile differs)."""
    y, x = np.mgrid[ty * TILE:(ty + 1) * TILE, tx * TILE:(tx + 1) * TILE]
    rgb = np.stack([x * 255 // side, y * 255 // side, (x // 7 + y // 5) % 64 * 4], axis=-1)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def write_large_colour(path: Path, side: int, dem_side: int) -> Path:
    """A side x side RGB tiled (256^2, Deflate) GeoTIFF covering exactly the area of
    ``write_large_3dep(..., dem_side)`` (NAD83 degrees, north-west corner -123, 38), written from a
    generator of tiles (memory: a tile)."""
    n = -(-side // TILE)
    px = THIRD_ARC_SECOND * dem_side / side
    gk = _geokeys(4269)
    extratags = [(33550, "d", 3, (px, px, 0.0), True), (33922, "d", 6, (0.0, 0.0, 0.0, -123.0, 38.0, 0.0), True),
                 (34735, "H", len(gk), gk, True)]
    tiles = (_colour_tile(ty, tx, side) for ty in range(n) for tx in range(n))
    tifffile.imwrite(path, tiles, shape=(side, side, 3), dtype=np.uint8, tile=(TILE, TILE), photometric="rgb",
                     compression="adobe_deflate", extratags=extratags, metadata=None)
    return path


def peak_rss(cmd: list[str], interval: float = 0.02) -> tuple[int, int, float]:
    """Run ``cmd``; (exit code, peak bytes of the summed RSS of the process and all its
    descendants, seconds). Children are found afresh at every sample (workers come and go)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ps = psutil.Process(proc.pid)
    peak = 0
    done = threading.Event()

    def sample():
        nonlocal peak
        while not done.is_set():
            total = 0
            try:
                procs = [ps] + ps.children(recursive=True)
            except psutil.NoSuchProcess:
                break
            for p in procs:
                try:
                    total += p.memory_info().rss
                except psutil.NoSuchProcess:
                    pass
            peak = max(peak, total)
            time.sleep(interval)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    _, err = proc.communicate()
    done.set()
    th.join()
    if proc.returncode:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}): {err.decode()[-2000:]}")
    return proc.returncode, peak, time.perf_counter() - t0


def measure(side: int, tmp: Path, executor: str | None = None) -> dict:
    """Generate a side^2 file, ingest it with heightcast, and report peak RSS and the tile count."""
    src = write_large_3dep(tmp / f"dem{side}.tif", side)
    out = tmp / f"set{side}"
    cmd = [str(HEIGHTCAST), "ingest", str(src), "--out", str(out)]
    if executor:
        cmd += ["--executor", executor]
    _, peak, secs = peak_rss(cmd)
    tiles = sum(1 for _ in (out / "height").rglob("*.png"))
    meta = json.loads((out / "metadata.json").read_text())
    src.unlink()
    return {"side": side, "samples_mb": side * side * 4 / 1e6, "peak_rss_mb": peak / 1e6, "seconds": secs,
            "tiles": tiles, "meta": meta}


@pytest.mark.slow
def test_peak_rss_of_heightcast_ingest_does_not_grow_with_the_input(tmp_path):
    small = measure(4000, tmp_path)
    large = measure(8000, tmp_path)
    print(json.dumps({k: {kk: v for kk, v in r.items() if kk != "meta"} for k, r in
                      (("small", small), ("large", large))}))
    # the files were ingested whole: every zoom, heights in range
    assert large["tiles"] > 3 * small["tiles"] > 0
    for r in (small, large):
        assert 500 < r["meta"]["min"] < 600 and 1200 < r["meta"]["max"] < 1300, r["meta"]
        assert r["meta"]["void_count"] > 0
    # 4x the samples (256 MB vs 64 MB): the peak stays under the bound and within 150 MB of the
    # small file's (it was 2.3x the source grid before: about 600 MB more for the large one).
    assert large["peak_rss_mb"] * 1e6 < BOUND_BYTES, large
    assert large["peak_rss_mb"] < small["peak_rss_mb"] + 150, (small, large)


def measure_colour(tmp: Path) -> dict:
    """Peak RSS of ``heightcast ingest`` of a COLOUR_DEM_SIDE^2 DEM with a ramp, with a small
    (1,000^2) and with the COLOUR_SIDE^2 RGB orthophoto of the same area as --color."""
    dem = write_large_3dep(tmp / "dem.tif", COLOUR_DEM_SIDE)
    res: dict = {"colour_side": COLOUR_SIDE, "colour_mb": COLOUR_SIDE ** 2 * 3 / 1e6,
                 "colour_float_mb": COLOUR_SIDE ** 2 * 3 * 4 / 1e6}
    for label, side in (("ramp", 0), ("small_colour", 1000), ("colour", COLOUR_SIDE)):
        out = tmp / f"set-{label}"
        extra = ["--color", str(write_large_colour(tmp / f"ortho{side}.tif", side, COLOUR_DEM_SIDE))] if side else []
        if side == COLOUR_SIDE:  # its own max zoom is the heights' + 2 (1,901 more tiles, ~60 s); + 1 here
            extra += ["--image-maxzoom", str(COLOUR_MAXZOOM)]
        _, peak, secs = peak_rss([str(HEIGHTCAST), "ingest", str(dem), "--out", str(out), *extra])
        res[f"{label}_peak_rss_mb"], res[f"{label}_seconds"] = peak / 1e6, secs
    res["out"] = str(tmp / "set-colour")
    return res


@pytest.mark.slow
def test_a_big_colour_geotiff_is_read_by_window(tmp_path):
    r = measure_colour(tmp_path)
    print(json.dumps(r))
    # The image as float channels is 768 MB (the whole-image read held that and more); read by
    # window, 64x the pixels of the small image add well under the image's own 192 MB of pixels
    # to the peak (measured, 2 workers, load ~14: 385 MB with the 8,000^2 image, 396 MB with the
    # 1,000^2 one; 2,379 MB with the old whole-image reader), and the run stays within the bound.
    assert r["colour_peak_rss_mb"] < r["small_colour_peak_rss_mb"] + 100, r
    assert r["colour_peak_rss_mb"] * 1e6 < BOUND_BYTES, r
    # and the colours are the image's: at max zoom, red rises west to east and green north to south
    from ingest.tileset import TileSet

    ts = TileSet(r["out"])
    assert ts.metadata["colour"]["image"].endswith(f"ortho{COLOUR_SIDE}.tif")
    # 4x the DEM's posts: its own max zoom is two above the heights' (docs/imagery.md; measured
    # without the override, 2 workers: 1,901 colour-only tiles, 299 MB vs 305 MB for the 1,000^2
    # image, about 60 s against 8 s); one above here (--image-maxzoom), to keep the test short,
    # the colour-only tiles built depth first within the same bound
    assert ts.color_maxzoom == ts.maxzoom + 1 == COLOUR_MAXZOOM
    _, c, _ = ts.mosaic(ts.maxzoom)
    valid = c[..., 3] == 255
    assert valid.mean() > 0.3
    rows, cols = np.nonzero(valid)
    west, east = cols < np.percentile(cols, 10), cols > np.percentile(cols, 90)
    north, south = rows < np.percentile(rows, 10), rows > np.percentile(rows, 90)
    red, green = c[rows, cols, 0].astype(float), c[rows, cols, 1].astype(float)
    assert red[west].mean() + 150 < red[east].mean(), (red[west].mean(), red[east].mean())
    assert green[north].mean() + 150 < green[south].mean(), (green[north].mean(), green[south].mean())


def _whole(path: Path) -> np.ndarray:
    """The image read whole as float (OpenImageIO) times 255: what the colour reader reads by window."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    try:
        return inp.read_image("float").astype(np.float32) * np.float32(255.0)
    finally:
        inp.close()


@pytest.mark.parametrize("kind", ["tiled-rgba-tiff", "striped-rgb-geotiff", "grey-png"])
def test_colour_windows_equal_the_whole_image(tmp_path, kind):
    """ColourChannelGrid.read_window gives exactly the whole image's values (alpha 0 -> NaN) for
    tiled and striped TIFFs and a PNG, at windows across tile edges and the image's edge."""
    import pickle

    from ingest.colour_image import colour_grids
    from ingest.geotiff import read as read_geotiff
    from ingest.png import encode_png

    rng = np.random.default_rng(3)
    side = 600
    rgba = rng.integers(0, 256, (side, side, 4), dtype=np.uint8)
    rgba[..., 3] = np.where(rng.random((side, side)) < 0.2, 0, 255)
    gk = _geokeys(4269)
    geo = [(33550, "d", 3, (THIRD_ARC_SECOND, THIRD_ARC_SECOND, 0.0), True),
           (33922, "d", 6, (0.0, 0.0, 0.0, -123.0, 38.0, 0.0), True), (34735, "H", len(gk), gk, True)]
    if kind == "tiled-rgba-tiff":
        path = tmp_path / "c.tif"
        tifffile.imwrite(path, rgba, tile=(128, 128), photometric="rgb", extrasamples=[2], compression="zlib",
                         extratags=geo, metadata=None)
    elif kind == "striped-rgb-geotiff":
        path = tmp_path / "c.tif"
        tifffile.imwrite(path, rgba[..., :3], rowsperstrip=37, photometric="rgb", compression="zlib",
                         extratags=geo, metadata=None)
    else:
        path = tmp_path / "c.png"
        path.write_bytes(encode_png(rgba[..., :1]))
    dem = read_geotiff(write_large_3dep(tmp_path / "dem.tif", 512))
    chans = colour_grids(path, dem)
    whole = _whole(path)
    nch = whole.shape[2]
    assert len(chans) == (1 if nch <= 2 else 3)
    assert chans[0].header["georeferenced"] == (kind != "grey-png")
    for ci, ch in enumerate(chans):
        want = whole[..., ci]
        if nch in (2, 4):
            want = np.where(whole[..., -1] > 0, want, np.nan)
        ch = pickle.loads(pickle.dumps(ch)) if ci == 1 else ch  # a worker's copy reads the same
        for rows, cols in (((0, side), (0, side)), ((100, 300), (120, 517)), ((590, 600), (0, 13))):
            got = ch.read_window(rows, cols)
            np.testing.assert_array_equal(got, want[rows[0]:rows[1], cols[0]:cols[1]])


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:] == ["colour"]:
        with tempfile.TemporaryDirectory() as d:
            r = measure_colour(Path(d))
            print(json.dumps(r), flush=True)
        sys.exit(0)
    with tempfile.TemporaryDirectory() as d:
        for s in sys.argv[1:] or ["4000", "8000"]:
            r = measure(int(s), Path(d))
            r.pop("meta")
            print(json.dumps(r), flush=True)
