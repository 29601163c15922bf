"""ingest.synthetic's list-of-tiles mode (``tiles=``, ``--tiles``) and ``virtual_set``: the
TileJSON and metadata of a whole set without its tiles, and exactly the tiles asked for, byte for
byte the tiles the whole set has, with no ranges.json (a subset's ranges would be tighter than the
whole set's and change a view's selection)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ingest import synthetic as S
from ingest.tileset import HEIGHT_DIR, TileSet
from server.headless.stream import parse_view, select
from tests.helpers import REPO as ROOT

SIDE = 1024  # 4 x 4 tiles at z17, z15..z17


def _pngs(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*.png"))


def test_virtual_set_describes_the_written_set(tmp_path):
    whole = tmp_path / "whole" / "syn"
    S.write_synthetic(whole, SIDE, seed=3)
    v = S.virtual_set(SIDE, seed=3, name="syn")
    ts = TileSet(whole)
    assert v.tilejson == ts.tilejson
    written = dict(ts.metadata)
    for m in (written, v.metadata):
        del m["created"], m["time_s"]
    assert v.metadata == written
    assert (whole / "ranges.json").is_file()   # a whole set keeps its ranges


def test_tiles_mode_writes_exactly_those_tiles_as_the_whole_set_has_them(tmp_path):
    whole, part = tmp_path / "whole" / "syn", tmp_path / "part" / "syn"
    S.write_synthetic(whole, SIDE, seed=3)
    t = S.make_terrain(SIDE, seed=3)
    x0, y0 = t.x0, t.y0
    leaves = [(17, x0 + 1, y0 + 2), (17, x0 + 3, y0 + 3)]
    tiles = S.with_ancestors(leaves, t.minzoom)
    assert tiles == [(15, x0 >> 2, y0 >> 2), (16, x0 >> 1, (y0 >> 1) + 1), (16, (x0 >> 1) + 1, (y0 >> 1) + 1),
                     (17, x0 + 1, y0 + 2), (17, x0 + 3, y0 + 3)]
    md = S.write_synthetic(part, SIDE, seed=3, tiles=tiles + [tiles[0]])  # a repeat is written once
    assert md["tile_count"] == len(tiles) and md["partial"] is True
    got = _pngs(part)
    assert got == sorted(f"{d}/{z}/{x}/{y}.png" for d in ("color", "height") for z, x, y in tiles)
    for f in got:
        assert (part / f).read_bytes() == (whole / f).read_bytes(), f
    lo, hi = TileSet(whole).metadata["min"], TileSet(whole).metadata["max"]
    assert TileSet(part).ranges() == {"/".join(map(str, t)): (lo, hi) for t in tiles}
    assert (part / "tilejson.json").read_bytes() == (whole / "tilejson.json").read_bytes()


def test_a_view_selects_the_same_pages_in_the_virtual_and_the_written_subset(tmp_path):
    """The point of the mode: select() on the virtual set names the tiles; written alone, they give
    select() the same cut (the test of the 32,768^2 set in tests/render/test_stream_big.py relies on it)."""
    side = 4096
    v = S.virtual_set(side, seed=2, name="s")
    view = parse_view("-122.01416,37.00255,300,3000,-60,30,50")  # over the middle, 3 km out
    a = select(v, view, 160, 90, budget_mb=8)
    part = tmp_path / "s"
    keys = [tuple(int(t) for t in k.split("/")) for k in a.resident]
    S.write_synthetic(part, side, seed=2, tiles=S.with_ancestors(keys, v.terrain.minzoom))
    b = select(TileSet(part), view, 160, 90, budget_mb=8)
    assert a.drawn == b.drawn and a.resident == b.resident and a.complete and len({z for z, _, _ in a.drawn}) >= 2


def test_bad_tiles_name_the_tile(tmp_path):
    t = S.make_terrain(SIDE)
    with pytest.raises(ValueError, match="tile 14/0/0: zoom outside the set's 15..17"):
        S.check_tiles(t, [(14, 0, 0)])
    with pytest.raises(ValueError, match=f"tile 17/{t.x0 + 4}/{t.y0} outside the set"):
        S.check_tiles(t, [(17, t.x0 + 4, t.y0)])
    with pytest.raises(ValueError, match="without zooms or bbox"):
        S.write_synthetic(tmp_path / "x", SIDE, tiles=[(15, t.x0 >> 2, t.y0 >> 2)], zooms=[15])
    r = subprocess.run([sys.executable, "-m", "ingest.synthetic", "--side", "1024", "--out", str(tmp_path / "y"),
                        "--tiles", "17/1/x"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode != 0 and "'17/1/x'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_the_command_line_takes_a_tile_list_file(tmp_path):
    t = S.make_terrain(SIDE, seed=2)
    tiles = [(15, t.x0 >> 2, t.y0 >> 2), (16, t.x0 >> 1, t.y0 >> 1)]
    lst = tmp_path / "tiles.txt"
    lst.write_text("".join(f"{z}/{x}/{y}\n" for z, x, y in tiles))
    r = subprocess.run([sys.executable, "-m", "ingest.synthetic", "--side", "1024", "--seed", "2",
                        "--out", str(tmp_path / "s"), "--tiles", f"@{lst}"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "wrote 2 tiles" in r.stdout
    assert _pngs(tmp_path / "s" / HEIGHT_DIR) == sorted(f"{z}/{x}/{y}.png" for z, x, y in tiles)
    assert json.loads((tmp_path / "s" / "metadata.json").read_text())["partial"] is True


def test_a_window_is_the_same_function_over_a_smaller_square():
    """window(): sets of several sides over one terrain (bench_stream's fetches against log2 N)."""
    big = S.make_terrain(32768)
    x0, y0 = big.x0 + 64, big.y0 + 64                          # the big set's centre tile
    small = S.window(big, x0, y0, 8)
    assert (small.side, small.minzoom, small.tile_range(17)) == (2048, 14, (x0, y0, x0 + 7, y0 + 7))
    for z, x, y in ((17, x0 + 3, y0 + 5), (15, (x0 >> 2) + 1, y0 >> 2), (14, x0 >> 3, y0 >> 3)):
        assert abs(S.evaluate(small, z, x, y) - S.evaluate(big, z, x, y)).max() < 1e-6   # metres
    v = S.VirtualSet(small, "w")
    assert v.tilejson["bounds"] == list(small.bounds) and v.metadata["shape"] == [[2048, 2048]]
    with pytest.raises(ValueError, match="multiple of 8"):
        S.window(big, x0 + 4, y0, 8)
