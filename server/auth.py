"""The bearer token: made on first start (mode 0600 in the data folder) or given by HEIGHTCAST_TOKEN.

Writes (upload, delete) always need it; with ``--private`` reads do too. Comparison is constant-time
(``hmac.compare_digest``) so response timing says nothing about how much of a guess was right.

Read tickets: a browser cannot put a header on an ``EventSource`` (job events) or an ``<img>`` (a
thumbnail), nor can a web map elsewhere on its tile requests. So a client holding the token can
trade it (``GET /api/read-ticket``, bearer header) for a short-lived ticket that GET requests may
carry as ``?ticket=``. A ticket is ``<expiry, hex unix seconds>.<HMAC-SHA256(token, "heightcast-read:"
+ expiry), 128 bits>``: the server keeps no state, it opens reads only (never a write, never another
ticket), and it dies at its expiry or when the token changes.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import time
from pathlib import Path

from .settings import SettingsError, check_token

TOKEN_FILE = "token"
TICKET_TTL_S = 300
TICKET_PARAM = "ticket"


def load_or_create_token(data_dir: Path, given: str | None = None) -> tuple[str, bool]:
    """The write token and whether it was just created (so the caller prints it, once).

    ``given`` (``HEIGHTCAST_TOKEN``) wins and nothing is written. Otherwise ``data_dir/token`` is read,
    or created with mode 0600 (O_EXCL, so two starting servers cannot both create one).
    """
    if given:
        return check_token(given, "HEIGHTCAST_TOKEN"), False
    path = Path(data_dir) / TOKEN_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:  # readable by others: tighten it rather than serve with a leaked secret file
            os.chmod(path, 0o600)
        try:
            token = path.read_text(encoding="ascii").strip()
        except (UnicodeDecodeError, OSError) as exc:
            raise SettingsError(str(path), f"cannot be read as an ASCII token ({exc}); delete it to make a "
                                           "new one") from None
        try:
            check_token(token, str(path))
        except SettingsError as exc:
            raise SettingsError(str(path), f"{str(exc).partition(': ')[2]}; delete the file to make a new one") from None
        return token, False
    token = secrets.token_urlsafe(32)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, True


def bearer_ok(authorization: str | None, token: str) -> bool:
    """True when an ``Authorization: Bearer <token>`` header carries ``token`` (constant time)."""
    if not authorization:
        return False
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() != "bearer":
        return False
    return hmac.compare_digest(value.strip().encode("utf-8", "replace"), token.encode("utf-8"))


def _ticket_mac(token: str, expires: int) -> str:
    return hmac.new(token.encode("utf-8"), f"heightcast-read:{expires}".encode(), hashlib.sha256).hexdigest()[:32]


def make_ticket(token: str, *, ttl_s: float = TICKET_TTL_S, now: float | None = None) -> tuple[str, int]:
    """A read ticket for ``token`` and its expiry (unix seconds), ``ttl_s`` from ``now``."""
    expires = int((time.time() if now is None else now) + ttl_s)
    return f"{expires:x}.{_ticket_mac(token, expires)}", expires


def ticket_ok(ticket: str | None, token: str, *, now: float | None = None) -> bool:
    """True when ``ticket`` was made from ``token`` and has not expired (MAC compared in constant time)."""
    if not ticket or len(ticket) > 64:
        return False
    head, _, mac = ticket.partition(".")
    try:
        expires = int(head, 16)
    except ValueError:
        return False
    if expires < (time.time() if now is None else now):
        return False
    return hmac.compare_digest(mac.encode("utf-8", "replace"), _ticket_mac(token, expires).encode())


def ticket_in_query(query_string: bytes) -> str | None:
    """The ``ticket`` parameter of a raw query string (the tile fast path has no parsed request)."""
    for part in query_string.split(b"&"):
        name, _, value = part.partition(b"=")
        if name == TICKET_PARAM.encode():
            return value.decode("latin-1")
    return None
