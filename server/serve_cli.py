"""``heightcast serve``: the server on uvicorn (one process; ingest runs in its worker processes).

Start-up is checked before anything is made: the settings (``server.settings``), then the listening
socket is bound, then the data folder is opened. A bad setting, an address that cannot be bound or a
data folder that cannot be used prints one line naming it and exits with status 2.
"""
from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path

LOG_LEVELS = ("critical", "error", "warning", "info", "debug", "trace")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("serve", help="serve the catalogue, uploads, tiles and the viewer",
                              description="Serve the heightcast API and viewer. The write token is "
                              "printed once on first start (saved to DATA/token, mode 0600) unless "
                              "HEIGHTCAST_TOKEN is set.")
    p.add_argument("--data", type=Path, default=None, help="data folder (default: ./data or $HEIGHTCAST_DATA)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", default="8000", help="port (default 8000)")
    p.add_argument("--private", action="store_true", default=None, help="reads need the token too")
    p.add_argument("--workers", default=None, help="ingest worker processes (default: cores - 1)")
    p.add_argument("--max-upload-bytes", default=None, help="upload size limit (default 2 GiB)")
    p.add_argument("--job-timeout", default=None, help="seconds before a job is killed (default 900)")
    p.add_argument("--no-samples", dest="samples", action="store_false", default=None,
                   help="do not ingest the sample datasets on first start")
    p.add_argument("--public-url", default=None,
                   help="the address clients reach this server by (https://tiles.example.org); TileJSON "
                        "tile URLs are made on it (default: from each request's Host, not cached as immutable)")
    p.add_argument("--trusted-proxy", dest="trusted_proxies", action="append", default=None, metavar="ADDR",
                   help="a reverse proxy (IP or CIDR) whose X-Forwarded-For names the client; repeatable "
                        "(default: none, or $HEIGHTCAST_TRUSTED_PROXIES, comma-separated)")
    p.add_argument("--header-timeout", default=None, help="seconds a client has to send a request's headers (default 10)")
    p.add_argument("--body-timeout", default=None, help="longest silence while a body is read, seconds (default 30)")
    p.add_argument("--max-connections-per-client", default=None, help="open connections per client (default 64)")
    p.add_argument("--tile-format", default=None, metavar="folder|pmtiles",
                   help="how ingest jobs store tiles: folder (default) or pmtiles archives, served with "
                        "HTTP Range too (or $HEIGHTCAST_TILE_FORMAT)")
    p.add_argument("--log-level", default="info", help="uvicorn log level (default info)")
    p.set_defaults(func=run)


def _fail(message: str) -> int:
    print(f"heightcast serve: {message}", file=sys.stderr, flush=True)
    return 2


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (IPv6 when ``host`` is one); OSError if it cannot be."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(address)
        sock.listen(2048)
        sock.set_inheritable(True)
    except OSError:
        sock.close()
        raise
    return sock


def run(args: argparse.Namespace) -> int:
    from .settings import Settings, SettingsError

    if args.log_level.lower() not in LOG_LEVELS:
        return _fail(f"--log-level: {args.log_level!r} must be one of {', '.join(LOG_LEVELS)}")
    try:
        settings = Settings.from_env(
            data_dir=args.data, host=args.host, port=args.port, private=args.private, workers=args.workers,
            max_upload_bytes=args.max_upload_bytes, job_timeout_s=args.job_timeout, samples=args.samples,
            public_url=args.public_url, trusted_proxies=args.trusted_proxies,
            header_timeout_s=args.header_timeout, body_timeout_s=args.body_timeout,
            max_connections_per_client=args.max_connections_per_client, tile_format=args.tile_format)
    except SettingsError as exc:
        return _fail(str(exc))
    try:
        sock = bind(settings.host, settings.port)
    except (OSError, UnicodeError) as exc:
        return _fail(f"--host/--port: cannot listen on {settings.host}:{settings.port}: "
                     f"{getattr(exc, 'strerror', None) or exc}")

    import uvicorn

    from .app import create_app
    from .protocol import hardened_protocol

    try:
        app = create_app(settings)
    except SettingsError as exc:  # the token file, read once the data folder is known good
        sock.close()
        return _fail(str(exc))
    config = uvicorn.Config(
        app, log_level=args.log_level.lower(), access_log=False, timeout_graceful_shutdown=5,
        http=hardened_protocol(settings), proxy_headers=bool(settings.trusted_proxies),
        forwarded_allow_ips=list(settings.trusted_proxies) or [], timeout_keep_alive=5)
    uvicorn.Server(config).run(sockets=[sock])
    return 0
