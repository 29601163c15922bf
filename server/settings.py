"""``Settings``: everything the server is configured by, resolved and checked once at start.

Values come from the ``heightcast serve`` flags, then ``HEIGHTCAST_*`` environment variables, then
the defaults below. Sizes are bytes, durations seconds, rates requests per second per client.

Every value is checked before anything is created: a bad one raises ``SettingsError`` naming the
flag or variable it came from and the rule it breaks, which ``heightcast serve`` prints as one line
(exit status 2). No data folder, token file or socket exists by then.
"""
from __future__ import annotations

import ipaddress
import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from urllib.parse import urlsplit

REPO = Path(__file__).resolve().parent.parent
GIB = 1 << 30
TOKEN_MIN = 16


class SettingsError(ValueError):
    """A start-up setting refused: ``setting`` is the flag or variable, the message the rule."""

    def __init__(self, setting: str, message: str):
        super().__init__(f"{setting}: {message}")
        self.setting = setting


def default_workers() -> int:
    """Ingest worker processes: the usable cores minus one (for the server), at least 1."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, cores - 1)


def check_token(token: str, setting: str = "HEIGHTCAST_TOKEN") -> str:
    """The token if usable: at least 16 characters, printable ASCII, no spaces (what a client can
    send back in ``Authorization: Bearer``); SettingsError otherwise."""
    if token != token.strip():
        raise SettingsError(setting, "has leading or trailing whitespace, which no Authorization header "
                                     "can carry; remove it")
    bad = sorted({c for c in token if not 33 <= ord(c) <= 126})
    if bad:
        raise SettingsError(setting, f"contains {''.join(bad)!r}: use printable ASCII without spaces "
                                     "(an Authorization header carries nothing else)")
    if len(token) < TOKEN_MIN:
        raise SettingsError(setting, f"is {len(token)} characters; use at least {TOKEN_MIN}")
    return token


def check_public_url(url: str, setting: str = "--public-url") -> str:
    """``http(s)://host[:port][/path]`` without query or fragment; returned without a trailing slash."""
    try:
        parts = urlsplit(url)
        parts.port  # noqa: B018 - raises ValueError for a port that is not 0..65535
    except ValueError as exc:
        raise SettingsError(setting, f"{url!r} is not a URL: {exc}") from None
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise SettingsError(setting, f"{url!r} must be an absolute http:// or https:// URL with a host")
    if parts.query or parts.fragment or parts.username or parts.password:
        raise SettingsError(setting, f"{url!r} must have no query, fragment or user name")
    if any(c.isspace() for c in url) or not url.isascii():
        raise SettingsError(setting, f"{url!r} must be ASCII without spaces")
    return url.rstrip("/")


def check_proxies(values, setting: str = "--trusted-proxy") -> tuple[str, ...]:
    """IP addresses or networks (CIDR) whose X-Forwarded-For is believed; normalised strings."""
    out = []
    for v in values:
        v = v.strip()
        if not v:
            continue
        try:
            net = ipaddress.ip_network(v, strict=False)
        except ValueError:
            raise SettingsError(setting, f"{v!r} is not an IP address or network (e.g. 10.0.0.5, 10.0.0.0/8)") from None
        out.append(str(net.network_address) if net.num_addresses == 1 else str(net))
    return tuple(out)


def _number(raw, setting: str, *, integer: bool, minimum: float, inclusive: bool = True):
    if isinstance(raw, str):
        text = raw.strip()
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise SettingsError(setting, f"{raw!r} is not {kind}") from None
    else:
        value = raw
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsError(setting, f"{value!r} is not a number")
    if integer and value != int(value):
        raise SettingsError(setting, f"{value!r} is not an integer")
    if not math.isfinite(value):
        raise SettingsError(setting, f"{value!r} must be a finite number")
    if value < minimum or (not inclusive and value == minimum):
        shown = str(int(minimum)) if integer else f"{minimum:g}"
        rule = f"at least {shown}" if inclusive else f"more than {shown}"
        raise SettingsError(setting, f"{value!r} must be {rule}")
    return int(value) if integer else float(value)


def _boolean(raw, setting: str) -> bool:
    if isinstance(raw, bool):
        return raw
    text = str(raw).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise SettingsError(setting, f"{raw!r} is not a yes/no value (1, true, yes, on / 0, false, no, off)")


def _data_dir(raw, setting: str) -> Path:
    path = Path(raw)
    if path.exists() and not path.is_dir():
        raise SettingsError(setting, f"{str(path)!r} exists and is not a folder")
    parent = path.absolute()
    while not parent.exists():
        parent = parent.parent
    if not path.exists() and not (parent.is_dir() and os.access(parent, os.W_OK | os.X_OK)):
        raise SettingsError(setting, f"{str(path)!r} cannot be created: {str(parent)!r} is not a writable folder")
    if path.exists() and not os.access(path, os.W_OK | os.X_OK):
        raise SettingsError(setting, f"{str(path)!r} is not writable")
    return path


TILE_FORMATS = ("folder", "pmtiles")


def _tile_format(raw, setting: str) -> str:
    text = str(raw).strip().lower()
    if text not in TILE_FORMATS:
        raise SettingsError(setting, f"{raw!r} must be one of {', '.join(TILE_FORMATS)}")
    return text


def _port(raw, setting: str) -> int:
    value = _number(raw, setting, integer=True, minimum=0)
    if value > 65535:
        raise SettingsError(setting, f"{value} must be at most 65535")
    return value


def _host(raw, setting: str) -> str:
    text = str(raw).strip()
    if not text or any(c.isspace() for c in text) or not text.isascii():
        raise SettingsError(setting, f"{raw!r} must be an address or host name to listen on")
    return text


# field: (flag, environment variable, check). The check takes (raw value, setting name).
SPEC = {
    "data_dir": ("--data", "HEIGHTCAST_DATA", _data_dir),
    "host": ("--host", None, _host),
    "port": ("--port", None, _port),
    "private": ("--private", "HEIGHTCAST_PRIVATE", _boolean),
    "token": (None, "HEIGHTCAST_TOKEN", lambda v, s: check_token(v, s)),
    "workers": ("--workers", "HEIGHTCAST_WORKERS", lambda v, s: _number(v, s, integer=True, minimum=1)),
    "max_upload_bytes": ("--max-upload-bytes", "HEIGHTCAST_MAX_UPLOAD_BYTES",
                         lambda v, s: _number(v, s, integer=True, minimum=1)),
    "job_timeout_s": ("--job-timeout", "HEIGHTCAST_JOB_TIMEOUT_S",
                      lambda v, s: _number(v, s, integer=False, minimum=0, inclusive=False)),
    "worker_max_rss_bytes": (None, "HEIGHTCAST_WORKER_MAX_RSS_BYTES",
                             lambda v, s: _number(v, s, integer=True, minimum=1 << 20)),
    "max_decompression_ratio": (None, "HEIGHTCAST_MAX_DECOMPRESSION_RATIO",
                                lambda v, s: _number(v, s, integer=False, minimum=1)),
    "decompression_floor_bytes": (None, "HEIGHTCAST_DECOMPRESSION_FLOOR_BYTES",
                                  lambda v, s: _number(v, s, integer=True, minimum=0)),
    "max_attempts": (None, "HEIGHTCAST_MAX_ATTEMPTS", lambda v, s: _number(v, s, integer=True, minimum=1)),
    "write_burst": (None, "HEIGHTCAST_WRITE_BURST", lambda v, s: _number(v, s, integer=True, minimum=1)),
    "write_rate": (None, "HEIGHTCAST_WRITE_RATE",
                   lambda v, s: _number(v, s, integer=False, minimum=0, inclusive=False)),
    "samples": ("--no-samples", "HEIGHTCAST_SAMPLES", _boolean),
    "viewer_dir": (None, "HEIGHTCAST_VIEWER_DIR", lambda v, s: Path(v)),
    "tile_cache_bytes": (None, "HEIGHTCAST_TILE_CACHE_BYTES", lambda v, s: _number(v, s, integer=True, minimum=0)),
    "max_event_streams": (None, "HEIGHTCAST_MAX_EVENT_STREAMS",
                          lambda v, s: _number(v, s, integer=True, minimum=1)),
    "ticket_ttl_s": (None, "HEIGHTCAST_TICKET_TTL_S",
                     lambda v, s: _number(v, s, integer=False, minimum=0, inclusive=False)),
    "public_url": ("--public-url", "HEIGHTCAST_PUBLIC_URL", lambda v, s: check_public_url(v, s)),
    "trusted_proxies": ("--trusted-proxy", "HEIGHTCAST_TRUSTED_PROXIES",
                        lambda v, s: check_proxies(v.split(",") if isinstance(v, str) else v, s)),
    "header_timeout_s": ("--header-timeout", "HEIGHTCAST_HEADER_TIMEOUT_S",
                         lambda v, s: _number(v, s, integer=False, minimum=0, inclusive=False)),
    "body_timeout_s": ("--body-timeout", "HEIGHTCAST_BODY_TIMEOUT_S",
                       lambda v, s: _number(v, s, integer=False, minimum=0, inclusive=False)),
    "max_connections_per_client": ("--max-connections-per-client", "HEIGHTCAST_MAX_CONNECTIONS_PER_CLIENT",
                                   lambda v, s: _number(v, s, integer=True, minimum=1)),
    "tile_format": ("--tile-format", "HEIGHTCAST_TILE_FORMAT", _tile_format),
    "test_job_delay_s": (None, "HEIGHTCAST_TEST_JOB_DELAY_S", lambda v, s: _number(v, s, integer=False, minimum=0)),
}


@dataclass(frozen=True)
class Settings:
    """The server's configuration.

    data_dir: the data folder (catalogue, token, uploads, tile sets); created when missing.
    private: reads need the bearer token too (writes always do).
    token: the write token; None means read ``HEIGHTCAST_TOKEN`` or the token file (made on first start).
    workers: ingest worker processes.
    max_upload_bytes: larger uploads are refused with 413 (default 2 GiB).
    job_timeout_s: an ingest job running longer is killed and failed.
    worker_max_rss_bytes: a worker whose resident memory passes this is killed and its job failed
        (the backstop behind the readers' own bounds on declared raster size and decompression).
    max_decompression_ratio / decompression_floor_bytes: a compressed raster upload (TIFF, PNG, EXR)
        whose header declares more than ``decompression_floor_bytes`` of samples may declare at most
        ``max_decompression_ratio`` times its file size (422 otherwise, before any pixel is decoded).
    max_attempts: how many times a job interrupted by a server restart is started before it fails.
    write_burst / write_rate: token bucket per client address for authenticated writes (POST,
        DELETE, queueing a USDZ export): 429 when empty. Requests that fail authentication draw on
        a separate bucket of the same size, so they never use up the owner's allowance.
    samples: on first start with an empty data folder, ingest the sample datasets in a worker.
    viewer_dir: the built viewer (``web/dist``) served at ``/``.
    tile_cache_bytes: the in-memory cache of published tile bytes.
    ticket_ttl_s: lifetime of a read ticket (``/api/read-ticket``; ``?ticket=`` on GET requests).
    max_event_streams: concurrent ``/api/jobs/{id}/events`` streams (503 beyond).
    public_url: the server's address as clients reach it (``https://tiles.example.org``); TileJSON
        tile URLs are made on it and cached as immutable. None: they are made from the request's
        ``Host`` and the TileJSON is sent ``no-cache`` with ``Vary: Host``.
    trusted_proxies: addresses or networks of reverse proxies whose ``X-Forwarded-For`` /
        ``X-Forwarded-Proto`` name the client; empty (the default): the socket's peer is the client.
    header_timeout_s: a connection must complete each request's headers within this (408, closed).
    body_timeout_s: the longest silence while a request body is being read (the connection is
        closed and a partial upload removed).
    max_connections_per_client: open connections per client address (a trusted proxy is exempt);
        beyond it a new connection gets 503 and is closed.
    tile_format: how the server's own ingest jobs store a dataset's tiles: ``folder`` (the default;
        ``height/`` and ``color/`` PNG trees) or ``pmtiles`` (``tiles.pmtiles`` + ``tiles.color.pmtiles``
        in the dataset's folder, beside tilejson.json, metadata.json and ranges.json). Both are served
        through the same tile routes; archives are also served whole, with HTTP Range.
    test_job_delay_s: TEST HOOK ONLY — each job sleeps this long (reporting progress) before its
        real work, so tests can kill a worker or restart the server mid-job.
    """

    data_dir: Path = Path("data")
    host: str = "127.0.0.1"
    port: int = 8000
    private: bool = False
    token: str | None = None
    workers: int = field(default_factory=default_workers)
    max_upload_bytes: int = 2 * GIB
    job_timeout_s: float = 900.0
    worker_max_rss_bytes: int = 8 * GIB
    max_decompression_ratio: float = 100.0
    decompression_floor_bytes: int = 64 << 20
    max_attempts: int = 2
    write_burst: int = 60
    write_rate: float = 2.0
    samples: bool = True
    viewer_dir: Path = REPO / "web" / "dist"
    tile_cache_bytes: int = 128 << 20
    max_event_streams: int = 256
    ticket_ttl_s: float = 300.0
    public_url: str | None = None
    trusted_proxies: tuple[str, ...] = ()
    header_timeout_s: float = 10.0
    body_timeout_s: float = 30.0
    max_connections_per_client: int = 64
    tile_format: str = "folder"
    test_job_delay_s: float = 0.0

    @classmethod
    def from_env(cls, environ=None, **overrides) -> "Settings":
        """Defaults, then ``HEIGHTCAST_*`` variables, then ``overrides`` (flags; those not None).

        SettingsError names the first bad value's flag (when given as one) or variable.
        """
        environ = os.environ if environ is None else environ
        values = {}
        for f in fields(cls):
            flag, env, check = SPEC[f.name]
            if overrides.get(f.name) is not None:
                raw, setting = overrides[f.name], flag or f.name
            elif env and environ.get(env, "") != "":
                raw, setting = environ[env], env
            else:
                continue
            values[f.name] = check(raw, setting)
        unknown = set(overrides) - {f.name for f in fields(cls)}
        if unknown:
            raise TypeError(f"unknown settings: {sorted(unknown)}")
        return replace(cls(), **values)
