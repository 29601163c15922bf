"""``heightcast serve``: the server on uvicorn (one process; ingest runs in its worker processes)."""
from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("serve", help="serve the catalogue, uploads, tiles and the viewer",
                              description="Serve the heightcast API and viewer. The write token is "
                              "printed once on first start (saved to DATA/token, mode 0600) unless "
                              "HEIGHTCAST_TOKEN is set.")
    p.add_argument("--data", type=Path, default=None, help="data folder (default: ./data or $HEIGHTCAST_DATA)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--private", action="store_true", default=None, help="reads need the token too")
    p.add_argument("--workers", type=int, default=None, help="ingest worker processes (default: cores - 1)")
    p.add_argument("--max-upload-bytes", type=int, default=None, help="upload size limit (default 2 GiB)")
    p.add_argument("--job-timeout", type=float, default=None, help="seconds before a job is killed (default 900)")
    p.add_argument("--no-samples", dest="samples", action="store_false", default=None,
                   help="do not ingest the sample datasets on first start")
    p.add_argument("--log-level", default="info", help="uvicorn log level (default info)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from .app import create_app
    from .settings import Settings

    settings = Settings.from_env(data_dir=args.data, host=args.host, port=args.port, private=args.private,
                                 workers=args.workers, max_upload_bytes=args.max_upload_bytes,
                                 job_timeout_s=args.job_timeout, samples=args.samples)
    app = create_app(settings)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level,
                access_log=False, timeout_graceful_shutdown=5)
    return 0
