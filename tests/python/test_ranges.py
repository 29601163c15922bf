"""Subtree height ranges (ranges.json): per tile, the min/max over the tile and all its descendants.

Checked against the tiles themselves: every tile of a real USGS DEM ingested by run_ingest (voids
and all) and of a synthetic set, read back through TileSet, decoded, and reduced over each
subtree by brute force. The ranges are exact (the decoded extremes), so they bound every
descendant's sample and are no wider than needed; a 2 x 2-mean parent's own range would not do.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ingest import synthetic as S
from ingest.pipeline import run_ingest
from ingest.pyramid import subtree_ranges, terrarium_range
from ingest.tiles import decode_terrarium, encode_terrarium, tiles_in_range
from ingest.tileset import RANGES_FILE, TileSet, TileSetError
from ingest.usgsdem import read
from tests.helpers import TEST_DATA, require


def brute_force(ts: TileSet) -> tuple[dict, dict]:
    """({"z/x/y": (min, max)} over each subtree's decoded samples, {same: the tile's own range})."""
    own = {}
    for z in range(ts.minzoom, ts.maxzoom + 1):
        for t in tiles_in_range(ts.tile_range(z), z):
            h = ts.height_tile(z, t.x, t.y)
            if np.isfinite(h).any():
                own[(z, t.x, t.y)] = (float(np.nanmin(h)), float(np.nanmax(h)))
    sub = {}
    for (z, x, y), (lo, hi) in own.items():  # every tile with data counts for each of its ancestors
        for a in range(z, ts.minzoom - 1, -1):
            k = f"{a}/{x >> (z - a)}/{y >> (z - a)}"
            p = sub.get(k)
            sub[k] = (lo, hi) if p is None else (min(p[0], lo), max(p[1], hi))
    return sub, {f"{z}/{x}/{y}": r for (z, x, y), r in own.items()}


def check_bounds_every_descendant(ts: TileSet) -> int:
    ranges = ts.ranges()
    assert ranges is not None
    sub, own = brute_force(ts)
    assert ranges == sub  # exact: bounds every descendant's sample, and is attained
    for k, (lo, hi) in ranges.items():
        z, x, y = (int(v) for v in k.split("/"))
        assert ts.subtree_range(z, x, y) == (lo, hi)
    # the reason for them: somewhere a parent's own range is narrower than its subtree's
    return sum(1 for k in own if own[k] != ranges[k])


@pytest.fixture(scope="module")
def san_francisco(tmp_path_factory):
    src = TEST_DATA / "San_Fran_North.dem"
    require(src.is_file(), f"real DEM {src}")
    return TileSet(run_ingest([read(src).to_grid()], tmp_path_factory.mktemp("sf") / "sf", executor="threads:2"))


def test_ranges_of_a_real_dem_bound_every_descendant_sample(san_francisco):
    ts = san_francisco
    assert ts.metadata["void_count"] > 0  # the sea: tiles with voids and all-void tiles
    narrower = check_bounds_every_descendant(ts)
    assert narrower > 0
    r = ts.ranges()
    root = [k for k in r if k.startswith(f"{ts.minzoom}/")]
    assert len(root) == 1  # one root tile holds the set
    lo, hi = r[root[0]]
    # bilinear warping stays inside the source's extremes (to the 1/256 m Terrarium step)
    assert ts.metadata["min"] - 1 / 256 <= lo <= hi <= ts.metadata["max"] + 1 / 256
    # tiles whose subtree is all void have no entry
    tiles = sum(len(tiles_in_range(ts.tile_range(z), z)) for z in range(ts.minzoom, ts.maxzoom + 1))
    assert len(r) <= tiles


def test_ranges_file_is_the_documented_compact_json(san_francisco):
    doc = json.loads((san_francisco.folder / RANGES_FILE).read_text())
    assert (doc["format"], doc["version"], doc["units"]) == ("heightcast-subtree-ranges", 1, "metre")
    for k, (lo, hi) in doc["ranges"].items():
        assert lo <= hi and (lo * 256) == int(lo * 256) and (hi * 256) == int(hi * 256), k  # Terrarium steps
    zs = [int(k.split("/")[0]) for k in doc["ranges"]]
    assert zs == sorted(zs)  # coarsest first


def test_ranges_of_the_jacksboro_dem(tmp_path):
    src = TEST_DATA / "jacksboro_geo.dem"
    require(src.is_file(), f"real DEM {src}")
    ts = TileSet(run_ingest([read(src).to_grid()], tmp_path / "jb", executor="serial"))
    assert ts.maxzoom > ts.minzoom + 2  # lower zooms from the blocks and from lower_zooms both
    assert check_bounds_every_descendant(ts) > 0


def test_ranges_of_a_synthetic_set_and_of_its_parallel_twin(tmp_path):
    S.write_synthetic(tmp_path / "a", 1024, seed=3)
    S.write_synthetic(tmp_path / "b", 1024, seed=3, executor="threads:2")
    a, b = TileSet(tmp_path / "a"), TileSet(tmp_path / "b")
    assert check_bounds_every_descendant(a) > 0
    assert a.ranges() == b.ranges()
    lo, hi = a.subtree_range(a.minzoom, *a.tile_range(a.minzoom)[:2])
    assert a.metadata["min"] <= lo and hi <= a.metadata["max"]  # the analytic bounds hold them


def test_a_partial_synthetic_set_bounds_the_tiles_it_wrote(tmp_path):
    S.write_synthetic(tmp_path / "p", 1024, seed=5, zooms=[16, 17])
    ts = TileSet(tmp_path / "p")
    r = ts.ranges()
    sub, _ = brute_force(ts)  # z15 is not written: its entry comes from its descendants
    assert r == sub and any(k.startswith("15/") for k in r)


def test_old_sets_have_none_and_a_bad_file_is_named(tmp_path):
    S.write_synthetic(tmp_path / "s", 512, seed=1)
    (tmp_path / "s" / RANGES_FILE).unlink()
    ts = TileSet(tmp_path / "s")
    assert ts.ranges() is None and ts.subtree_range(16, *ts.tile_range(16)[:2]) is None
    (tmp_path / "s" / RANGES_FILE).write_text('{"format": "heightcast-subtree-ranges", "ranges": {"1/0/0": [5, 1]}}')
    with pytest.raises(TileSetError, match=r"1/0/0.*\[5, 1\]"):
        TileSet(tmp_path / "s").ranges()
    (tmp_path / "s" / RANGES_FILE).write_text("{")
    with pytest.raises(TileSetError, match="ranges.json"):
        TileSet(tmp_path / "s").ranges()


heights = arrays(np.float32, (8, 8), elements=st.one_of(
    st.floats(-40000, 40000, width=32), st.just(float("nan"))))


@settings(max_examples=300, deadline=None)
@given(heights)
def test_terrarium_range_is_the_decoded_extremes(h):
    r = terrarium_range(h)
    d = decode_terrarium(encode_terrarium(h))
    if not np.isfinite(h).any():
        assert r is None
    else:
        assert r == (float(np.nanmin(d)), float(np.nanmax(d)))


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.tuples(st.integers(3, 6), st.integers(0, 63), st.integers(0, 63)),
                       st.tuples(st.integers(-100, 100), st.integers(0, 50)), max_size=40))
def test_subtree_ranges_fold_every_descendant(own_raw):
    own = {(z, x % (1 << z), y % (1 << z)): (float(lo), float(lo + w)) for (z, x, y), (lo, w) in own_raw.items()}
    out = subtree_ranges(own, 2)
    for (z, x, y), (lo, hi) in own.items():
        for a in range(z, 1, -1):
            r = out[(a, x >> (z - a), y >> (z - a))]
            assert r[0] <= lo and hi <= r[1]
    for (z, x, y), (lo, hi) in out.items():  # and each is attained by a tile below it
        below = [r for (c, cx, cy), r in own.items() if c >= z and (cx >> (c - z), cy >> (c - z)) == (x, y)]
        assert lo == min(r[0] for r in below) and hi == max(r[1] for r in below)


def test_a_pmtiles_set_has_the_folders_ranges_and_an_old_one_none(tmp_path):
    """Archives carry ranges.json in the height archive's metadata: folder -> archives -> folder
    keeps them. An archive written without them (before they were kept) answers None (no
    error), so a consumer falls back to the set's min/max."""
    from ingest.pmtiles_tileset import (ArchiveSetWriter, archives_to_folder, folder_tiles, folder_to_archives,
                                        open_tileset)
    from ingest.tileset import tile_path

    S.write_synthetic(tmp_path / "s", 512, seed=1)
    folder = TileSet(tmp_path / "s")
    h, _ = folder_to_archives(tmp_path / "s", tmp_path / "s.pmtiles")
    with open_tileset(h) as ts:
        assert ts.ranges() == folder.ranges() and len(folder.ranges()) == 5  # 4 at z17, 1 at z16
        z, (x, y) = ts.maxzoom, ts.tile_range(ts.maxzoom)[:2]
        assert ts.subtree_range(z, x, y) == folder.subtree_range(z, x, y) is not None
    back = archives_to_folder(h, tmp_path / "back")
    assert (back / RANGES_FILE).read_bytes() == (tmp_path / "s" / RANGES_FILE).read_bytes()
    old = tmp_path / "old.pmtiles"
    with ArchiveSetWriter(old) as w:
        for layer in ("height", "color"):
            for zxy in folder_tiles(folder.folder, layer):
                w.add(layer, *zxy, tile_path(folder.folder, layer, *zxy).read_bytes())
        w.finish(folder.tilejson, folder.metadata)  # no ranges
    with open_tileset(old) as ts:
        assert ts.ranges() is None and ts.subtree_range(16, *ts.tile_range(16)[:2]) is None


def test_ranges_of_an_old_set_from_its_tiles_are_the_ingested_ones(san_francisco):
    from ingest.pyramid import tileset_ranges

    got = {f"{z}/{x}/{y}": r for (z, x, y), r in tileset_ranges(san_francisco).items()}
    assert got == san_francisco.ranges()
