"""ingest.synthetic: big tile sets written straight as tiles, read back with ingest's own reader."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ingest import colour as _colour
from ingest import synthetic as S
from ingest.crs import SourceCRS
from ingest.grid import Grid
from ingest.pyramid import downsample_heights
from ingest.tiles import TILE_SIZE, tile_bounds_lonlat
from ingest.tileset import COLOR_DIR, HEIGHT_DIR, TileSet, make_metadata, make_tilejson, tile_path
from tests.helpers import REPO as ROOT

SIDE = 1024  # 4 x 4 tiles at z17, z15..z17: 21 tiles
TERRARIUM_STEP = 1.0 / 256.0  # metres
F32 = 2e-4  # float32 rounding of heights near 2 km, metres


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, S.Terrain]:
    out = tmp_path_factory.mktemp("syn") / "syn1024"
    S.write_synthetic(out, SIDE, seed=3)
    return out, S.make_terrain(SIDE, seed=3)


def test_opens_with_the_tileset_reader_as_ingest_writes_it(small):
    out, terrain = small
    ts = TileSet(out)
    assert (ts.minzoom, ts.maxzoom) == (15, 17) == (terrain.minzoom, terrain.maxzoom)
    assert ts.tilejson == make_tilejson(out.name, ts.bounds, 15, 17, description=ts.tilejson["description"])
    grid = Grid(np.zeros((2, 2), np.float32), (0, 1, 0, 0, 0, -1), SourceCRS("webmercator"), False, "x")
    ingest_keys = make_metadata("x", [grid], spacing_m=1, lo=0, hi=1, voids=0, bounds=ts.bounds, minzoom=15,
                                maxzoom=17, tile_count=1, ramp="terrain", color=None, hillshade=True,
                                wrap=False, time_s=0).keys()
    assert set(ingest_keys) <= set(ts.metadata)
    assert ts.metadata["partial"] is False and ts.metadata["tile_count"] == 16 + 4 + 1
    for z in range(15, 18):
        assert ts.tile_range(z) == terrain.tile_range(z)
        x0, y0, x1, y1 = ts.tile_range(z)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                assert tile_path(out, HEIGHT_DIR, z, x, y).is_file() and tile_path(out, COLOR_DIR, z, x, y).is_file()
    # the set's corner tiles are the bounds' tiles at max zoom
    nw = tile_bounds_lonlat(17, terrain.x0, terrain.y0)
    assert ts.bounds[0] == nw.xmin and ts.bounds[3] == nw.ymax
    h, c, _ = ts.mosaic(17)
    assert h.shape == (SIDE, SIDE) and np.isfinite(h).all() and (c[..., 3] == 255).all()
    assert ts.metadata["min"] <= float(h.min()) and float(h.max()) <= ts.metadata["max"]
    assert float(h.std()) > 50.0  # terrain, not a plane


def test_heights_decode_within_terrarium_precision_of_the_function(small):
    out, terrain = small
    ts = TileSet(out)
    for z in range(15, 18):
        x0, y0, x1, y1 = ts.tile_range(z)
        for x, y in {(x0, y0), (x1, y1), (x0, y1)}:
            err = np.abs(ts.height_tile(z, x, y).astype(np.float64) - S.evaluate(terrain, z, x, y))
            assert err.max() <= TERRARIUM_STEP / 2 + F32, (z, x, y, err.max())


def test_a_lower_zoom_is_the_mean_of_the_zoom_above(small):
    out, terrain = small
    ts = TileSet(out)
    for z in (15, 16):
        parent = ts.mosaic(z)[0]
        children = ts.mosaic(z + 1)[0]
        mean = downsample_heights(children)  # what ingest.pyramid builds for real data
        n = mean.shape[0]
        x0, y0, _, _ = ts.tile_range(z)
        px0, py0 = x0 * TILE_SIZE, y0 * TILE_SIZE
        cx0, cy0 = ts.tile_range(z + 1)[:2]
        # the child mosaic's origin in parent pixels
        ox, oy = cx0 * TILE_SIZE // 2 - px0, cy0 * TILE_SIZE // 2 - py0
        assert np.abs(parent[oy:oy + n, ox:ox + n] - mean).max() <= TERRARIUM_STEP + 2 * F32
    # before quantisation the area means nest exactly
    x, y = terrain.tile_range(16)[:2]
    p = S.evaluate(terrain, 16, x, y)
    kids = np.block([[S.evaluate(terrain, 17, 2 * x, 2 * y), S.evaluate(terrain, 17, 2 * x + 1, 2 * y)],
                     [S.evaluate(terrain, 17, 2 * x, 2 * y + 1), S.evaluate(terrain, 17, 2 * x + 1, 2 * y + 1)]])
    k = kids.reshape(TILE_SIZE, 2, TILE_SIZE, 2).mean(axis=(1, 3))
    assert np.abs(p - k).max() < 1e-7


def test_tiles_of_one_zoom_agree_at_shared_edges(small):
    out, terrain = small
    ts = TileSet(out)
    z = 17
    x0, y0, _, _ = ts.tile_range(z)
    # one evaluation over tile (x0+1, y0+1) with a whole tile of apron covers its 8 neighbours
    big = S.evaluate(terrain, z, x0 + 1, y0 + 1, apron=TILE_SIZE)
    mosaic = ts.mosaic(z)[0][:3 * TILE_SIZE, :3 * TILE_SIZE].astype(np.float64)
    assert np.abs(mosaic - big).max() <= TERRARIUM_STEP / 2 + F32
    # the jump across a tile border is no larger than jumps inside tiles
    cols = np.abs(np.diff(mosaic, axis=1))
    border = cols[:, TILE_SIZE - 1]
    inside = np.delete(cols, [TILE_SIZE - 1, 2 * TILE_SIZE - 1], axis=1)
    assert border.max() <= inside.max()
    # colour: the hillshade across borders is the one of the block shaded at once
    colour = ts.mosaic(z)[1][:3 * TILE_SIZE, :3 * TILE_SIZE, :3].astype(int)
    lo, hi = ts.metadata["min"], ts.metadata["max"]
    dx = S._ground_dx(z, y0 + 1, big.shape[0], TILE_SIZE)
    dy = S.tile_resolution(z) * np.cos(np.radians((ts.bounds[1] + ts.bounds[3]) / 2))
    whole = _colour.shaded_colour_tile(big.astype(np.float32), S.RAMP, lo, hi, dx, dy,
                                       strength=S.HILLSHADE_STRENGTH)[..., :3].astype(int)
    inner = (slice(1, -1), slice(1, -1))  # the block's own outer ring has no neighbours here
    d = np.abs(colour[inner] - whole[inner])
    assert d.max() <= 1 and (d == 0).mean() > 0.999


def test_same_seed_same_bytes_in_parallel_too_other_seed_other_terrain(tmp_path):
    a, b, c = tmp_path / "a" / "set", tmp_path / "b" / "set", tmp_path / "c" / "set"
    for out, seed, executor in ((a, 5, None), (b, 5, "threads:2"), (c, 6, None)):
        S.write_synthetic(out, 512, seed=seed, zooms=[17], executor=executor, batch=1)
    files = sorted(p.relative_to(a) for p in a.rglob("*.png"))
    assert len(files) == 2 * 4
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert (a / "tilejson.json").read_bytes() == (b / "tilejson.json").read_bytes()
    ma, mb = (json.loads((p / "metadata.json").read_text()) for p in (a, b))
    for m in (ma, mb):
        del m["created"], m["time_s"]
    assert ma == mb
    ha, hc = (TileSet(p).mosaic(17)[0] for p in (a, c))
    assert np.abs(ha - hc).mean() > 10.0


def test_writes_only_the_zooms_and_bbox_asked_for(tmp_path):
    terrain = S.make_terrain(32768)
    assert (terrain.minzoom, terrain.maxzoom, terrain.side) == (10, 17, 32768)
    t = tile_bounds_lonlat(17, terrain.x0 + 5, terrain.y0 + 7)
    inner = ((t.xmin * 3 + t.xmax) / 4, (t.ymin * 3 + t.ymax) / 4, (t.xmin + t.xmax * 3) / 4, (t.ymin + t.ymax * 3) / 4)
    md = S.write_synthetic(tmp_path / "part", 32768, zooms=[16, 17], bbox=inner)
    written = sorted(str(p.relative_to(tmp_path / "part" / HEIGHT_DIR)) for p in (tmp_path / "part").rglob("height/**/*.png"))
    x, y = terrain.x0 + 5, terrain.y0 + 7
    assert written == sorted([f"16/{x >> 1}/{y >> 1}.png", f"17/{x}/{y}.png"])
    assert md["partial"] is True and md["tile_count"] == 2
    ts = TileSet(tmp_path / "part")
    assert (ts.minzoom, ts.maxzoom) == (10, 17)
    assert np.abs(ts.height_tile(17, x, y).astype(np.float64) - S.evaluate(terrain, 17, x, y)).max() <= TERRARIUM_STEP / 2 + F32


def test_bad_input_names_the_value(tmp_path):
    with pytest.raises(ValueError, match="multiple of 256 posts, got 1000"):
        S.make_terrain(1000)
    with pytest.raises(ValueError, match="zoom 9 outside the set's 16..17"):
        S.plan(S.make_terrain(512), zooms=[9])
    r = subprocess.run([sys.executable, "-m", "ingest.synthetic", "--side", "300", "--out", str(tmp_path / "x")],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == ["error: side must be a positive multiple of 256 posts, got 300"]
    assert not (tmp_path / "x").exists()


def test_the_command_line_writes_a_set(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ingest.synthetic", "--side", "512", "--out", str(tmp_path / "s"),
                        "--seed", "2"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "wrote 5 tiles (z16-17, 512^2 posts)" in r.stdout
    ts = TileSet(tmp_path / "s")
    assert ts.mosaic(16)[0].shape == (TILE_SIZE, TILE_SIZE)


@pytest.mark.slow  # the real server in a subprocess
def test_heightcast_serve_serves_a_synthetic_set(tmp_path):
    """The set in a server's data folder is adopted like a sample and its tiles come back over HTTP."""
    from tests.python.server_harness import ServerProcess, decode_png, terrarium_decode

    S.write_synthetic(tmp_path / "data" / "samples" / "syn", 512, seed=4)
    terrain = S.make_terrain(512, seed=4)
    with ServerProcess(tmp_path / "data") as srv, srv.client() as client:
        [ds] = [d for d in client.get("/api/datasets").json() if d["name"] == "syn"]
        assert ds["state"] == "ready" and ds["maxzoom"] == 17
        tj = client.get(ds["tilejson_url"]).json()
        assert (tj["minzoom"], tj["maxzoom"], tj["encoding"]) == (16, 17, "terrarium")
        x, y = terrain.x0 + 1, terrain.y0
        r = client.get(f"/api/datasets/{ds['id']}/height/17/{x}/{y}.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        h = terrarium_decode(decode_png(r.content)[..., :3])
        assert np.abs(h - S.evaluate(terrain, 17, x, y)).max() <= TERRARIUM_STEP / 2 + F32
