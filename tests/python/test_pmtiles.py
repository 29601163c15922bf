"""PMTiles v3 archives (ingest.pmtiles, ingest.pmtiles_tileset, heightcast convert) on a real tile
set -- San Francisco North (USGS DEM) ingested by the pipeline -- with protomaps' ``pmtiles``
Python package as the independent peer: it reads our archives, we read its archives."""
from __future__ import annotations

import io
import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pmtiles.reader as peer_reader
import pmtiles.tile as peer_tile
import pmtiles.writer as peer_writer
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ingest import pmtiles as P
from ingest.pipeline import run_ingest
from ingest.pmtiles_tileset import (RANGES_KEY, ArchiveSetWriter, FolderTileSet, PMTilesTileSet, archive_metadata,
                                    archives_to_folder, colour_archive_path, folder_tiles, folder_to_archives,
                                    open_tileset, read_ranges_document)
from ingest.tileset import TileSet, TileSetError
from tests.helpers import REPO


@pytest.fixture(scope="module")
def sf_set(usgsdem_dir, tmp_path_factory) -> Path:
    """A real tile set folder: San_Fran_North.dem through run_ingest."""
    return run_ingest([usgsdem_dir / "San_Fran_North.dem"], tmp_path_factory.mktemp("sf") / "sfnorth")


@pytest.fixture(scope="module")
def sf_archive(sf_set, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sfa") / "sfnorth.pmtiles"
    height, colour = folder_to_archives(sf_set, out)
    assert (height, colour) == (out, out.with_name("sfnorth.color.pmtiles"))
    return out


def _peer_tiles(path: Path) -> dict[tuple[int, int, int], bytes]:
    with open(path, "rb") as fh:
        return dict(peer_reader.all_tiles(peer_reader.MmapSource(fh)))


def _peer_header(path: Path) -> dict:
    with open(path, "rb") as fh:
        return peer_reader.Reader(peer_reader.MmapSource(fh)).header()


def _peer_metadata(path: Path) -> dict:
    with open(path, "rb") as fh:
        return peer_reader.Reader(peer_reader.MmapSource(fh)).metadata()


def _folder_tiles(folder: Path, layer: str) -> dict[tuple[int, int, int], bytes]:
    return {(int(p.parent.parent.name), int(p.parent.name), int(p.stem)): p.read_bytes()
            for p in (folder / layer).glob("*/*/*.png")}


def _blocks(path: Path) -> int:
    """Bytes of disk blocks a file or folder uses (du)."""
    if path.is_file():
        return path.stat().st_blocks * 512
    return sum(p.lstat().st_blocks * 512 for p in [path, *path.rglob("*")])


# ---------------------------------------------------------------------------------------------
# Tile IDs, varints, directories against the peer's implementation

def test_tile_ids_match_the_peer_and_invert():
    rng = random.Random(5)
    for _ in range(5000):
        z = rng.randint(0, 24)
        x, y = rng.randrange(1 << z), rng.randrange(1 << z)
        tid = P.zxy_to_tileid(z, x, y)
        assert tid == peer_tile.zxy_to_tileid(z, x, y), (z, x, y)
        assert P.tileid_to_zxy(tid) == (z, x, y)
    # the first IDs of zooms 0..2 and the Hilbert order of zoom 1 (spec: 0/0/0 = 0; z1 from 1)
    assert [P.zxy_to_tileid(1, x, y) for x, y in ((0, 0), (0, 1), (1, 1), (1, 0))] == [1, 2, 3, 4]
    assert P.zxy_to_tileid(2, 0, 0) == 5
    for z in (0, 3, 12, 20):
        xs = np.array([rng.randrange(1 << z) for _ in range(300)])
        ys = np.array([rng.randrange(1 << z) for _ in range(300)])
        want = [peer_tile.zxy_to_tileid(z, int(a), int(b)) for a, b in zip(xs, ys)]
        assert P.tileids(z, xs, ys).tolist() == want
    with pytest.raises(ValueError, match="outside"):
        P.zxy_to_tileid(3, 8, 0)


@given(st.lists(st.integers(0, 2**64 - 1), max_size=60))
def test_varints_match_the_peer(values):
    b = io.BytesIO()
    for v in values:
        peer_tile.write_varint(b, v)
    assert P.encode_varints(np.array(values, np.uint64)) == b.getvalue()
    assert P.decode_varints(b.getvalue()).tolist() == values


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 63), st.integers(0, 63), st.integers(0, 5)),
                min_size=1, max_size=300),
       st.sampled_from([P.ROOT_MAX_BYTES, 40, 80, 200]), st.sampled_from([1, 2, 3, 16]))
def test_any_tiles_round_trip_through_the_peer_reader(tmp_path_factory, tiles, root_max, leaf_start):
    """Random tiles (duplicates of content, any order, small roots forcing leaf directories):
    both readers give back exactly what was added."""
    want = {}
    for z, x, y, k in tiles:
        want[(z, x % (1 << z), y % (1 << z))] = b"content-%d" % k  # few distinct contents: dedup, runs
    path = tmp_path_factory.mktemp("fz") / "t.pmtiles"
    items = list(want.items())
    random.Random(len(items)).shuffle(items)
    with P.Writer(path, root_max_bytes=root_max, leaf_start_entries=leaf_start) as w:
        for (z, x, y), data in items:
            w.add(z, x, y, data)
        h = w.finish({"k": 1})
    assert _peer_tiles(path) == want
    with P.Reader(path) as r:
        assert {zxy: d for zxy, d in r.tiles()} == want
        for (z, x, y), data in items[:50]:
            assert r.get(z, x, y) == data
        assert r.get(6, 63, 63) == want.get((6, 63, 63))
    assert h.addressed_tiles == len(want)
    assert h.tile_contents == len(set(want.values()))
    assert h.root_length <= root_max
    with P.Reader(path) as r:  # leaves exactly when one directory of all entries is over the budget
        if h.leaf_length:
            assert int(r.root.run_length.max()) == 0
            leaves = [r._leaf(int(o), int(n)) for o, n in zip(r.root.offset, r.root.length)]
            whole = P.Directory(*(np.concatenate([getattr(d, f) for d in leaves])
                                  for f in ("tile_id", "run_length", "length", "offset")))
            assert len(whole) == h.tile_entries and len(P.serialize_directory(whole)) > root_max
        else:
            assert len(r.root) == h.tile_entries


# ---------------------------------------------------------------------------------------------
# The real set: folder -> archives -> folder

def test_round_trip_is_byte_identical(sf_set, sf_archive, tmp_path):
    back = archives_to_folder(sf_archive, tmp_path / "back")
    for layer in ("height", "color"):
        a, b = _folder_tiles(sf_set, layer), _folder_tiles(back, layer)
        assert len(a) > 20 and a == b, layer
    for doc in ("tilejson.json", "metadata.json", "ranges.json"):  # ranges.json from the archive's metadata
        assert (back / doc).read_bytes() == (sf_set / doc).read_bytes(), doc
    assert sorted(p.name for p in back.iterdir()) == sorted(p.name for p in sf_set.iterdir())
    assert not list(tmp_path.glob(".*staging*"))
    assert not list(sf_archive.parent.glob(".*staging*"))


def test_the_subtree_ranges_travel_in_the_height_archive(sf_set, sf_archive, tmp_path):
    """ranges.json is kept in the height archive's metadata (as the peer reads it), read back by
    PMTilesTileSet.ranges(), written back by archives -> folder; the colour archive has none."""
    doc = json.loads((sf_set / "ranges.json").read_text())
    assert _peer_metadata(sf_archive)[RANGES_KEY] == doc and len(doc["ranges"]) > 20
    assert RANGES_KEY not in _peer_metadata(colour_archive_path(sf_archive))
    with open_tileset(sf_archive) as a:
        assert a.ranges() == TileSet(sf_set).ranges()
        z = a.minzoom
        x, y = a.tile_range(z)[:2]
        assert a.subtree_range(z, x, y) == TileSet(sf_set).subtree_range(z, x, y) is not None
    # folder -> archive -> folder -> archive: the same document all the way
    back = archives_to_folder(sf_archive, tmp_path / "back")
    again, _ = folder_to_archives(back, tmp_path / "again.pmtiles")
    assert _peer_metadata(again)[RANGES_KEY] == doc
    # an archive whose ranges are damaged: one clear error naming the archive and key
    bad = tmp_path / "bad.pmtiles"
    ts = TileSet(sf_set)
    with ArchiveSetWriter(bad) as w:
        for layer in ("height", "color"):
            for (z, x, y), data in _folder_tiles(sf_set, layer).items():
                w.add(layer, z, x, y, data)
        w.finish(ts.tilejson, ts.metadata, {"format": "heightcast-subtree-ranges", "ranges": {"1/0/0": [3, 1]}})
    with open_tileset(bad) as b, pytest.raises(TileSetError, match=f"bad.pmtiles metadata {RANGES_KEY}: range of 1/0/0"):
        b.ranges()


def test_the_peer_reads_our_archives(sf_set, sf_archive):
    for path, layer in ((sf_archive, "height"), (colour_archive_path(sf_archive), "color")):
        assert _peer_tiles(path) == _folder_tiles(sf_set, layer)
        md = _peer_metadata(path)
        tj = json.loads((sf_set / "tilejson.json").read_text())
        assert md["heightcast"]["tilejson"] == tj
        assert md["heightcast"]["metadata"] == json.loads((sf_set / "metadata.json").read_text())
        assert md["heightcast"]["layer"] == layer
        for k in ("name", "bounds", "center", "minzoom", "maxzoom", "tileSize", "scheme"):
            assert md[k] == tj[k], k
        assert md["format"] == "png" and "tiles" not in md
        assert (md.get("encoding") == "terrarium") == (layer == "height")


def test_header_fields(sf_set, sf_archive):
    tj = json.loads((sf_set / "tilejson.json").read_text())
    n_tiles = len(_folder_tiles(sf_set, "height"))
    ph = _peer_header(sf_archive)
    assert ph["tile_type"] == peer_tile.TileType.PNG
    assert ph["tile_compression"] == peer_tile.Compression.NONE  # PNG is compressed already
    assert ph["internal_compression"] == peer_tile.Compression.GZIP
    assert (ph["min_zoom"], ph["max_zoom"]) == (tj["minzoom"], tj["maxzoom"])
    assert ph["clustered"] is True and ph["root_offset"] == 127
    assert ph["addressed_tiles_count"] == n_tiles
    w, s, e, n = tj["bounds"]
    assert [ph[k] for k in ("min_lon_e7", "min_lat_e7", "max_lon_e7", "max_lat_e7")] == \
        [round(v * 1e7) for v in (w, s, e, n)]
    assert (ph["center_lon_e7"], ph["center_lat_e7"], ph["center_zoom"]) == \
        (round(tj["center"][0] * 1e7), round(tj["center"][1] * 1e7), tj["center"][2])
    with P.Reader(sf_archive) as r:  # ours parses the same
        h = r.header
        assert (h.min_zoom, h.max_zoom, h.tile_type, h.addressed_tiles) == (tj["minzoom"], tj["maxzoom"], P.TILE_PNG, n_tiles)
        assert np.allclose(h.bounds, tj["bounds"], atol=1e-7) and np.allclose(h.center, tj["center"], atol=1e-7)
        assert h.root_offset + h.root_length <= 16384


def test_leaf_directories_on_the_real_set(sf_set, tmp_path):
    """A root budget of 60 bytes forces leaves (several levels' worth) on the real set."""
    out = tmp_path / "leafy.pmtiles"
    folder_to_archives(sf_set, out, root_max_bytes=60, leaf_start_entries=2)
    with P.Reader(out) as r:
        assert r.header.leaf_length > 0 and int(r.root.run_length.max()) == 0  # the root holds only leaves
    assert _peer_tiles(out) == _folder_tiles(sf_set, "height")
    back = archives_to_folder(out, tmp_path / "back")
    assert _folder_tiles(back, "color") == _folder_tiles(sf_set, "color")


@pytest.mark.slow  # ~17 s: tens of thousands of tiles
def test_leaf_directories_with_many_tiles(tmp_path):
    """40,000 distinct tiles at the default 16 KiB root: the writer must split into leaves; the
    peer reads every tile back, and both readers find random ones (and miss absent ones)."""
    rng = np.random.default_rng(3)
    z = 9
    cells = rng.choice(1 << (2 * z), size=40000, replace=False)
    path = tmp_path / "many.pmtiles"
    want = {}
    with P.Writer(path) as w:
        for c in cells.tolist():
            x, y = c % (1 << z), c // (1 << z)
            data = b"%d/%d/%d:" % (z, x, y) + rng.bytes(int(rng.integers(1, 40)))
            want[(z, x, y)] = data
            w.add(z, x, y, data)
        h = w.finish({}, min_zoom=0, max_zoom=z)
    assert h.leaf_length > 0 and h.root_length <= P.ROOT_MAX_BYTES
    assert h.addressed_tiles == h.tile_entries == 40000
    assert _peer_tiles(path) == want
    absent = [(z, c % (1 << z), c // (1 << z)) for c in set(range(1 << (2 * z))).difference(cells.tolist())][:200]
    keys = list(want)
    with open(path, "rb") as fh, P.Reader(path) as ours:
        peer = peer_reader.Reader(peer_reader.MmapSource(fh))
        for i, key in enumerate(rng.choice(len(want), 300).tolist()):
            zxy = keys[key]
            assert ours.get(*zxy) == want[zxy]
            if i < 40:  # the peer parses a whole leaf per lookup (no cache): a few suffice
                assert peer.get(*zxy) == want[zxy]
        for i, zxy in enumerate(absent):
            assert ours.get(*zxy) is None
            if i < 40:
                assert peer.get(*zxy) is None


def test_dedup_and_run_lengths(tmp_path):
    """Identical tiles are stored once; consecutive identical ones share one run-length entry."""
    path = tmp_path / "d.pmtiles"
    blank, other = b"blank" * 10, b"other"
    z = 4
    ids = sorted(P.zxy_to_tileid(z, x, y) for x in range(16) for y in range(16))
    with P.Writer(path) as w:
        for i, tid in enumerate(ids):
            w.add_id(tid, other if i == 100 else blank)
        h = w.finish({})
    assert (h.addressed_tiles, h.tile_contents, h.tile_entries) == (256, 2, 3)
    assert h.tile_data_length == len(blank) + len(other)
    tiles = _peer_tiles(path)
    assert len(tiles) == 256 and sum(v == other for v in tiles.values()) == 1


def test_we_read_the_peers_archives(sf_set, tmp_path):
    """The peer's writer makes a pair of archives (our metadata); open_tileset reads them like the
    folder: same tiles, same mosaics."""
    ts = TileSet(sf_set)
    out = tmp_path / "peer.pmtiles"
    for layer, path in (("height", out), ("color", colour_archive_path(out))):
        tiles = sorted(((P.zxy_to_tileid(*k), v) for k, v in _folder_tiles(sf_set, layer).items()))
        w_, s_, e_, n_ = ts.bounds
        with peer_writer.write(str(path)) as w:
            for tid, data in tiles:
                w.write_tile(tid, data)
            w.finalize({"tile_type": peer_tile.TileType.PNG, "tile_compression": peer_tile.Compression.NONE,
                        "min_lon_e7": round(w_ * 1e7), "min_lat_e7": round(s_ * 1e7),
                        "max_lon_e7": round(e_ * 1e7), "max_lat_e7": round(n_ * 1e7), "center_zoom": 11},
                       archive_metadata(ts.tilejson, ts.metadata, layer))
    with open_tileset(out) as pts:
        assert isinstance(pts, PMTilesTileSet) and isinstance(pts, TileSet)
        assert pts.ranges() is None  # written without the ranges (as archives before they were kept)
        assert (pts.minzoom, pts.maxzoom, pts.bounds) == (ts.minzoom, ts.maxzoom, ts.bounds)
        assert np.allclose(pts.height.header.bounds, ts.bounds, atol=1e-7)
        for layer in ("height", "color"):
            assert dict(pts.tiles(layer)) == _folder_tiles(sf_set, layer)
        for z in (ts.minzoom, ts.maxzoom):
            h1, c1, b1 = ts.mosaic(z)
            h2, c2, b2 = pts.mosaic(z)
            np.testing.assert_array_equal(h1, h2)
            np.testing.assert_array_equal(c1, c2)
            assert b1 == b2
    back = archives_to_folder(out, tmp_path / "back")  # ranges.json rebuilt from the height tiles
    assert (back / "ranges.json").read_bytes() == (sf_set / "ranges.json").read_bytes()


def test_open_tileset_one_interface(sf_set, sf_archive):
    with open_tileset(sf_set) as f, open_tileset(sf_archive) as a:
        assert isinstance(f, FolderTileSet) and isinstance(a, PMTilesTileSet)
        assert f.tilejson == a.tilejson and f.metadata == a.metadata
        z = a.maxzoom
        x0, y0, x1, y1 = a.tile_range(z)
        for x, y in ((x0, y0), (x1, y1), ((x0 + x1) // 2, (y0 + y1) // 2)):
            for layer in ("height", "color"):
                assert f.tile_bytes(layer, z, x, y) == a.tile_bytes(layer, z, x, y) is not None
            np.testing.assert_array_equal(f.height_tile(z, x, y), a.height_tile(z, x, y))
            np.testing.assert_array_equal(f.colour_tile(z, x, y), a.colour_tile(z, x, y))
        assert a.tile_bytes("height", z, x1 + 1, y1) is None and f.tile_bytes("height", z, x1 + 1, y1) is None
        assert np.isnan(a.height_tile(z, x1 + 1, y1)).all()
        assert not a.colour_tile(z, x1 + 1, y1).any()
        assert list(f.tiles("height")) == list(a.tiles("height"))  # both in tile-ID order
        with pytest.raises(TileSetError, match="layer must be one of"):
            a.tile_bytes("heights", z, x0, y0)


def test_archive_size_vs_folder(sf_set, sf_archive):
    """An archive pair holds the tiles in fewer disk blocks than the folder's files (no 4 KiB
    block per small PNG); the measured numbers go to the log."""
    folder = _blocks(sf_set / "height") + _blocks(sf_set / "color")
    archives = _blocks(sf_archive) + _blocks(colour_archive_path(sf_archive))
    payload = sum(len(v) for layer in ("height", "color") for v in _folder_tiles(sf_set, layer).values())
    print(f"folder {folder} B in blocks, archives {archives} B, tile bytes {payload} B")
    assert archives < folder
    assert archives < payload + 64 * 1024  # directories and metadata are small


# ---------------------------------------------------------------------------------------------
# Bad archives and bad writes

def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg
    return msg


def test_bad_archives_give_one_clear_error(sf_archive, tmp_path):
    data = sf_archive.read_bytes()
    cases = {
        "short.pmtiles": (data[:100], "truncated: 100 bytes"),
        "cut.pmtiles": (data[: len(data) // 2], "truncated: the tile data ends at byte"),
        "magic.pmtiles": (b"PMTilez" + data[7:], "not a PMTiles archive"),
        "v2.pmtiles": (data[:7] + b"\x02" + data[8:], "PMTiles version 2 not supported"),
        "root.pmtiles": (data[:127] + b"\x1f\x8b" + bytes(30) + data[159:], "corrupt root directory"),
    }
    for name, (blob, message) in cases.items():
        p = tmp_path / name
        p.write_bytes(blob)
        with pytest.raises(P.PMTilesError) as ei:
            P.Reader(p)
        msg = _one_line(ei.value)
        assert message in msg and str(p) in msg, (name, msg)
    with pytest.raises(P.PMTilesError, match="archive not found"):
        P.Reader(tmp_path / "nope.pmtiles")


def test_tileset_needs_both_archives_and_our_metadata(sf_archive, tmp_path):
    lone = tmp_path / "lone.pmtiles"
    lone.write_bytes(sf_archive.read_bytes())
    with pytest.raises(TileSetError, match="colour archive .*lone.color.pmtiles is missing"):
        open_tileset(lone)
    foreign = tmp_path / "foreign.pmtiles"
    for p in (foreign, colour_archive_path(foreign)):
        with P.Writer(p) as w:
            w.add(0, 0, 0, b"x")
            w.finish({"name": "someone else's"})
    with pytest.raises(TileSetError, match="not a heightcast tile set archive"):
        open_tileset(foreign)
    with pytest.raises(TileSetError, match="NAME.pmtiles"):
        colour_archive_path(tmp_path / "x.mbtiles")
    md = P.Reader(sf_archive).metadata
    stray = tmp_path / "stray.pmtiles"
    for p, layer in ((stray, "height"), (colour_archive_path(stray), "color")):
        with P.Writer(p) as w:
            w.add(0, 0, 0, b"a tile of zoom 0, outside the set's zooms")
            w.finish(archive_metadata(md["heightcast"]["tilejson"], md["heightcast"]["metadata"], layer))
    with pytest.raises(TileSetError, match="tile 0/0/0 lies outside the set's zooms 10-13"):
        archives_to_folder(stray, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out.staging*"))


def test_failed_write_leaves_the_old_archive(tmp_path):
    path = tmp_path / "a.pmtiles"
    with P.Writer(path) as w:
        w.add(0, 0, 0, b"old")
        w.finish({})
    old = path.read_bytes()
    with pytest.raises(P.PMTilesError, match="tile 1/0/1 added twice"):
        with P.Writer(path) as w:
            w.add(1, 0, 1, b"a")
            w.add(1, 0, 1, b"b")
            w.finish({})
    with pytest.raises(RuntimeError):
        with ArchiveSetWriter(path) as aw:
            aw.add("height", 0, 0, 0, b"new")
            raise RuntimeError("killed mid-write")
    assert path.read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pmtiles"]  # no staging or temp files
    with pytest.raises(P.PMTilesError, match="no tiles"):
        with P.Writer(tmp_path / "empty.pmtiles") as w:
            w.finish({})
    assert not (tmp_path / "empty.pmtiles").exists()


def test_folder_with_a_stray_file_is_refused(sf_set, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(sf_set, bad)
    z = json.loads((bad / "tilejson.json").read_text())["maxzoom"]
    xdir = next((bad / "height" / str(z)).iterdir())
    (xdir / "notes.txt").write_text("hello")
    with pytest.raises(TileSetError, match="unexpected entry in a tile set: .*notes.txt"):
        list(folder_tiles(bad, "height"))
    (xdir / "notes.txt").unlink()
    (xdir / ".DS_Store").write_bytes(b"")  # dot files are skipped
    assert len(list(folder_tiles(bad, "height"))) == len(_folder_tiles(sf_set, "height"))


# ---------------------------------------------------------------------------------------------
# heightcast convert, as a user runs it

def _convert(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server.cli", "convert", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=300)


@pytest.mark.slow  # heightcast processes
def test_convert_cli_both_ways(sf_set, tmp_path):
    arch = tmp_path / "set.pmtiles"
    r = _convert(str(sf_set), str(arch))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(arch)
    assert arch.is_file() and (tmp_path / "set.color.pmtiles").is_file()
    assert "tiles" in r.stderr and "zoom" in r.stderr
    r = _convert(str(arch), str(tmp_path / "back"))
    assert r.returncode == 0, r.stderr
    for layer in ("height", "color"):
        assert _folder_tiles(tmp_path / "back", layer) == _folder_tiles(sf_set, layer)


@pytest.mark.slow  # heightcast processes
def test_convert_cli_bad_input_exits_2_with_one_line(sf_set, tmp_path):
    bad = tmp_path / "bad.pmtiles"
    bad.write_bytes(b"PMTiles\x07" + bytes(200))
    (tmp_path / "bad.color.pmtiles").write_bytes(b"PMTiles\x03" + bytes(200))
    for args, message in (((str(tmp_path / "nope"), str(tmp_path / "x.pmtiles")), "SRC not found"),
                          ((str(sf_set), str(tmp_path / "x.mbtiles")), "DST must be NAME.pmtiles"),
                          ((str(bad), str(tmp_path / "out")), "PMTiles version 7 not supported"),
                          ((str(sf_set / "tilejson.json"), str(tmp_path / "out")), "neither a tile set folder")):
        r = _convert(*args)
        assert r.returncode == 2, (args, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("heightcast convert:") and message in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_writer_streams_tiles_without_holding_them(tmp_path):
    """3,000 distinct 24 KiB tiles (70 MiB): the writer's traced peak stays a small fraction of
    that (tiles wait in a temp file; the final copy goes in chunks of at most 8 MiB)."""
    import tracemalloc

    rng = np.random.default_rng(0)
    z, n, size = 7, 3000, 24 * 1024
    path = tmp_path / "big.pmtiles"
    tracemalloc.start()
    try:
        with P.Writer(path) as w:
            for i in range(n):
                w.add(z, i % 128, i // 128, rng.bytes(size))
            w.finish({})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert path.stat().st_size > n * size
    assert peak < 12 * 2**20, peak / 2**20
    with P.Reader(path) as r:
        assert len(r.get(z, 5, 3)) == size and r.header.addressed_tiles == n


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_damaged_archives_raise_pmtiles_error_or_read(tmp_path_factory, data):
    """Any byte damage or truncation of a small archive with leaves: opening and reading every
    tile either works or raises PMTilesError -- never another exception, never a hang."""
    d = tmp_path_factory.mktemp("dmg")
    good = d / "good.pmtiles"
    if not good.exists():
        with P.Writer(good, root_max_bytes=40, leaf_start_entries=3) as w:
            for i in range(40):
                w.add(3, i % 8, i // 8, b"t%d" % (i % 7))
            w.finish({"a": [1, 2]})
    blob = bytearray(good.read_bytes())
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(blob) - 1))
        blob[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    p = d / "bad.pmtiles"
    p.write_bytes(bytes(blob))
    try:
        with P.Reader(p) as r:
            _ = r.metadata
            tiles = list(r.tiles())
            r.get(3, 1, 1)
    except P.PMTilesError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
    else:
        assert len(tiles) <= 40


def test_tile_order_does_not_change_the_archive(sf_set, sf_archive, tmp_path):
    """ArchiveSetWriter (what an ingest writing straight to archives uses) takes tiles in any
    order and writes the same bytes as converting the folder: archives are deterministic."""
    ts = TileSet(sf_set)
    items = [(layer, zxy, data) for layer in ("color", "height") for zxy, data in _folder_tiles(sf_set, layer).items()]
    random.Random(11).shuffle(items)
    out = tmp_path / "shuffled.pmtiles"
    with ArchiveSetWriter(out) as w:
        for layer, (z, x, y), data in items:
            w.add(layer, z, x, y, data)
        headers = w.finish(ts.tilejson, ts.metadata, read_ranges_document(sf_set))
    assert out.read_bytes() == sf_archive.read_bytes()
    assert colour_archive_path(out).read_bytes() == colour_archive_path(sf_archive).read_bytes()
    assert headers["height"].addressed_tiles == len(_folder_tiles(sf_set, "height"))
