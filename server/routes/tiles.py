"""A published dataset's files: TileJSON (URLs rewritten to this server), height and colour tiles
(Terrarium / RGBA PNG, XYZ Web Mercator tile z/x/y with y counted from the north), subtree height
ranges (ranges.json), thumbnail, USDZ.

Published folders never change (a new upload is a new dataset id), so responses carry an ETag of
their bytes and ``Cache-Control: immutable``; ``If-None-Match`` gets 304. Tile bytes are kept in an
LRU cache so a hot tile costs no file system call.

Every one of these responses is the same for every origin (``Access-Control-Allow-Origin: *``, sent
whether or not the request has an ``Origin``) and says ``Vary: Origin``, so a shared cache never keeps
a copy without CORS for a web map to get. The TileJSON's tile URLs are absolute (TileJSON 3.0.0 asks
for it; MapLibre needs it): made on ``--public-url`` when set (then immutable like the tiles), else on
the request's ``Host`` — and then the body is sent ``no-cache`` with ``Vary: Host``, never immutable,
so a forged ``Host`` can poison no cache for longer than one request.

A dataset ingested by a ``--tile-format pmtiles`` server keeps its tiles in ``tiles.pmtiles`` +
``tiles.color.pmtiles`` (``ingest.pmtiles_tileset``): the tile routes read them through a
``PMTilesTileSet`` kept open per dataset (directories cached) with the same bytes, ETags and headers
as a folder's, and the archives themselves are served with HTTP Range for ``pmtiles://`` clients.
"""
from __future__ import annotations

import asyncio
import hashlib
import json
import os
import re

from fastapi import APIRouter, HTTPException, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse

from ingest.errors import IngestError

from ..auth import TICKET_PARAM, bearer_ok, ticket_in_query, ticket_ok
from ..catalogue import is_id
from .deps import PRIVATE, UNAUTHORIZED, limited, client_of, read_allowed

router = APIRouter(prefix="/api/datasets", tags=["tiles"])
MAX_ZOOM = 30
PNG = {"content": {"image/png": {}}}
NOT_FOUND = {"description": "no such dataset or tile (outside the pyramid)"}
CORS_HEADERS = {"Access-Control-Allow-Origin": "*", "Access-Control-Expose-Headers": "ETag", "Vary": "Origin"}
# what a page elsewhere (MapLibre with the pmtiles protocol) must read of a range response
EXPOSED = ("ETag", "Content-Range", "Accept-Ranges", "Content-Length")
ARCHIVE_CORS = {**CORS_HEADERS, "Access-Control-Expose-Headers": ", ".join(EXPOSED)}
LABEL = r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
HOST = re.compile(rf"(?=.{{1,253}}(?::|$))(?:{LABEL})(?:\.{LABEL})*\.?(?::[0-9]{{1,5}})?"
                  r"|\[[0-9A-Fa-f:.]{2,45}\](?::[0-9]{1,5})?")


def _etag(data: bytes) -> str:
    return '"' + hashlib.blake2b(data, digest_size=12).hexdigest() + '"'


def _matches(if_none_match: str | None, etag: str) -> bool:
    if not if_none_match:
        return False
    for tag in if_none_match.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/") == etag:
            return True
    return False


def _cache_control(state) -> str:
    scope = "private" if state.settings.private else "public"
    return f"{scope}, max-age=31536000, immutable"


def _folder(request: Request, dataset_id: str):
    """(state, published folder) or 401/404."""
    state = request.app.state.hc
    if not read_allowed(request, state):
        raise HTTPException(401, PRIVATE, headers=UNAUTHORIZED)
    folder = state.folder_of(dataset_id) if is_id(dataset_id) else None
    if folder is None:
        raise HTTPException(404, f"no published dataset {dataset_id[:40]!r}")
    return state, folder


def _bytes_response(request: Request, state, data: bytes, etag: str, media_type: str, *,
                    cache_control: str | None = None, vary: str = "Origin") -> Response:
    headers = {**CORS_HEADERS, "ETag": etag, "Cache-Control": cache_control or _cache_control(state), "Vary": vary}
    if _matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=304, headers=headers)
    return Response(content=data, media_type=media_type, headers=headers)


def _tile(request: Request, dataset_id: str, layer: str, z: int, x: int, y: int) -> Response:
    state, folder = _folder(request, dataset_id)
    if not (0 <= z <= MAX_ZOOM and 0 <= x < (1 << z) and 0 <= y < (1 << z)):
        raise HTTPException(404, f"tile {z}/{x}/{y} is outside the XYZ tile grid")
    key = (dataset_id, layer, z, x, y)
    hit = state.tiles.get(key)
    if hit is None:
        archive = state.archive_of(dataset_id, folder)
        if archive is not None:
            try:
                data = archive.tile_bytes(layer, z, x, y)
            except (OSError, IngestError):  # deleted under us, or a damaged archive: no such tile
                data = None
        else:
            try:
                data = (folder / layer / str(z) / str(x) / f"{y}.png").read_bytes()
            except (FileNotFoundError, NotADirectoryError):
                data = None
        if data is None:
            top = _layer_maxzoom(folder, layer)
            if top is not None and z > top:
                raise HTTPException(404, f"no {layer} tile {z}/{x}/{y} in dataset {dataset_id}: its {layer} "
                                         f"tiles stop at zoom {top}")
            raise HTTPException(404, f"no {layer} tile {z}/{x}/{y} in dataset {dataset_id}")
        hit = (data, _etag(data))
        state.tiles.put(key, *hit)
    return _bytes_response(request, state, hit[0], hit[1], "image/png")


def _layer_maxzoom(folder, layer: str) -> int | None:
    """The max zoom of a published set's ``layer`` tiles (heights: TileJSON ``maxzoom``; colour:
    ``color_maxzoom``, absent in older sets: ``maxzoom``), or None when its tilejson.json cannot
    be read. Read on a miss only (a 404's message); the tiles served are what the set holds."""
    try:
        tj = json.loads((folder / "tilejson.json").read_text())
        return int(tj.get("color_maxzoom", tj["maxzoom"]) if layer == "color" else tj["maxzoom"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


@router.get("/{dataset_id}/height/{z}/{x}/{y}.png", summary="A height tile (Terrarium PNG)",
            response_class=Response, responses={200: PNG, 304: {"description": "not modified"}, 404: NOT_FOUND})
async def height_tile(request: Request, dataset_id: str, z: int, x: int, y: int):
    return _tile(request, dataset_id, "height", z, x, y)


@router.get("/{dataset_id}/color/{z}/{x}/{y}.png", summary="A colour tile (RGBA PNG)",
            response_class=Response, responses={200: PNG, 304: {"description": "not modified"}, 404: NOT_FOUND})
async def color_tile(request: Request, dataset_id: str, z: int, x: int, y: int):
    return _tile(request, dataset_id, "color", z, x, y)


def rewrite_tilejson(tilejson: dict, base: str, dataset_id: str, ticket: str | None = None) -> dict:
    """The tile set's TileJSON with every tile URL template pointing at this server's tile paths.

    A template that names ``color`` becomes the colour path, any other the height path; every other
    key (``maxzoom``, ``color_maxzoom``: the colour tiles' own max zoom, ...) passes through. With a read
    ticket (a private server asked with ``?ticket=``) the templates carry it, so a web map that
    cannot send headers can still read the tiles until the ticket expires.
    """
    root = f"{base.rstrip('/')}/api/datasets/{dataset_id}"
    query = f"?{TICKET_PARAM}={ticket}" if ticket else ""

    def url_for(template: str) -> str:
        layer = "color" if "color" in template or "colour" in template else "height"
        return f"{root}/{layer}/{{z}}/{{x}}/{{y}}.png{query}"

    def walk(value):
        if isinstance(value, str) and "{z}" in value and "{x}" in value and "{y}" in value:
            return url_for(value)
        if isinstance(value, list):
            return [walk(v) for v in value]
        if isinstance(value, dict):
            return {k: walk(v) for k, v in value.items()}
        return value

    out = walk(tilejson)
    out["tiles"] = [f"{root}/height/{{z}}/{{x}}/{{y}}.png{query}"]
    return out


@router.get("/{dataset_id}/tilejson.json", summary="TileJSON 3.0.0 with this server's tile URLs",
            responses={404: NOT_FOUND})
async def tilejson(request: Request, dataset_id: str):
    state, folder = _folder(request, dataset_id)
    try:
        tj = json.loads((folder / "tilejson.json").read_text())
    except (OSError, ValueError) as exc:  # the message names the error, never the server's path
        raise HTTPException(404, f"dataset {dataset_id} has no readable tilejson.json "
                                 f"({type(exc).__name__})") from None
    ticket = request.query_params.get(TICKET_PARAM)
    if not (state.settings.private and ticket and ticket_ok(ticket, state.token)):
        ticket = None  # public servers need none; an invalid one never reaches the templates
    scope = "private" if state.settings.private else "public"
    if state.settings.public_url:
        base, cache, vary = state.settings.public_url, _cache_control(state), "Origin"
    else:
        host = request.headers.get("host", "")
        if not HOST.fullmatch(host):
            raise HTTPException(400, f"Host header {host[:80]!r} is not a host name (and port)")
        base, cache, vary = str(request.base_url), f"{scope}, no-cache", "Origin, Host"
    if ticket:  # a ticket in the body: never stored by a shared cache, and it expires
        cache = "private, no-store"
    body = json.dumps(rewrite_tilejson(tj, base, dataset_id, ticket)).encode()
    return _bytes_response(request, state, body, _etag(body), "application/json", cache_control=cache, vary=vary)


@router.get("/{dataset_id}/ranges.json", summary="Subtree height ranges: {\"z/x/y\": [min, max] metres}",
            responses={404: NOT_FOUND})
async def subtree_ranges(request: Request, dataset_id: str):
    """The set's ranges.json (``ingest.tileset``): per tile, the min/max height over the tile and
    all its descendants, for the streaming viewer's ``Residency.landed``. An archive-backed set's
    come from its height archive's metadata (``ingest.pmtiles_tileset.RANGES_KEY``), else from a
    ranges.json beside it. 404 for a set ingested before ranges were written (the viewer then
    culls with the set's metadata min/max)."""
    state, folder = _folder(request, dataset_id)
    archive = state.archive_of(dataset_id, folder)
    doc = None
    if archive is not None:
        try:
            doc = archive.ranges_document()
        except (OSError, IngestError):  # deleted under us, or damaged metadata: try the file
            doc = None
    if doc is not None:
        data = (json.dumps(doc, separators=(",", ":")) + "\n").encode()
    else:
        try:
            data = (folder / "ranges.json").read_bytes()
        except (FileNotFoundError, NotADirectoryError):
            raise HTTPException(404, f"dataset {dataset_id} has no ranges.json (ingested before subtree "
                                     f"ranges were written)") from None
    return _bytes_response(request, state, data, _etag(data), "application/json")


FILE_CHUNK = 1 << 20


def _file(request: Request, dataset_id: str, name: str, media_type: str, what: str) -> Response:
    """A published file (thumbnail, USDZ) streamed from one open descriptor, so a DELETE that moves
    the folder away mid-request cannot turn into a 500: it is either served whole or 404."""
    state, folder = _folder(request, dataset_id)
    try:
        f = open(folder / name, "rb")
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        raise HTTPException(404, f"dataset {dataset_id} has no {what} (yet)") from None
    st = os.fstat(f.fileno())
    etag = f'"{st.st_size:x}-{st.st_mtime_ns:x}"'
    headers = {**CORS_HEADERS, "ETag": etag, "Cache-Control": _cache_control(state).replace(", immutable", "")}
    if _matches(request.headers.get("if-none-match"), etag):
        f.close()
        return Response(status_code=304, headers=headers)
    headers["Content-Length"] = str(st.st_size)
    if name.endswith(".usdz"):
        headers["Content-Disposition"] = f'attachment; filename="{dataset_id}.usdz"'

    async def chunks():
        try:
            while chunk := await asyncio.to_thread(f.read, FILE_CHUNK):
                yield chunk
        finally:
            f.close()

    return StreamingResponse(chunks(), media_type=media_type, headers=headers)


@router.get("/{dataset_id}/thumbnail.png", summary="A thumbnail rendered headlessly after ingest",
            response_class=Response, responses={200: PNG, 404: NOT_FOUND})
async def thumbnail(request: Request, dataset_id: str):
    return _file(request, dataset_id, "thumbnail.png", "image/png", "thumbnail")


@router.get("/{dataset_id}/export.usdz", summary="The terrain as a USDZ package",
            response_class=Response,
            responses={200: {"content": {"model/vnd.usdz+zip": {}}},
                       202: {"description": "the export is being made: its job URL; retry later"},
                       401: {"description": "not made yet, and making it needs the token"},
                       404: NOT_FOUND, 429: {"description": "too many writes"},
                       422: {"description": "the export failed: the terrain cannot be made a mesh (message says why)"}})
async def export_usdz(request: Request, dataset_id: str):
    """Served to any reader when made; the first request, which queues the export job (one per
    dataset), needs the token and gets 202 with the job's URL; later ones get the same job until it ends."""
    state, folder = _folder(request, dataset_id)
    if (folder / "export.usdz").is_file():
        return _file(request, dataset_id, "export.usdz", "model/vnd.usdz+zip", "USDZ export")
    job = state.catalogue.latest_job(dataset_id, "export")
    if job is not None and job.state == "failed" and not (job.error or "").startswith("cancelled"):
        # the dataset exists but its terrain cannot be a mesh (e.g. one profile wide): the data's fault
        raise HTTPException(422, f"the USDZ export of dataset {dataset_id} failed: {job.error}")
    if job is None or job.state in ("done", "failed"):  # done but no file: the folder was replaced
        # Queueing costs worker time (seconds to minutes on a large set): a write, for the token holder.
        if not bearer_ok(request.headers.get("authorization"), state.token):
            limited(state.auth_failures, client_of(request), "requests without the token")
            raise HTTPException(401, f"the USDZ export of dataset {dataset_id} is not made yet; making it "
                                     "needs the token: Authorization: Bearer <token> (once made, anyone "
                                     "who can read the dataset can download it)", headers=UNAUTHORIZED)
        limited(state.limiter, client_of(request), "write requests")
        job_id = state.catalogue.add_job("export", dataset_id=dataset_id)
        state.supervisor.wake()
    else:
        job_id = job.id
    return JSONResponse({"detail": "the USDZ export is being made", "job_id": job_id,
                         "job_url": f"/api/jobs/{job_id}"}, status_code=202,
                        headers={"Retry-After": "5", "Location": f"/api/jobs/{job_id}", "Cache-Control": "no-store"})


# -- the archives themselves, with HTTP Range ------------------------------------------------------
RANGE_NOTE = ("Single byte ranges (`bytes=a-b`, `bytes=a-`, `bytes=-n`) get 206 with Content-Range; an "
              "unsatisfiable, malformed or multi-range request gets 416 with `Content-Range: bytes */SIZE` "
              "(multipart responses are not made; PMTiles readers ask one range at a time). A range in "
              "another unit is ignored (200, the whole file). If-Range with a different ETag (or a date) "
              "gets the whole file; If-Match that matches nothing gets 412; If-None-Match 304.")
ONE_READ = 256 << 10  # ranges up to this are read at once; longer ones are streamed in FILE_CHUNKs
ARCHIVE_RESPONSES = {200: {"content": {"application/vnd.pmtiles": {}}}, 206: {"description": "the range asked for"},
                     304: {"description": "not modified"}, 404: NOT_FOUND, 412: {"description": "If-Match failed"},
                     416: {"description": "range not satisfiable (also: malformed or several ranges)"}}


def _byte_range(header: str, size: int) -> tuple[int, int] | None:
    """(first, last) byte, inclusive, of a ``Range: bytes=...`` header over ``size`` bytes; None for
    a unit other than bytes (the header is then ignored); ValueError (a one-line reason) for a
    range that is malformed, multiple or unsatisfiable."""
    unit, _, spec = header.strip().partition("=")
    if unit.strip().lower() != "bytes":
        return None
    spec = spec.strip()
    if "," in spec:
        raise ValueError(f"range {spec[:60]!r} asks for several ranges; ask for one (bytes=first-last)")
    first, dash, last = spec.partition("-")
    first, last = first.strip(), last.strip()
    if not dash or not (first or last) or not (first.isdigit() or not first) or not (last.isdigit() or not last) \
            or not (first + last).isascii():
        raise ValueError(f"range {spec[:60]!r} is not bytes=first-last, bytes=first- or bytes=-suffix")
    if not first:  # a suffix: the last n bytes
        n = int(last)
        if n == 0:
            raise ValueError("range bytes=-0 asks for no bytes")
        return max(0, size - n), size - 1
    a = int(first)
    b = int(last) if last else size - 1
    if b < a:
        raise ValueError(f"range bytes={spec[:60]} ends before it starts")
    if a >= size:
        raise ValueError(f"range bytes={spec[:60]} starts at or past the end of the {size}-byte archive")
    return a, min(b, size - 1)


def _strong_match(header: str, etag: str) -> bool:
    return any(t.strip() in ("*", etag) for t in header.split(","))


def _archive_file(request: Request, dataset_id: str, name: str, what: str) -> Response:
    """One of a dataset's PMTiles archives, whole or one byte range of it, from one open descriptor
    (a DELETE racing the request cannot turn it into a 500)."""
    state, folder = _folder(request, dataset_id)
    try:
        f = open(folder / name, "rb")
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        raise HTTPException(404, f"dataset {dataset_id} has no {what}: it is stored as a tile set folder "
                                 f"(the server wrote archives only with --tile-format pmtiles)") from None
    try:
        st = os.fstat(f.fileno())
        size = st.st_size
        etag = f'"{size:x}-{st.st_mtime_ns:x}"'  # published archives never change: a strong ETag
        headers = {**ARCHIVE_CORS, "ETag": etag, "Accept-Ranges": "bytes", "Cache-Control": _cache_control(state)}
        if_match = request.headers.get("if-match")
        if if_match is not None and not _strong_match(if_match, etag):
            raise HTTPException(412, f"If-Match {if_match[:80]!r} does not match the {what}'s ETag {etag}",
                                headers=headers)
        if _matches(request.headers.get("if-none-match"), etag):
            f.close()
            return Response(status_code=304, headers=headers)
        wanted = request.headers.get("range")
        if_range = request.headers.get("if-range")
        if wanted is not None and if_range is not None and if_range.strip() != etag:
            wanted = None  # the client's copy is another version (or dated): the whole file
        span = None
        if wanted is not None:
            try:
                span = _byte_range(wanted, size)
            except ValueError as exc:
                raise HTTPException(416, f"{exc}", headers={**headers, "Content-Range": f"bytes */{size}"}) from None
        first, last = span if span is not None else (0, size - 1)
        length = last - first + 1
        status = 206 if span is not None else 200
        if span is not None:
            headers["Content-Range"] = f"bytes {first}-{last}/{size}"
        media = "application/vnd.pmtiles"
        if length <= ONE_READ:  # a header, a directory, a tile: one read
            data = os.pread(f.fileno(), length, first)
            f.close()
            return Response(content=data, status_code=status, media_type=media, headers=headers)
    except BaseException:
        f.close()
        raise
    headers["Content-Length"] = str(length)

    async def chunks():
        try:
            pos, end = first, last + 1
            while pos < end:
                chunk = await asyncio.to_thread(os.pread, f.fileno(), min(FILE_CHUNK, end - pos), pos)
                if not chunk:
                    break
                pos += len(chunk)
                yield chunk
        finally:
            f.close()

    return StreamingResponse(chunks(), status_code=status, media_type=media, headers=headers)


@router.get("/{dataset_id}/tiles.pmtiles", summary="The height tiles as a PMTiles v3 archive (HTTP Range)",
            response_class=Response, responses=ARCHIVE_RESPONSES, description=RANGE_NOTE)
async def height_archive(request: Request, dataset_id: str):
    """``pmtiles://`` + this URL is a MapLibre raster-dem source (Terrarium encoding)."""
    return _archive_file(request, dataset_id, "tiles.pmtiles", "PMTiles height archive")


@router.get("/{dataset_id}/tiles.color.pmtiles", summary="The colour tiles as a PMTiles v3 archive (HTTP Range)",
            response_class=Response, responses=ARCHIVE_RESPONSES, description=RANGE_NOTE)
async def color_archive(request: Request, dataset_id: str):
    return _archive_file(request, dataset_id, "tiles.color.pmtiles", "PMTiles colour archive")


FAST_CORS = [(k.lower().encode(), v.encode()) for k, v in CORS_HEADERS.items()]


class TileFastPath:
    """ASGI middleware answering cached tile GETs before routing (the hot path of a map client).

    Only a cache hit of ``GET|HEAD /api/datasets/{id}/{height|color}/{z}/{x}/{y}.png`` is answered here,
    with exactly the headers the routed handler gives (ETag, Cache-Control, CORS, nosniff, 304);
    everything else — misses, auth failures, other paths — goes on to the application unchanged.
    """

    def __init__(self, app, state):
        self.app = app
        self.state = state

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] not in ("GET", "HEAD"):
            return await self.app(scope, receive, send)
        path: str = scope["path"]
        parts = path.split("/")  # "", "api", "datasets", id, layer, z, x, "y.png"
        if (len(parts) != 8 or parts[1] != "api" or parts[2] != "datasets" or parts[4] not in ("height", "color")
                or not parts[7].endswith(".png")):
            return await self.app(scope, receive, send)
        try:
            key = (parts[3], parts[4], int(parts[5]), int(parts[6]), int(parts[7][:-4]))
        except ValueError:
            return await self.app(scope, receive, send)
        hit = self.state.tiles.get(key)
        if hit is None or key[0] not in self.state.folders:
            return await self.app(scope, receive, send)
        headers = dict(scope["headers"]) if len(scope["headers"]) < 64 else {}
        if self.state.settings.private:
            auth = headers.get(b"authorization")
            if not (bearer_ok(auth.decode("latin-1") if auth else None, self.state.token)
                    or ticket_ok(ticket_in_query(scope.get("query_string", b"")), self.state.token)):
                return await self.app(scope, receive, send)
        data, etag = hit
        out = [(b"etag", etag.encode()), (b"cache-control", _cache_control(self.state).encode()),
               (b"x-content-type-options", b"nosniff"), *FAST_CORS]
        inm = headers.get(b"if-none-match")
        if inm is not None and _matches(inm.decode("latin-1"), etag):
            await send({"type": "http.response.start", "status": 304, "headers": out})
            await send({"type": "http.response.body", "body": b""})
            return
        out += [(b"content-type", b"image/png"), (b"content-length", str(len(data)).encode())]
        await send({"type": "http.response.start", "status": 200, "headers": out})
        await send({"type": "http.response.body", "body": b"" if scope["method"] == "HEAD" else data})
