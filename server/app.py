"""``create_app(settings) -> FastAPI``: the heightcast server (routes, error handlers, middleware).

What the routes share lives in ``server.state.ServerState``; the data folder's layout is described there.
"""
from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from .routes import datasets, jobs, tickets, tiles, viewer
from .settings import Settings
from .state import ServerState

log = logging.getLogger("heightcast.server")


class NoSniffMiddleware:
    """Adds ``X-Content-Type-Options: nosniff`` to every response (pure ASGI: streams pass through)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_header(message):
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", ()), (b"x-content-type-options", b"nosniff")]
            await send(message)

        await self.app(scope, receive, send_with_header)


class HeadAsGet:
    """``HEAD`` wherever there is a ``GET``: the request is routed as GET and the body dropped, so
    the status and headers (Content-Length, ETag, Cache-Control) are exactly GET's (pure ASGI).

    A streamed body (job events) is not run to its end: once the head is sent, the application's
    ``receive`` reports the client gone, which stops the stream.
    """

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] != "HEAD":
            return await self.app(scope, receive, send)
        finished = asyncio.Event()

        async def send_head(message):
            if finished.is_set():
                return
            if message["type"] == "http.response.body":
                finished.set()
                message = {"type": "http.response.body", "body": b"", "more_body": False}
            await send(message)

        async def receive_until_finished():
            if finished.is_set():
                return {"type": "http.disconnect"}
            inner = asyncio.ensure_future(receive())
            stop = asyncio.ensure_future(finished.wait())
            done, _ = await asyncio.wait({inner, stop}, return_when=asyncio.FIRST_COMPLETED)
            if inner in done:
                stop.cancel()
                return inner.result()
            inner.cancel()
            return {"type": "http.disconnect"}

        await self.app({**scope, "method": "GET"}, receive_until_finished, send_head)


def _one_line(value) -> str:
    return " ".join(str(value).split())


def create_app(settings: Settings | None = None) -> FastAPI:
    """The FastAPI application over ``settings.data_dir`` (workers start with the app's lifespan)."""
    settings = settings or Settings.from_env()
    state = ServerState(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        state.recover()
        state.supervisor.start()
        state.prober.warm()
        try:
            yield
        finally:
            state.supervisor.stop()
            state.prober.close()

    app = FastAPI(title="heightcast", version="0.1.0", lifespan=lifespan,
                  description="Heightfield tile sets: upload elevation files, follow their ingest "
                              "jobs, read their tiles. Writes need `Authorization: Bearer <token>`. On a "
                              "`--private` server reads do too, or, for GET requests that cannot send a "
                              "header (EventSource, <img>, web maps), `?ticket=` from `GET /api/read-ticket`. "
                              "Making a dataset's USDZ export (its first request) needs the token too; "
                              "a made one is read like a tile. HEAD is answered wherever GET is.")
    app.state.hc = state

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        return JSONResponse({"detail": _one_line(exc.detail)}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        parts = []
        for err in exc.errors()[:3]:
            where = ".".join(str(x) for x in err.get("loc", ()))
            parts.append(f"{where}: {err.get('msg', 'invalid')}")
        return JSONResponse({"detail": _one_line("invalid request: " + "; ".join(parts))}, status_code=422)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": _one_line(f"internal error: {type(exc).__name__}")}, status_code=500)

    app.include_router(datasets.router)
    app.include_router(jobs.router)
    app.include_router(tiles.router)
    app.include_router(tickets.router)
    app.include_router(viewer.router)
    app.add_middleware(NoSniffMiddleware)
    # Reads are open to pages elsewhere (web maps using the tiles); writes are not CORS-enabled.
    app.add_middleware(CORSMiddleware, allow_origins=["*"], allow_methods=["GET", "HEAD"],
                       allow_headers=["Authorization", "If-None-Match", "Range", "If-Range", "If-Match"],
                       expose_headers=list(tiles.EXPOSED),
                       max_age=600)
    app.add_middleware(tiles.TileFastPath, state=state)  # cached tiles skip the rest
    app.add_middleware(HeadAsGet)  # outermost: every layer below sees HEAD as the GET it mirrors
    return app
