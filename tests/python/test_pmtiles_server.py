"""PMTiles archives end to end over real HTTP (issue 14, item 5).

``heightcast ingest --out NAME.pmtiles`` writes the pair of archives (and nothing half-written on a
failure); a server started with ``--tile-format pmtiles`` ingests a real USGS DEM into archives and
serves exactly the tile bytes a folder-format server serves for the same upload (TileJSON, height
and colour tiles, ranges.json, ETag / 304 / CORS / HEAD), and serves the archive files themselves
with HTTP Range (206, suffix ranges, 416, If-Range, If-Match, CORS exposing Content-Range) so that
the protomaps ``pmtiles`` Python reader, given only an httpx range fetch, reads every tile back.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from pmtiles.reader import Reader as ProtomapsReader

from ingest import pmtiles as P
from ingest.pmtiles_tileset import RANGES_KEY, open_tileset
from server.routes import tiles as tiles_routes
from tests.python.server_harness import REPO, ServerProcess, decode_png

DEM = "San_Fran_North.dem"
ORIGIN = "https://map.example.org"


@pytest.fixture(scope="module")
def pair(tmp_path_factory, usgsdem_dir):
    """A folder-format and an archive-format server, each given the same upload, ingested."""
    root = tmp_path_factory.mktemp("srv_pmtiles")
    folder_srv = ServerProcess(root / "folder")
    archive_srv = ServerProcess(root / "archive", args=("--tile-format", "pmtiles"))
    with folder_srv, archive_srv:
        out = {}
        for kind, srv in (("folder", folder_srv), ("archive", archive_srv)):
            with srv.client() as c:
                r = srv.upload(c, usgsdem_dir / DEM)
                assert r.status_code == 202, r.text
                out[kind] = (srv, r.json())
        for srv, r in out.values():
            with srv.client() as c:
                job = srv.wait_job(c, r["job_id"], timeout=180)
                assert job["state"] == "done", job
        yield out


def _ds(srv, r) -> dict:
    with srv.client() as c:
        return c.get(r["url"]).json()


def _tiles_of(folder: Path, layer: str) -> list[tuple[int, int, int]]:
    return sorted((int(p.parent.parent.name), int(p.parent.name), int(p.stem))
                  for p in (folder / layer).glob("*/*/*.png"))


def test_archive_server_stores_archives_and_the_folder_server_folders(pair):
    fsrv, fr = pair["folder"]
    asrv, ar = pair["archive"]
    ffolder = fsrv.data_dir / "datasets" / fr["id"]
    afolder = asrv.data_dir / "datasets" / ar["id"]
    assert (ffolder / "height").is_dir() and not (ffolder / "tiles.pmtiles").exists()
    names = sorted(p.name for p in afolder.iterdir())
    assert "height" not in names and "color" not in names, names
    assert {"tiles.pmtiles", "tiles.color.pmtiles", "tilejson.json", "metadata.json", "ranges.json"} <= set(names)
    assert P.is_pmtiles(afolder / "tiles.pmtiles") and P.is_pmtiles(afolder / "tiles.color.pmtiles")
    assert not list((asrv.data_dir / "work").iterdir())  # the job's work folder went with the publish
    ads, fds = _ds(asrv, ar), _ds(fsrv, fr)
    assert ads["tile_format"] == "pmtiles" and ads["pmtiles_url"] == f"{ar['url']}/tiles.pmtiles"
    assert ads["color_pmtiles_url"] == f"{ar['url']}/tiles.color.pmtiles"
    assert fds["tile_format"] == "folder" and fds["pmtiles_url"] is None


def test_archive_server_serves_the_same_tiles_tilejson_and_ranges_as_the_folder_server(pair):
    fsrv, fr = pair["folder"]
    asrv, ar = pair["archive"]
    ffolder = fsrv.data_dir / "datasets" / fr["id"]
    with fsrv.client() as fc, asrv.client() as ac:
        for layer in ("height", "color"):
            tiles = _tiles_of(ffolder, layer)
            assert len(tiles) > 10
            for z, x, y in tiles:
                a = ac.get(f"{ar['url']}/{layer}/{z}/{x}/{y}.png")
                f = fc.get(f"{fr['url']}/{layer}/{z}/{x}/{y}.png")
                assert a.status_code == f.status_code == 200, (layer, z, x, y, a.text)
                assert a.content == f.content, (layer, z, x, y)
                assert a.headers["etag"] == f.headers["etag"]
                assert a.headers["content-type"] == "image/png"
            z = tiles[-1][0]
            assert (z, 0, 0) not in tiles
            missing = ac.get(f"{ar['url']}/{layer}/{z}/0/0.png")  # in the grid, not in the archive
            assert missing.status_code == 404 and f"no {layer} tile" in missing.json()["detail"]
        assert decode_png(ac.get(f"{ar['url']}/height/{tiles[0][0]}/{tiles[0][1]}/{tiles[0][2]}.png")
                          .content).shape[:2] == (256, 256)
        tj_a = ac.get(f"{ar['url']}/tilejson.json").json()
        tj_f = fc.get(f"{fr['url']}/tilejson.json").json()
        assert tj_a["tiles"] == [f"{asrv.url}{ar['url']}/height/{{z}}/{{x}}/{{y}}.png"]
        for k in ("bounds", "minzoom", "maxzoom", "encoding", "center"):
            assert tj_a[k] == tj_f[k], k
        ra, rf = ac.get(f"{ar['url']}/ranges.json"), fc.get(f"{fr['url']}/ranges.json")
        assert ra.status_code == rf.status_code == 200
        assert ra.json() == rf.json() and len(ra.json()["ranges"]) > 10


def test_archive_ranges_are_served_from_the_archive_metadata(pair):
    """The ranges.json route of an archive-backed set serves the height archive's
    heightcast_ranges (the file beside the archives is not needed: moved away here), with ETag,
    304 and CORS as the folder's."""
    asrv, ar = pair["archive"]
    afolder = asrv.data_dir / "datasets" / ar["id"]
    with P.Reader(afolder / "tiles.pmtiles") as rd:
        want = rd.metadata[RANGES_KEY]
    beside = afolder / "ranges.json"
    aside = afolder.parent / f".{ar['id']}-ranges.json"
    beside.rename(aside)
    try:
        with asrv.client() as ac:
            r = ac.get(f"{ar['url']}/ranges.json", headers={"Origin": ORIGIN})
            assert r.status_code == 200, r.text
            assert r.json() == want and r.json() == json.loads(aside.read_text())
            assert r.headers["access-control-allow-origin"] == "*" and r.headers["content-type"] == "application/json"
            again = ac.get(f"{ar['url']}/ranges.json", headers={"If-None-Match": r.headers["etag"]})
            assert again.status_code == 304
    finally:
        aside.rename(beside)


@pytest.mark.parametrize("origin", [None, ORIGIN])
def test_archive_tiles_have_etag_304_cors_vary_and_head(pair, origin):
    asrv, ar = pair["archive"]
    z = httpx.get(f"{asrv.url}{ar['url']}/tilejson.json").json()["maxzoom"]
    with P.Reader(asrv.data_dir / "datasets" / ar["id"] / "tiles.color.pmtiles") as reader:
        stored = [t for t in (P.tileid_to_zxy(e[0]) for e in reader.entries()) if t[0] == z]
    # a different tile per parameter, so "cold" really is the first request for it
    _, x, y = stored[len(stored) // 2 + (1 if origin else 0)]
    url = f"{ar['url']}/color/{z}/{x}/{y}.png"
    with asrv.client() as c:
        hdr = {"Origin": origin} if origin else {}
        for attempt in ("cold", "cached"):  # the second answer comes from the tile cache's fast path
            r = c.get(url, headers=hdr)
            assert r.status_code == 200, (attempt, r.text)
            assert r.headers["access-control-allow-origin"] == "*" and "Origin" in r.headers["vary"]
            assert "immutable" in r.headers["cache-control"]
            etag = r.headers["etag"]
            n = c.get(url, headers={**hdr, "If-None-Match": etag})
            assert n.status_code == 304 and n.content == b"" and n.headers["etag"] == etag
            h = c.head(url, headers=hdr)
            assert h.status_code == 200 and h.content == b"" and h.headers["etag"] == etag
            assert int(h.headers["content-length"]) == len(r.content)


def _archive_bytes(srv, r, name="tiles.pmtiles") -> bytes:
    return (srv.data_dir / "datasets" / r["id"] / name).read_bytes()


def test_range_requests_on_the_archive(pair):
    asrv, ar = pair["archive"]
    whole = _archive_bytes(asrv, ar)
    size = len(whole)
    url = f"{ar['url']}/tiles.pmtiles"
    with asrv.client() as c:
        assert size > 2 * tiles_routes.ONE_READ  # so the whole file and long ranges are streamed
        full = c.get(url)
        assert full.status_code == 200 and full.content == whole and full.headers["content-length"] == str(size)
        assert full.headers["accept-ranges"] == "bytes" and full.headers["content-type"] == "application/vnd.pmtiles"
        etag = full.headers["etag"]

        head = c.get(url, headers={"Range": "bytes=0-126"})
        assert head.status_code == 206, head.text
        assert head.headers["content-range"] == f"bytes 0-126/{size}" and head.headers["content-length"] == "127"
        assert head.content == whole[:127] and head.content[:8] == b"PMTiles\x03"
        h = P.Header.unpack(head.content)
        assert h.root_offset == 127 and h.tile_type == P.TILE_PNG

        suffix = c.get(url, headers={"Range": "bytes=-1000"})
        assert suffix.status_code == 206 and suffix.content == whole[-1000:]
        assert suffix.headers["content-range"] == f"bytes {size - 1000}-{size - 1}/{size}"
        open_end = c.get(url, headers={"Range": f"bytes={size - 10}-"})
        assert open_end.status_code == 206 and open_end.content == whole[-10:]
        past = c.get(url, headers={"Range": f"bytes=100-{size * 2}"})  # clipped to the end
        assert past.status_code == 206 and past.content == whole[100:]
        assert past.headers["content-range"] == f"bytes 100-{size - 1}/{size}"
        big_suffix = c.get(url, headers={"Range": f"bytes=-{size * 3}"})
        assert big_suffix.status_code == 206 and big_suffix.content == whole

        for bad in (f"bytes={size}-", f"bytes={size + 5}-{size + 9}", "bytes=10-5", "bytes=-0", "bytes=abc",
                    "bytes=0-1,5-6", "bytes=", "bytes=1-2-3", "bytes=٣-٤", "bytes=+1-2"):
            r = c.get(url, headers={"Range": bad.encode()})  # bytes: httpx sends non-ASCII as is
            assert r.status_code == 416, (bad, r.status_code)
            assert r.headers["content-range"] == f"bytes */{size}", bad
            assert len(r.json()["detail"].splitlines()) == 1
            assert r.headers["access-control-allow-origin"] == "*"

        other_unit = c.get(url, headers={"Range": "items=0-5"})
        assert other_unit.status_code == 200 and other_unit.content == whole

        same = c.get(url, headers={"Range": "bytes=0-9", "If-Range": etag})
        assert same.status_code == 206 and same.content == whole[:10]
        changed = c.get(url, headers={"Range": "bytes=0-9", "If-Range": '"0-0"'})
        assert changed.status_code == 200 and changed.content == whole
        assert c.get(url, headers={"If-None-Match": etag}).status_code == 304
        assert c.get(url, headers={"Range": "bytes=0-9", "If-Match": etag}).status_code == 206
        assert c.get(url, headers={"Range": "bytes=0-9", "If-Match": '"nope"'}).status_code == 412
        hd = c.head(url, headers={"Range": "bytes=0-126"})
        assert hd.status_code == 206 and hd.content == b"" and hd.headers["content-length"] == "127"
        hd = c.head(url)  # streamed: the head only
        assert hd.status_code == 200 and hd.content == b"" and hd.headers["content-length"] == str(size)

        colour = c.get(f"{ar['url']}/tiles.color.pmtiles", headers={"Range": "bytes=0-126"})
        assert colour.status_code == 206 and colour.content == _archive_bytes(asrv, ar, "tiles.color.pmtiles")[:127]


def test_archive_is_readable_from_another_origin(pair):
    """What a MapLibre page elsewhere needs: the preflight allows Range / If-Match, and the range
    response exposes Content-Range, Accept-Ranges and ETag to the page's script."""
    asrv, ar = pair["archive"]
    url = f"{ar['url']}/tiles.pmtiles"
    with asrv.client() as c:
        pre = c.options(url, headers={"Origin": ORIGIN, "Access-Control-Request-Method": "GET",
                                      "Access-Control-Request-Headers": "range, if-match"})
        assert pre.status_code == 200, pre.text
        allowed = pre.headers["access-control-allow-headers"].lower()
        assert "range" in allowed and "if-match" in allowed
        r = c.get(url, headers={"Origin": ORIGIN, "Range": "bytes=0-126"})
        assert r.status_code == 206
        exposed = {h.strip().lower() for h in r.headers["access-control-expose-headers"].split(",")}
        assert {"content-range", "accept-ranges", "etag", "content-length"} <= exposed, exposed
        assert r.headers["access-control-allow-origin"] == "*" and "Origin" in r.headers["vary"]


def test_folder_server_has_no_archives_and_says_why(pair):
    fsrv, fr = pair["folder"]
    with fsrv.client() as c:
        for name in ("tiles.pmtiles", "tiles.color.pmtiles"):
            r = c.get(f"{fr['url']}/{name}")
            assert r.status_code == 404 and "tile set folder" in r.json()["detail"], r.text
        assert c.get("/api/datasets/0123456789abcdef/tiles.pmtiles").status_code == 404


def test_protomaps_reader_reads_the_served_archive_over_range_requests(pair):
    """The ``pmtiles`` package's reader, fed only by HTTP range requests, gets every tile the server
    serves on its XYZ routes, and the metadata names the set."""
    fsrv, fr = pair["folder"]
    asrv, ar = pair["archive"]
    asked = []
    with asrv.client() as c, fsrv.client() as fc:
        for layer, name in (("height", "tiles.pmtiles"), ("color", "tiles.color.pmtiles")):
            url = f"{ar['url']}/{name}"

            def get_bytes(offset: int, length: int) -> bytes:
                r = c.get(url, headers={"Range": f"bytes={offset}-{offset + length - 1}"})
                assert r.status_code == 206, r.text
                assert r.headers["content-range"].startswith(f"bytes {offset}-{offset + length - 1}/")
                asked.append(length)
                return r.content

            reader = ProtomapsReader(get_bytes)
            header = reader.header()
            tj = fc.get(f"{fr['url']}/tilejson.json").json()
            assert header["min_zoom"] == tj["minzoom"] and header["max_zoom"] == tj["maxzoom"]
            md = reader.metadata()
            assert md["heightcast"]["layer"] == layer and md["bounds"] == tj["bounds"]
            tiles = _tiles_of(fsrv.data_dir / "datasets" / fr["id"], layer)
            for z, x, y in tiles:
                assert reader.get(z, x, y) == fc.get(f"{fr['url']}/{layer}/{z}/{x}/{y}.png").content, (layer, z, x, y)
            z, x, y = tiles[-1]
            assert reader.get(z, (x + 7) % (1 << z), (y + 7) % (1 << z)) is None
    assert asked and max(asked) < len(_archive_bytes(asrv, ar))  # never the whole file


# -- heightcast ingest --out NAME.pmtiles ----------------------------------------------------------------
def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "server.cli", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def test_cli_ingest_to_pmtiles_writes_the_pair_the_folder_ingest_holds(tmp_path, usgsdem_dir):
    dem = usgsdem_dir / DEM
    out = tmp_path / "sets" / "sf.pmtiles"
    r = _cli("ingest", dem, "--out", out, "--executor", "threads")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["sf.color.pmtiles", "sf.pmtiles"]  # no temporaries
    ref = tmp_path / "folder"
    assert _cli("ingest", dem, "--out", ref, "--executor", "threads").returncode == 0
    with open_tileset(out) as arch, open_tileset(ref) as folder:
        assert arch.kind == "pmtiles" and folder.kind == "folder"
        assert arch.tilejson == folder.tilejson

        def untimed(md: dict) -> dict:  # two runs differ only in when and how long they ran
            return {k: v for k, v in md.items() if not k.startswith("time") and k != "created"}

        assert untimed(arch.metadata) == untimed(folder.metadata) and "bounds" in arch.metadata
        for layer in ("height", "color"):
            a, f = list(arch.tiles(layer)), list(folder.tiles(layer))
            assert len(a) == len(f) > 10 and a == f, layer


def test_cli_ingest_failure_publishes_nothing_and_keeps_existing_archives(tmp_path, usgsdem_dir):
    out = tmp_path / "set.pmtiles"
    assert _cli("ingest", usgsdem_dir / "39079G6_truncated.dem", "--out", out).returncode == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    bad = tmp_path / "broken.dem"
    bad.write_bytes(b"not a DEM at all " * 200)
    r = _cli("ingest", bad, "--out", out)
    last = r.stderr.strip().splitlines()[-1]  # progress lines, then the one-line error
    assert r.returncode == 2 and last.startswith("heightcast ingest: ") and "broken.dem" in last, r.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name != "broken.dem"} == before
    r = _cli("ingest", usgsdem_dir / "39079G6_truncated.dem", "--out", tmp_path / "x.color.pmtiles")
    assert r.returncode == 2 and "NAME.pmtiles" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "x.color.pmtiles").exists()
    assert sorted(before) == sorted(p.name for p in tmp_path.iterdir() if p.name != "broken.dem")


def test_archive_dataset_has_its_thumbnail_and_usdz_export(pair):
    """The thumbnail is rendered before the tiles go into archives; the USDZ export job reads the
    archives (converted back to a folder in its work folder) and publishes beside them."""
    asrv, ar = pair["archive"]
    ds = _ds(asrv, ar)
    with asrv.client() as c:
        thumb = c.get(ds["thumbnail_url"])
        assert thumb.status_code == 200 and thumb.content[:4] == b"\x89PNG"
        r = c.get(ds["export_url"], headers=asrv.auth)
        assert r.status_code == 202, r.text
        job = asrv.wait_job(c, r.json()["job_id"], timeout=240)
        assert job["state"] == "done", job
        usdz = c.get(ds["export_url"])
        assert usdz.status_code == 200 and usdz.content[:2] == b"PK" and len(usdz.content) > 10000
    folder = asrv.data_dir / "datasets" / ar["id"]
    assert (folder / "export.usdz").is_file() and not (folder / "height").exists()
    assert not list((asrv.data_dir / "work").iterdir())
