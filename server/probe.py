"""Upload probing: read a sniffed upload once in a separate process, so that a file ingest cannot
read is refused at upload time (422, the reader's own one-line message) instead of becoming a job
that fails later.

Sniffing says what a file claims to be; the probe checks that the reader accepts it: a truncated
DEM, a header declaring an absurd raster (refused by the reader before allocating), a corrupt
TIFF. Files up to ``FULL_READ_BYTES`` are read completely (``ingest.sources.open_grid``, a fraction
of a second for a 7.5-minute quad); for larger ones only a DEM's A record is checked here and the
rest is left to the ingest job. The probe runs in its own process (one, spawned), never in the
request handler: a crash or a hang (``timeout_s``) refuses the upload and the process is replaced.
"""
from __future__ import annotations

import asyncio
import multiprocessing
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

FULL_READ_BYTES = 64 << 20
HEAD_BYTES = 64 << 10


def probe_file(path: str, kind: str) -> str | None:
    """In the probe process: None when the reader accepts ``path``, else its one-line message."""
    from ingest.errors import IngestError

    try:
        if os.path.getsize(path) <= FULL_READ_BYTES:
            from ingest.sources import open_grid

            open_grid(path)
        elif kind == "usgsdem":  # the A record (declared size, corners) from the file's head
            from ingest import usgsdem

            with open(path, "rb") as f:
                head = f.read(HEAD_BYTES)
            with tempfile.NamedTemporaryFile(suffix=".dem") as tmp:
                tmp.write(head)
                tmp.flush()
                usgsdem.read_header(tmp.name)
        return None
    except IngestError as exc:
        return " ".join(str(exc).replace(path, "upload").split())
    except MemoryError:
        return "reading the file ran out of memory"
    except ValueError as exc:  # a reader's numeric complaint that escaped its IngestError wrapping
        return f"cannot read the file: {' '.join(str(exc).split())}"


def _warm() -> None:
    try:
        import ingest.sources  # noqa: F401
    except Exception:
        pass


class Prober:
    """One probe process (spawned lazily, replaced after a crash or a timeout)."""

    def __init__(self, timeout_s: float = 30.0):
        self.timeout_s = timeout_s
        self._pool: ProcessPoolExecutor | None = None
        self._lock = asyncio.Lock()

    def _get(self) -> ProcessPoolExecutor:
        if self._pool is None:
            from .worker import _die_with_parent

            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_die_with_parent)
        return self._pool

    def warm(self) -> None:
        self._get().submit(_warm)

    def _reset(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.kill()
            pool.shutdown(wait=False, cancel_futures=True)

    async def check(self, path: Path, kind: str) -> str | None:
        """None if ingest can read ``path``; else why not (one line)."""
        async with self._lock:  # one probe at a time: the process is single-threaded anyway
            fut = self._get().submit(probe_file, str(path), kind)
            try:
                return await asyncio.wait_for(asyncio.wrap_future(fut), self.timeout_s)
            except asyncio.TimeoutError:
                self._reset()
                return f"reading the file took longer than {self.timeout_s:g} s"
            except BrokenProcessPool:
                self._reset()
                return "reading the file crashed the reader"

    def close(self) -> None:
        self._reset()
