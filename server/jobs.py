"""Job bodies: what a worker process does for one job. Never imported by request handlers' hot paths.

Each body writes only under ``data_dir/work/<job id>/`` and returns a small dict; publication (the
rename into ``datasets/`` and the catalogue update) is the supervisor's, in the server process, so a
worker killed at any moment leaves nothing published.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Callable

Progress = Callable[[float, str], None]

# Share of the progress bar per stage of an ingest job (the rest: the thumbnail).
INGEST_SHARE = 0.9
USD_MAX_VERTICES = 250_000


def _test_delay(seconds: float, progress: Progress) -> None:
    """TEST HOOK: sleep ``seconds`` in steps, reporting progress, before the real work."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        progress(0.0, f"test delay, {left:.1f} s left")
        time.sleep(min(0.1, left))


ARCHIVE = "tiles.pmtiles"  # server.state.ARCHIVE (not imported: workers stay off the server's modules)


def run_ingest_job(data_dir: Path, job: dict, progress: Progress, *, test_delay_s: float = 0.0) -> dict:
    """Ingest ``job['input']`` into ``work/<job id>/tiles``, then its thumbnail (best effort).

    With ``job['tile_format'] == "pmtiles"`` the height/ and color/ trees are then converted into
    ``tiles.pmtiles`` + ``tiles.color.pmtiles`` in the same folder and removed (tilejson.json,
    metadata.json, ranges.json and the thumbnail stay beside the archives).

    The USDZ export is not made here: it can take far longer than the ingest, so it is its own job
    (``export``), queued when a client first asks for it.

    Returns {"folder": work folder relative to data_dir, "notes": [...]}; raises IngestError on bad input.
    """
    from ingest.pipeline import run_ingest

    if test_delay_s > 0:
        _test_delay(test_delay_s, progress)
    work = data_dir / "work" / job["id"]
    if work.exists():  # a previous attempt's leftovers (never published)
        shutil.rmtree(work)
    work.mkdir(parents=True)
    out = work / "tiles"
    source = data_dir / job["input"]

    def ingest_progress(fraction: float, message: str) -> None:
        progress(INGEST_SHARE * float(fraction), str(message))

    # Threads, not processes: the server already runs one worker process per core, and a worker
    # killed on timeout must not leave pool processes behind.
    opts = job.get("options") or {}
    run_ingest([source], out, name=job.get("name") or None, executor="threads", progress=ingest_progress,
               extent=tuple(opts["extent"]) if opts.get("extent") else None,
               height_scale=opts.get("height_scale"), crs=opts.get("crs"))
    notes = []
    progress(INGEST_SHARE, "rendering thumbnail")
    try:
        from server.headless.thumbnail import render_thumbnail

        png = render_thumbnail(out)
        (out / "thumbnail.png").write_bytes(png)
    except Exception as exc:  # the dataset is still good without a thumbnail
        notes.append(f"thumbnail: {type(exc).__name__}: {exc}")
    if job.get("tile_format") == "pmtiles":
        from ingest.pmtiles_tileset import COLOR_DIR, HEIGHT_DIR, folder_to_archives

        progress(INGEST_SHARE, "writing PMTiles archives")
        folder_to_archives(out, out / ARCHIVE)
        for layer in (HEIGHT_DIR, COLOR_DIR):
            shutil.rmtree(out / layer)
    progress(1.0, "finished")
    return {"folder": str(out.relative_to(data_dir)), "notes": notes}


def run_samples_job(data_dir: Path, job: dict, progress: Progress, *, test_delay_s: float = 0.0) -> dict:
    """Ingest the sample datasets into the data folder (``ingest.samples.write_samples``)."""
    from ingest.samples import write_samples

    if test_delay_s > 0:
        _test_delay(test_delay_s, progress)
    progress(0.0, "ingesting the sample datasets")
    write_samples(data_dir)
    progress(1.0, "finished")
    return {}


def run_artifacts_job(data_dir: Path, job: dict, progress: Progress, *, test_delay_s: float = 0.0) -> dict:
    """A thumbnail for an adopted tile set (the samples), into ``work/<job id>/thumbnail.png``."""
    if not job.get("folder"):
        return {}
    from server.headless.thumbnail import render_thumbnail

    work = data_dir / "work" / job["id"]
    work.mkdir(parents=True, exist_ok=True)
    progress(0.0, "rendering thumbnail")
    (work / "thumbnail.png").write_bytes(render_thumbnail(data_dir / job["folder"]))
    progress(1.0, "finished")
    return {}


def run_export_job(data_dir: Path, job: dict, progress: Progress, *, test_delay_s: float = 0.0) -> dict:
    """The dataset's terrain as USDZ (``usdexport.terrain.export_usd``), into ``work/<job id>/export.usdz``."""
    from usdexport.terrain import export_usd

    if test_delay_s > 0:
        _test_delay(test_delay_s, progress)
    work = data_dir / "work" / job["id"]
    work.mkdir(parents=True, exist_ok=True)
    progress(0.0, "exporting USDZ")
    folder = data_dir / job["folder"]
    if (folder / ARCHIVE).is_file():  # an archive set: the exporter reads folders
        from ingest.pmtiles_tileset import archives_to_folder

        folder = archives_to_folder(folder / ARCHIVE, work / "set")
    export_usd(folder, work / "export.usdz", max_vertices=USD_MAX_VERTICES)
    progress(1.0, "finished")
    return {}


def run_test_job(data_dir: Path, job: dict, progress: Progress, *, test_delay_s: float = 0.0) -> dict:
    """TEST HOOK: a job that only sleeps (for supervision tests without ingest)."""
    _test_delay(max(test_delay_s, 0.0), progress)
    return {}


BODIES = {"ingest": run_ingest_job, "samples": run_samples_job, "artifacts": run_artifacts_job,
          "export": run_export_job, "test": run_test_job}
