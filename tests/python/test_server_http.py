"""The server over real HTTP: tile serving, caching headers, CORS, the viewer page, auth, bad input.

A hand-made tile set (written here with OpenImageIO, heights we choose) sits in the data folder
before the server starts, so these tests need no ingest: the server adopts it as a sample would be.
"""
from __future__ import annotations

import json
import socket
import time

import httpx
import numpy as np
import pytest

from tests.python.server_harness import ServerProcess, decode_png, terrarium_decode, write_png

HEIGHTS = {(0, 0, 0): 100.0, (1, 0, 0): 1000.0, (1, 1, 0): -50.5, (1, 0, 1): 8848.0, (1, 1, 1): 0.25}


def terrarium(h: np.ndarray) -> np.ndarray:
    """metres -> Terrarium RGB, written out from the spec (value + 32768 = R*256 + G + B/256)."""
    v = h.astype(np.float64) + 32768.0
    r = np.floor(v / 256.0)
    g = np.floor(v - r * 256.0)
    b = np.round((v - r * 256.0 - g) * 256.0)
    return np.stack([r, g, b], axis=-1).clip(0, 255).astype(np.uint8)


def make_tileset(folder):
    """A two-zoom tile set: each tile one constant height, with a ramp across x for orientation."""
    for (z, x, y), h in HEIGHTS.items():
        heights = np.full((256, 256), h, np.float32) + np.arange(256, dtype=np.float32)[None, :] * 0.5
        write_png(folder / "height" / str(z) / str(x) / f"{y}.png", terrarium(heights))
        write_png(folder / "color" / str(z) / str(x) / f"{y}.png",
                  np.full((256, 256, 4), (z * 60, x * 100, y * 100, 255), np.uint8))
    (folder / "tilejson.json").write_text(json.dumps({
        "tilejson": "3.0.0", "name": "handmade", "tiles": ["height/{z}/{x}/{y}.png"],
        "minzoom": 0, "maxzoom": 1, "bounds": [-180, -85.05, 180, 85.05]}))
    (folder / "metadata.json").write_text(json.dumps({"name": "handmade", "minzoom": 0, "maxzoom": 1,
                                                      "bounds": [-180, -85.05, 180, 85.05]}))


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_a")
    make_tileset(root / "data" / "samples" / "handmade")
    dist = root / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text('<!doctype html><script type="module" src="/assets/app.js"></script>')
    (dist / "assets" / "app.js").write_text("console.log('viewer')")
    (root / "data" / "secret.txt").write_text("do not serve")
    with ServerProcess(root / "data", env={"HEIGHTCAST_VIEWER_DIR": str(dist)}) as srv:
        yield srv


@pytest.fixture(scope="module")
def client(server):
    with server.client() as c:
        yield c


@pytest.fixture(scope="module")
def handmade(server, client):
    listing = client.get("/api/datasets").json()
    [ds] = [d for d in listing if d["name"] == "handmade"]
    return ds


def test_adopted_tileset_is_listed_ready_with_urls(handmade, client):
    assert handmade["state"] == "ready" and handmade["sample"] is True
    assert handmade["maxzoom"] == 1  # metadata.json fields are part of the dataset
    one = client.get(f"/api/datasets/{handmade['id']}").json()
    assert one["tilejson_url"] == f"/api/datasets/{handmade['id']}/tilejson.json"


def test_tilejson_tile_urls_are_the_servers(server, client, handmade):
    tj = client.get(handmade["tilejson_url"]).json()
    assert tj["tiles"] == [f"{server.url}/api/datasets/{handmade['id']}/height/{{z}}/{{x}}/{{y}}.png"]
    assert tj["maxzoom"] == 1


def test_a_forged_host_is_never_cached_as_immutable(server, client, handmade):
    """No --public-url: the tile URLs follow the request's Host, so the TileJSON is revalidated each
    time (no-cache, ETag) and varies on Host; a shared cache cannot keep evil.example's for a year."""
    r = client.get(handmade["tilejson_url"], headers={"Host": "evil.example"})
    assert r.status_code == 200 and r.json()["tiles"][0].startswith("http://evil.example/api/datasets/")
    assert "immutable" not in r.headers["cache-control"] and "no-cache" in r.headers["cache-control"]
    assert "max-age" not in r.headers["cache-control"]
    assert "Host" in [v.strip() for v in r.headers["vary"].split(",")]
    for host in ("evil.example/x", "a b", "x:y:z", "<script>"):
        bad = client.get(handmade["tilejson_url"], headers={"Host": host})
        assert bad.status_code == 400 and "Host" in bad.json()["detail"], (host, bad.text)


@pytest.mark.parametrize("zxy", sorted(HEIGHTS))
def test_height_tiles_decode_to_the_heights_written(client, handmade, zxy):
    z, x, y = zxy
    r = client.get(f"/api/datasets/{handmade['id']}/height/{z}/{x}/{y}.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    h = terrarium_decode(decode_png(r.content)[..., :3])
    expected = HEIGHTS[zxy] + np.arange(256) * 0.5
    np.testing.assert_allclose(h[17], expected, atol=1 / 256)


def test_colour_tile_is_the_one_on_disk(client, handmade):
    r = client.get(f"/api/datasets/{handmade['id']}/color/1/1/0.png")
    assert r.status_code == 200
    assert tuple(decode_png(r.content)[5, 5]) == (60, 100, 0, 255)


def test_tiles_have_etag_immutable_and_304(client, handmade):
    url = f"/api/datasets/{handmade['id']}/height/1/0/1.png"
    r = client.get(url)
    etag = r.headers["etag"]
    assert "immutable" in r.headers["cache-control"] and "max-age=31536000" in r.headers["cache-control"]
    again = client.get(url, headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == etag
    other = client.get(f"/api/datasets/{handmade['id']}/height/1/0/0.png", headers={"If-None-Match": etag})
    assert other.status_code == 200 and other.headers["etag"] != etag


def test_cors_is_open_for_reads_only(client, handmade):
    url = f"/api/datasets/{handmade['id']}/height/0/0/0.png"
    r = client.get(url, headers={"Origin": "https://maps.example"})
    assert r.headers["access-control-allow-origin"] == "*"
    pre = client.options(url, headers={"Origin": "https://maps.example", "Access-Control-Request-Method": "GET"})
    assert pre.status_code == 200 and "GET" in pre.headers["access-control-allow-methods"]
    post = client.options("/api/datasets", headers={"Origin": "https://evil.example",
                                                    "Access-Control-Request-Method": "POST"})
    assert "POST" not in post.headers.get("access-control-allow-methods", "")


def test_every_read_is_open_to_other_origins_and_304s_keep_cors(client, handmade):
    origin = {"Origin": "https://maps.example"}
    base = f"/api/datasets/{handmade['id']}"
    for url in ("/api/datasets", base, f"{base}/tilejson.json", f"{base}/color/1/0/0.png"):
        r = client.get(url, headers=origin)
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "*", url
    tj = client.get(f"{base}/tilejson.json")
    # no --public-url: its tile URLs come from Host, so it is revalidated (ETag), never immutable
    assert tj.headers["etag"] and tj.headers["cache-control"] == "public, no-cache"
    assert {"Origin", "Host"} <= {v.strip() for v in tj.headers["vary"].split(",")}
    tile = f"{base}/color/1/0/0.png"  # cached by now: the fast path answers
    etag = client.get(tile).headers["etag"]
    for url, tag in ((tile, etag), (f"{base}/tilejson.json", tj.headers["etag"])):
        r = client.get(url, headers={**origin, "If-None-Match": tag})
        assert r.status_code == 304 and r.headers["access-control-allow-origin"] == "*", url
        assert "ETag" in r.headers["access-control-expose-headers"]


@pytest.mark.parametrize("path", ["height/2/0/0.png", "height/1/2/0.png", "height/1/0/-1.png",
                                  "color/31/0/0.png", "height/0/0/0.jpg"])
def test_outside_the_pyramid_is_404_with_a_message(client, handmade, path):
    r = client.get(f"/api/datasets/{handmade['id']}/{path}")
    assert r.status_code == 404 and r.json()["detail"]


@pytest.mark.parametrize("dataset_id", ["0123456789abcdef", "..", "handmade", "x" * 300])
def test_unknown_datasets_are_404(client, dataset_id):
    r = client.get(f"/api/datasets/{dataset_id}/height/0/0/0.png")
    assert r.status_code == 404 and "detail" in r.json()
    assert client.get(f"/api/datasets/{dataset_id}").status_code == 404


def test_viewer_page_has_a_csp_allowing_only_its_own_scripts(client):
    r = client.get("/")
    assert r.status_code == 200 and "app.js" in r.text
    csp = {d.split()[0]: d.split()[1:] for d in r.headers["content-security-policy"].split("; ")}
    assert csp["script-src"] == ["'self'"] and csp["default-src"] == ["'self'"]
    assert csp["connect-src"] == ["'self'"] and csp["object-src"] == ["'none'"]
    js = client.get("/assets/app.js")
    assert js.status_code == 200 and "javascript" in js.headers["content-type"]


@pytest.mark.parametrize("path", ["/assets/%2e%2e/%2e%2e/data/secret.txt", "/..%2fdata%2fsecret.txt",
                                  "/%2e%2e/%2e%2e/%2e%2e/etc/passwd"])
def test_viewer_does_not_serve_outside_dist(server, path):
    with socket.create_connection(("127.0.0.1", server.port)) as s:  # raw: no client-side normalising
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    assert reply.split(b"\r\n", 1)[0].split()[1] in (b"404", b"400") and b"do not serve" not in reply


def test_missing_viewer_build_is_a_clear_503(tmp_path):
    with ServerProcess(tmp_path / "data", env={"HEIGHTCAST_VIEWER_DIR": str(tmp_path / "nowhere")}) as srv:
        r = httpx.get(srv.url + "/")
        assert r.status_code == 503 and "make build" in r.text and "not built" in r.text
        assert httpx.get(srv.url + "/api/datasets").json() == []


def test_writes_need_the_token(server, client, handmade):
    for headers in ({}, {"Authorization": "Bearer wrong-token-0123456789"}, {"Authorization": server.token}):
        r = client.post("/api/datasets", content=b"x" * 10, headers=headers)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer" and r.json()["detail"]
        r = client.delete(f"/api/datasets/{handmade['id']}", headers=headers)
        assert r.status_code == 401
    assert client.get(f"/api/datasets/{handmade['id']}").json()["state"] == "ready"


def test_declared_oversize_upload_is_413_before_reading(server):
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        s.sendall((f"POST /api/datasets?filename=big.dem HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
                   f"{server.token}\r\nContent-Type: application/octet-stream\r\nContent-Length: "
                   f"{3 << 30}\r\n\r\n").encode())
        s.settimeout(10)
        reply = b""
        while b"\r\n\r\n" not in reply or not reply.rstrip().endswith(b"}"):
            chunk = s.recv(65536)
            if not chunk:
                break
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 413") and b"limit" in reply


def test_unsupported_body_is_415_after_its_first_bytes_not_its_whole_length(server):
    """The client declares 1 GiB and sends 8 KiB of zip: the answer comes without the rest."""
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        s.sendall((f"POST /api/datasets?filename=quad.zip HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
                   f"{server.token}\r\nContent-Type: application/octet-stream\r\nContent-Length: "
                   f"{1 << 30}\r\n\r\n").encode() + b"PK\x03\x04" + bytes(8188))
        s.settimeout(10)
        reply = b""
        while not reply.rstrip().endswith(b"}"):
            chunk = s.recv(65536)
            if not chunk:
                break
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 415") and b"zip archive" in reply and b"expected" in reply, reply[:300]
    assert not list((server.data_dir / "uploads").iterdir())


@pytest.mark.parametrize("case", ["random", "empty", "zip", "png_as_dem", "json_type"])
def test_bad_uploads_are_4xx_with_a_message_and_the_server_stays_up(server, client, case):
    rng = np.random.default_rng(7)
    png = (server.data_dir / "samples" / "handmade" / "height" / "0" / "0" / "0.png").read_bytes()
    body, filename, ctype = {
        "random": (rng.integers(0, 256, 8192, dtype=np.uint8).tobytes(), "noise.bin", "application/octet-stream"),
        "empty": (b"", "empty.dem", "application/octet-stream"),
        "zip": (b"PK\x03\x04" + bytes(4000), "quad.zip", "application/octet-stream"),
        "png_as_dem": (png, "quad.dem", "application/octet-stream"),
        "json_type": (b'{"a": 1}', "x.json", "application/json"),
    }[case]
    r = client.post("/api/datasets", params={"filename": filename}, content=body,
                    headers={**server.auth, "Content-Type": ctype})
    assert 400 <= r.status_code < 500, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail and len(detail) > 10
    if case != "empty":
        assert r.status_code == 415 and "expected" in detail or "says" in detail
    assert client.get("/api/datasets").status_code == 200
    assert not list((server.data_dir / "uploads").iterdir())  # nothing kept from a refused upload


def test_delete_unpublishes_at_once(server, client, handmade):
    tile = f"/api/datasets/{handmade['id']}/height/0/0/0.png"
    assert client.get(tile).status_code == 200
    assert client.delete(f"/api/datasets/{handmade['id']}", headers=server.auth).status_code == 204
    assert client.get(tile).status_code == 404
    assert client.get(f"/api/datasets/{handmade['id']}").status_code == 404
    assert handmade["id"] not in [d["id"] for d in client.get("/api/datasets").json()]
    assert client.delete(f"/api/datasets/{handmade['id']}", headers=server.auth).status_code == 404


# -- a constrained server: --private, small upload limit, tight write rate ------------------------
@pytest.fixture(scope="module")
def strict(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_b")
    make_tileset(root / "data" / "samples" / "handmade")
    env = {"HEIGHTCAST_MAX_UPLOAD_BYTES": "100000", "HEIGHTCAST_WRITE_BURST": "6",
           "HEIGHTCAST_WRITE_RATE": "0.01"}
    with ServerProcess(root / "data", env=env, args=("--private",)) as srv:
        yield srv


def test_private_server_needs_the_token_for_reads(strict):
    with strict.client() as c:
        assert c.get("/api/datasets").status_code == 401
        listing = c.get("/api/datasets", headers=strict.auth).json()
        ds = listing[0]
        tile = f"/api/datasets/{ds['id']}/height/0/0/0.png"
        assert c.get(tile).status_code == 401
        r = c.get(tile, headers=strict.auth)
        assert r.status_code == 200 and r.headers["cache-control"].startswith("private")
        assert c.get(tile, headers=strict.auth).status_code == 200  # now from the tile cache's fast path
        assert c.get(tile).status_code == 401  # which checks the token too
        assert c.get(tile, headers={"Authorization": "Bearer nope-nope-nope-nope"}).status_code == 401


def _ticket(srv) -> str:
    r = httpx.get(srv.url + "/api/read-ticket", headers=srv.auth)
    assert r.status_code == 200 and r.headers["cache-control"] == "no-store", r.text
    body = r.json()
    assert body["param"] == "ticket" and body["ttl_s"] == 300 and body["private"] is True
    assert abs(body["expires"] - time.time() - 300) < 30
    return body["ticket"]


def test_read_ticket_opens_private_reads_but_never_writes(strict):
    with strict.client() as c:
        assert c.get("/api/read-ticket").status_code == 401  # the token itself is needed to get one
        ticket = _ticket(strict)
        assert c.get("/api/read-ticket", params={"ticket": ticket}).status_code == 401  # no renewal by ticket
        ds = c.get("/api/datasets", params={"ticket": ticket}).json()[0]
        tile = f"/api/datasets/{ds['id']}/color/1/1/0.png"
        assert c.get(f"/api/datasets/{ds['id']}", params={"ticket": ticket}).status_code == 200
        for _ in range(2):  # routed, then from the tile cache's fast path
            r = c.get(tile, params={"ticket": ticket})
            assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
        forged = ticket[:-1] + ("0" if ticket[-1] != "0" else "1")
        expired = f"{int(time.time()) - 1:x}.{ticket.partition('.')[2]}"
        for bad in (forged, expired, "", "zz." + "0" * 32, ticket + "0"):
            r = c.get(tile, params={"ticket": bad})
            assert r.status_code == 401 and "ticket" in r.json()["detail"], bad
        assert c.get("/api/datasets", params={"ticket": forged}).status_code == 401
        # writes: a ticket is neither a token in the header nor accepted in the query
        r = c.delete(f"/api/datasets/{ds['id']}", params={"ticket": ticket})
        assert r.status_code == 401
        r = c.delete(f"/api/datasets/{ds['id']}", headers={"Authorization": f"Bearer {ticket}"})
        assert r.status_code == 401
        assert c.get(f"/api/datasets/{ds['id']}", headers=strict.auth).json()["state"] == "ready"


def test_event_source_follows_a_job_on_a_private_server_with_a_ticket(strict):
    """What a browser's EventSource sends: a plain GET, Accept: text/event-stream, no headers of ours."""
    from server.catalogue import Catalogue

    job_id = Catalogue(strict.data_dir / "catalogue.sqlite").add_job("test")
    url = f"{strict.url}/api/jobs/{job_id}/events"
    sse = {"Accept": "text/event-stream"}
    assert httpx.get(url, headers=sse).status_code == 401
    events = []
    with httpx.stream("GET", url, params={"ticket": _ticket(strict)}, headers=sse, timeout=30) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("data: "):
                events.append(json.loads(line[6:]))
    assert events and events[-1]["state"] == "done" and events[-1]["id"] == job_id, events


def test_tilejson_asked_with_a_ticket_hands_it_to_the_tile_urls(strict):
    with strict.client() as c:
        ticket = _ticket(strict)
        ds = c.get("/api/datasets", headers=strict.auth).json()[0]
        tj = c.get(f"/api/datasets/{ds['id']}/tilejson.json", params={"ticket": ticket}).json()
        assert tj["tiles"][0].endswith(f"/height/{{z}}/{{x}}/{{y}}.png?ticket={ticket}")
        r = httpx.get(tj["tiles"][0].format(z=1, x=0, y=1))  # a web map elsewhere: no headers at all
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        plain = c.get(f"/api/datasets/{ds['id']}/tilejson.json", headers=strict.auth).json()
        assert "ticket" not in plain["tiles"][0]  # the token is never written into a URL


def test_public_server_hands_out_tickets_only_for_the_token(server):
    assert httpx.get(server.url + "/api/read-ticket").status_code == 401
    r = httpx.get(server.url + "/api/read-ticket", headers=server.auth)
    assert r.status_code == 200 and r.json()["private"] is False


def test_streamed_upload_over_the_limit_is_413(strict):
    def chunks():  # no Content-Length: the limit has to be enforced while streaming
        for _ in range(30):
            yield b"\0" * 10000

    with strict.client() as c:
        try:
            r = c.post("/api/datasets", params={"filename": "big.dem"}, content=chunks(),
                       headers={**strict.auth, "Content-Type": "application/octet-stream"})
            assert r.status_code in (413, 415), r.text  # 415 if sniffing refuses the zeros first
        except httpx.TransportError:
            pass  # the server may close the connection while the client is still sending
        assert c.get("/api/datasets", headers=strict.auth).status_code == 200
        assert not list((strict.data_dir / "uploads").iterdir())


def test_writes_are_rate_limited_per_client(strict):
    with strict.client() as c:
        codes = [c.delete("/api/datasets/0123456789abcdef", headers=strict.auth).status_code
                 for _ in range(12)]
        assert codes.count(429) >= 6 and set(codes) <= {404, 429}, codes
        r = c.delete("/api/datasets/0123456789abcdef", headers=strict.auth)
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1 and "too many" in r.json()["detail"]
        assert c.get("/api/datasets", headers=strict.auth).status_code == 200  # reads unaffected
        # no --trusted-proxy: X-Forwarded-For does not give a client a fresh bucket
        r = c.delete("/api/datasets/0123456789abcdef", headers={**strict.auth, "X-Forwarded-For": "203.0.113.7"})
        assert r.status_code == 429 and "from 127.0.0.1" in r.json()["detail"], r.text


def test_token_is_made_on_first_start_printed_once_and_used(tmp_path):
    import os
    import stat

    srv = ServerProcess(tmp_path / "data", token=None)
    with srv:
        token_file = tmp_path / "data" / "token"
        token = token_file.read_text().strip()
        assert stat.S_IMODE(os.stat(token_file).st_mode) == 0o600 and len(token) >= 32
        assert srv.log().count(token) == 1
        srv.token = token
        with srv.client() as c:  # the file's token is the one the server checks
            assert c.delete("/api/datasets/0123456789abcdef", headers=srv.auth).status_code == 404
            assert c.delete("/api/datasets/0123456789abcdef",
                            headers={"Authorization": "Bearer " + token[:-1]}).status_code == 401
    with srv:  # second start: same token, not printed again
        assert token_file.read_text().strip() == token
        assert srv.log().count(token) == 1
