"""The catalogue: datasets and ingest jobs in one SQLite file (WAL), shared by threads.

Dataset states: ``processing`` (its job is queued or running), ``ready`` (published: its tile set
folder is complete and served), ``failed``, ``deleted``. Job states: ``queued``, ``running``,
``done``, ``failed``; ``progress`` is the fraction done in [0, 1].

Only the server process writes it (worker processes report through pipes). Each thread gets its own
connection; WAL lets readers proceed while the supervisor writes.
"""
from __future__ import annotations

import json
import secrets
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS datasets (
    id           TEXT PRIMARY KEY,
    name         TEXT NOT NULL,
    state        TEXT NOT NULL,
    folder       TEXT UNIQUE,          -- tile set folder relative to the data folder, once published
    source_name  TEXT,                 -- the client's file name, stored as text only
    source_kind  TEXT,                 -- what sniffing found: usgsdem | geotiff | image
    source_bytes INTEGER,
    metadata     TEXT,                 -- the tile set's metadata.json, copied at publication
    error        TEXT,
    job_id       TEXT,
    sample       INTEGER NOT NULL DEFAULT 0,
    created      REAL NOT NULL,
    updated      REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    id           TEXT PRIMARY KEY,
    dataset_id   TEXT,
    kind         TEXT NOT NULL,        -- ingest | samples
    state        TEXT NOT NULL,
    progress     REAL NOT NULL DEFAULT 0,
    message      TEXT NOT NULL DEFAULT '',
    error        TEXT,
    input        TEXT,                 -- the uploaded file relative to the data folder
    options      TEXT,                 -- JSON: how to read it (extent, height_scale, crs of images)
    attempts     INTEGER NOT NULL DEFAULT 0,
    worker_pid   INTEGER,              -- the process running it (operators, tests; not in the API)
    created      REAL NOT NULL,
    started      REAL,
    finished     REAL
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, created);
"""

JOB_STATES = ("queued", "running", "done", "failed")
DATASET_STATES = ("processing", "ready", "failed", "deleted")


def new_id() -> str:
    """A server-generated id: 16 lowercase hex digits (64 random bits)."""
    return secrets.token_hex(8)


def is_id(value: str) -> bool:
    """True for strings shaped like ``new_id()``'s (checked before any lookup or path use)."""
    return len(value) == 16 and all(c in "0123456789abcdef" for c in value)


@dataclass(frozen=True)
class Job:
    id: str
    dataset_id: str | None
    kind: str
    state: str
    progress: float
    message: str
    error: str | None
    input: str | None
    options: dict | None
    attempts: int
    worker_pid: int | None
    created: float
    started: float | None
    finished: float | None


@dataclass(frozen=True)
class Dataset:
    id: str
    name: str
    state: str
    folder: str | None
    source_name: str | None
    source_kind: str | None
    source_bytes: int | None
    metadata: dict[str, Any] | None
    error: str | None
    job_id: str | None
    sample: bool
    created: float
    updated: float


def _dataset(row: sqlite3.Row | None) -> Dataset | None:
    if row is None:
        return None
    d = dict(row)
    d["metadata"] = json.loads(d["metadata"]) if d["metadata"] else None
    d["sample"] = bool(d["sample"])
    return Dataset(**d)


def _job(row: sqlite3.Row | None) -> Job | None:
    if row is None:
        return None
    d = dict(row)
    d["options"] = json.loads(d["options"]) if d["options"] else None
    return Job(**d)


class Catalogue:
    """The SQLite catalogue at ``path`` (created with its schema when missing)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.created_now = not self.path.exists()
        self._local = threading.local()
        self._write_lock = threading.Lock()  # one writer at a time inside this process
        with self._conn() as c:
            c.executescript(SCHEMA)

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=10.0, isolation_level=None,
                                   check_same_thread=False)
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("PRAGMA foreign_keys=ON")
            self._local.conn = conn
        return conn

    def _write(self, sql: str, args: tuple = ()) -> sqlite3.Cursor:
        with self._write_lock:
            return self._conn().execute(sql, args)

    def _transaction(self, statements: list[tuple[str, tuple]]) -> None:
        with self._write_lock:
            c = self._conn()
            c.execute("BEGIN IMMEDIATE")
            try:
                for sql, args in statements:
                    c.execute(sql, args)
                c.execute("COMMIT")
            except BaseException:
                c.execute("ROLLBACK")
                raise

    def journal_mode(self) -> str:
        return self._conn().execute("PRAGMA journal_mode").fetchone()[0]

    # -- datasets -------------------------------------------------------------------------------
    def add_upload(self, *, dataset_id: str, job_id: str, name: str, source_name: str | None,
                   source_kind: str, source_bytes: int, input_rel: str, options: dict | None = None) -> None:
        """Register an uploaded file and queue its ingest job, atomically."""
        now = time.time()
        self._transaction([
            ("INSERT INTO datasets (id, name, state, source_name, source_kind, source_bytes, job_id,"
             " created, updated) VALUES (?, ?, 'processing', ?, ?, ?, ?, ?, ?)",
             (dataset_id, name, source_name, source_kind, source_bytes, job_id, now, now)),
            ("INSERT INTO jobs (id, dataset_id, kind, state, input, options, created) VALUES (?, ?,"
             " 'ingest', 'queued', ?, ?, ?)",
             (job_id, dataset_id, input_rel, json.dumps(options) if options else None, now)),
        ])

    def add_published(self, *, name: str, folder: str, metadata: dict, sample: bool = False) -> str:
        """Register an already complete tile set folder (the samples); returns its new id."""
        now = time.time()
        dataset_id = new_id()
        self._write(
            "INSERT INTO datasets (id, name, state, folder, metadata, sample, created, updated)"
            " VALUES (?, ?, 'ready', ?, ?, ?, ?, ?)",
            (dataset_id, name, folder, json.dumps(metadata), int(sample), now, now))
        return dataset_id

    def publish(self, dataset_id: str, folder: str, metadata: dict) -> bool:
        """Mark a processing dataset ready in ``folder``; False when it is no longer processing
        (deleted meanwhile), in which case nothing changed."""
        cur = self._write("UPDATE datasets SET state='ready', folder=?, metadata=?, error=NULL, updated=?"
                          " WHERE id=? AND state='processing'",
                          (folder, json.dumps(metadata), time.time(), dataset_id))
        return cur.rowcount == 1

    def fail_dataset(self, dataset_id: str, error: str) -> None:
        self._write("UPDATE datasets SET state='failed', error=?, updated=? WHERE id=?"
                    " AND state='processing'", (error, time.time(), dataset_id))

    def mark_deleted(self, dataset_id: str) -> Dataset | None:
        """Flag a dataset deleted (its folder is removed by the caller); returns it as it was."""
        before = self.dataset(dataset_id)
        if before is None or before.state == "deleted":
            return None
        cur = self._write("UPDATE datasets SET state='deleted', updated=? WHERE id=? AND state != 'deleted'",
                          (time.time(), dataset_id))
        return before if cur.rowcount == 1 else None  # two deletes at once: one wins

    def dataset(self, dataset_id: str) -> Dataset | None:
        return _dataset(self._conn().execute("SELECT * FROM datasets WHERE id=?", (dataset_id,)).fetchone())

    def datasets(self, include_deleted: bool = False) -> list[Dataset]:
        sql = "SELECT * FROM datasets" + ("" if include_deleted else " WHERE state != 'deleted'")
        return [_dataset(r) for r in self._conn().execute(sql + " ORDER BY created, id")]

    def folders(self) -> set[str]:
        return {r[0] for r in self._conn().execute("SELECT folder FROM datasets WHERE folder IS NOT NULL")}

    # -- jobs -----------------------------------------------------------------------------------
    def add_job(self, kind: str, *, dataset_id: str | None = None, input_rel: str | None = None) -> str:
        job_id = new_id()
        self._write("INSERT INTO jobs (id, dataset_id, kind, state, input, created) VALUES"
                    " (?, ?, ?, 'queued', ?, ?)", (job_id, dataset_id, kind, input_rel, time.time()))
        return job_id

    def job(self, job_id: str) -> Job | None:
        return _job(self._conn().execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone())

    def jobs(self, state: str | None = None) -> list[Job]:
        if state is None:
            rows = self._conn().execute("SELECT * FROM jobs ORDER BY created, id")
        else:
            rows = self._conn().execute("SELECT * FROM jobs WHERE state=? ORDER BY created, id", (state,))
        return [_job(r) for r in rows]

    def active_jobs(self, dataset_id: str) -> list[Job]:
        """The dataset's jobs that are queued or running (ingest, artifacts, export)."""
        rows = self._conn().execute("SELECT * FROM jobs WHERE dataset_id=? AND state IN ('queued','running')"
                                    " ORDER BY created, id", (dataset_id,))
        return [_job(r) for r in rows]

    def latest_job(self, dataset_id: str, kind: str) -> Job | None:
        return _job(self._conn().execute(
            "SELECT * FROM jobs WHERE dataset_id=? AND kind=? ORDER BY created DESC LIMIT 1",
            (dataset_id, kind)).fetchone())

    def claim_next(self) -> Job | None:
        """Move the oldest queued job to running (attempts + 1) and return it, or None."""
        row = self._write(
            "UPDATE jobs SET state='running', attempts=attempts+1, started=?, progress=0,"
            " message='started' WHERE id=(SELECT id FROM jobs WHERE state='queued'"
            " ORDER BY created, id LIMIT 1) RETURNING *", (time.time(),)).fetchone()
        return _job(row)

    def set_worker(self, job_id: str, pid: int | None) -> None:
        self._write("UPDATE jobs SET worker_pid=? WHERE id=?", (pid, job_id))

    def set_progress(self, job_id: str, fraction: float, message: str) -> None:
        fraction = min(1.0, max(0.0, float(fraction)))
        self._write("UPDATE jobs SET progress=?, message=? WHERE id=? AND state='running'",
                    (fraction, message[:500], job_id))

    def finish_job(self, job_id: str, *, error: str | None = None) -> None:
        """Mark a job done (error None) or failed with ``error`` (one line)."""
        if error is None:
            self._write("UPDATE jobs SET state='done', progress=1, message='done', finished=?"
                        " WHERE id=? AND state IN ('queued','running')", (time.time(), job_id))
        else:
            self._write("UPDATE jobs SET state='failed', error=?, message='failed', finished=?"
                        " WHERE id=? AND state IN ('queued','running')", (error[:2000], time.time(), job_id))

    def recover(self, max_attempts: int) -> list[tuple[str, str]]:
        """After a restart: re-queue jobs that were running, or fail those out of attempts.

        Returns (job id, what happened) pairs.
        """
        outcome = []
        for job in self.jobs("running"):
            if job.attempts < max_attempts:
                self._write("UPDATE jobs SET state='queued', progress=0, message=? WHERE id=?",
                            (f"re-queued after a server restart (attempt {job.attempts} interrupted)", job.id))
                outcome.append((job.id, "re-queued"))
            else:
                reason = (f"server restarted while the job was running (attempt {job.attempts} of "
                          f"{max_attempts}); not retried")
                self.finish_job(job.id, error=reason)
                if job.dataset_id:
                    self.fail_dataset(job.dataset_id, reason)
                outcome.append((job.id, "failed"))
        return outcome
