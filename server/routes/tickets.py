"""``/api/read-ticket``: trade the token (bearer header) for a short-lived read ticket.

For what cannot send a header: the browser's ``EventSource`` on ``/api/jobs/{id}/events``, an
``<img>`` of a thumbnail, a web map elsewhere reading a private server's tiles. GET requests carry
the ticket as ``?ticket=``; it opens reads only, until ``expires`` (see ``server.auth``).
"""
from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse

from ..auth import TICKET_PARAM, make_ticket
from .deps import require_token

router = APIRouter(prefix="/api", tags=["auth"])


@router.get("/read-ticket", summary="A short-lived ticket for GET requests (?ticket=), for the token",
            responses={200: {"description": "ticket, expires (unix seconds), ttl_s, param"},
                       401: {"description": "no token"}})
def read_ticket(state=Depends(require_token)):
    ttl = state.settings.ticket_ttl_s
    ticket, expires = make_ticket(state.token, ttl_s=ttl)
    return JSONResponse({"ticket": ticket, "expires": expires, "ttl_s": ttl, "param": TICKET_PARAM,
                         "private": state.settings.private},
                        headers={"Cache-Control": "no-store"})
