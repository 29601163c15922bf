"""Issue 11, over real HTTP: what an attack on a running server found, one regression test per item.

1 cached tiles say ``Vary: Origin`` and carry CORS whatever the request; 2 stalled connections are
cut off in bounded time (headers, bodies, connections per client) and a stalled upload leaves no
``.part``; 3 DELETE leaves the data folder byte for byte as it was, at every state of a dataset; 4 a
forged ``Host`` is never cached immutable, ``--public-url`` is; 5 (in test_server_hostile.py) the
requests that gave 500; 6 every bad start-up setting is one line, exit 2, nothing created; 7 extents
outside their frame or numerically empty are 422 at upload; 8 HEAD wherever GET; 9 a job's error
names the upload, not the server's path; 10 exports need the token, failed auth spends no write
allowance, X-Forwarded-For is believed only from a configured proxy.
"""
from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from ingest import pmtiles as P
from tests.python.server_harness import REPO, TOKEN, ServerProcess, write_png
from tests.python.test_server_http import make_tileset

HEADER_TIMEOUT_S = 1.5
BODY_TIMEOUT_S = 1.5
MAX_CONNECTIONS = 12
PUBLIC_URL = "https://tiles.example.org/terrain"


@pytest.fixture(scope="module")
def hard(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_hard")
    make_tileset(root / "data" / "samples" / "handmade")
    (root / "data" / "samples" / "handmade" / "thumbnail.png").write_bytes(
        (root / "data" / "samples" / "handmade" / "color" / "0" / "0" / "0.png").read_bytes())
    dist = root / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text("<!doctype html><title>viewer</title>")
    (dist / "assets" / "app.js").write_text("console.log('viewer')")
    env = {"HEIGHTCAST_VIEWER_DIR": str(dist), "HEIGHTCAST_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
           "HEIGHTCAST_BODY_TIMEOUT_S": str(BODY_TIMEOUT_S),
           "HEIGHTCAST_MAX_CONNECTIONS_PER_CLIENT": str(MAX_CONNECTIONS)}
    with ServerProcess(root / "data", env=env, args=("--public-url", PUBLIC_URL)) as srv:
        yield srv


@pytest.fixture(scope="module")
def handmade(hard):
    with hard.client() as c:
        [ds] = [d for d in c.get("/api/datasets").json() if d["name"] == "handmade"]
    return ds


def status_of(reply: bytes) -> int:
    return int(reply.split(b" ", 2)[1])


def read_reply(sock: socket.socket, timeout: float) -> bytes:
    """Everything the server sends until it closes (or ``timeout`` passes)."""
    sock.settimeout(timeout)
    out = b""
    try:
        while chunk := sock.recv(65536):
            out += chunk
    except (TimeoutError, socket.timeout):
        pass
    except ConnectionResetError:
        pass
    return out


# -- 1 ------------------------------------------------------------------------------------------
def test_tiles_vary_on_origin_and_carry_cors_with_or_without_one(hard, handmade):
    """A shared cache may keep whichever copy it sees first: each must serve every web map."""
    base = f"/api/datasets/{handmade['id']}"
    with hard.client() as c:
        for url in (f"{base}/height/1/1/1.png", f"{base}/color/1/0/1.png", f"{base}/tilejson.json",
                    f"{base}/thumbnail.png"):
            first = c.get(url)  # routed (a tile's first read fills the cache) ...
            for r in (first, c.get(url), c.get(url, headers={"Origin": "https://maps.example"})):  # ... then cached
                assert r.status_code == 200, (url, r.text)
                assert r.headers["access-control-allow-origin"] == "*", url
                assert "Origin" in [v.strip() for v in r.headers["vary"].split(",")], url
            again = c.get(url, headers={"If-None-Match": first.headers["etag"]})
            assert again.status_code == 304 and again.headers["access-control-allow-origin"] == "*"
            assert "Origin" in again.headers["vary"]


# -- 2 ------------------------------------------------------------------------------------------
def test_stalled_headers_are_cut_off_within_the_timeout(hard):
    """Connections that never finish their headers — silent, or trickling a byte every 0.2 s — all get
    408 and are closed within the header timeout (plus scheduling slack), not held for ever."""
    socks = []
    t0 = time.monotonic()
    for i in range(MAX_CONNECTIONS - 2):
        s = socket.create_connection(("127.0.0.1", hard.port))
        if i % 2:
            s.sendall(b"GET /api/datasets HTTP/1.1\r\nHost: x\r\n")
        socks.append(s)
    closed_at = {}
    stop = threading.Event()

    def trickle():
        while not stop.is_set():
            for i, s in enumerate(socks):
                if i % 2 and i not in closed_at:
                    try:
                        s.sendall(b"X")
                    except OSError:
                        pass
            time.sleep(0.2)

    feeder = threading.Thread(target=trickle, daemon=True)
    feeder.start()
    replies = {}
    try:
        for i, s in enumerate(socks):
            replies[i] = read_reply(s, timeout=HEADER_TIMEOUT_S + 5)
            closed_at[i] = time.monotonic() - t0
    finally:
        stop.set()
        feeder.join()
        for s in socks:
            s.close()
    assert all(status_of(r) == 408 for r in replies.values()), replies
    assert max(closed_at.values()) < HEADER_TIMEOUT_S + 2.0, closed_at
    assert min(closed_at.values()) >= HEADER_TIMEOUT_S * 0.9, closed_at
    assert httpx.get(hard.url + "/api/datasets").status_code == 200


def test_five_hundred_stalled_connections_are_all_released(hard):
    """The attack that filed issue 11 held 500 half-open requests past 70 s. From 50 loopback addresses
    (10 each, under the per-client cap), every one is answered 408 and closed within the header
    timeout plus slack, and the server's open files come back to what they were."""
    import psutil

    server = psutil.Process(hard.proc.pid)
    fds_before = server.num_fds()
    socks = []
    try:
        for i in range(500):
            s = socket.socket()
            s.bind((f"127.0.0.{2 + i // 10}", 0))
            s.connect(("127.0.0.1", hard.port))
            s.sendall(b"POST /api/datasets HTTP/1.1\r\nHost: x\r\nContent-Le")
            socks.append(s)
        t0 = time.monotonic()
        held = 0
        while time.monotonic() - t0 < HEADER_TIMEOUT_S * 0.8:  # the server accepts and holds them
            held = max(held, server.num_fds() - fds_before)
            if held >= 450:
                break
            time.sleep(0.01)
        assert held >= 450, held
        statuses = [status_of(read_reply(s, timeout=HEADER_TIMEOUT_S + 8)) for s in socks]
        waited = time.monotonic() - t0
    finally:
        for s in socks:
            s.close()
    assert statuses == [408] * 500
    assert waited < HEADER_TIMEOUT_S + 4.0, waited
    deadline = time.monotonic() + 5
    while server.num_fds() > fds_before + 5 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert server.num_fds() <= fds_before + 5, (fds_before, server.num_fds())


def test_stalled_upload_body_is_cut_off_and_its_part_file_removed(hard, usgsdem_dir):
    dem = (usgsdem_dir / "San_Fran_North.dem").read_bytes()
    uploads = hard.data_dir / "uploads"
    with socket.create_connection(("127.0.0.1", hard.port)) as s:
        s.sendall((f"POST /api/datasets?filename=sf.dem HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {hard.token}"
                   f"\r\nContent-Type: application/octet-stream\r\nContent-Length: {len(dem)}\r\n\r\n").encode()
                  + dem[:20000])
        deadline = time.monotonic() + 5
        while not list(uploads.glob("*.part")) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert list(uploads.glob("*.part")), "the upload never started"
        t0 = time.monotonic()
        reply = read_reply(s, timeout=BODY_TIMEOUT_S + 5)  # ... and then nothing more is sent
        waited = time.monotonic() - t0
    assert reply == b"" or status_of(reply) == 408, reply[:200]
    assert waited < BODY_TIMEOUT_S + 2.0, waited
    deadline = time.monotonic() + 3
    while list(uploads.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(uploads.iterdir()) == []
    with hard.client() as c:
        assert all(d["name"] != "sf" for d in c.get("/api/datasets").json())


def test_a_slow_but_steady_upload_is_not_cut_off(hard, usgsdem_dir):
    """The body timeout is about silence: chunks 0.5 s apart for 3.5 s (> the timeout) still arrive."""
    dem = (usgsdem_dir / "39079G6_truncated.dem").read_bytes()
    pieces = [dem[i:i + 500] for i in range(0, len(dem), 500)]

    def body():
        for piece in pieces:
            yield piece
            time.sleep(0.5)

    assert 0.5 * len(pieces) > BODY_TIMEOUT_S * 2
    with hard.client() as c:
        r = c.post("/api/datasets", params={"filename": "steady.dem"}, content=body(),
                   headers={**hard.auth, "Content-Type": "application/octet-stream",
                            "Content-Length": str(len(dem))})
        assert r.status_code == 202 and r.json()["bytes"] == len(dem), r.text
        assert hard.wait_job(c, r.json()["job_id"])["state"] == "done"


def test_connections_per_client_are_capped(hard):
    held = [socket.create_connection(("127.0.0.1", hard.port)) for _ in range(MAX_CONNECTIONS)]
    try:
        time.sleep(0.2)
        with socket.create_connection(("127.0.0.1", hard.port)) as extra:
            extra.sendall(b"GET /api/datasets HTTP/1.1\r\nHost: x\r\n\r\n")
            reply = read_reply(extra, timeout=3)
        assert status_of(reply) == 503 and b"too many open connections" in reply, reply
        other = socket.socket()  # another client address is not affected
        other.bind(("127.0.0.200", 0))
        other.connect(("127.0.0.1", hard.port))
        with other:
            other.sendall(b"GET /api/datasets HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            assert status_of(read_reply(other, timeout=5)) == 200
    finally:
        for s in held:
            s.close()
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline:  # the server sees the closes
        try:
            if httpx.get(hard.url + "/api/datasets").status_code == 200:
                break
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    assert httpx.get(hard.url + "/api/datasets").status_code == 200


# -- 3 ------------------------------------------------------------------------------------------
def snapshot(data_dir: Path) -> dict[str, str]:
    """Every file (its SHA-256) and folder under the data folder, but the catalogue (which records
    the deletes)."""
    out = {}
    for p in sorted(data_dir.rglob("*")):
        rel = p.relative_to(data_dir).as_posix()
        if rel.startswith("catalogue.sqlite"):
            continue
        out[rel] = "folder" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def deleting(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_delete")
    with ServerProcess(root / "data", workers=1, env={"HEIGHTCAST_TEST_JOB_DELAY_S": "1.5"}) as srv:
        yield srv


def _job(srv, c, job_id):
    return c.get(f"/api/jobs/{job_id}").json()


@pytest.fixture(scope="module")
def deleting_pmtiles(tmp_path_factory):
    """As ``deleting``, on a server whose ingest jobs write PMTiles archives."""
    root = tmp_path_factory.mktemp("srv_delete_pmtiles")
    with ServerProcess(root / "data", workers=1, args=("--tile-format", "pmtiles"),
                       env={"HEIGHTCAST_TEST_JOB_DELAY_S": "1.5"}) as srv:
        yield srv


@pytest.mark.slow
def test_delete_at_every_state_leaves_the_data_folder_as_it_was(deleting, usgsdem_dir):
    """Queued, running (in the delay, and while cutting tiles), done, and during a USDZ export: after
    each DELETE (204) the data folder is byte for byte what it was before the upload."""
    delete_at_every_state(deleting, usgsdem_dir)


@pytest.mark.slow
def test_delete_at_every_state_of_an_archive_server_removes_its_archives(deleting_pmtiles, usgsdem_dir):
    """The same on a ``--tile-format pmtiles`` server: the published archives (and the export made
    from them) go with the dataset."""
    delete_at_every_state(deleting_pmtiles, usgsdem_dir, archives=True)


def delete_at_every_state(srv, usgsdem_dir, archives: bool = False):
    small = usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem"
    before = snapshot(srv.data_dir)
    assert set(before) == {"uploads", "work", "datasets", "trash"}, before
    with srv.client() as c:
        # queued behind a running one (one worker, each job sleeps 1.5 s first)
        a = srv.upload(c, small).json()
        b = srv.upload(c, small).json()
        assert _job(srv, c, b["job_id"])["state"] == "queued"
        assert _job(srv, c, a["job_id"])["state"] in ("queued", "running")
        assert any(p.name.startswith(b["id"]) for p in (srv.data_dir / "uploads").iterdir())
        assert c.delete(b["url"], headers=srv.auth).status_code == 204
        assert not any(p.name.startswith(b["id"]) for p in (srv.data_dir / "uploads").iterdir())
        assert _job(srv, c, b["job_id"])["error"].startswith("cancelled")
        srv.wait_job(c, a["job_id"], states=("running",))
        assert c.delete(a["url"], headers=srv.auth).status_code == 204  # running, in its delay
        assert snapshot(srv.data_dir) == before
        assert _job(srv, c, a["job_id"])["state"] == "failed"

        # running, while the tiles are being cut into work/<job>/
        r = srv.upload(c, usgsdem_dir / "record_1025_ending_with_linefeed.dem").json()
        work = srv.data_dir / "work" / r["job_id"]
        deadline = time.monotonic() + 60
        while not work.is_dir() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert work.is_dir() and _job(srv, c, r["job_id"])["state"] == "running"
        assert c.delete(r["url"], headers=srv.auth).status_code == 204
        assert snapshot(srv.data_dir) == before
        assert _job(srv, c, r["job_id"])["state"] == "failed"

        # done (published)
        d = srv.upload(c, small).json()
        assert srv.wait_job(c, d["job_id"])["state"] == "done"
        assert snapshot(srv.data_dir) != before  # datasets/<id>/ is there
        published = srv.data_dir / "datasets" / d["id"]
        assert (published / "tiles.pmtiles").is_file() == archives
        assert (published / "height").is_dir() == (not archives)
        if archives:  # open in the server (tiles read through it, the archive served) when deleted
            assert c.get(f"{d['url']}/tiles.pmtiles", headers={"Range": "bytes=0-126"}).status_code == 206
            with P.Reader(published / "tiles.pmtiles") as reader:
                z, x, y = P.tileid_to_zxy(next(reader.entries())[0])
            tile = c.get(f"{d['url']}/height/{z}/{x}/{y}.png")
            assert tile.status_code == 200 and tile.content[:4] == b"\x89PNG"
        assert c.delete(d["url"], headers=srv.auth).status_code == 204
        assert snapshot(srv.data_dir) == before

        # during its USDZ export
        e = srv.upload(c, usgsdem_dir / "San_Fran_North.dem").json()
        assert srv.wait_job(c, e["job_id"], timeout=120)["state"] == "done"
        export = c.get(f"{e['url']}/export.usdz", headers=srv.auth)
        assert export.status_code == 202, export.text
        export_job = export.json()["job_id"]
        work = srv.data_dir / "work" / export_job
        deadline = time.monotonic() + 60
        while not work.is_dir() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert work.is_dir() and _job(srv, c, export_job)["state"] == "running"
        assert c.delete(e["url"], headers=srv.auth).status_code == 204
        assert snapshot(srv.data_dir) == before
        job = _job(srv, c, export_job)
        assert job["state"] == "failed" and job["error"].startswith("cancelled"), job
        assert c.get(e["url"]).status_code == 404
    time.sleep(0.5)  # nothing arrives late either (a worker finishing after the delete)
    assert snapshot(srv.data_dir) == before


# -- 4 ------------------------------------------------------------------------------------------
def test_public_url_makes_the_tile_urls_whatever_the_host(hard, handmade):
    with hard.client() as c:
        for host in (f"127.0.0.1:{hard.port}", "evil.example"):
            r = c.get(handmade["tilejson_url"], headers={"Host": host})
            assert r.status_code == 200
            assert r.json()["tiles"] == [f"{PUBLIC_URL}/api/datasets/{handmade['id']}/height/{{z}}/{{x}}/{{y}}.png"]
            assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
            assert "Host" not in r.headers["vary"]


# -- 6 ------------------------------------------------------------------------------------------
BAD_SETTINGS = [  # (flags, environment, the setting the line must name, a word of its rule)
    ((), {"HEIGHTCAST_TOKEN": "short"}, "HEIGHTCAST_TOKEN", "at least 16"),
    ((), {"HEIGHTCAST_TOKEN": " " + TOKEN}, "HEIGHTCAST_TOKEN", "whitespace"),
    ((), {"HEIGHTCAST_TOKEN": TOKEN + "\t"}, "HEIGHTCAST_TOKEN", "whitespace"),
    ((), {"HEIGHTCAST_TOKEN": TOKEN + "é"}, "HEIGHTCAST_TOKEN", "ASCII"),
    ((), {"HEIGHTCAST_TOKEN": "token with spaces inside"}, "HEIGHTCAST_TOKEN", "ASCII"),
    (("--workers", "0"), {}, "--workers", "at least 1"),
    (("--workers", "two"), {}, "--workers", "integer"),
    ((), {"HEIGHTCAST_WORKERS": "1.5"}, "HEIGHTCAST_WORKERS", "integer"),
    (("--port", "70000"), {}, "--port", "65535"),
    (("--port", "http"), {}, "--port", "integer"),
    (("--max-upload-bytes", "-1"), {}, "--max-upload-bytes", "at least 1"),
    (("--job-timeout", "0"), {}, "--job-timeout", "more than 0"),
    (("--job-timeout", "nan"), {}, "--job-timeout", "finite"),
    ((), {"HEIGHTCAST_PRIVATE": "maybe"}, "HEIGHTCAST_PRIVATE", "yes/no"),
    ((), {"HEIGHTCAST_WRITE_RATE": "0"}, "HEIGHTCAST_WRITE_RATE", "more than 0"),
    ((), {"HEIGHTCAST_WRITE_BURST": "lots"}, "HEIGHTCAST_WRITE_BURST", "integer"),
    ((), {"HEIGHTCAST_TICKET_TTL_S": "-5"}, "HEIGHTCAST_TICKET_TTL_S", "more than 0"),
    ((), {"HEIGHTCAST_MAX_ATTEMPTS": "0"}, "HEIGHTCAST_MAX_ATTEMPTS", "at least 1"),
    ((), {"HEIGHTCAST_TILE_CACHE_BYTES": "1e999"}, "HEIGHTCAST_TILE_CACHE_BYTES", "integer"),
    ((), {"HEIGHTCAST_WORKER_MAX_RSS_BYTES": "1000"}, "HEIGHTCAST_WORKER_MAX_RSS_BYTES", "at least 1048576"),
    ((), {"HEIGHTCAST_MAX_DECOMPRESSION_RATIO": "0.5"}, "HEIGHTCAST_MAX_DECOMPRESSION_RATIO", "at least 1"),
    ((), {"HEIGHTCAST_MAX_EVENT_STREAMS": "0"}, "HEIGHTCAST_MAX_EVENT_STREAMS", "at least 1"),
    (("--public-url", "tiles.example.org"), {}, "--public-url", "http"),
    (("--public-url", "https://tiles.example.org/?a=1"), {}, "--public-url", "query"),
    ((), {"HEIGHTCAST_PUBLIC_URL": "ftp://x"}, "HEIGHTCAST_PUBLIC_URL", "http"),
    (("--trusted-proxy", "proxy.local"), {}, "--trusted-proxy", "IP address"),
    ((), {"HEIGHTCAST_TRUSTED_PROXIES": "10.0.0.1,300.1.1.1"}, "HEIGHTCAST_TRUSTED_PROXIES", "IP address"),
    (("--header-timeout", "0"), {}, "--header-timeout", "more than 0"),
    (("--body-timeout", "-1"), {}, "--body-timeout", "more than 0"),
    (("--max-connections-per-client", "0"), {}, "--max-connections-per-client", "at least 1"),
    ((), {"HEIGHTCAST_TEST_JOB_DELAY_S": "-1"}, "HEIGHTCAST_TEST_JOB_DELAY_S", "at least 0"),
    (("--host", "999.999.999.999"), {}, "--host/--port", "cannot listen"),
    (("--log-level", "loud"), {}, "--log-level", "one of"),
    (("--tile-format", "mbtiles"), {}, "--tile-format", "one of folder, pmtiles"),
    ((), {"HEIGHTCAST_TILE_FORMAT": "zip"}, "HEIGHTCAST_TILE_FORMAT", "one of folder, pmtiles"),
    (("--data", "{file}"), {}, "--data", "not a folder"),
    (("--data", "{file}/data"), {}, "--data", "cannot be created"),
]


@pytest.mark.parametrize("flags, env, setting, rule", BAD_SETTINGS,
                         ids=[f"{s}={(f[1:] or list(e.values()))[0]!r}" for f, e, s, _ in BAD_SETTINGS])
def test_bad_start_up_setting_is_one_line_exit_2_and_nothing_made(tmp_path, flags, env, setting, rule):
    afile = tmp_path / "a-file"
    afile.write_text("not a folder")
    data = tmp_path / "data"
    flags = [f.replace("{file}", str(afile)) for f in flags]
    if "--data" not in flags:
        flags = ["--data", str(data), *flags]
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("HEIGHTCAST_")}
    full_env.update({"HEIGHTCAST_TOKEN": TOKEN, **env})
    proc = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--port", "0", "--no-samples", *flags],
                          cwd=REPO, env=full_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"heightcast serve: {setting}") and rule in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # no data folder, nothing else


def test_short_token_file_is_one_line_too(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "token").write_text("tiny\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HEIGHTCAST_")}
    proc = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--data", str(data), "--port", "0"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "token" in proc.stderr and "at least 16" in proc.stderr and "delete" in proc.stderr
    assert sorted(p.name for p in data.iterdir()) == ["token"]


# -- 7 ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ramp_png(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("png") / "ramp.png"
    write_png(path, np.tile(np.arange(64, dtype=np.uint8)[None, :, None], (64, 1, 3)))
    return path


@pytest.mark.parametrize("params, named", [
    ({"extent": "0,0,10,100", "extent_crs": 4326}, "latitudes must be within -90..90"),
    ({"extent": "-190,0,10,10", "extent_crs": 4326}, "longitudes must be within -180..180"),
    ({"extent": "0,0,1e-300,1e-300"}, "1e-300 metres across"),
    ({"extent": "0,0,1e-9,1e-9", "extent_crs": 4326}, "1e-09 degrees across"),
    ({"extent": "0,0,1e300,1e300"}, "beyond"),
    ({"extent": "0,0,3e7,3e7", "extent_crs": 3857}, "beyond"),
    ({"extent": "0,0,1,1", "extent_crs": 1234}, "EPSG:1234"),
    ({"extent": "1e16,1e16,1.0000000000000002e16,1.0000000000000002e16"}, "beyond"),
])
def test_extent_outside_its_frame_is_422_at_upload(hard, ramp_png, params, named):
    with hard.client() as c:
        r = c.post("/api/datasets", params={"filename": "ramp.png", **params}, content=ramp_png.read_bytes(),
                   headers={**hard.auth, "Content-Type": "application/octet-stream"})
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        assert named in detail and (params["extent"] in detail or str(params.get("extent_crs")) in detail), detail
    assert list((hard.data_dir / "uploads").iterdir()) == []


def test_an_extent_within_its_frame_still_ingests(hard, ramp_png):
    with hard.client() as c:
        r = c.post("/api/datasets", params={"filename": "ramp.png", "extent": "-1,-1,1,1", "extent_crs": 4326},
                   content=ramp_png.read_bytes(), headers={**hard.auth, "Content-Type": "application/octet-stream"})
        assert r.status_code == 202, r.text
        assert hard.wait_job(c, r.json()["job_id"])["state"] == "done"


# -- 8 ------------------------------------------------------------------------------------------
def test_head_answers_wherever_get_does_with_gets_headers(hard, handmade):
    ds = handmade["id"]
    with hard.client() as c:
        fill = {"{dataset_id}": ds, "{job_id}": "0123456789abcdef", "{z}": "0", "{x}": "0", "{y}": "0"}
        api = []
        for template, ops in c.get("/openapi.json").json()["paths"].items():
            if "get" in ops:  # every GET route of the API, its parameters filled
                for name, value in fill.items():
                    template = template.replace(name, value)
                api.append(template)
        assert len(api) >= 10 and "{" not in "".join(api), api
        paths = [*api, f"/api/datasets/{ds}/color/1/1/0.png", "/api/datasets/0123456789abcdef",
                 "/", "/assets/app.js", "/openapi.json", "/docs"]
        for path in paths:
            got = c.get(path)
            head = c.head(path)
            assert head.status_code == got.status_code and head.status_code != 405, (path, head.status_code)
            assert head.content == b"", path
            for name in ("content-type", "etag", "cache-control", "content-length"):
                if name in got.headers and not got.headers.get("content-type", "").startswith("text/event-stream"):
                    assert head.headers.get(name) == got.headers[name], (path, name)
        # twice from the tile cache's fast path too
        tile = f"/api/datasets/{ds}/height/0/0/0.png"
        for _ in range(2):
            head = c.head(tile)
            assert head.status_code == 200 and head.content == b"" and int(head.headers["content-length"]) > 100


# -- 9 ------------------------------------------------------------------------------------------
def test_job_error_names_the_upload_not_the_servers_path(hard, usgsdem_dir):
    path = usgsdem_dir / "114p01_0100_deme_truncated.dem"  # every post void
    with hard.client() as c:
        r = hard.upload(c, path)
        assert r.status_code == 202, r.text
        job = hard.wait_job(c, r.json()["job_id"])
        ds = c.get(r.json()["url"]).json()
    assert job["state"] == "failed" and "no valid elevations" in job["error"], job
    for text in (job["error"], ds["error"]):
        assert path.name in text, text
        assert str(hard.data_dir) not in text and "uploads/" not in text and str(hard.data_dir.parent) not in text


# -- 10 -----------------------------------------------------------------------------------------
def test_queueing_a_usdz_export_needs_the_token_but_reading_one_does_not(hard, usgsdem_dir):
    with hard.client() as c:
        r = hard.upload(c, usgsdem_dir / "39079G6_truncated.dem")
        assert hard.wait_job(c, r.json()["job_id"])["state"] == "done"
        url = f"{r.json()['url']}/export.usdz"
        anon = c.get(url)
        assert anon.status_code == 401 and "token" in anon.json()["detail"], anon.text
        assert c.get(f"/api/datasets/{r.json()['id']}").json()["state"] == "ready"
        queued = c.get(url, headers=hard.auth)
        assert queued.status_code == 202, queued.text
        assert c.get(url).json()["job_id"] == queued.json()["job_id"]  # the same job, open to readers
        assert hard.wait_job(c, queued.json()["job_id"])["state"] == "done"
        made = c.get(url)  # made: anyone who can read the dataset downloads it
        assert made.status_code == 200 and made.content[:4] == b"PK\x03\x04"


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """A tight write allowance, behind a trusted proxy (this test process plays the proxy)."""
    root = tmp_path_factory.mktemp("srv_limits")
    env = {"HEIGHTCAST_WRITE_BURST": "4", "HEIGHTCAST_WRITE_RATE": "0.01"}
    with ServerProcess(root / "data", env=env, args=("--trusted-proxy", "127.0.0.1")) as srv:
        yield srv


def test_failed_auth_does_not_spend_the_owners_write_allowance(limited):
    fake = "/api/datasets/0123456789abcdef"
    behind = {"X-Forwarded-For": "198.51.100.20"}  # owner and attacker behind one NAT: one address
    with limited.client() as c:
        bad = [c.delete(fake, headers={**behind, "Authorization": "Bearer not-the-token-at-all"}).status_code
               for _ in range(10)]
        assert bad[:4] == [401] * 4 and bad[4:] == [429] * 6, bad  # the failures' own bucket
        owner = [c.delete(fake, headers={**behind, **limited.auth}).status_code for _ in range(4)]
        assert owner == [404] * 4, owner  # the owner's 4 writes are all still there
        assert c.delete(fake, headers={**behind, **limited.auth}).status_code == 429


def test_forwarded_for_is_believed_from_a_trusted_proxy(limited):
    fake = "/api/datasets/0123456789abcdef"
    with limited.client() as c:
        codes = [c.delete(fake, headers={"X-Forwarded-For": f"203.0.113.{i}", **limited.auth}).status_code
                 for i in range(1, 9)]
        assert codes == [404] * 8, codes  # eight clients, one write each
        for _ in range(4):
            c.delete(fake, headers={"X-Forwarded-For": "203.0.113.50", **limited.auth})
        r = c.delete(fake, headers={"X-Forwarded-For": "203.0.113.50", **limited.auth})
        assert r.status_code == 429 and "203.0.113.50" in r.json()["detail"], r.text


def test_forwarded_for_is_ignored_by_default(hard):
    """No --trusted-proxy: a client cannot pick its own rate-limit bucket by sending X-Forwarded-For."""
    with hard.client() as c:
        r = c.delete("/api/datasets/0123456789abcdef",
                     headers={"X-Forwarded-For": "203.0.113.9", "Authorization": "Bearer wrong-wrong-wrong-1"})
        assert r.status_code == 401
        codes = [c.delete("/api/datasets/0123456789abcdef",
                          headers={"X-Forwarded-For": f"203.0.113.{i}", "Authorization": "Bearer wrong-wrong-wrong-1"})
                 for i in range(80)]
        refused = [r for r in codes if r.status_code == 429]
        assert refused and all("from 127.0.0.1" in r.json()["detail"] for r in refused), [r.status_code for r in codes]


def test_head_of_a_live_event_stream_answers_at_once(deleting):
    """HEAD on /events of a running job returns the stream's head without waiting for the job to end."""
    from server.catalogue import Catalogue

    job_id = Catalogue(deleting.data_dir / "catalogue.sqlite").add_job("test")  # sleeps 1.5 s
    with deleting.client() as c:
        deleting.wait_job(c, job_id, states=("running",))
        t0 = time.monotonic()
        head = c.head(f"/api/jobs/{job_id}/events")
        took = time.monotonic() - t0
        assert head.status_code == 200 and head.content == b""
        assert head.headers["content-type"].startswith("text/event-stream")
        assert c.get(f"/api/jobs/{job_id}").json()["state"] == "running"
    assert took < 1.0, took


def test_concurrent_deletes_of_one_dataset_give_one_204_and_404s(deleting, usgsdem_dir):
    from concurrent.futures import ThreadPoolExecutor

    with deleting.client() as c:
        r = deleting.upload(c, usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem").json()
        assert deleting.wait_job(c, r["job_id"])["state"] == "done"

    def delete(_):
        with deleting.client() as dc:
            return dc.delete(r["url"], headers=deleting.auth).status_code

    with ThreadPoolExecutor(8) as pool:
        codes = sorted(pool.map(delete, range(8)))
    assert codes == [204] + [404] * 7, codes
    assert not (deleting.data_dir / "datasets" / r["id"]).exists()
    assert list((deleting.data_dir / "trash").iterdir()) == []


def test_reads_racing_a_delete_get_the_file_or_404_never_5xx(deleting, usgsdem_dir):
    """Thumbnail, TileJSON, tiles and dataset reads hammered from four threads while the dataset is
    deleted: every answer is a whole 200 or a 404 (the file is served from one open descriptor)."""
    with deleting.client() as c:
        r = deleting.upload(c, usgsdem_dir / "39079G6_truncated.dem").json()
        assert deleting.wait_job(c, r["job_id"])["state"] == "done"
        ds = c.get(r["url"]).json()
        assert ds["thumbnail_url"], ds
    urls = [ds["thumbnail_url"], ds["tilejson_url"], r["url"], f"{r['url']}/height/{ds['minzoom']}/0/0.png"]
    codes, broken, stop = [], [], threading.Event()

    def hammer(url):
        with deleting.client() as hc:
            while not stop.is_set():
                resp = hc.get(url)
                codes.append(resp.status_code)
                if resp.status_code == 200 and url == ds["thumbnail_url"] and not (
                        resp.content[:4] == b"\x89PNG" and len(resp.content) == int(resp.headers["content-length"])):
                    broken.append(len(resp.content))

    threads = [threading.Thread(target=hammer, args=(u,)) for u in urls]
    for t in threads:
        t.start()
    time.sleep(0.5)
    with deleting.client() as c:
        assert c.delete(r["url"], headers=deleting.auth).status_code == 204
    time.sleep(0.3)
    stop.set()
    for t in threads:
        t.join()
    assert codes and set(codes) <= {200, 404}, sorted(set(codes))
    assert 200 in codes and 404 in codes and broken == []


def test_archive_reads_racing_a_delete_get_whole_answers_or_404_never_5xx(deleting_pmtiles, usgsdem_dir):
    """On an archive-format server: tiles read through the open archive (cold ones: each request a
    different tile, so the tile cache does not answer) and ranges of the archive file, hammered while
    the dataset is deleted: every answer is a whole 200 / 206 or a 404."""
    srv = deleting_pmtiles
    with srv.client() as c:
        r = srv.upload(c, usgsdem_dir / "San_Fran_North.dem").json()
        assert srv.wait_job(c, r["job_id"], timeout=120)["state"] == "done"
    with P.Reader(srv.data_dir / "datasets" / r["id"] / "tiles.pmtiles") as reader:
        tiles = [P.tileid_to_zxy(e[0]) for e in reader.entries()]
    codes, broken, stop = [], [], threading.Event()

    def tiles_forever():
        with srv.client() as hc:
            i = 0
            while not stop.is_set():
                z, x, y = tiles[i % len(tiles)]
                layer = ("height", "color")[(i // len(tiles)) % 2]
                resp = hc.get(f"{r['url']}/{layer}/{z}/{x}/{y}.png")
                codes.append(resp.status_code)
                if resp.status_code == 200 and resp.content[:4] != b"\x89PNG":
                    broken.append((layer, z, x, y))
                i += 1

    def ranges_forever():
        with srv.client() as hc:
            while not stop.is_set():
                resp = hc.get(f"{r['url']}/tiles.pmtiles", headers={"Range": "bytes=0-126"})
                codes.append(resp.status_code)
                if resp.status_code == 206 and resp.content[:7] != b"PMTiles":
                    broken.append("header")

    threads = [threading.Thread(target=f) for f in (tiles_forever, tiles_forever, ranges_forever)]
    for t in threads:
        t.start()
    time.sleep(0.5)
    with srv.client() as c:
        assert c.delete(r["url"], headers=srv.auth).status_code == 204
    time.sleep(0.3)
    stop.set()
    for t in threads:
        t.join()
    assert codes and set(codes) <= {200, 206, 404}, sorted(set(codes))
    assert 200 in codes and 206 in codes and 404 in codes and broken == []
    assert not (srv.data_dir / "datasets" / r["id"]).exists()
