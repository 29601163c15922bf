"""Live light only (issue 15, item 3): ingest's colour tiles are the ramp of the heights with no
shading term; sets with a baked hillshade (``--hillshade``, or made before it was off) still open
in Python, the headless renderer and over HTTP."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ingest import colour as C
from server.cli import build_parser
from ingest.pipeline import colourise, run_ingest
from ingest.tileset import TileSet


def _tiles(ts: TileSet):
    for z in range(ts.minzoom, ts.maxzoom + 1):
        x0, y0, x1, y1 = ts.tile_range(z)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                yield z, x, y


@pytest.fixture(scope="module")
def jacksboro_sets(tmp_path_factory, usgsdem_dir):
    root = tmp_path_factory.mktemp("albedo")
    dem = usgsdem_dir / "jacksboro_geo.dem"
    albedo = run_ingest([dem], root / "albedo", name="albedo")
    baked = run_ingest([dem], root / "baked", name="baked", hillshade=True)
    return TileSet(albedo), TileSet(baked)


def test_ingest_colour_tiles_are_the_ramp_of_the_heights_without_shading(jacksboro_sets):
    ts, _ = jacksboro_sets
    meta = json.loads((ts.folder / "metadata.json").read_text())
    assert meta["colour"]["hillshade"] is False and meta["colour"]["shading"].startswith("none: the colour tiles are albedo")
    lo, hi, ramp = meta["min"], meta["max"], meta["colour"]["ramp"]
    n = worst = 0
    flips = 0
    for z, x, y in _tiles(ts):
        h = ts.height_tile(z, x, y)
        got = ts.colour_tile(z, x, y).astype(int)
        want = C.colour_tile(h, ramp, lo, hi).astype(int)   # the ramp alone, no shading term
        valid = np.isfinite(h)
        assert (got[~valid] == 0).all()                     # voids transparent black
        d = np.abs(got - want)[valid]
        worst = max(worst, int(d.max(initial=0)))
        flips += int((d > 0).any(axis=-1).sum())
        n += int(valid.sum())
    assert n > 100_000
    # equal but where the 1/256 m Terrarium rounding of the heights moves a ramp-table index
    assert worst <= 2, worst
    assert flips / n < 0.01, flips / n


def test_baked_hillshade_differs_from_albedo_by_the_shading_term(jacksboro_sets):
    albedo, baked = jacksboro_sets
    z = albedo.maxzoom
    x0, y0, _, _ = albedo.tile_range(z)
    diffs = []
    for z_, x, y in _tiles(albedo):
        valid = np.isfinite(albedo.height_tile(z_, x, y))
        d = np.abs(albedo.colour_tile(z_, x, y).astype(int) - baked.colour_tile(z_, x, y).astype(int))[..., :3]
        diffs.append(d[valid].mean(axis=-1))
    # the baked factor 0.4 + 0.6 x shade is about 0.82 on flat ground: tens of colour steps
    assert np.concatenate(diffs).mean() > 10, "the baked set should carry the hillshade"
    meta = json.loads((baked.folder / "metadata.json").read_text())
    assert meta["colour"]["hillshade"] is True and meta["colour"]["shading"].startswith("baked")
    # and the pipeline's colouring without hillshade is exactly the numpy ramp (same float heights)
    h = baked.height_tile(z, x0, y0)
    assert np.array_equal(colourise(h, z, y0, "terrain", 0.0, 500.0, False), C.colour_tile(h, "terrain", 0.0, 500.0))


def test_ingest_cli_defaults_to_albedo_and_keeps_both_flags():
    p = build_parser()
    base = ["ingest", "a.dem", "--out", "o"]
    assert p.parse_args(base).hillshade is False
    assert p.parse_args(base + ["--hillshade"]).hillshade is True
    assert p.parse_args(base + ["--no-hillshade"]).hillshade is False   # old scripts


def test_a_baked_set_still_opens_in_the_headless_renderer(jacksboro_sets):
    from server.headless.inputs import load_input

    _, baked = jacksboro_sets
    heights, colour, info = load_input(baked.folder)
    assert info["kind"] == "tileset" and colour is not None and colour.shape[:2] == heights.shape
    z = info["zoom"]
    mosaic = baked.mosaic(z)[1]
    assert np.array_equal(colour, mosaic)   # the baked colour comes through as it is


@pytest.mark.slow  # the real server in a subprocess
def test_a_baked_set_is_still_served(tmp_path, jacksboro_sets):
    import shutil

    from tests.python.server_harness import ServerProcess

    _, baked = jacksboro_sets
    shutil.copytree(baked.folder, tmp_path / "data" / "samples" / "baked")
    z = baked.maxzoom
    x0, y0, _, _ = baked.tile_range(z)
    with ServerProcess(tmp_path / "data") as srv, srv.client() as client:
        [ds] = [d for d in client.get("/api/datasets").json() if d["name"] == "baked"]
        assert ds["state"] == "ready"
        assert client.get(ds["tilejson_url"]).status_code == 200
        r = client.get(f"/api/datasets/{ds['id']}/color/{z}/{x0}/{y0}.png")
        assert r.status_code == 200
        assert r.content == (baked.folder / "color" / str(z) / str(x0) / f"{y0}.png").read_bytes()
