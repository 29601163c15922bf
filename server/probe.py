"""Upload probing: read a sniffed upload once in a separate process, so that a file ingest cannot
read is refused at upload time (422, the reader's own one-line message) instead of becoming a job
that fails later.

Sniffing says what a file claims to be; the probe checks that the reader accepts it: a truncated
DEM, a header declaring an absurd raster (refused by the reader before allocating), a corrupt
TIFF. Files up to ``FULL_READ_BYTES`` are read completely (``ingest.sources.open_grid``, a fraction
of a second for a 7.5-minute quad); for larger ones only a DEM's A record is checked here and the
rest is left to the ingest job. The probe runs in its own process (one, spawned), never in the
request handler: a crash or a hang (``timeout_s``) refuses the upload and the process is replaced,
and its address space is capped (``max_bytes``) as a last resort.

Compressed rasters (deflate/LZW/ZSTD TIFF, PNG, EXR) are bounded before any pixel is decoded: the
raster their header declares (width x height x channels x bytes per sample) may be at most
``max_ratio`` times the file's size once it is larger than ``floor_bytes``. A 1.6 MB deflate
GeoTIFF declaring 20000 x 20000 float32 zeros (1.6 GB, 1000:1) is refused in milliseconds instead of
costing the probe 16 s and 3.3 GB, and a worker minutes of ingest. The readers' own bound on the
declared size (``ingest.sources.max_posts``) still applies on top.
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
MAX_RATIO = 100.0
FLOOR_BYTES = 64 << 20


def declared_raster(path: str) -> tuple[int, int, int, str, int] | None:
    """(width, height, channels, sample type, bytes) of the first image as its header declares
    them (OpenImageIO reads the header only), or None when OpenImageIO cannot open the file (the
    reader then says why)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        oiio.geterror()  # clear it: the reader reports its own
        return None
    try:
        spec = inp.spec()
        w, h, c, d = int(spec.width), int(spec.height), int(spec.nchannels), max(1, int(spec.depth))
        return w, h, c * d, str(spec.format), w * h * c * d * int(spec.format.size())
    finally:
        inp.close()


def check_decompression(path: str, *, max_ratio: float = MAX_RATIO, floor_bytes: int = FLOOR_BYTES) -> str | None:
    """None when the raster ``path`` declares is within the decompression bound, else why not."""
    declared = declared_raster(path)
    if declared is None:
        return None
    w, h, c, fmt, nbytes = declared
    size = max(1, os.path.getsize(path))
    if nbytes <= floor_bytes or nbytes <= max_ratio * size:
        return None
    return (f"the file declares {w} x {h} x {c} {fmt} samples ({nbytes} bytes) in {size} bytes, "
            f"{nbytes / size:.0f}:1 compression; rasters over {floor_bytes} bytes may be at most "
            f"{max_ratio:g}:1 (a decompression bomb?)")


def probe_file(path: str, kind: str, options: dict | None = None, *, max_ratio: float = MAX_RATIO,
               floor_bytes: int = FLOOR_BYTES) -> str | None:
    """In the probe process: None when the reader accepts ``path``, else its one-line message."""
    from ingest.errors import IngestError

    try:
        if kind != "usgsdem":  # any size: a large compressed file is a large bomb
            problem = check_decompression(path, max_ratio=max_ratio, floor_bytes=floor_bytes)
            if problem is not None:
                return problem
        if os.path.getsize(path) <= FULL_READ_BYTES:
            from ingest.sources import open_grid

            opts = options or {}
            open_grid(path, extent=tuple(opts["extent"]) if opts.get("extent") else None,
                      height_scale=opts.get("height_scale"), crs=opts.get("crs"))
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


def _init_probe(max_bytes: int) -> None:
    """Probe process start: die with the server; cap its address space (a bomb fails, the host lives)."""
    import resource

    from .worker import _die_with_parent

    _die_with_parent()
    if max_bytes > 0:
        resource.setrlimit(resource.RLIMIT_AS, (max_bytes, max_bytes))


def _warm() -> None:
    try:
        import ingest.sources  # noqa: F401
    except Exception:
        pass


class Prober:
    """One probe process (spawned lazily, replaced after a crash or a timeout)."""

    def __init__(self, timeout_s: float = 30.0, max_bytes: int = 8 << 30, *, max_ratio: float = MAX_RATIO,
                 floor_bytes: int = FLOOR_BYTES):
        self.timeout_s = timeout_s
        self.max_bytes = max_bytes
        self.limits = {"max_ratio": max_ratio, "floor_bytes": floor_bytes}
        self._pool: ProcessPoolExecutor | None = None
        self._lock = asyncio.Lock()

    def _get(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_init_probe, initargs=(self.max_bytes,))
        return self._pool

    def warm(self) -> None:
        self._get().submit(_warm)

    def _reset(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.kill()
            pool.shutdown(wait=False, cancel_futures=True)

    async def check(self, path: Path, kind: str, options: dict | None = None) -> str | None:
        """None if ingest can read ``path``; else why not (one line)."""
        async with self._lock:  # one probe at a time: the process is single-threaded anyway
            fut = self._get().submit(probe_file, str(path), kind, options, **self.limits)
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
