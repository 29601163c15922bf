"""Ingest workers: N long-lived processes under a supervisor thread in the server process.

The queue is the catalogue (jobs in state ``queued``, oldest first). The supervisor hands one job at
a time to each idle worker over a pipe, records the progress the worker sends back, and watches
each busy worker: if its process dies (a crash, a kill), runs past the job timeout, or grows past
the memory bound, the process is killed, the job fails with a message saying which, and a fresh
worker takes its place. The server itself never runs ingest code.

Workers are started with the ``spawn`` method (the server has threads; forking it is unsafe) and
ask the kernel to kill them when the supervisor goes (PR_SET_PDEATHSIG), so a killed server leaves
no orphan writing into the data folder.
"""
from __future__ import annotations

import ctypes
import logging
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import psutil

from .catalogue import Catalogue, Job

log = logging.getLogger("heightcast.worker")
PROGRESS_INTERVAL_S = 0.1  # a worker sends at most this often (the final 1.0 always goes)


# -- the worker process ---------------------------------------------------------------------------
def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    parent = os.getppid()

    def watch():  # belt and braces where prctl is unavailable
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def public_message(text: str, root: Path, job: dict) -> str:
    """A job's message as its readers may see it: the server's own paths replaced by names.

    The upload becomes its client file name (``'quad.dem'``, or ``the upload``), anything else under
    the data folder its path relative to it, and the data folder itself ``<data>``.
    """
    name = job.get("source_name")
    shown = repr(name) if name else "the upload"
    if job.get("input"):
        for form in {str(root / job["input"]), str((root / job["input"]).resolve())}:
            text = text.replace(form, shown)
    for form in sorted({str(root.resolve()), str(root), str(root.absolute())}, key=len, reverse=True):
        text = text.replace(form + "/", "").replace(form, "<data>")
    return text


def worker_main(conn, data_dir: str, test_delay_s: float) -> None:
    """The worker loop: receive a job dict, run its body, send ("progress"|"done"|"failed", ...)."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server; it stops us
    os.environ.setdefault("EGL_PLATFORM", "surfaceless")  # thumbnails: headless EGL, no display
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from ingest.errors import IngestError

    from . import jobs

    try:  # import the heavy modules once, before the first job
        import ingest.pipeline  # noqa: F401
    except Exception:
        pass
    root = Path(data_dir)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "stop":
            return
        job = msg[1]
        last = [0.0]

        def progress(fraction: float, message: str, _id=job["id"]) -> None:
            now = time.monotonic()
            if fraction < 1.0 and now - last[0] < PROGRESS_INTERVAL_S:
                return
            last[0] = now
            conn.send(("progress", _id, float(fraction), str(message)[:300]))

        try:
            body = jobs.BODIES[job["kind"]]
            result = body(root, job, progress, test_delay_s=test_delay_s)
            conn.send(("done", job["id"], result))
        except IngestError as exc:
            conn.send(("failed", job["id"], public_message(_one_line(exc), root, job)))
        except MemoryError:
            conn.send(("failed", job["id"], "ran out of memory"))
        except Exception as exc:
            log.error("job %s crashed:\n%s", job["id"], traceback.format_exc())
            text = f"internal error: {type(exc).__name__}: {_one_line(exc)}"
            conn.send(("failed", job["id"], public_message(text, root, job)))


# -- the supervisor (server process) --------------------------------------------------------------
@dataclass
class _Slot:
    index: int
    proc: multiprocessing.Process | None = None
    conn: multiprocessing.connection.Connection | None = None
    job: Job | None = None
    started: float = 0.0
    extra: dict = field(default_factory=dict)


def _exit_reason(proc: multiprocessing.Process) -> str:
    code = proc.exitcode
    if code is None:
        return "worker process stopped"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"worker process was killed by {name}"
    return f"worker process exited with code {code}"


class Supervisor:
    """Runs queued jobs of ``catalogue`` in ``workers`` processes.

    ``finalize(job, result) -> str | None`` runs in the supervisor thread when a worker reports a
    job done; it publishes the result and returns an error message if publishing failed.
    ``on_change()`` is called after every state change (for event streams).
    """

    def __init__(self, catalogue: Catalogue, data_dir: Path, *, workers: int, job_timeout_s: float,
                 max_rss_bytes: int, finalize: Callable[[Job, dict], str | None],
                 on_terminal: Callable[[Job], None] = lambda job: None, test_delay_s: float = 0.0,
                 tile_format: str = "folder"):
        self.catalogue = catalogue
        self.data_dir = Path(data_dir)
        self.job_timeout_s = job_timeout_s
        self.max_rss_bytes = max_rss_bytes
        self.finalize = finalize
        self.on_terminal = on_terminal
        self.test_delay_s = test_delay_s
        self.tile_format = tile_format
        self._ctx = multiprocessing.get_context("spawn")
        self._slots = [_Slot(i) for i in range(workers)]
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._wake_lock = threading.Lock()
        self._cancel: dict[str, list[threading.Event]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.version = 0  # bumped on every job state change

    # public ------------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="heightcast-supervisor", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        with self._wake_lock:
            try:
                self._wake_w.send_bytes(b"w")
            except OSError:
                pass

    def cancel(self, job_id: str) -> threading.Event:
        """Stop a running job (its worker is killed and replaced; its work folder and input removed);
        a queued one is failed by the caller first. The event is set once the supervisor has done so,
        or has found the job running nowhere."""
        done = threading.Event()
        with self._wake_lock:
            self._cancel.setdefault(job_id, []).append(done)
        self.wake()
        return done

    def worker_pids(self) -> dict[int, str | None]:
        """Worker pid -> the job id it is running (None when idle)."""
        return {s.proc.pid: (s.job.id if s.job else None) for s in self._slots if s.proc and s.proc.pid}

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self.wake()
        if self._thread:
            self._thread.join(timeout)
        for slot in self._slots:
            self._kill(slot)

    # internals ---------------------------------------------------------------------------------
    def _spawn(self, slot: _Slot) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=worker_main, args=(child, str(self.data_dir), self.test_delay_s),
                                 name=f"heightcast-worker-{slot.index}", daemon=True)
        proc.start()
        child.close()
        slot.proc, slot.conn, slot.job = proc, parent, None

    def _kill(self, slot: _Slot) -> None:
        if slot.proc is not None:
            if slot.proc.is_alive():
                try:  # whatever the job started (an executor's processes) goes with it
                    children = psutil.Process(slot.proc.pid).children(recursive=True)
                except psutil.Error:
                    children = []
                slot.proc.kill()
                for child in children:
                    try:
                        child.kill()
                    except psutil.Error:
                        pass
            slot.proc.join(2.0)
        if slot.conn is not None:
            slot.conn.close()
        slot.proc = slot.conn = None

    def _changed(self) -> None:
        self.version += 1

    def _terminal(self, slot: _Slot, error: str | None, result: dict | None = None) -> None:
        job = slot.job
        slot.job = None
        if job is None:
            return
        if error is None and result is not None:
            error = self.finalize(job, result)
        # Clean up first, record after: whoever sees the job ended sees nothing of it left behind.
        if error is not None:
            shutil.rmtree(self.data_dir / "work" / job.id, ignore_errors=True)
        try:
            self.on_terminal(job)
        except Exception:
            log.exception("on_terminal for job %s", job.id)
        self.catalogue.finish_job(job.id, error=error)
        if error is not None and job.dataset_id:
            self.catalogue.fail_dataset(job.dataset_id, error)
        log.info("job %s %s%s", job.id, "done" if error is None else "failed: ", error or "")
        self._changed()

    def _fail_and_replace(self, slot: _Slot, error: str) -> None:
        self._kill(slot)
        self._terminal(slot, error)
        if not self._stop.is_set():
            self._spawn(slot)

    def _handle(self, slot: _Slot, msg: tuple) -> None:
        kind, job_id = msg[0], msg[1]
        if slot.job is None or job_id != slot.job.id:
            return
        if kind == "progress":
            self.catalogue.set_progress(job_id, msg[2], msg[3])
            self._changed()
        elif kind == "done":
            self._terminal(slot, None, msg[2])
        elif kind == "failed":
            self._terminal(slot, msg[2])

    def _drain(self, slot: _Slot) -> None:
        """Read every message a worker sent before it died."""
        try:
            while slot.conn is not None and slot.conn.poll():
                self._handle(slot, slot.conn.recv())
        except (EOFError, OSError):
            pass

    def _run(self) -> None:
        """The supervisor thread: the loop, restarted (workers replaced, their jobs failed) on a bug."""
        while not self._stop.is_set():
            try:
                self._loop()
                return
            except Exception:
                log.exception("supervisor loop failed; restarting its workers")
                for slot in self._slots:
                    job, slot.job = slot.job, None
                    self._kill(slot)
                    if job is not None:
                        self.catalogue.finish_job(job.id, error="internal error in the job supervisor")
                        if job.dataset_id:
                            self.catalogue.fail_dataset(job.dataset_id, "internal error in the job supervisor")
                time.sleep(1.0)

    def _loop(self) -> None:
        for slot in self._slots:
            self._spawn(slot)
        last_rss = 0.0
        while not self._stop.is_set():
            for slot in self._slots:
                if slot.job is None and slot.proc is not None and slot.proc.is_alive():
                    job = self.catalogue.claim_next()
                    if job is None:
                        break
                    payload = {"id": job.id, "kind": job.kind, "input": job.input,
                               "dataset_id": job.dataset_id, "options": job.options or {},
                               "tile_format": self.tile_format}
                    if job.dataset_id:
                        ds = self.catalogue.dataset(job.dataset_id)
                        payload["name"] = ds.name if ds else None
                        payload["folder"] = ds.folder if ds else None
                        payload["source_name"] = ds.source_name if ds else None
                    slot.job, slot.started = job, time.monotonic()
                    self.catalogue.set_worker(job.id, slot.proc.pid)
                    self._changed()
                    try:
                        slot.conn.send(("job", payload))
                    except (OSError, ValueError):
                        self._fail_and_replace(slot, "worker process could not be reached")
            waitables = [self._wake_r]
            for slot in self._slots:
                if slot.proc is not None:
                    waitables += [slot.conn, slot.proc.sentinel]
            ready = multiprocessing.connection.wait(waitables, timeout=0.25)
            if self._wake_r in ready:
                while self._wake_r.poll():
                    self._wake_r.recv_bytes()
            with self._wake_lock:
                cancel, self._cancel = self._cancel, {}
            now = time.monotonic()
            check_rss = now - last_rss > 0.25
            if check_rss:
                last_rss = now
            for slot in self._slots:
                if slot.proc is None:
                    if not self._stop.is_set():
                        self._spawn(slot)
                    continue
                if slot.conn in ready:
                    try:
                        while slot.conn.poll():
                            self._handle(slot, slot.conn.recv())
                    except (EOFError, OSError):
                        pass
                if not slot.proc.is_alive():
                    self._drain(slot)
                    reason = _exit_reason(slot.proc)
                    if slot.job is not None:
                        log.warning("job %s: %s", slot.job.id, reason)
                    self._fail_and_replace(slot, f"{reason} while running the job")
                    continue
                if slot.job is None:
                    continue
                if slot.job.id in cancel:
                    self._fail_and_replace(slot, "cancelled: the dataset was deleted")
                elif now - slot.started > self.job_timeout_s:
                    self._fail_and_replace(slot, f"timed out after {self.job_timeout_s:g} s")
                elif check_rss:
                    try:
                        rss = psutil.Process(slot.proc.pid).memory_info().rss
                    except psutil.Error:
                        rss = 0
                    if rss > self.max_rss_bytes:
                        self._fail_and_replace(
                            slot, f"worker used {rss} bytes of memory, more than the limit of "
                                  f"{self.max_rss_bytes} bytes")
            for events in cancel.values():  # cancelled jobs are now killed, or were running nowhere
                for done in events:
                    done.set()
