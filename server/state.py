"""``ServerState``: what the routes share (settings, catalogue, supervisor, token, limiter, caches),
and the data folder's life: recovery at start, publication of finished jobs, deletion.

The data folder holds everything the server keeps::

    token             the write token (mode 0600), unless HEIGHTCAST_TOKEN is set
    catalogue.sqlite  datasets and jobs (WAL)
    uploads/          uploaded files, named <dataset id>.<ext> by the server (.part while streaming)
    work/<job id>/    a job's output while it runs (never served)
    datasets/<id>/    published tile set folders (tilejson.json, height/, color/, metadata.json,
                      ranges.json, thumbnail.png, export.usdz), moved here by one rename when
                      complete; with ``--tile-format pmtiles`` height/ and color/ are instead the
                      archives tiles.pmtiles and tiles.color.pmtiles (``ingest.pmtiles_tileset``)
    trash/            folders of deleted datasets on their way out
    anything else     tile set folders written by ``ingest.samples.write_samples`` (adopted at start)
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import threading
from collections import OrderedDict
from pathlib import Path

from . import auth
from .catalogue import Catalogue, Job, new_id
from .probe import Prober
from .ratelimit import RateLimiter
from .settings import Settings
from .worker import Supervisor

log = logging.getLogger("heightcast.server")
MANAGED = {"uploads", "work", "datasets", "trash"}
CANCELLED = "cancelled: the dataset was deleted"
ARCHIVE = "tiles.pmtiles"  # in a dataset folder of an archive-format server; colours in tiles.color.pmtiles
COLOUR_ARCHIVE = "tiles.color.pmtiles"
ADOPT_DEPTH = 2  # sample tile sets may sit at data/NAME or data/GROUP/NAME


class TileCache:
    """Least-recently-used tile bytes with their ETags, bounded in total bytes (thread-safe)."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self.size = 0
        self._items: OrderedDict[tuple, tuple[bytes, str]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple) -> tuple[bytes, str] | None:
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
            return item

    def put(self, key: tuple, data: bytes, etag: str) -> None:
        if len(data) > self.max_bytes // 8:
            return
        with self._lock:
            if key in self._items:
                return
            self._items[key] = (data, etag)
            self.size += len(data)
            while self.size > self.max_bytes:
                _, (old, _) = self._items.popitem(last=False)
                self.size -= len(old)

    def drop_dataset(self, dataset_id: str) -> None:
        with self._lock:
            for key in [k for k in self._items if k[0] == dataset_id]:
                self.size -= len(self._items.pop(key)[0])


class ServerState:
    """What the routes share: settings, catalogue, supervisor, token, limiter, caches."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.data_dir = Path(settings.data_dir).resolve()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        was_empty = not any(self.data_dir.iterdir())
        self.token, created = auth.load_or_create_token(self.data_dir, settings.token)
        if created:  # printed once: the file keeps it from now on
            print(f"heightcast: write token (saved to {self.data_dir / auth.TOKEN_FILE}, mode 0600): "
                  f"{self.token}", file=sys.stderr, flush=True)
        self.catalogue = Catalogue(self.data_dir / "catalogue.sqlite")
        self.first_start = was_empty
        for sub in MANAGED:
            (self.data_dir / sub).mkdir(exist_ok=True)
        self.limiter = RateLimiter(settings.write_burst, settings.write_rate)
        self.auth_failures = RateLimiter(settings.write_burst, settings.write_rate)  # apart from writes
        self.tiles = TileCache(settings.tile_cache_bytes)
        self.folders: dict[str, Path] = {}  # published dataset id -> folder (a cache of the catalogue)
        self.archives: dict[str, object] = {}  # dataset id -> its open PMTilesTileSet, or None (a folder set)
        self.event_streams = 0
        self.prober = Prober(max_bytes=settings.worker_max_rss_bytes,
                             max_ratio=settings.max_decompression_ratio,
                             floor_bytes=settings.decompression_floor_bytes)
        self.supervisor = Supervisor(
            self.catalogue, self.data_dir, workers=settings.workers,
            job_timeout_s=settings.job_timeout_s, max_rss_bytes=settings.worker_max_rss_bytes,
            finalize=self.finalize, on_terminal=self.on_terminal,
            test_delay_s=settings.test_job_delay_s, tile_format=settings.tile_format)

    # -- start-up --------------------------------------------------------------------------------
    def recover(self) -> None:
        """Resolve what a previous run left: interrupted jobs, partial files, unpublished folders."""
        for job_id, what in self.catalogue.recover(self.settings.max_attempts):
            log.warning("job %s %s after restart", job_id, what)
        for sub in ("work", "trash"):
            for p in (self.data_dir / sub).iterdir():
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        for p in (self.data_dir / "uploads").glob("*.part"):
            p.unlink(missing_ok=True)
        live = {d.id: d for d in self.catalogue.datasets(include_deleted=True)}
        for p in (self.data_dir / "datasets").iterdir():
            d = live.get(p.name)
            if d is None or d.state != "ready" or d.folder != f"datasets/{p.name}":
                shutil.rmtree(p, ignore_errors=True)  # renamed in but never published, or deleted
        pending = {j.input for j in self.catalogue.jobs() if j.state in ("queued", "running") and j.input}
        for p in (self.data_dir / "uploads").iterdir():
            if f"uploads/{p.name}" not in pending:
                p.unlink(missing_ok=True)
        self.adopt()
        if self.first_start and self.settings.samples:
            self.catalogue.add_job("samples")

    def adopt(self) -> list[str]:
        """Register tile set folders in the data folder that the catalogue does not know (samples)."""
        known = self.catalogue.folders()
        added = []

        def visit(folder: Path, depth: int) -> None:
            for p in sorted(folder.iterdir()):
                if not p.is_dir() or (depth == 0 and p.name in MANAGED) or p.name.startswith("."):
                    continue
                if (p / "tilejson.json").is_file() and (p / "metadata.json").is_file():
                    rel = str(p.relative_to(self.data_dir))
                    if rel not in known:
                        meta = _read_json(p / "metadata.json")
                        name = str(meta.get("name") or p.name)[:200]
                        added.append(self.catalogue.add_published(name=name, folder=rel, metadata=meta,
                                                                  sample=True))
                        self.catalogue.add_job("artifacts", dataset_id=added[-1])
                elif depth + 1 < ADOPT_DEPTH:
                    visit(p, depth + 1)

        visit(self.data_dir, 0)
        if added:
            log.info("adopted %d tile set(s) from the data folder", len(added))
        return added

    # -- supervisor callbacks (supervisor thread) --------------------------------------------------
    def finalize(self, job: Job, result: dict) -> str | None:
        """Publish a finished job's output; an error message if that fails."""
        if job.kind == "samples":
            self.adopt()
            return None
        if job.kind in ("artifacts", "export"):
            return self._place_artifacts(job, result)
        if job.kind != "ingest":
            return None
        ds = self.catalogue.dataset(job.dataset_id)
        src = self.data_dir / result["folder"]
        if ds is None or ds.state != "processing":  # deleted meanwhile: discard
            shutil.rmtree(self.data_dir / "work" / job.id, ignore_errors=True)
            return CANCELLED
        missing = [n for n in ("tilejson.json", "metadata.json") if not (src / n).is_file()]
        if missing:
            return f"ingest produced no {', '.join(missing)} in its tile set folder"
        dest = self.data_dir / "datasets" / job.dataset_id
        if dest.exists():  # a previous attempt moved it but died before the catalogue update
            shutil.rmtree(dest)
        os.replace(src, dest)  # one rename: the folder appears complete or not at all
        shutil.rmtree(self.data_dir / "work" / job.id, ignore_errors=True)
        meta = _read_json(dest / "metadata.json")
        if result.get("notes"):
            log.warning("dataset %s: %s", job.dataset_id, "; ".join(result["notes"]))
        if not self.catalogue.publish(job.dataset_id, f"datasets/{job.dataset_id}", meta):
            shutil.rmtree(dest, ignore_errors=True)  # deleted between the check and the rename
            return CANCELLED
        return None

    def _place_artifacts(self, job: Job, result: dict) -> str | None:
        """Move a thumbnail or export into its dataset's folder; CANCELLED if the dataset went."""
        ds = self.catalogue.dataset(job.dataset_id)
        work = self.data_dir / "work" / job.id
        try:
            if ds is None or ds.state != "ready" or not ds.folder:
                return CANCELLED
            for name in ("thumbnail.png", "export.usdz"):
                if (work / name).is_file():
                    os.replace(work / name, self.data_dir / ds.folder / name)
        except OSError:  # the folder was moved to trash meanwhile
            return CANCELLED
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return None

    # -- deletion (request handler) ----------------------------------------------------------------
    def delete_dataset(self, dataset_id: str, wait_s: float = 15.0) -> bool:
        """Delete a dataset and everything the server keeps for it, whatever its state; False if none.

        Unpublished at once; its queued jobs are failed and its running ones (ingest, thumbnail,
        USDZ export) killed, waiting up to ``wait_s`` for the supervisor; then their uploads and work
        folders and the published folder are removed (sample folders are only unlisted: they belong
        to ``write_samples``). Blocking: call it in a thread.
        """
        before = self.catalogue.mark_deleted(dataset_id)
        if before is None:
            return False
        self.forget(dataset_id)
        cancelled = []
        for job in self.catalogue.active_jobs(dataset_id):
            self.catalogue.finish_job(job.id, error=CANCELLED)
            cancelled.append((job, self.supervisor.cancel(job.id)))
        for job, done in cancelled:
            if not done.wait(wait_s):
                log.warning("job %s: its worker was not stopped within %g s of the delete", job.id, wait_s)
            if job.input:
                (self.data_dir / job.input).unlink(missing_ok=True)
            shutil.rmtree(self.data_dir / "work" / job.id, ignore_errors=True)
        self.forget(dataset_id)  # a read that raced the delete may have cached the folder again
        if before.folder and not before.sample:
            folder = self.data_dir / before.folder
            trash = self.data_dir / "trash" / f"{dataset_id}-{new_id()}"
            try:
                os.replace(folder, trash)  # unpublished at once; then removed
            except FileNotFoundError:
                pass
            shutil.rmtree(trash, ignore_errors=True)
        return True

    def on_terminal(self, job: Job) -> None:
        if job.input:  # the upload has served its purpose (done) or cannot (failed)
            (self.data_dir / job.input).unlink(missing_ok=True)

    # -- lookups for routes ----------------------------------------------------------------------
    def folder_of(self, dataset_id: str) -> Path | None:
        """The published folder of a ready dataset, or None."""
        folder = self.folders.get(dataset_id)
        if folder is not None:
            return folder
        ds = self.catalogue.dataset(dataset_id)
        if ds is None or ds.state != "ready" or not ds.folder:
            return None
        folder = self.data_dir / ds.folder
        self.folders[dataset_id] = folder
        return folder

    def archive_of(self, dataset_id: str, folder: Path):
        """The open ``PMTilesTileSet`` of a dataset stored as archives (its directories cached for
        as long as it stays open), or None for a tile set folder."""
        try:
            return self.archives[dataset_id]
        except KeyError:
            pass
        from ingest.errors import IngestError
        from ingest.pmtiles_tileset import PMTilesTileSet

        ts = None
        if (folder / ARCHIVE).is_file():
            try:
                ts = PMTilesTileSet(folder / ARCHIVE)
            except (OSError, IngestError):  # deleted meanwhile, or damaged: nothing cached
                return None
        self.archives[dataset_id] = ts
        if dataset_id not in self.folders:  # deleted while it was opened: serve this request only,
            self.archives.pop(dataset_id, None)  # never keep a deleted archive's descriptors open
        return ts

    def forget(self, dataset_id: str) -> None:
        # An archive is not closed here: a request may be reading it; its descriptors close when
        # the last reference goes (closing now could let a reused descriptor number be read).
        self.archives.pop(dataset_id, None)
        self.folders.pop(dataset_id, None)
        self.tiles.drop_dataset(dataset_id)


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


