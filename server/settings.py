"""``Settings``: everything the server is configured by, resolved once at start.

Values come from the ``heightcast serve`` flags, then ``HEIGHTCAST_*`` environment variables, then
the defaults below. Sizes are bytes, durations seconds, rates requests per second per client.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
GIB = 1 << 30


def default_workers() -> int:
    """Ingest worker processes: the usable cores minus one (for the server), at least 1."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, cores - 1)


def _env_float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        return float(raw)
    except ValueError:
        raise ValueError(f"{name}={raw!r} is not a number") from None


def _env_bool(name: str, default: bool) -> bool:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    return raw.strip().lower() in ("1", "true", "yes", "on")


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
    write_burst / write_rate: token bucket per client address for POST/DELETE (429 when empty).
    samples: on first start with an empty data folder, ingest the sample datasets in a worker.
    viewer_dir: the built viewer (``web/dist``) served at ``/``.
    tile_cache_bytes: the in-memory cache of published tile bytes.
    ticket_ttl_s: lifetime of a read ticket (``/api/read-ticket``; ``?ticket=`` on GET requests).
    max_event_streams: concurrent ``/api/jobs/{id}/events`` streams (503 beyond).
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
    test_job_delay_s: float = 0.0

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        """Defaults, then ``HEIGHTCAST_*`` variables, then ``overrides`` (those that are not None)."""
        s = cls(
            data_dir=Path(os.environ.get("HEIGHTCAST_DATA", "data")),
            private=_env_bool("HEIGHTCAST_PRIVATE", False),
            token=os.environ.get("HEIGHTCAST_TOKEN") or None,
            workers=int(_env_float("HEIGHTCAST_WORKERS", default_workers())),
            max_upload_bytes=int(_env_float("HEIGHTCAST_MAX_UPLOAD_BYTES", 2 * GIB)),
            job_timeout_s=_env_float("HEIGHTCAST_JOB_TIMEOUT_S", 900.0),
            worker_max_rss_bytes=int(_env_float("HEIGHTCAST_WORKER_MAX_RSS_BYTES", 8 * GIB)),
            max_decompression_ratio=_env_float("HEIGHTCAST_MAX_DECOMPRESSION_RATIO", 100.0),
            decompression_floor_bytes=int(_env_float("HEIGHTCAST_DECOMPRESSION_FLOOR_BYTES", 64 << 20)),
            max_attempts=int(_env_float("HEIGHTCAST_MAX_ATTEMPTS", 2)),
            write_burst=int(_env_float("HEIGHTCAST_WRITE_BURST", 60)),
            write_rate=_env_float("HEIGHTCAST_WRITE_RATE", 2.0),
            samples=_env_bool("HEIGHTCAST_SAMPLES", True),
            viewer_dir=Path(os.environ.get("HEIGHTCAST_VIEWER_DIR", REPO / "web" / "dist")),
            tile_cache_bytes=int(_env_float("HEIGHTCAST_TILE_CACHE_BYTES", 128 << 20)),
            ticket_ttl_s=_env_float("HEIGHTCAST_TICKET_TTL_S", 300.0),
            test_job_delay_s=_env_float("HEIGHTCAST_TEST_JOB_DELAY_S", 0.0),
        )
        s = replace(s, **{k: v for k, v in overrides.items() if v is not None})
        if s.workers < 1:
            raise ValueError(f"workers={s.workers}: need at least 1")
        if s.ticket_ttl_s <= 0:
            raise ValueError(f"ticket_ttl_s={s.ticket_ttl_s}: need a positive lifetime")
        if s.max_upload_bytes < 1:
            raise ValueError(f"max_upload_bytes={s.max_upload_bytes}: need at least 1")
        return s
