"""The bearer token: made on first start (mode 0600 in the data folder) or given by HEIGHTCAST_TOKEN.

Writes (upload, delete) always need it; with ``--private`` reads do too. Comparison is constant-time
(``hmac.compare_digest``) so response timing says nothing about how much of a guess was right.
"""
from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

TOKEN_FILE = "token"


def load_or_create_token(data_dir: Path, given: str | None = None) -> tuple[str, bool]:
    """The write token and whether it was just created (so the caller prints it, once).

    ``given`` (``HEIGHTCAST_TOKEN``) wins and nothing is written. Otherwise ``data_dir/token`` is read,
    or created with mode 0600 (O_EXCL, so two starting servers cannot both create one).
    """
    if given:
        if len(given) < 16:
            raise ValueError(f"HEIGHTCAST_TOKEN is {len(given)} characters; use at least 16")
        return given, False
    path = Path(data_dir) / TOKEN_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:  # readable by others: tighten it rather than serve with a leaked secret file
            os.chmod(path, 0o600)
        token = path.read_text().strip()
        if len(token) < 16:
            raise ValueError(f"{path}: token is {len(token)} characters; delete the file to make a new one")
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
