"""Uploads through the real ingest: every shared USGS DEM over HTTP, its tiles against GDAL, bad
files refused, a worker killed mid-ingest, 20 concurrent uploads under tile reads, schemathesis.

Referees: gdalwarp (bilinear, ``-et 0``, the same pinned 3-parameter NAD27 -> WGS84 shift as the
tiles parity test, so the comparison is of heights, not of datum choices) on the grids wide enough
to warp; GDAL's own reading (``reference/*.npy``, converted to metres) for the value range of all.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import psutil
import pytest

from tests.helpers import require
from server.catalogue import Catalogue
from tests.python.server_harness import ServerProcess, bomb_geotiff, bomb_png, decode_png, terrarium_decode

NAD27 = "+ellps=clrk66 +towgs84=-8,160,176"
DATUMS = {"North_American_Datum_1927": NAD27, "North_American_Datum_1983": "+ellps=GRS80 +towgs84=0,0,0",
          "World_Geodetic_System_1972": "+ellps=WGS72 +towgs84=0,0,4.5,0,0,0.554,0.2263"}
WARPABLE = {"San_Fran_North.dem", "San_Fran_North_unblocked.dem", "jacksboro_geo.dem"}
FEET = 0.3048


def shared_dems(usgsdem_dir: Path) -> list[Path]:
    return sorted(p for p in usgsdem_dir.iterdir() if p.is_file() and p.suffix != ".md")


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_ingest")
    # no write rate limit here (test_server_http proves it): schemathesis must reach POST/DELETE's logic
    with ServerProcess(root / "data", workers=2, env={"HEIGHTCAST_WRITE_BURST": "100000"}) as s:
        yield s


@pytest.fixture(scope="module")
def uploaded(srv, usgsdem_dir):
    """Every shared DEM uploaded once, up front, so their jobs run while the tests look."""
    out = {}
    with srv.client() as c:
        for path in shared_dems(usgsdem_dir):
            out[path.name] = srv.upload(c, path)
    return out


def lonlat_to_tile(lon: float, lat: float, z: int) -> tuple[int, int]:
    n = 1 << z
    x = int((lon + 180.0) / 360.0 * n)
    lat_r = math.radians(max(-85.0511, min(85.0511, lat)))
    y = int((1.0 - math.asinh(math.tan(lat_r)) / math.pi) / 2.0 * n)
    return min(max(x, 0), n - 1), min(max(y, 0), n - 1)


def tile_bounds_3857(z: int, x: int, y: int) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) Web Mercator metres of XYZ tile (y from the north)."""
    half = math.pi * 6378137.0
    size = 2 * half / (1 << z)
    return -half + x * size, half - (y + 1) * size, -half + (x + 1) * size, half - y * size


def fetch_mosaic(c, ds_id: str, z: int, xr: range, yr: range) -> np.ndarray:
    rows = []
    for y in yr:
        row = []
        for x in xr:
            r = c.get(f"/api/datasets/{ds_id}/height/{z}/{x}/{y}.png")
            if r.status_code == 404:
                row.append(np.full((256, 256), np.nan, np.float32))
                continue
            assert r.status_code == 200, r.text
            px = decode_png(r.content)
            h = terrarium_decode(px[..., :3])
            if px.shape[-1] == 4:
                h[px[..., 3] == 0] = np.nan  # transparent = void
            row.append(h)
        rows.append(np.hstack(row))
    return np.vstack(rows)


def gdal_mosaic(src: Path, ref: dict, z: int, xr: range, yr: range, tmp: Path) -> np.ndarray:
    datum = DATUMS[ref["datum"]]
    if ref.get("utm_zone"):
        s_srs = f"+proj=utm +zone={ref['utm_zone']} {datum} +units=m +no_defs"
    else:
        s_srs = f"+proj=longlat {datum} +no_defs"
    xmin, _, _, ymax = tile_bounds_3857(z, xr.start, yr.start)
    _, ymin, xmax, _ = tile_bounds_3857(z, xr.stop - 1, yr.stop - 1)
    cols, rows = len(xr) * 256, len(yr) * 256
    out = tmp / f"{src.name}.bin"
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-s_srs", s_srs, "-t_srs", "EPSG:3857", "-r", "bilinear",
                    "-et", "0", "-te", repr(xmin), repr(ymin), repr(xmax), repr(ymax), "-ts", str(cols), str(rows),
                    "-ot", "Float32", "-dstnodata", "-99999", "-of", "ENVI", str(src), str(out)], check=True)
    a = np.fromfile(out, dtype=np.float32).reshape(rows, cols)
    a[a == -99999] = np.nan
    return a * (FEET if ref.get("units") == "ft" else 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["022gdeme_truncated", "114p01_0100_deme_truncated.dem", "39079G6_truncated.dem",
                                  "4619old_truncated.dem", "San_Fran_North.dem", "San_Fran_North_unblocked.dem",
                                  "fema06-140cm_2995441b_truncated.dem", "jacksboro_geo.dem", "record_1025_crlf.dem",
                                  "record_1025_ending_with_linefeed.dem", "usgsdem_with_spaces_after_byte_864.dem"])
def test_shared_dem_upload_ingests_and_tiles_hold_its_heights(srv, uploaded, usgsdem_dir, tmp_path, name):
    r = uploaded[name]
    ref_name = name if (usgsdem_dir / "reference" / f"{name}.npy").exists() else name.replace("_crlf", "_ending_with_linefeed")
    ref_npy = usgsdem_dir / "reference" / f"{ref_name}.npy"
    if not ref_npy.exists():  # GDAL cannot read it either (the header-only FEMA file): refused, with why
        assert r.status_code == 422 and "byte" in r.json()["detail"], r.text
        return
    ref = json.loads((usgsdem_dir / "reference" / f"{ref_name}.json").read_text())
    heights = np.load(ref_npy) * (FEET if ref.get("units") == "ft" else 1.0)
    assert r.status_code == 202, r.text
    with srv.client() as c:
        job = srv.wait_job(c, r.json()["job_id"], timeout=150)
        if not np.isfinite(heights).any():  # all void: nothing to tile, and the job says so
            assert job["state"] == "failed" and "no valid elevations" in job["error"], job
            assert c.get(r.json()["url"]).json()["state"] == "failed"
            return
        assert job["state"] == "done", job
        ds = c.get(r.json()["url"]).json()
        assert ds["state"] == "ready" and ds["source"]["filename"] == name
        tj = c.get(ds["tilejson_url"]).json()
        z = tj["maxzoom"]
        west, south, east, north = tj["bounds"]
        x0, y0 = lonlat_to_tile(west, north, z)
        x1, y1 = lonlat_to_tile(east, south, z)
        xr, yr = range(x0, min(x1, x0 + 7) + 1), range(y0, min(y1, y0 + 7) + 1)
        ours = fetch_mosaic(c, ds["id"], z, xr, yr)
    valid = ours[np.isfinite(ours)]
    assert valid.size > 0
    lo, hi = float(np.nanmin(heights)), float(np.nanmax(heights))
    assert lo - 0.01 <= valid.min() and valid.max() <= hi + 0.01, (valid.min(), valid.max(), lo, hi)
    if name in WARPABLE:
        require(shutil.which("gdalwarp") is not None, "gdalwarp (Debian gdal-bin) not installed")
        theirs = gdal_mosaic(usgsdem_dir / name, ref, z, xr, yr, tmp_path)
        both = np.isfinite(ours) & np.isfinite(theirs)
        assert both.sum() > 0.5 * np.isfinite(theirs).sum()
        p95 = float(np.percentile(np.abs(ours[both] - theirs[both]), 95))
        assert p95 < 0.5, f"{name}: p95 |served - gdalwarp| = {p95:.3f} m over {both.sum()} px"


def _sf(usgsdem_dir) -> bytearray:
    return bytearray((usgsdem_dir / "San_Fran_North.dem").read_bytes())


@pytest.mark.parametrize("case", ["truncated", "posts_1e9"])
def test_unreadable_dem_is_422_with_the_readers_message(srv, usgsdem_dir, tmp_path, case):
    data = _sf(usgsdem_dir)
    if case == "truncated":
        data = data[:1500]  # the A record and the start of the first profile
        expect = "profile"
    else:
        data[858:864] = b"999999"  # 999999 profiles ...
        data[618:642] = b"  4.208000000000000D+006"  # ... of ~1000 rows (NW corner 16 km further north)
        expect = "limit"
        data = data[:200_000]
    path = tmp_path / f"{case}.dem"
    path.write_bytes(bytes(data))
    with srv.client() as c:
        r = srv.upload(c, path)
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        assert expect in detail and "byte" in detail and str(tmp_path) not in detail, detail
        assert c.get("/api/datasets").status_code == 200


@pytest.mark.parametrize("kind", ["geotiff", "png"])
def test_decompression_bomb_is_refused_before_its_pixels_are_decoded(srv, tmp_path, kind):
    """A ~1 MB deflate GeoTIFF declaring 1 GiB of float32 (or a 128 KB PNG declaring 128 MiB): 422 at
    once, naming the ratio; before this bound the probe decoded it (~10 s, 2 GB) and accepted it."""
    if kind == "geotiff":
        path, params = bomb_geotiff(tmp_path / "bomb.tif"), {}
    else:
        path, params = bomb_png(tmp_path / "bomb.png"), {"extent": "0,0,1000,1000"}
    with srv.client() as c:
        t0 = time.monotonic()
        r = c.post("/api/datasets", params={"filename": path.name, **params}, content=path.read_bytes(),
                   headers={**srv.auth, "Content-Type": "application/octet-stream"})
        elapsed = time.monotonic() - t0
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        assert "decompression bomb" in detail and ":1 compression" in detail and str(path.stat().st_size) in detail
        assert elapsed < 5.0, f"refusing took {elapsed:.1f} s: the pixels were decoded"
        assert c.get("/api/datasets").status_code == 200
    assert not list((srv.data_dir / "uploads").glob(f"*{path.suffix}"))


class _RssPeak(threading.Thread):
    """The peak resident memory of one process, sampled every 10 ms until stopped."""

    def __init__(self, pid: int):
        super().__init__(daemon=True)
        self.proc, self.peak, self.done = psutil.Process(pid), 0, threading.Event()

    def run(self):
        while not self.done.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(0.01)


@pytest.mark.parametrize("form", ["raw", "multipart"])
def test_large_upload_streams_to_disk_with_flat_server_memory(srv, usgsdem_dir, form):
    """A 256 MiB body (a real DEM, then blank padding, generated on the fly) raises the server's RSS by
    far less than its size; the stored file is every byte. (bench_upload.py: the 1 GiB figure.)"""
    head, total, chunk = (usgsdem_dir / "San_Fran_North.dem").read_bytes(), 256 << 20, b" " * (1 << 20)
    boundary = b"hcboundary0123456789"
    pre = (b"--" + boundary + b'\r\nContent-Disposition: form-data; name="file"; filename="big.dem"\r\n'
           b"Content-Type: application/octet-stream\r\n\r\n") if form == "multipart" else b""
    post = b"\r\n--" + boundary + b"--\r\n" if form == "multipart" else b""

    def body():
        yield pre + head
        sent = len(head)
        while sent < total:
            n = min(len(chunk), total - sent)
            yield chunk[:n]
            sent += n
        yield post

    ctype = f"multipart/form-data; boundary={boundary.decode()}" if form == "multipart" else "application/octet-stream"
    time.sleep(0.3)
    idle = psutil.Process(srv.proc.pid).memory_info().rss
    sampler = _RssPeak(srv.proc.pid)
    sampler.start()
    try:
        with srv.client(timeout=120) as c:
            r = c.post("/api/datasets", params={"filename": "big.dem"}, content=body(),
                       headers={**srv.auth, "Content-Type": ctype, "Content-Length": str(len(pre) + total + len(post))})
    finally:
        sampler.done.set()
        sampler.join()
    assert r.status_code == 202, r.text
    assert r.json()["bytes"] == total
    with srv.client() as c:  # the ingest of 256 MiB of padding is not what this test is about
        assert c.delete(r.json()["url"], headers=srv.auth).status_code == 204
    grew = sampler.peak - idle
    assert grew < 48 << 20, f"server RSS grew {grew / 2**20:.0f} MiB during a {total >> 20} MiB upload"


def test_filename_is_text_only(srv, usgsdem_dir):
    with srv.client() as c:
        r = c.post("/api/datasets", params={"filename": "../../../etc/passwd.dem", "name": "x\x00\x1b[31mred"},
                   content=(usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem").read_bytes(),
                   headers={**srv.auth, "Content-Type": "application/octet-stream"})
        assert r.status_code == 202, r.text
        ds = c.get(r.json()["url"]).json()
        assert ds["source"]["filename"] == "../../../etc/passwd.dem" and ds["name"] == "x[31mred"
        srv.wait_job(c, r.json()["job_id"])
    assert not (srv.data_dir.parent / "etc").exists()


def test_multipart_upload_is_accepted(srv, usgsdem_dir):
    path = usgsdem_dir / "39079G6_truncated.dem"
    with srv.client() as c:
        r = c.post("/api/datasets", files={"file": (path.name, path.read_bytes(), "application/octet-stream")},
                   data={"name": "multipart quad"}, headers=srv.auth)
        assert r.status_code == 202, r.text
        assert r.json()["kind"] == "usgsdem" and r.json()["bytes"] == path.stat().st_size
        job = srv.wait_job(c, r.json()["job_id"])
        assert job["state"] == "done", job
        assert c.get(r.json()["url"]).json()["name"] == "multipart quad"


def test_worker_killed_mid_ingest_fails_the_job_and_the_next_upload_works(srv, usgsdem_dir):
    import os
    import signal

    path = usgsdem_dir / "record_1025_ending_with_linefeed.dem"  # z17: a second or two of tiles to cut
    cat = Catalogue(srv.data_dir / "catalogue.sqlite")  # read straight from SQLite: no HTTP round trip
    with srv.client() as c:
        for _attempt in range(4):  # the ingest is fast: if it finishes before the kill lands, again
            r = srv.upload(c, path)
            job_id = r.json()["job_id"]
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                job = cat.job(job_id)
                if job.state == "running" and job.message.startswith("tiles") and job.worker_pid:
                    break
                assert job.state in ("queued", "running"), job
                time.sleep(0.005)
            os.kill(job.worker_pid, signal.SIGKILL)
            job = srv.wait_job(c, job_id)
            if job["state"] == "failed":
                break
        assert job["state"] == "failed" and "SIGKILL" in job["error"], job
        assert c.get(r.json()["url"]).json()["state"] == "failed"
        assert not (srv.data_dir / "datasets" / r.json()["id"]).exists()  # nothing half-written published
        assert not (srv.data_dir / "work" / job_id).exists()
        again = srv.upload(c, usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem")
        assert srv.wait_job(c, again.json()["job_id"])["state"] == "done"


def test_twenty_concurrent_uploads_under_tile_reads_all_complete(srv, usgsdem_dir):
    small = [usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem", usgsdem_dir / "39079G6_truncated.dem"]
    with srv.client() as c:
        first = srv.upload(c, small[0])
        srv.wait_job(c, first.json()["job_id"])
        tj = c.get(f"/api/datasets/{first.json()['id']}/tilejson.json").json()
        tile_url = tj["tiles"][0].format(z=tj["minzoom"], x=0, y=0).replace(srv.url, "")
        z = tj["minzoom"]
        west, _, _, north = tj["bounds"]
        x, y = lonlat_to_tile(west, north, z)
        tile_url = f"/api/datasets/{first.json()['id']}/height/{z}/{x}/{y}.png"
        reference = c.get(tile_url)
        assert reference.status_code == 200
    stop = threading.Event()
    reads = {"ok": 0, "bad": []}

    def reader():
        with srv.client() as rc:
            while not stop.is_set():
                resp = rc.get(tile_url)
                if resp.status_code == 200 and resp.content == reference.content:
                    reads["ok"] += 1
                else:
                    reads["bad"].append(resp.status_code)

    def upload(i):
        with srv.client(timeout=60) as uc:
            return srv.upload(uc, small[i % 2], name=f"concurrent {i}")

    readers = [threading.Thread(target=reader) for _ in range(2)]
    for t in readers:
        t.start()
    try:
        with ThreadPoolExecutor(20) as pool:
            responses = list(pool.map(upload, range(20)))
        assert [r.status_code for r in responses] == [202] * 20, [r.text for r in responses if r.status_code != 202]
        ids = {r.json()["id"] for r in responses}
        assert len(ids) == 20
        with srv.client() as c:
            jobs = [srv.wait_job(c, r.json()["job_id"], timeout=150) for r in responses]
            listing = {d["id"]: d for d in c.get("/api/datasets").json()}
    finally:
        stop.set()
        for t in readers:
            t.join()
    assert [j["state"] for j in jobs] == ["done"] * 20, [j["error"] for j in jobs if j["state"] != "done"]
    assert ids <= set(listing) and all(listing[i]["state"] == "ready" for i in ids)
    assert sorted(listing[i]["name"] for i in ids) == sorted(f"concurrent {i}" for i in range(20))
    assert reads["bad"] == [] and reads["ok"] > 20


def test_thumbnail_is_rendered_and_usdz_made_on_first_request(srv, uploaded, tmp_path):
    r = uploaded["San_Fran_North.dem"]
    with srv.client() as c:
        assert srv.wait_job(c, r.json()["job_id"])["state"] == "done"
        ds = c.get(r.json()["url"]).json()
        assert ds["thumbnail_url"], "no thumbnail: " + srv.log()[-2000:]
        thumb = c.get(ds["thumbnail_url"])
        assert thumb.status_code == 200 and thumb.headers["content-type"] == "image/png"
        px = decode_png(thumb.content)
        assert px.shape[:2] == (200, 320) and px[..., :3].std() > 1.0  # a picture, not a blank
        assert c.get(ds["export_url"]).status_code == 401  # making it is work: the token's
        first = c.get(ds["export_url"], headers=srv.auth)
        assert first.status_code == 202 and first.json()["job_url"]
        again = c.get(ds["export_url"])  # one export job per dataset
        assert again.status_code in (200, 202) and (again.status_code == 200 or
                                                    again.json()["job_id"] == first.json()["job_id"])
        job = srv.wait_job(c, first.json()["job_id"], timeout=120)
        assert job["state"] == "done", job
        usdz = c.get(ds["export_url"])
        assert usdz.status_code == 200 and usdz.content[:4] == b"PK\x03\x04"
        assert usdz.headers["content-type"] == "model/vnd.usdz+zip"
    from pxr import Usd, UsdGeom

    package = tmp_path / "served.usdz"
    package.write_bytes(usdz.content)
    stage = Usd.Stage.Open(str(package))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1 and len(UsdGeom.Mesh(meshes[0]).GetPointsAttr().Get()) > 1000


def test_export_of_a_one_profile_dem_fails_as_422_naming_the_shape(srv, uploaded):
    """A dataset whose terrain is one profile wide ingests, but cannot be a mesh: 422 with the exporter's line."""
    r = uploaded["022gdeme_truncated"]  # one CDED profile: its tile set is one post wide
    with srv.client() as c:
        assert srv.wait_job(c, r.json()["job_id"])["state"] == "done"
        ds = c.get(r.json()["url"]).json()
        first = c.get(ds["export_url"], headers=srv.auth)
        assert first.status_code == 202, first.text
        job = srv.wait_job(c, first.json()["job_id"], timeout=120)
        assert job["state"] == "failed" and job["error"], job
        failed = c.get(ds["export_url"])
        assert failed.status_code == 422, failed.text
        detail = failed.json()["detail"]
        assert "export" in detail and "\n" not in detail and job["error"] in detail
        assert c.get("/api/datasets").status_code == 200  # and the server still answers


def test_first_start_registers_the_samples_without_blocking(tmp_path):
    t0 = time.monotonic()
    s = ServerProcess(tmp_path / "data", samples=True).start()
    try:
        started = time.monotonic() - t0
        with s.client() as c:
            assert c.get("/api/datasets").status_code == 200  # answering while the samples ingest
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                names = {d["name"]: d for d in c.get("/api/datasets").json()}
                if {"fractal", "jacksboro"} <= set(names):
                    break
                time.sleep(0.2)
            assert {"fractal", "jacksboro"} <= set(names), s.log()
            assert all(names[n]["state"] == "ready" and names[n]["sample"] for n in ("fractal", "jacksboro"))
            tj = c.get(names["jacksboro"]["tilejson_url"]).json()
            assert tj["tiles"][0].startswith(s.url)
        s.stop()
        s.start()  # a second start: the same two, not two more
        with s.client() as c:
            again = [d["name"] for d in c.get("/api/datasets").json()]
        assert sorted(again) == ["fractal", "jacksboro"]
        assert started < 30
    finally:
        s.stop()


def test_heightmap_image_needs_an_extent_and_then_ingests(srv, tmp_path):
    import OpenImageIO as oiio

    path = tmp_path / "plateau.png"  # 16-bit grey: a ramp from 1000 to 1630 units across columns
    img = (1000 + 10 * np.arange(64, dtype=np.uint16))[None, :].repeat(64, axis=0)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(64, 64, 1, oiio.UINT16))
    out.write_image(np.ascontiguousarray(img[..., None]))
    out.close()
    with srv.client() as c:
        r = srv.upload(c, path)
        assert r.status_code == 422 and "extent=" in r.json()["detail"], r.text
        r = c.post("/api/datasets", params={"filename": path.name, "extent": "10,45,10.01,45.01",
                                            "extent_crs": 4326, "height_scale": 0.5},
                   content=path.read_bytes(), headers={**srv.auth, "Content-Type": "application/octet-stream"})
        assert r.status_code == 202, r.text
        job = srv.wait_job(c, r.json()["job_id"])
        assert job["state"] == "done", job
        tj = c.get(f"/api/datasets/{r.json()['id']}/tilejson.json").json()
        z = tj["maxzoom"]
        west, south, east, north = tj["bounds"]
        assert abs(west - 10) < 1e-3 and abs(north - 45.01) < 1e-3
        x0, y0 = lonlat_to_tile(west, north, z)
        x1, y1 = lonlat_to_tile(east, south, z)
        ours = fetch_mosaic(c, r.json()["id"], z, range(x0, x1 + 1), range(y0, y1 + 1))
        valid = ours[np.isfinite(ours)]
        assert valid.size > 1000
        assert 500 - 0.01 <= valid.min() and valid.max() <= 815 + 0.01  # 0.5 m per unit of 1000..1630
        bad = c.post("/api/datasets", params={"filename": path.name, "extent": "10,45,9,46"},
                     content=path.read_bytes(), headers={**srv.auth, "Content-Type": "application/octet-stream"})
        assert bad.status_code == 422 and "east > west" in bad.json()["detail"]


def test_geotiff_upload_ingests(srv, usgsdem_dir, tmp_path):
    require(shutil.which("gdal_translate") is not None, "gdal_translate (Debian gdal-bin) not installed")
    tif = tmp_path / "sf.tif"
    subprocess.run(["gdal_translate", "-q", "-of", "GTiff", "-co", "COMPRESS=DEFLATE",
                    str(usgsdem_dir / "San_Fran_North.dem"), str(tif)], check=True)
    with srv.client() as c:
        r = srv.upload(c, tif)
        assert r.status_code == 202 and r.json()["kind"] == "geotiff", r.text
        job = srv.wait_job(c, r.json()["job_id"])
        assert job["state"] == "done", job
        assert c.get(r.json()["url"]).json()["maxzoom"] >= 12


FUZZ_HOOKS = """
import os

import schemathesis
from hypothesis import strategies as st

# Raw upload bodies are real small DEMs (not random bytes), so the fuzzer gets past the sniffer and
# the probe to 202s, then follows the links to the job, its events and the dataset.
DEMS = [open(p, "rb").read() for p in os.environ["HEIGHTCAST_FUZZ_DEMS"].split(os.pathsep)]
schemathesis.openapi.media_type("application/octet-stream", st.sampled_from(DEMS))
"""
FUZZ_DEMS = ["39079G6_truncated.dem", "usgsdem_with_spaces_after_byte_864.dem", "022gdeme_truncated",
             "4619old_truncated.dem", "114p01_0100_deme_truncated.dem", "fema06-140cm_2995441b_truncated.dem"]


def _statuses(ndjson: Path) -> list[int]:
    """Every response status in a schemathesis NDJSON event file."""
    out = []

    def walk(value):
        if isinstance(value, dict):
            response = value.get("response")
            if isinstance(response, dict) and isinstance(response.get("status_code"), int):
                out.append(response["status_code"])
            for v in value.values():
                walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)

    for line in ndjson.read_text().splitlines():
        if line.strip():
            walk(json.loads(line))
    return out


# Last: with the token, schemathesis also deletes what it finds.
def test_schemathesis_finds_no_server_errors_and_reaches_real_uploads(srv, uploaded, usgsdem_dir, tmp_path):
    st = Path(shutil.which("schemathesis") or Path(__file__).parents[2] / ".venv" / "bin" / "schemathesis")
    require(st.exists(), "schemathesis not installed in the venv")
    hooks = tmp_path / "fuzz_hooks.py"
    hooks.write_text(FUZZ_HOOKS)
    started = time.time()
    env = {**__import__("os").environ, "SCHEMATHESIS_HOOKS": str(hooks),
           "HEIGHTCAST_FUZZ_DEMS": __import__("os").pathsep.join(str(usgsdem_dir / n) for n in FUZZ_DEMS)}
    common = ["--checks", "not_a_server_error", "--generation-deterministic", "--request-timeout", "20", "-w", "2",
              "-H", f"Authorization: Bearer {srv.token}", "--report", "ndjson", "--no-color"]
    # Everything but the event streams, every phase (the stateful one follows upload -> job -> dataset);
    # then the event streams without the stateful phase: a stream linked from a fresh upload lasts as
    # long as its job's wait in the queue, which under load can pass any request timeout.
    runs = [("all", ["--exclude-path-regex", "/events$", "--max-examples", "25", "--max-time", "40"]),
            ("events", ["--include-path-regex", "/events$", "--phases", "examples,coverage,fuzzing",
                        "--max-examples", "25", "--max-time", "15"])]
    statuses = []
    for name, extra in runs:
        report = tmp_path / f"{name}.ndjson"
        proc = subprocess.run([str(st), "run", f"{srv.url}/openapi.json", *common, *extra,
                               "--report-ndjson-path", str(report)],
                              capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path)
        assert proc.returncode == 0, f"{name}: " + proc.stdout[-4000:] + proc.stderr[-2000:]
        statuses += _statuses(report)
    fuzzed = Catalogue(srv.data_dir / "catalogue.sqlite").datasets(include_deleted=True)
    made = [d for d in fuzzed if d.created >= started and d.source_kind == "usgsdem"]
    print(f"\nschemathesis: {len(statuses)} responses, {sum(s >= 500 for s in statuses)} >= 500, "
          f"{statuses.count(202)} x 202, {len(made)} datasets uploaded")
    assert statuses and all(s < 500 for s in statuses), sorted(set(statuses))
    assert statuses.count(202) >= 1 and len(made) >= 1  # it got past the sniffer and the probe
    with srv.client() as c:
        assert c.get("/api/datasets").status_code == 200
