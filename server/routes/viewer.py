"""``/``: the built viewer (``web/dist``), with a Content-Security-Policy that allows only its own
scripts. When the viewer is not built, ``/`` answers 503 with a page saying how to build it."""
from __future__ import annotations

import mimetypes
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse

router = APIRouter(include_in_schema=False)
NAME_MAX = 255  # bytes in one path segment (Linux NAME_MAX)

# Scripts and workers only from this origin (Vite emits files, no inline script); tiles and API
# from this origin; inline styles allowed because lil-gui injects its stylesheet at run time.
CSP = ("default-src 'self'; script-src 'self'; worker-src 'self' blob:; connect-src 'self'; "
       "img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; font-src 'self' data:; "
       "object-src 'none'; base-uri 'self'; form-action 'self'; frame-ancestors 'none'")
NOT_BUILT = """<!doctype html><meta charset="utf-8"><title>heightcast: viewer not built</title>
<h1>The viewer is not built</h1>
<p>This server serves the viewer from <code>{dist}</code>, which has no <code>index.html</code>.
Build it from the repository root with <code>make build</code> (or <code>npx vite build</code>),
then reload. The API is up: <a href="/api/datasets">/api/datasets</a>, <a href="/docs">/docs</a>.</p>
"""


def _headers(path: Path) -> dict:
    headers = {"Content-Security-Policy": CSP, "Referrer-Policy": "no-referrer"}
    if path.name == "index.html":
        headers["Cache-Control"] = "no-cache"
    elif "assets" in path.parts:  # Vite's content-hashed file names
        headers["Cache-Control"] = "public, max-age=31536000, immutable"
    return headers


def _serve(request: Request, rel: str):
    dist = Path(request.app.state.hc.settings.viewer_dir).resolve()
    index = dist / "index.html"
    if not index.is_file():
        return HTMLResponse(NOT_BUILT.format(dist=dist), status_code=503,
                            headers={"Content-Security-Policy": CSP, "Retry-After": "60"})
    if "\x00" in rel or any(len(part.encode()) > NAME_MAX for part in rel.split("/")):
        raise HTTPException(404, f"no file {rel[:100]!r} in the viewer: not a file name this server has")
    try:
        path = (dist / rel).resolve() if rel else index
        if path.is_dir():
            path = path / "index.html"
        found = path.is_relative_to(dist) and path.is_file()
    except (OSError, ValueError):  # a name the file system refuses (too long a path, ...)
        found = False
    if not found:
        raise HTTPException(404, f"no file {rel[:100]!r} in the viewer")
    media = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    return FileResponse(path, media_type=media, headers=_headers(path))


@router.get("/")
async def viewer_index(request: Request):
    return _serve(request, "")


@router.get("/{rel:path}")
async def viewer_file(request: Request, rel: str):
    if rel.startswith("api/"):
        raise HTTPException(404, f"no API path /{rel[:100]}")
    return _serve(request, rel)
