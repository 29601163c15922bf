"""Resumable ingest: the work folder beside ``out``, its journal, and the fingerprint of what is
being ingested (``run_ingest(..., resume=True)``, ``heightcast ingest --resume``).

An ingest into ``DIR`` writes everything into the work folder ``.DIR.staging`` beside it and
renames it to ``DIR`` only when complete (readers never see a half-written set). The work folder's
name is fixed, so a run that was killed (SIGKILL, the OOM killer, a power-off of the process,
Ctrl-C) leaves it where the next run finds it:

- ``.fingerprint.json``: what the tiles depend on -- each input's resolved path, size and
  modification time (ns), the colour image's, and the options (``FINGERPRINT_OPTIONS``), plus
  ``VERSION``. Written before any tile.
- ``.journal.jsonl``: one JSON object a line, appended (one ``write`` on an ``O_APPEND``
  descriptor) after the data it names is on disk: ``{"stats": [valid, min, max]}`` once the
  source statistics are known, then for every finished block ``{"block": [bx, by], "tiles": n,
  "ranges": [[z, x, y, min, max], ...]}`` (the decoded height range of each tile with data,
  metres, for ranges.json). A line torn by a kill is ignored.

With ``resume`` a matching work folder is continued: the statistics and the journaled blocks
(whose tile files and scratch tile are still there) are taken as done, only the rest is run.
A work folder made for other inputs or options is refused (``IngestError``: one line naming what
differs). Without ``resume`` a leftover work folder is removed first (and the log says so).
A second ingest into the same ``DIR`` while one runs is refused (a POSIX lock on
``.DIR.staging.lock``, released by the kernel when the process dies).

What "on disk" means: written and closed by the task, so in the kernel's page cache -- it
survives the process being killed at any moment. Nothing is ``fsync``-ed (a tile set is
hundreds of thousands of small files), so after a power failure resume only trusts blocks whose
files exist; a torn file there would need a fresh run.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .errors import IngestError

VERSION = 2
"""Bump when the tiles an ingest writes for the same inputs and options change (2: a colour image
finer than the heights is tiled to its own max zoom, docs/imagery.md)."""
JOURNAL = ".journal.jsonl"
FINGERPRINT = ".fingerprint.json"
FINGERPRINT_OPTIONS = ("ramp", "color", "hillshade", "wrap", "extent", "height_scale", "crs", "image_maxzoom")
"""The ``run_ingest`` options the tiles depend on (name, executor and extra metadata do not)."""
OPTION_DEFAULTS = {"ramp": "terrain", "color": None, "hillshade": False, "wrap": False, "extent": None,
                   "height_scale": None, "crs": None, "image_maxzoom": None}


class ResumeError(IngestError):
    """``resume`` refused: the work folder was made for other inputs or options (one line naming
    what differs; exit 2). The work folder is left as it was."""


def work_folder(out: Path) -> Path:
    """The fixed work folder of an ingest into ``out``: ``.NAME.staging`` beside it."""
    return out.parent / f".{out.name}.staging"


# ---------------------------------------------------------------------------------------------
# Fingerprint

def _file_identity(path: Path | str) -> dict:
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return {"path": str(p.resolve()), "size": None, "mtime_ns": None}
    return {"path": str(p.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _input_identity(item: Any) -> dict:
    """A file's identity; an in-memory ``Grid`` by a hash of its samples and georeference; a
    ``LazyGrid`` by its reader, state and file."""
    from .grid import Grid
    from .lazygrid import LazyGrid

    if isinstance(item, Grid):
        h = hashlib.blake2b(np.ascontiguousarray(item.elevation).tobytes(), digest_size=16)
        h.update(repr((item.geotransform, item.crs, item.pixel_is_point)).encode())
        return {"grid": h.hexdigest(), "shape": list(item.shape), "source": item.source or ""}
    if isinstance(item, LazyGrid):
        state = item.__getstate__() if hasattr(item, "__getstate__") else {}
        ident = {"lazy": f"{type(item).__module__}.{type(item).__qualname__}",
                 "state": json.loads(json.dumps(state, default=repr, sort_keys=True))}
        if state.get("path"):
            ident.update(_file_identity(state["path"]))
        return ident
    return _file_identity(item)


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=repr))


def fingerprint(inputs: Sequence[Any], **options: Any) -> dict:
    """What an ingest's tiles depend on (see the module doc): ``inputs`` as ``run_ingest`` takes
    them, ``options`` its keyword arguments (those outside ``FINGERPRINT_OPTIONS`` are ignored,
    missing ones take ``run_ingest``'s defaults)."""
    opts = {k: options.get(k, OPTION_DEFAULTS[k]) for k in FINGERPRINT_OPTIONS}
    if opts["color"] is not None:
        opts["color"] = _file_identity(opts["color"])
    if opts["extent"] is not None:
        opts["extent"] = [float(v) for v in opts["extent"]]
    return {"version": VERSION, "inputs": [_input_identity(i) for i in inputs], "options": _jsonable(opts)}


def _describe_file(d: dict) -> str:
    return Path(d.get("path") or d.get("source") or "<grid>").name


def differences(old: dict, new: dict) -> list[str]:
    """What changed between two fingerprints, as short phrases naming the values."""
    if old.get("version") != new.get("version"):
        return [f"the work folder was written by journal version {old.get('version')!r}, this is {new['version']}"]
    diffs = []
    oi, ni = old.get("inputs", []), new.get("inputs", [])
    if [i.get("path", i.get("grid")) for i in oi] != [i.get("path", i.get("grid")) for i in ni]:
        diffs.append(f"inputs were {[_describe_file(i) for i in oi]}, now {[_describe_file(i) for i in ni]}")
    else:
        for a, b in zip(oi, ni):
            if a != b:
                what = [f"{k} {a.get(k)} -> {b.get(k)}" for k in ("size", "mtime_ns") if a.get(k) != b.get(k)]
                diffs.append(f"input {a.get('path') or _describe_file(a)} changed ({', '.join(what) or 'content'})")
    oo, no = old.get("options", {}), new.get("options", {})
    for k in FINGERPRINT_OPTIONS:
        a, b = oo.get(k), no.get(k)
        if a == b:
            continue
        if k == "color" and a and b and a.get("path") == b.get("path"):
            diffs.append(f"colour image {a['path']} changed")
        else:
            show = lambda v: _describe_file(v) if k == "color" and v else v  # noqa: E731
            flag = {"crs": "--extent-crs", "color": "--image"}.get(k, f"--{k.replace('_', '-')}")
            diffs.append(f"{flag} was {show(a)!r}, now {show(b)!r}")
    return diffs


# ---------------------------------------------------------------------------------------------
# Lock

class WorkLock:
    """An exclusive POSIX record lock (``fcntl.lockf``) on ``path``: not inherited by forked
    workers, released by the kernel when the process dies. ``release()`` unlinks the file."""

    def __init__(self, path: Path, what: str):
        self.path = path
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.lockf(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self.fd)
            raise IngestError(f"another ingest into {what} is running (it holds {path})") from None
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())

    def release(self) -> None:
        if self.fd < 0:
            return
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        os.close(self.fd)
        self.fd = -1


# ---------------------------------------------------------------------------------------------
# Journal

@dataclass
class Journal:
    """The journal of one work folder: what a resumed run takes as done, and the appender.

    stats: (valid posts, min, max metres) or None; blocks: {(bx, by): (tiles written, {(z, x, y):
    (min, max)})} of the blocks a previous run journaled (read by ``read_journal``)."""

    folder: Path
    stats: tuple[int, float, float] | None = None
    blocks: dict = field(default_factory=dict)
    _fd: int = -1

    def open_for_append(self) -> None:
        self._fd = os.open(self.folder / JOURNAL, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o644)

    def _append(self, obj: dict) -> None:
        os.write(self._fd, (json.dumps(obj, separators=(",", ":")) + "\n").encode())

    def record_stats(self, valid: int, lo: float, hi: float) -> None:
        self.stats = (valid, lo, hi)
        self._append({"stats": [valid, lo, hi]})

    def record_block(self, bx: int, by: int, tiles: int, ranges: dict) -> None:
        """Append a finished block (not kept in ``blocks``: the caller holds its ranges)."""
        self._append({"block": [bx, by], "tiles": tiles,
                      "ranges": [[z, x, y, float(a), float(b)] for (z, x, y), (a, b) in ranges.items()]})

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def forget(self, keep: Callable[[int, int], bool]) -> int:
        """Drop journaled blocks for which ``keep(bx, by)`` is false (their files are gone);
        returns how many were dropped."""
        gone = [b for b in self.blocks if not keep(*b)]
        for b in gone:
            del self.blocks[b]
        return len(gone)


def read_journal(folder: Path) -> Journal:
    """The journal of a work folder (empty when it has none); a torn or foreign line is skipped."""
    j = Journal(folder)
    try:
        text = (folder / JOURNAL).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return j
    for line in text.splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue  # the last line, cut by a kill
        if not isinstance(obj, dict):
            continue
        try:
            if "stats" in obj:
                n, a, b = obj["stats"]
                j.stats = (int(n), float(a), float(b))
            elif "block" in obj:
                bx, by = (int(v) for v in obj["block"])
                ranges = {(int(z), int(x), int(y)): (float(a), float(b)) for z, x, y, a, b in obj["ranges"]}
                j.blocks[(bx, by)] = (int(obj["tiles"]), ranges)
        except (TypeError, ValueError, KeyError):
            continue
    return j


def read_fingerprint(folder: Path) -> dict | None:
    try:
        return json.loads((folder / FINGERPRINT).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_fingerprint(folder: Path, fp: dict) -> None:
    tmp = folder / (FINGERPRINT + ".tmp")
    tmp.write_text(json.dumps(fp, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, folder / FINGERPRINT)


def prepare(work: Path, fp: dict, *, resume: bool, what: Path, report: Callable[[float, str], None]) -> Journal:
    """Make ``work`` ready for an ingest with fingerprint ``fp``: continue it (``resume`` and the
    fingerprint matches), refuse (``resume`` and it differs: IngestError naming the difference),
    or start it afresh (removing a leftover); returns its journal, open for appending."""
    if work.exists():
        old = read_fingerprint(work)
        if resume:
            if old is None:
                raise ResumeError(f"cannot resume into {what}: the work folder {work} has no {FINGERPRINT} "
                                  f"(remove it or run without --resume)")
            diffs = differences(old, fp)
            if diffs:
                raise ResumeError(f"cannot resume into {what}: {'; '.join(diffs)} (run without --resume "
                                  f"to start afresh)")
            journal = read_journal(work)
            journal.open_for_append()
            return journal
        n = len(read_journal(work).blocks)
        report(0.02, f"work: replacing a stale work folder {work.name} ({n} block(s) journaled; "
                     f"--resume would have continued it)")
        shutil.rmtree(work)
    elif resume:
        report(0.02, f"resume: nothing to resume ({work.name} not found); starting afresh")
    work.mkdir(parents=True)
    write_fingerprint(work, fp)
    journal = Journal(work)
    journal.open_for_append()
    return journal


def remove_bookkeeping(work: Path) -> None:
    """Remove the journal and fingerprint before the work folder is published."""
    for name in (JOURNAL, FINGERPRINT):
        try:
            (work / name).unlink()
        except FileNotFoundError:
            pass

