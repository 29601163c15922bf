"""What every route needs: the server state, the token checks, the id check."""
from __future__ import annotations

from fastapi import HTTPException, Request

from ..state import ServerState
from ..auth import TICKET_PARAM, bearer_ok, ticket_ok
from ..catalogue import is_id

UNAUTHORIZED = {"WWW-Authenticate": "Bearer"}


def hc(request: Request) -> ServerState:
    return request.app.state.hc


def client_of(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def limited(limiter, client: str, what: str) -> None:
    allowed, wait = limiter.allow(client)
    if not allowed:
        raise HTTPException(429, f"too many {what} from {client}; retry in {wait:.1f} s",
                            headers={"Retry-After": str(max(1, round(wait)))})


def require_write(request: Request) -> ServerState:
    """Writes: the bearer token (401), then the write rate limit per client (429).

    A request without the right token draws on a separate per-client bucket of failures (429 when it
    is empty), never on the write allowance: a bad client behind the owner's address (a shared proxy,
    NAT) cannot use the owner's writes up.
    """
    state = hc(request)
    client = client_of(request)
    if not bearer_ok(request.headers.get("authorization"), state.token):
        limited(state.auth_failures, client, "requests without the token")
        raise HTTPException(401, "this request needs the write token: Authorization: Bearer <token>",
                            headers=UNAUTHORIZED)
    limited(state.limiter, client, "write requests")
    return state


PRIVATE = ("this server is private: Authorization: Bearer <token>, or ?ticket= from /api/read-ticket "
           "(expired or wrong tickets are refused)")


def read_allowed(request: Request, state: ServerState) -> bool:
    """A read may proceed: the server is public, or the request carries the token (header) or, for
    GET/HEAD, a live read ticket (``?ticket=``)."""
    if not state.settings.private or bearer_ok(request.headers.get("authorization"), state.token):
        return True
    return request.method in ("GET", "HEAD") and ticket_ok(request.query_params.get(TICKET_PARAM), state.token)


def require_read(request: Request) -> ServerState:
    """Reads: public unless the server runs with --private."""
    state = hc(request)
    if not read_allowed(request, state):
        raise HTTPException(401, PRIVATE, headers=UNAUTHORIZED)
    return state


def require_token(request: Request) -> ServerState:
    """The bearer header itself, whatever the mode (a ticket never stands in for it)."""
    state = hc(request)
    if not bearer_ok(request.headers.get("authorization"), state.token):
        limited(state.auth_failures, client_of(request), "requests without the token")
        raise HTTPException(401, "this request needs the token: Authorization: Bearer <token>",
                            headers=UNAUTHORIZED)
    return state


def check_id(value: str, what: str) -> str:
    if not is_id(value):
        raise HTTPException(404, f"no {what} {value[:40]!r}: ids are 16 hex digits")
    return value
