"""``hardened_protocol(settings)``: uvicorn's HTTP/1.1 protocol with the timeouts and the connection
cap it lacks, so a client that stalls cannot hold sockets (and file descriptors) for ever.

uvicorn closes an idle keep-alive connection, but a connection that is half way through its headers,
or whose request body stops arriving, is held for as long as the client likes. Per connection:

- header timeout: from the moment a connection opens (or its previous response completes) the
  client has ``header_timeout_s`` to finish the next request's headers; past it the server answers
  ``408 Request Timeout`` and closes. The clock is not reset by more bytes: a client trickling one
  header byte a second is cut off like one that sends nothing.
- body timeout: while the application reads a request body, ``body_timeout_s`` of silence from the
  client (time the server itself has paused reading, because the application is busy, does not
  count) closes the connection; the application sees the client gone, so an upload's ``.part``
  file is removed (``server.uploads.receive``).
- connections per client: at most ``max_connections_per_client`` open connections per peer
  address; one more gets ``503`` and is closed. A trusted proxy's address is exempt (every client
  behind it shares it).

The base protocol is uvicorn's ``httptools`` one when installed, else ``h11``; both expose what is
used here (``cycle``, ``flow``, ``transport``, ``on_response_complete``).
"""
from __future__ import annotations

import ipaddress
import logging

log = logging.getLogger("heightcast.server")



def plain_response(status: int, reason: str, text: str, *extra: str) -> bytes:
    """A complete ``Connection: close`` HTTP/1.1 response with a one-line text body."""
    body = text.encode()
    head = [f"HTTP/1.1 {status} {reason}", "content-type: text/plain; charset=utf-8",
            f"content-length: {len(body)}", "connection: close", "x-content-type-options: nosniff", *extra]
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


HEADERS_408 = plain_response(408, "Request Timeout", "request headers not complete within the header timeout")
BODY_408 = plain_response(408, "Request Timeout", "request body silent for longer than the body timeout")
BUSY_503 = plain_response(503, "Service Unavailable", "too many open connections from this client",
                          "retry-after: 5")


def _base_protocol():
    try:
        import httptools  # noqa: F401

        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
        return HttpToolsProtocol
    except ImportError:  # pragma: no cover - h11 is uvicorn's fallback
        from uvicorn.protocols.http.h11_impl import H11Protocol
        return H11Protocol


def _trusted(address: str | None, networks) -> bool:
    if address is None:
        return False
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return False
    return any(ip in net for net in networks)


def hardened_protocol(settings, base=None):
    """A protocol class for ``uvicorn.Config(http=...)`` enforcing ``settings``' connection limits."""
    base = base or _base_protocol()
    header_timeout = float(settings.header_timeout_s)
    body_timeout = float(settings.body_timeout_s)
    max_per_client = int(settings.max_connections_per_client)
    proxies = [ipaddress.ip_network(p, strict=False) for p in settings.trusted_proxies]
    open_per_client: dict[str, int] = {}  # peer address -> open connections (one event loop: no lock)
    refused_logged: dict[str, float] = {}  # peer address -> when a refusal was last logged (loop time)

    class HardenedProtocol(base):
        def connection_made(self, transport):
            super().connection_made(transport)
            self._hc_header_timer = self._hc_body_timer = None
            self._hc_seen_cycle = None
            self._hc_peer = self.client[0] if self.client else None
            self._hc_counted = False
            if self._hc_peer is not None and not _trusted(self._hc_peer, proxies):
                n = open_per_client.get(self._hc_peer, 0)
                if n >= max_per_client:
                    now = self.loop.time()
                    if now - refused_logged.get(self._hc_peer, -60.0) >= 60.0:  # once a minute per client
                        if len(refused_logged) > 1000:
                            refused_logged.clear()
                        refused_logged[self._hc_peer] = now
                        log.warning("refusing connections from %s: %d already open (the limit)", self._hc_peer, n)
                    transport.write(BUSY_503)
                    transport.close()
                    return
                open_per_client[self._hc_peer] = n + 1
                self._hc_counted = True
            self._hc_arm_header()

        def connection_lost(self, exc):
            self._hc_cancel()
            if getattr(self, "_hc_counted", False):
                self._hc_counted = False
                left = open_per_client.get(self._hc_peer, 1) - 1
                if left > 0:
                    open_per_client[self._hc_peer] = left
                else:
                    open_per_client.pop(self._hc_peer, None)
            super().connection_lost(exc)

        def data_received(self, data):
            if self.transport.is_closing():
                return
            super().data_received(data)
            self._hc_after_input()

        def on_response_complete(self):
            super().on_response_complete()
            if self.transport.is_closing():
                return
            self._hc_after_input()
            if self.cycle is self._hc_seen_cycle and (self.cycle is None or self.cycle.response_complete):
                self._hc_arm_header()  # waiting for the next request's headers

        # -- timers ----------------------------------------------------------------------------
        def _hc_after_input(self):
            cycle = self.cycle
            if cycle is not None and cycle is not self._hc_seen_cycle:  # a new request's headers arrived
                self._hc_seen_cycle = cycle
                if self._hc_header_timer is not None:
                    self._hc_header_timer.cancel()
                    self._hc_header_timer = None
            if cycle is not None and cycle.more_body and not cycle.response_complete:
                self._hc_arm_body()  # bytes arrived: the silence starts again
            elif self._hc_body_timer is not None:
                self._hc_body_timer.cancel()
                self._hc_body_timer = None

        def _hc_arm_header(self):
            if self._hc_header_timer is None:
                self._hc_header_timer = self.loop.call_later(header_timeout, self._hc_header_expired)

        def _hc_arm_body(self):
            if self._hc_body_timer is not None:
                self._hc_body_timer.cancel()
            self._hc_body_timer = self.loop.call_later(body_timeout, self._hc_body_expired)

        def _hc_cancel(self):
            for name in ("_hc_header_timer", "_hc_body_timer"):
                timer = getattr(self, name, None)
                if timer is not None:
                    timer.cancel()
                    setattr(self, name, None)

        def _hc_header_expired(self):
            self._hc_header_timer = None
            if self.transport.is_closing():
                return
            if self.cycle is not None and self.cycle is not self._hc_seen_cycle:
                return  # headers came in the same tick
            if self.cycle is not None and not self.cycle.response_complete:
                return  # a request is being answered (pipelining): not idle
            self.transport.write(HEADERS_408)
            self.transport.close()

        def _hc_body_expired(self):
            self._hc_body_timer = None
            cycle = self.cycle
            if self.transport.is_closing() or cycle is None or not cycle.more_body or cycle.response_complete:
                return
            if self.flow.read_paused:  # the server stopped reading, not the client sending
                self._hc_arm_body()
                return
            log.warning("closed a connection from %s: request body silent for %g s", self._hc_peer, body_timeout)
            if not cycle.response_started:
                self.transport.write(BODY_408)
            cycle.disconnected = True  # the application's receive() says the client left; its send() is dropped
            cycle.message_event.set()
            self.transport.close()

    HardenedProtocol.__name__ = HardenedProtocol.__qualname__ = f"Hardened{base.__name__}"
    return HardenedProtocol
