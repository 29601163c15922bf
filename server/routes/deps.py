"""What every route needs: the server state, the token checks, the id check."""
from __future__ import annotations

from fastapi import HTTPException, Request

from ..app import ServerState
from ..auth import bearer_ok
from ..catalogue import is_id

UNAUTHORIZED = {"WWW-Authenticate": "Bearer"}


def hc(request: Request) -> ServerState:
    return request.app.state.hc


def client_of(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def require_write(request: Request) -> ServerState:
    """Writes: rate-limited per client (429), then the bearer token (401)."""
    state = hc(request)
    allowed, wait = state.limiter.allow(client_of(request))
    if not allowed:
        raise HTTPException(429, f"too many write requests from {client_of(request)}; retry in {wait:.1f} s",
                            headers={"Retry-After": str(max(1, round(wait)))})
    if not bearer_ok(request.headers.get("authorization"), state.token):
        raise HTTPException(401, "this request needs the write token: Authorization: Bearer <token>",
                            headers=UNAUTHORIZED)
    return state


def require_read(request: Request) -> ServerState:
    """Reads: public unless the server runs with --private."""
    state = hc(request)
    if state.settings.private and not bearer_ok(request.headers.get("authorization"), state.token):
        raise HTTPException(401, "this server is private: Authorization: Bearer <token>", headers=UNAUTHORIZED)
    return state


def check_id(value: str, what: str) -> str:
    if not is_id(value):
        raise HTTPException(404, f"no {what} {value[:40]!r}: ids are 16 hex digits")
    return value
