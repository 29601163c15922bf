"""Hostile requests, sent as raw bytes over a real socket: not one may get a 5xx or a traceback.

The list is built below from a few families (traversal and odd paths, odd ids and tile numbers,
injection in every query parameter, auth headers and tickets, multipart abuse, lying or broken
Content-Length, protocol abuse, wrong methods, small upload bombs); ``len(HOSTILE)`` is the count the
suite tries (``.venv/bin/python -c "import tests.python.test_server_hostile as t; print(len(t.HOSTILE))"``).
Each case names the statuses it accepts; every one is a 4xx (or the server closing a connection
it cannot parse), so a regression to 500 — as ``GET /%00``, a 256-character path segment and a
5,000-character multipart boundary were before issue 11 — fails here by name.
"""
from __future__ import annotations

import socket
from dataclasses import dataclass

import pytest

from tests.python.server_harness import ServerProcess, bomb_geotiff, bomb_png
from tests.python.test_server_http import make_tileset

CLIENT_4XX = range(400, 500)


@dataclass(frozen=True)
class Hostile:
    """One raw request: ``{ds}`` and ``{token}`` are filled in at run time."""

    name: str
    raw: bytes
    accept: tuple = tuple(CLIENT_4XX)  # the statuses that are right; None: the server may just close
    shutdown: bool = False  # half-close after sending (a body that never comes)


def request(method: str, target: str, headers: dict | None = None, body: bytes = b"", *,
            length: str | None = None) -> bytes:
    head = {"Host": "127.0.0.1", "Connection": "close", **(headers or {})}
    if body or length is not None:
        head.setdefault("Content-Length", length if length is not None else str(len(body)))
    lines = [f"{method} {target} HTTP/1.1"] + [f"{k}: {v}" for k, v in head.items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + body


AUTH = {"Authorization": "Bearer {token}"}
OCTET = {**AUTH, "Content-Type": "application/octet-stream"}


def _families() -> list[Hostile]:
    out: list[Hostile] = []
    add = out.append
    # -- paths: traversal, encodings, NUL, long segments, odd characters (viewer and API) --------
    for path in ["/%00", "/a%00b", "/assets/%00.js", "/" + "a" * 256, "/" + "a" * 4000, "/" + ("b" * 255 + "/") * 20,
                 "/..%2f..%2fetc%2fpasswd", "/%2e%2e/%2e%2e/etc/passwd", "/assets/..%5c..%5cwin.ini", "/%c0%ae%c0%ae/",
                 "/%ff%fe", "/%", "/%zz", "//etc/passwd", "/./././index.html/..", "/api/../../etc/passwd",
                 "/api/%00", "/api/datasets/%00", "/api/datasets/%00/tilejson.json", "/api/jobs/%00/x",
                 "/api/datasets/" + "f" * 300, "/api/datasets/{ds}/height/0/0/" + "9" * 300 + ".png",
                 "/api/datasets/{ds}/height/%00/0/0.png", "/\u00e9\u4e2d".encode().decode("latin-1"),
                 "/api/datasets/{ds}/../../token", "/api/datasets/{ds}/thumbnail.png%00.txt"]:
        ok = (200,) if path == "/./././index.html/.." else ()  # the viewer's index, inside dist: fine
        add(Hostile(f"GET {path[:40]} ({len(path)} characters)", request("GET", path), accept=(400, 404, 405, 414, 422, *ok)))
    # -- ids and tile numbers ----------------------------------------------------------------------
    for ds in ["0123456789abcdef", "0123456789ABCDEF", "{ds}0", "'; DROP TABLE datasets;--", "..", "*", "%2e%2e",
               "{ds}%0d%0aSet-Cookie:%20x=1"]:
        for suffix in ["", "/tilejson.json", "/height/0/0/0.png", "/thumbnail.png", "/export.usdz"]:
            add(Hostile(f"GET dataset {ds[:20]}{suffix}", request("GET", f"/api/datasets/{ds}{suffix}"),
                        accept=(400, 401, 404, 422)))
    for zxy in ["-1/0/0", "31/0/0", "1/2/0", "1/0/2", "99999999999999999999/0/0", "0/0/0.0", "0/0/1e3",
                "0/0/0x0", "0/0/ 0", "1/-0/0", "0/0/%2d1", "40/1099511627775/0"]:
        for layer in ("height", "color"):
            same = (200,) if zxy in ("0/0/0.0", "1/-0/0") else ()  # other spellings of a real tile
            add(Hostile(f"GET tile {layer} {zxy}", request("GET", f"/api/datasets/{{ds}}/{layer}/{zxy}.png"),
                        accept=(400, 404, 422, *same)))
    for job in ["0123456789abcdef", "0123456789ABCDEF", "{ds}", "../{ds}", "%00", "x" * 300, "-1", "*"]:
        for suffix in ("", "/events"):
            add(Hostile(f"GET job {job[:20]}{suffix}", request("GET", f"/api/jobs/{job}{suffix}"),
                        accept=(400, 404, 422)))
    # -- conditional, range and odd request headers on reads -------------------------------------
    for name, value in [("If-None-Match", "*"), ("If-None-Match", 'W/"x", "y", ' * 500), ("If-None-Match", "\x00"),
                        ("If-None-Match", '"' * 100), ("If-Modified-Since", "yesterday"), ("Range", "bytes=0-0"),
                        ("Range", "bytes=999999999-"), ("Range", "bytes=5-1"), ("Range", "bytes=" + "0-1," * 500),
                        ("Range", "lines=1-2"), ("Accept-Encoding", "gzip;q=" + "9" * 100), ("Cookie", "a=" + "b" * 4000),
                        ("Origin", "null"), ("Origin", "https://evil.example\r\nX: y")]:
        for path in ("/api/datasets/{ds}/height/0/0/0.png", "/api/datasets/{ds}/thumbnail.png"):
            add(Hostile(f"GET {path[-20:]} {name}: {value[:20]!r}", request("GET", path, {name: value}),
                        accept=(200, 206, 304, 400, 404, 416)))
    for query in ["a=%00", "ticket=" + "t" * 5000, "ticket=1&ticket=2", "x=" + "y" * 20000, "%ff=%fe", "&&&&=&="]:
        add(Hostile(f"GET /api/datasets?{query[:20]}", request("GET", f"/api/datasets?{query}"),
                    accept=(200, 400, 414, 431)))
    # -- query injection on the upload (with the token, a tiny body) ------------------------------
    dem_head = b"x" * 64
    for params in ["filename=" + "a" * 300, "filename=%00.dem", "filename=../../x.dem", "name=" + "n" * 300,
                   "name=%00%1b[31m", "extent=1,2,3", "extent=a,b,c,d", "extent=nan,0,1,1", "extent=inf,0,1,1",
                   "extent=0,0,10,100&extent_crs=4326", "extent=0,0,1e-300,1e-300", "extent=" + "9" * 300,
                   "extent_crs=0", "extent_crs=-4326", "extent_crs=99999999999", "extent_crs=abc", "extent_crs=1234",
                   "height_scale=0", "height_scale=-1", "height_scale=nan", "height_scale=1e309", "height_scale=x",
                   "filename=x.dem&filename=y.png", "extent=1,1,0,0", "extent=,,,", "extent=0,0,1,1,1"]:
        add(Hostile(f"POST ?{params[:40]}", request("POST", f"/api/datasets?{params}", OCTET, dem_head),
                    accept=(400, 413, 415, 422)))
    # -- auth headers and tickets --------------------------------------------------------------------
    for value in ["", "Bearer", "Bearer ", "Basic dXNlcjpwYXNz", "Bearer {token}x", "bearer  {token} extra",
                  "Bearer " + "A" * 10000, "Bearer \x7f", "Token {token}", "Bearer {token},Bearer x"]:
        add(Hostile(f"DELETE auth {value[:30]!r}", request("DELETE", "/api/datasets/{ds}", {"Authorization": value}),
                    accept=(400, 401, 431)))
        add(Hostile(f"read-ticket auth {value[:30]!r}", request("GET", "/api/read-ticket", {"Authorization": value}),
                    accept=(400, 401, 431)))
    for ticket in ["", "x", "0." + "0" * 32, "ffffffffffffffff." + "0" * 32, "%00", "a" * 100, "1.2.3",
                   "-1." + "0" * 32]:
        add(Hostile(f"DELETE ?ticket={ticket[:20]}", request("DELETE", f"/api/datasets/{{ds}}?ticket={ticket}"),
                    accept=(401,)))
    # -- multipart abuse ---------------------------------------------------------------------------
    def multipart(boundary: str, body: bytes, name: str) -> None:
        headers = {**AUTH, "Content-Type": f"multipart/form-data; boundary={boundary}"}
        add(Hostile(f"multipart {name}", request("POST", "/api/datasets", headers, body), accept=(400, 413, 415, 422)))

    part = b'--B\r\nContent-Disposition: form-data; name="file"; filename="x.dem"\r\n\r\n' + dem_head + b"\r\n"
    multipart("B" * 5000, b"--" + b"B" * 5000 + b"\r\n", "boundary of 5000 characters")
    multipart("B" * 71, b"--" + b"B" * 71 + b"\r\n", "boundary of 71 characters")
    multipart("", part + b"--B--\r\n", "empty boundary")
    multipart('"B', part + b"--B--\r\n", "unbalanced quote in the boundary")
    multipart("B", b"", "empty body")
    multipart("B", b"--B--\r\n", "no parts")
    multipart("B", b'--B\r\nContent-Disposition: form-data; name="name"\r\n\r\nx\r\n--B--\r\n', "no file field")
    multipart("B", part * 2 + b"--B--\r\n", "two file fields")
    multipart("B", (b'--B\r\nContent-Disposition: form-data; name="n"\r\n\r\nx\r\n') * 20 + b"--B--\r\n", "20 parts")
    multipart("B", b"--B\r\nContent-Disposition: " + b"x" * 10000 + b"\r\n\r\n\r\n--B--\r\n", "10 kB part header")
    multipart("B", b'--B\r\nContent-Disposition: form-data; name="name"\r\n\r\n' + b"n" * 5000 + b"\r\n--B--\r\n",
              "5 kB text field")
    multipart("B", part, "no closing boundary")
    multipart("B", b"garbage without any boundary" * 10, "garbage")
    multipart("B", b"--B\r\n\r\n\r\n--B--\r\n", "part without headers")
    multipart("B", b'--B\r\nContent-Disposition: form-data; name="file"\r\n\r\n' + b"PK\x03\x04" + bytes(5000)
              + b"\r\n--B--\r\n", "zip in the file field")
    # -- Content-Length lies and framing ---------------------------------------------------------
    add(Hostile("Content-Length not a number", request("POST", "/api/datasets", OCTET, b"x", length="ten")))
    add(Hostile("Content-Length negative", request("POST", "/api/datasets", OCTET, b"x", length="-1")))
    add(Hostile("Content-Length 3 GiB", request("POST", "/api/datasets", OCTET, b"x", length=str(3 << 30)),
                accept=(400, 413)))
    add(Hostile("Content-Length shorter than the body",
                request("POST", "/api/datasets", OCTET, b"PK\x03\x04" + bytes(6000), length="4100"), accept=(415,)))
    add(Hostile("Content-Length longer, then the client stops",
                request("POST", "/api/datasets", OCTET, b"PK\x03\x04" + bytes(100), length="100000"),
                accept=(400, 415, None), shutdown=True))
    add(Hostile("two Content-Lengths", request("POST", "/api/datasets", {**OCTET, "content-length": "5"}, b"abc",
                                               length="3"), accept=(400, 415, None)))
    add(Hostile("Content-Length and chunked", request(
        "POST", "/api/datasets", {**OCTET, "Transfer-Encoding": "chunked"}, b"0\r\n\r\n", length="5"),
        accept=(400, None)))
    add(Hostile("bad chunk size", request("POST", "/api/datasets", {**OCTET, "Transfer-Encoding": "chunked"})
                + b"zz\r\nabc\r\n0\r\n\r\n", accept=(400, None)))
    add(Hostile("unknown transfer coding", request("POST", "/api/datasets", {**OCTET, "Transfer-Encoding": "gzip"}),
                accept=(400, None)))
    # -- protocol abuse ----------------------------------------------------------------------------
    for name, raw in [("garbage request line", b"HELLO\r\n\r\n"), ("HTTP/0.9", b"GET /\r\n\r\n"),
                      ("HTTP/2 preface", b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"),
                      ("header without colon", b"GET / HTTP/1.1\r\nHost: x\r\nnocolon\r\n\r\n"),
                      ("header name with space", b"GET / HTTP/1.1\r\nHost: x\r\nBad Name: y\r\n\r\n"),
                      ("70 kB header", b"GET / HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 70000 + b"\r\n\r\n"),
                      ("2000 headers", b"GET / HTTP/1.1\r\nHost: x\r\n" + b"X-A: b\r\n" * 2000 + b"\r\n"),
                      ("10 kB URL", b"GET /" + b"a" * 10000 + b" HTTP/1.1\r\nHost: x\r\n\r\n"),
                      ("NUL in a header", b"GET / HTTP/1.1\r\nHost: x\r\nX-A: a\x00b\r\n\r\n"),
                      ("CR in a header", b"GET / HTTP/1.1\r\nHost: x\r\nX-A: a\rb\r\n\r\n"),
                      ("bare LF lines", b"GET / HTTP/1.1\nHost: x\n\n"),
                      ("absolute-form target", b"GET http://evil.example/api/datasets HTTP/1.1\r\nHost: x\r\n\r\n"),
                      ("HTTP/1.1 without Host", b"GET /api/datasets HTTP/1.1\r\n\r\n"),
                      ("version 9.9", b"GET / HTTP/9.9\r\nHost: x\r\n\r\n"),
                      ("asterisk target", b"OPTIONS * HTTP/1.1\r\nHost: x\r\n\r\n"),
                      ("Expect: 100-continue without a body",
                       b"POST /api/datasets HTTP/1.1\r\nHost: x\r\nExpect: 100-continue\r\nContent-Length: 0\r\n\r\n"),
                      ("websocket upgrade", b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                                            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"),
                      ("h2c upgrade", b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: h2c\r\nConnection: Upgrade, HTTP2-Settings\r\n"
                                      b"HTTP2-Settings: AAMAAABkAARAAAAAAAIAAAAA\r\n\r\n")]:
        add(Hostile(f"protocol: {name}", raw, accept=(*CLIENT_4XX, 200, 204, 404, None)))
    # -- wrong methods ---------------------------------------------------------------------------
    for method in ("PUT", "PATCH", "TRACE", "PROPFIND", "FOO"):
        for path in ("/api/datasets/{ds}", "/api/datasets/{ds}/tilejson.json", "/api/read-ticket"):
            add(Hostile(f"{method} {path}", request(method, path, AUTH), accept=(400, 404, 405)))
    add(Hostile("CONNECT", b"CONNECT evil.example:443 HTTP/1.1\r\nHost: evil.example:443\r\n\r\n",
                accept=(400, 404, 405, None)))
    # -- Host and forwarding headers -------------------------------------------------------------
    for host in ["evil.example/x", "<script>", "a b", "x" * 300, "[::1", "127.0.0.1:99999999"]:
        add(Hostile(f"tilejson Host {host[:20]!r}", request("GET", "/api/datasets/{ds}/tilejson.json", {"Host": host}),
                    accept=(400,)))
    for xff in ["203.0.113.9", "not-an-ip", "1.2.3.4, 5.6.7.8", "%00", "x" * 1000]:
        add(Hostile(f"X-Forwarded-For {xff[:20]!r}", request("DELETE", "/api/datasets/{ds}",
                                                             {"X-Forwarded-For": xff}), accept=(401,)))
    return out


HOSTILE = _families()
assert len({h.name for h in HOSTILE}) == len({h.raw for h in HOSTILE}) == len(HOSTILE), "cases must be distinct"
BOMBS = ["geotiff", "png"]
RESULTS: dict[str, int | None] = {}


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    root = tmp_path_factory.mktemp("srv_hostile")
    make_tileset(root / "data" / "samples" / "handmade")
    env = {"HEIGHTCAST_WRITE_BURST": "100000", "HEIGHTCAST_HEADER_TIMEOUT_S": "3", "HEIGHTCAST_BODY_TIMEOUT_S": "3"}
    with ServerProcess(root / "data", env=env) as srv:
        with srv.client() as c:
            srv.ds = c.get("/api/datasets").json()[0]["id"]
        yield srv


def send_raw(srv, raw: bytes, *, shutdown: bool = False, timeout: float = 15.0) -> int | None:
    """The status of the server's reply to ``raw``, or None when it closed without one."""
    with socket.create_connection(("127.0.0.1", srv.port)) as s:
        try:
            s.sendall(raw)
            if shutdown:
                s.shutdown(socket.SHUT_WR)
        except (BrokenPipeError, ConnectionResetError):
            pass
        s.settimeout(timeout)
        reply = b""
        try:
            while b"\r\n" not in reply and (chunk := s.recv(65536)):
                reply += chunk
        except (ConnectionResetError, TimeoutError, socket.timeout):
            pass
    if not reply.startswith(b"HTTP/"):
        return None
    return int(reply.split(b" ", 2)[1])


@pytest.mark.parametrize("case", HOSTILE, ids=[h.name for h in HOSTILE])
def test_hostile_request_is_refused_without_a_server_error(target, case):
    raw = case.raw.replace(b"{ds}", target.ds.encode()).replace(b"{token}", target.token.encode())
    status = send_raw(target, raw, shutdown=case.shutdown)
    RESULTS[case.name] = status
    assert status in case.accept, f"{case.name}: {status}, expected one of {sorted(map(str, case.accept))}"
    assert target.alive()


@pytest.mark.parametrize("kind", BOMBS)
def test_upload_bomb_is_refused_without_a_server_error(target, tmp_path, kind):
    path = bomb_geotiff(tmp_path / "bomb.tif") if kind == "geotiff" else bomb_png(tmp_path / "bomb.png")
    params = "" if kind == "geotiff" else "&extent=0,0,1000,1000"
    raw = request("POST", f"/api/datasets?filename={path.name}{params}",
                  {"Authorization": f"Bearer {target.token}", "Content-Type": "application/octet-stream"},
                  path.read_bytes())
    status = send_raw(target, raw)
    RESULTS[f"bomb {kind}"] = status
    assert status == 422


def test_no_hostile_request_left_a_traceback_or_a_5xx(target):
    """Run last: the server log has no traceback, and no case above got a 5xx."""
    server_errors = {k: v for k, v in RESULTS.items() if v is not None and v >= 500}
    print(f"\nhostile inputs tried: {len(RESULTS)} of {len(HOSTILE) + len(BOMBS)}; 5xx: {len(server_errors)}")
    assert server_errors == {}
    assert "Traceback" not in target.log() and "unhandled error" not in target.log(), target.log()[-3000:]
    assert len(HOSTILE) + len(BOMBS) >= 236  # at least as many as the attack that filed issue 11
