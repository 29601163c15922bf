"""Where ingest's tile tasks run: a ``concurrent.futures.Executor`` chosen by a short spec.

Specs (the CLI's ``--executor``):
- ``None`` / ``"local"`` / ``"processes"``: a ``ProcessPoolExecutor`` with one worker per CPU
  (``"processes:N"`` for N workers), forked directly from a single-threaded caller, else through
  ``forkserver`` so that a caller with threads (the server) never forks a locked interpreter.
  ``local`` inside a daemonic process (which may not have children, e.g. a multiprocessing
  worker of the server) falls back to ``threads``.
- ``"threads"`` / ``"threads:N"``: a ``ThreadPoolExecutor`` (numpy and PNG encoding release the GIL
  for much of the work; no process start-up cost, handy for tiny sets and tests).
- ``"serial"``: runs each task in the caller at submit time (debugging, profiling).
- ``"dask://HOST:PORT"`` (or ``tcp://HOST:PORT``): a dask.distributed cluster. ``Client`` is
  an executor in spirit; we use ``client.get_executor()``, which returns a real
  ``concurrent.futures.Executor`` whose futures work with ``concurrent.futures.wait``. The
  workers must be able to import ``ingest`` (same environment).
- An ``Executor`` instance passes through unchanged (the caller keeps ownership).
"""
from __future__ import annotations

import multiprocessing
import os
import threading
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from typing import Iterator

from .errors import IngestError


class ExecutorError(IngestError):
    """A bad ``--executor`` spec or an unreachable cluster (the message names it)."""


class SerialExecutor(Executor):
    """Runs each task immediately in the calling thread; futures are already done."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            f.set_exception(exc)
        return f


def _count(spec: str, default: int) -> int:
    if ":" not in spec:
        return default
    tail = spec.split(":", 1)[1]
    try:
        n = int(tail)
    except ValueError:
        raise ExecutorError(f"bad worker count {tail!r} in executor spec {spec!r}") from None
    if n < 1:
        raise ExecutorError(f"worker count must be >= 1 in executor spec {spec!r}")
    return n


def default_workers() -> int:
    """CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def open_executor(spec: str | Executor | None = None, *, connect_timeout: float = 10.0,
                  fork_ok: bool = True) -> Iterator[Executor]:
    """Yield an executor for ``spec`` (see the module docstring) and shut down what we made.

    connect_timeout: seconds to wait for a dask scheduler. fork_ok: the caller has started no
    native thread pools (OpenImageIO's, after reading an image) that a forked child would
    inherit broken; local workers are then forked directly when the caller runs a single
    Python thread (no interpreter start-up), else started through ``forkserver``.
    """
    if isinstance(spec, Executor):
        yield spec
        return
    spec = (spec or "local").strip()
    if spec == "local" and multiprocessing.current_process().daemon:
        # A daemonic process (a server's worker) may not start children: threads instead.
        spec = "threads"
    if spec in ("local", "processes") or spec.startswith("processes:"):
        if fork_ok and threading.active_count() == 1:
            ctx = multiprocessing.get_context("fork")  # no other Python thread to hold a lock
        else:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["ingest.pipeline"])  # workers start with the pipeline imported
        ex: Executor = ProcessPoolExecutor(max_workers=_count(spec, default_workers()), mp_context=ctx)
        try:
            yield ex
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
        return
    if spec == "threads" or spec.startswith("threads:"):
        ex = ThreadPoolExecutor(max_workers=_count(spec, default_workers()))
        try:
            yield ex
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
        return
    if spec == "serial":
        yield SerialExecutor()
        return
    if spec.startswith("dask://") or spec.startswith("tcp://"):
        address = "tcp://" + spec.split("://", 1)[1]
        try:
            from distributed import Client  # here: ~0.7 s to import, and only dask:// needs it
        except ImportError:  # pragma: no cover - dask[distributed] is a dependency
            raise ExecutorError(f"executor {spec!r} needs dask[distributed] installed") from None
        try:
            client = Client(address, timeout=connect_timeout, set_as_default=False)
        except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, CommClosedError...
            raise ExecutorError(f"cannot reach dask scheduler {address}: {exc}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    raise ExecutorError(
        f"unknown executor {spec!r}; use local, processes[:N], threads[:N], serial or dask://HOST:PORT")


def max_in_flight(executor: Executor) -> int:
    """How many tasks to keep submitted at once: enough to keep workers busy, few enough that
    pending task inputs (source windows) stay a fixed budget."""
    n = getattr(executor, "_max_workers", None)
    client = getattr(executor, "_client", None)  # a dask executor: ask its scheduler
    if n is None and client is not None:
        try:
            n = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
        except (OSError, KeyError):  # the scheduler cannot answer (comm errors are OSErrors)
            n = None
    if n is None:
        n = default_workers()
    return max(2, 2 * int(n or 1))
