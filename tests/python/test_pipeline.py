"""run_ingest end to end on real grids: zooms, every tile present, lower zooms averaged from the
level below, metadata, mosaics of adjacent grids, colour images, atomic output, bad input."""
from __future__ import annotations

import shutil
import subprocess
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ingest.colour import ColourError
from ingest.errors import IngestError
from ingest.grid import Grid
from ingest.pipeline import _block_mercator, _window, run_ingest
from ingest.pyramid import downsample_heights
from ingest.reproject import warp_tile
from ingest.samples import jacksboro_grid
from ingest.tiles import lonlat_to_mercator, tile_for_lonlat, tiles_in_range
from ingest.tileset import TileSet, read_png, tile_path, write_png
from ingest.usgsdem import read
from tests.helpers import require


@pytest.fixture(scope="module")
def jacksboro_set(tmp_path_factory):
    events = []
    out = run_ingest([jacksboro_grid()], tmp_path_factory.mktemp("jb") / "jacksboro",
                     progress=lambda f, m: events.append((f, m)))  # default: local process pool
    return out, events


def test_zooms_and_every_tile_of_the_range_exist(jacksboro_set):
    out, _ = jacksboro_set
    ts = TileSet(out)
    assert (ts.minzoom, ts.maxzoom) == (5, 11)  # 3" at 36.6 N -> z11; one tile holds it at z5
    for z in range(ts.minzoom, ts.maxzoom + 1):
        for t in tiles_in_range(ts.tile_range(z), z):
            for layer in ("height", "color"):
                assert tile_path(out, layer, z, t.x, t.y).is_file(), (layer, t)
    assert not list(out.parent.glob(".*staging*"))


def test_lower_zoom_is_the_nan_aware_average_of_the_level_below(jacksboro_set):
    ts = TileSet(jacksboro_set[0])
    for z in (ts.maxzoom - 1, ts.maxzoom - 3):  # one built inside a block task, one in the caller
        fine, _, fb = ts.mosaic(z + 1)
        coarse, _, cb = ts.mosaic(z)
        # Cut the fine mosaic to the coarse one's footprint (ranges nest), then average.
        fx0, fy0, _, _ = ts.tile_range(z + 1)
        cx0, cy0, cx1, cy1 = ts.tile_range(z)
        ox, oy = (2 * cx0 - fx0) * 256, (2 * cy0 - fy0) * 256
        want_rows, want_cols = coarse.shape[0] * 2, coarse.shape[1] * 2
        pad = np.full((want_rows, want_cols), np.nan, np.float32)
        sub = fine[max(oy, 0):oy + want_rows, max(ox, 0):ox + want_cols]
        pad[max(-oy, 0):max(-oy, 0) + sub.shape[0], max(-ox, 0):max(-ox, 0) + sub.shape[1]] = sub
        expect = downsample_heights(pad)
        np.testing.assert_array_equal(np.isnan(coarse), np.isnan(expect))
        assert np.nanmax(np.abs(coarse - expect)) <= 2 / 256  # Terrarium steps at both levels


def test_metadata_and_progress(jacksboro_set):
    out, events = jacksboro_set
    md = TileSet(out).metadata
    assert md["source"] == ["jacksboro_fault_dem.npz"] and md["datum"] == "NAD27"
    assert md["min"] == 236.0 and md["max"] == 1076.0 and md["void_count"] == 0
    assert md["vertical_units"] == "metre" and md["spacing_units"] == "degree"
    assert md["spacing"] == pytest.approx([1 / 1200, 1 / 1200]) and md["time_s"] > 0
    assert md["crs"]["system"] == "geographic" and md["crs"]["datum"] == "NAD27" and md["crs"]["units"] == "degree"
    assert "3-parameter" in md["datum_shift"] and "NAD83 taken as WGS84" in md["datum_shift"]
    fractions = [f for f, _ in events]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any(m.startswith("tiles: ") for _, m in events)


def test_decoded_max_zoom_keeps_source_range(jacksboro_set):
    h, c, _ = TileSet(jacksboro_set[0]).mosaic(11)
    assert 236.0 - 0.01 <= np.nanmin(h) and np.nanmax(h) <= 1076.0 + 0.01
    assert ((c[..., 3] == 0) == np.isnan(h)).all()


def _split(grid: Grid, col: int) -> list[Grid]:
    """Two adjacent "quads" sharing the posts of column ``col`` (as real neighbouring quads do)."""
    gt = grid.geotransform
    west = replace(grid, elevation=np.ascontiguousarray(grid.elevation[:, :col + 1]))
    east = replace(grid, elevation=np.ascontiguousarray(grid.elevation[:, col:]),
                   geotransform=(gt[0] + col * gt[1],) + tuple(gt[1:]))
    return [west, east]


def test_adjacent_grids_mosaic_like_the_whole(usgsdem_dir, tmp_path):
    whole = read(usgsdem_dir / "San_Fran_North.dem").to_grid()
    one = TileSet(run_ingest([whole], tmp_path / "one", executor="threads:2"))
    two = TileSet(run_ingest(_split(whole, 185), tmp_path / "two", executor="threads:2"))
    assert two.tilejson["bounds"] == pytest.approx(one.tilejson["bounds"], abs=1e-9)
    a, _, _ = one.mosaic(13)
    b, _, _ = two.mosaic(13)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    # Identical except in the half-post strip beyond the shared column, where the west grid's
    # edge rule (GDAL's: renormalise over the neighbours inside) decides.
    diff = np.abs(a - b)[np.isfinite(a)]
    assert np.percentile(diff, 99) < 0.01 and (diff > 0.01).mean() < 0.01
    assert len(two.metadata["source"]) == 2


def test_colour_image_replaces_the_ramp(tmp_path):
    g = jacksboro_grid()
    img = np.zeros((100, 120, 3), np.uint8)
    img[:, :60] = (255, 0, 0)
    img[:, 60:] = (0, 0, 255)
    write_png(tmp_path / "ortho.png", img)
    ts = TileSet(run_ingest([g], tmp_path / "set", color=tmp_path / "ortho.png", executor="threads:2"))
    _, c, (xmin, _, xmax, _) = ts.mosaic(ts.maxzoom)
    w, _, e, _ = ts.tilejson["bounds"]
    mid, _ = lonlat_to_mercator((w + e) / 2, 36.6)
    colcut = int((float(mid) - xmin) / (xmax - xmin) * c.shape[1])
    valid = c[..., 3] == 255
    left = c[:, : colcut - 8][valid[:, : colcut - 8]]
    right = c[:, colcut + 8:][valid[:, colcut + 8:]]
    assert (left[:, 0] > 200).all() and (left[:, 2] < 50).all()
    assert (right[:, 2] > 200).all() and (right[:, 0] < 50).all()
    assert ts.metadata["colour"]["image"].endswith("ortho.png")
    # lower zooms average the image colour, still red in the west
    _, c5, _ = ts.mosaic(ts.minzoom)
    px = c5[c5[..., 3] > 0]
    assert len(px) and px[:, 0].max() > 200


class _FailingExecutor(Executor):
    """Runs tasks on threads but fails the second: a crash in the middle of writing tiles."""

    def __init__(self):
        self.inner = ThreadPoolExecutor(1)
        self.n = 0

    def submit(self, fn, *args, **kwargs) -> Future:
        self.n += 1
        if self.n == 2:
            f: Future = Future()
            f.set_exception(RuntimeError("worker died"))
            return f
        return self.inner.submit(fn, *args, **kwargs)


def test_a_crash_leaves_no_half_tile_set(usgsdem_dir, tmp_path):
    g = read(usgsdem_dir / "San_Fran_North.dem").to_grid()
    with pytest.raises(RuntimeError, match="worker died"):
        run_ingest([g], tmp_path / "set", executor=_FailingExecutor())
    assert list(tmp_path.iterdir()) == []


def test_bad_input_is_an_ingest_error(tmp_path):
    g = jacksboro_grid()
    with pytest.raises(ColourError, match="'rainbow'"):
        run_ingest([g], tmp_path / "a", ramp="rainbow")
    with pytest.raises(IngestError, match="not found: .*nope.dem"):
        run_ingest([tmp_path / "nope.dem"], tmp_path / "b")
    void = replace(g, elevation=np.full((4, 4), np.nan, np.float32))
    with pytest.raises(IngestError, match="no valid elevations"):
        run_ingest([void], tmp_path / "c")
    with pytest.raises(IngestError, match="no input"):
        run_ingest([], tmp_path / "d")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_tasks_get_only_the_source_window_they_need(usgsdem_dir):
    """Memory bound: a block task carries a window of the grid, and warping the window gives
    the same tile as warping the whole grid."""
    g = read(usgsdem_dir / "San_Fran_North.dem").to_grid()
    t = tile_for_lonlat(-122.45, 37.78, 15)
    bx, by = t.x >> 2, t.y >> 2
    w = _window(g, _block_mercator(15, 2, bx, by))
    # The block is 4 x 256 z15 pixels = ~3.82 km on the ground at 37.78 N = ~127 posts of 30 m
    # (a little more across the UTM grid's rotation), plus a 2-post margin each side.
    assert w is not None and max(w.shape) <= 140 and min(w.shape) >= 125, w.shape
    for dx, dy in [(0, 0), (3, 3), (1, 2)]:
        full = warp_tile([g], 15, 4 * bx + dx, 4 * by + dy)
        part = warp_tile([w], 15, 4 * bx + dx, 4 * by + dy)
        np.testing.assert_array_equal(np.isnan(full), np.isnan(part))
        np.testing.assert_array_equal(full[np.isfinite(full)], part[np.isfinite(part)])
    far = _window(g, _block_mercator(15, 2, 0, 0))  # a block on the other side of the world
    assert far is None or far.elevation.size < 0.2 * g.elevation.size


def test_tiles_with_voids_are_rgba_and_full_tiles_rgb(jacksboro_set):
    out, _ = jacksboro_set
    ts = TileSet(out)
    seen = set()
    for t in tiles_in_range(ts.tile_range(ts.maxzoom), ts.maxzoom):
        px = read_png(tile_path(out, "height", t.z, t.x, t.y))
        h = ts.height_tile(t.z, t.x, t.y)
        seen.add(px.shape[2])
        assert (px.shape[2] == 4) == bool(np.isnan(h).any())
        if px.shape[2] == 4:
            assert (px[np.isnan(h)] == 0).all()  # void: RGBA (0, 0, 0, 0)
    assert seen == {3, 4}


@pytest.mark.gdal
def test_colour_geotiff_uses_its_own_georeference(tmp_path):
    """An orthophoto GeoTIFF covering only the western half of the DEM colours that half; the
    rest of the colour tiles is transparent."""
    require(shutil.which("gdal_translate") is not None, "gdal_translate (Debian gdal-bin) not installed")
    g = jacksboro_grid()
    w, n = g.geotransform[0], g.geotransform[3]
    e = w + g.shape[1] * g.geotransform[1]
    s = n + g.shape[0] * g.geotransform[5]
    mid = (w + e) / 2
    img = np.zeros((50, 60, 3), np.uint8)
    img[...] = (20, 200, 40)
    write_png(tmp_path / "o.png", img)
    subprocess.run(["gdal_translate", "-q", "-of", "GTiff", "-a_srs", "EPSG:4267", "-a_ullr", repr(w), repr(n),
                    repr(mid), repr(s), str(tmp_path / "o.png"), str(tmp_path / "o.tif")], check=True)
    ts = TileSet(run_ingest([g], tmp_path / "set", color=tmp_path / "o.tif", executor="threads:2"))
    _, c, (xmin, _, xmax, _) = ts.mosaic(ts.maxzoom)
    mx, _ = lonlat_to_mercator(mid, 36.6)
    cut = int((float(mx) - xmin) / (xmax - xmin) * c.shape[1])
    west = c[:, : cut - 8]
    east = c[:, cut + 8:]
    assert (west[west[..., 3] == 255][:, :3] == (20, 200, 40)).all() and (west[..., 3] == 255).sum() > 1000
    assert (east[..., 3] == 0).all()


def test_file_inputs_equal_grid_inputs_and_tasks_read_their_windows(usgsdem_dir, tmp_path):
    """A file path goes in lazily (each task reads its own window of the DEM) and gives the same
    tiles, metadata and ranges as the DEM read whole first; no scratch is left in the set."""
    src = usgsdem_dir / "San_Fran_North.dem"
    lazy = TileSet(run_ingest([src], tmp_path / "lazy", executor="processes:2"))
    eager = TileSet(run_ingest([read(src).to_grid()], tmp_path / "eager", executor="threads:2"))
    assert lazy.tilejson == eager.tilejson
    for key in ("min", "max", "void_count", "shape", "bounds", "tile_count", "spacing"):
        assert lazy.metadata[key] == eager.metadata[key], key
    for z in range(eager.minzoom, eager.maxzoom + 1):
        a, ca, _ = lazy.mosaic(z)
        b, cb, _ = eager.mosaic(z)
        np.testing.assert_array_equal(a, b, err_msg=f"z{z}")
        np.testing.assert_array_equal(ca, cb, err_msg=f"z{z}")
    assert (tmp_path / "lazy" / "ranges.json").read_bytes() == (tmp_path / "eager" / "ranges.json").read_bytes()
    assert not (tmp_path / "lazy" / ".lowest").exists()


def test_lower_zooms_from_hold_a_few_tiles_not_a_zoom():
    """32 x 32 tiles at z6 (256 MB of float32 if held at once) folded to z1: each loaded once, and
    the traced peak stays at a few tiles per level (the old whole-zoom dict held 64 MB at z5)."""
    import tracemalloc

    from ingest.pyramid import lower_zooms_from
    from ingest.tiles import tile_bounds_lonlat

    w, _, _, n = tile_bounds_lonlat(6, 0, 0)
    _, s, e, _ = tile_bounds_lonlat(6, 31, 31)
    loads: list[tuple[int, int]] = []

    def load(x, y):
        loads.append((x, y))
        return np.full((256, 256), float(x + 100 * y), np.float32), None

    tracemalloc.start()
    try:
        seen = {}
        for z, x, y, h, _ in lower_zooms_from(load, (w, s, e, n), 5, 1, colour=False):
            if z == 5:
                seen[(x, y)] = (float(h[0, 0]), float(h[-1, -1]))  # NW and SE quarters: two children
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sorted(loads) == [(x, y) for x in range(32) for y in range(32)]
    assert len(seen) == 256 and seen[(3, 5)] == (6 + 100 * 10, 7 + 100 * 11)
    assert peak < 12e6, peak
