"""``heightcast ingest --resume`` on real processes: a 4,000^2 3DEP-like GeoTIFF (about 35 blocks,
a few seconds) is ingested by the CLI, the whole process group (the CLI and its workers) is
SIGKILLed once a few blocks are in the journal, and the same command with ``--resume`` finishes
it: nothing was published in between, the tiles equal a clean run's byte for byte, the blocks
journaled before the kill were not written again, changed inputs or options are refused with one
line (exit 2), and ``--resume`` with nothing to resume is a plain run. The same for ``--out
NAME.pmtiles``.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ingest import pmtiles as P
from ingest.journal import FINGERPRINT, JOURNAL, WorkLock, read_journal, work_folder
from ingest.pipeline import BLOCK_LEVELS, _block_files
from ingest.pmtiles_tileset import colour_archive_path, folder_tiles
from ingest.tileset import TileSet, tile_path
from tests.helpers import REPO
from tests.python.test_ingest_memory import write_large_3dep

pytestmark = pytest.mark.slow
HEIGHTCAST = Path(sys.executable).with_name("heightcast")
SIDE = 4000
KILL_AFTER_BLOCKS = 4


def _cmd(src: Path, out: Path, *extra: str) -> list[str]:
    return [str(HEIGHTCAST), "ingest", str(src), "--out", str(out), "--executor", "processes:2", *extra]


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)


def _error(r: subprocess.CompletedProcess) -> str:
    """The run's error: exit 2 and one line (after the progress lines) saying why."""
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("[")]
    assert len(lines) == 1 and lines[0].startswith("heightcast ingest: "), r.stderr
    return lines[0]


def _blocks_in(journal: Path) -> int:
    try:
        return sum(1 for line in journal.read_text().splitlines() if line.startswith('{"block"'))
    except FileNotFoundError:
        return 0


def _kill_after_blocks(cmd: list[str], journal: Path, blocks: int) -> None:
    """Start ``cmd`` in its own process group and SIGKILL the group once ``journal`` names at
    least ``blocks`` blocks (the run must not have finished by then)."""
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while _blocks_in(journal) < blocks:
            assert proc.poll() is None, f"the ingest ended before {blocks} blocks were journaled: " \
                                        f"{proc.stderr.read().decode()[-1500:]}"
            assert time.monotonic() < deadline, "no journal lines in 120 s"
            time.sleep(0.01)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="module")
def dem(tmp_path_factory) -> Path:
    return write_large_3dep(tmp_path_factory.mktemp("dem") / "dem.tif", SIDE)


@pytest.fixture(scope="module")
def clean(dem, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clean") / "set"
    r = _run(_cmd(dem, out))
    assert r.returncode == 0, r.stderr
    return out


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for layer in ("height", "color")
            for p in (folder / layer).rglob("*.png")}


def _differing(got: dict, want: dict) -> list:
    """The keys whose values differ or are in one dict only (a failure names tiles, not megabytes of
    bytes: pytest's diff of two dicts of PNGs runs for many minutes)."""
    return sorted((k for k in set(got) | set(want) if got.get(k) != want.get(k)), key=str)


def _journaled_tiles(work: Path, clean: Path) -> dict[Path, int]:
    """mtime_ns of every tile file of the blocks journaled in ``work`` (the plan -- max zoom,
    block levels, tile range -- is the clean set's: it is fixed by the file's header)."""
    ts = TileSet(clean)
    z, rng = ts.maxzoom, ts.tile_range(ts.maxzoom)
    k = min(BLOCK_LEVELS, ts.maxzoom - ts.minzoom)
    out = {}
    for bx, by in read_journal(work).blocks:
        for p in _block_files(work, work / ".lowest", z, k, bx, by, rng, False):
            if ".lowest" not in p.parts:
                out[p] = p.stat().st_mtime_ns
    return out


def test_a_killed_folder_ingest_resumes_without_redoing_blocks(dem, clean, tmp_path):
    out = tmp_path / "set"
    work = work_folder(out)
    _kill_after_blocks(_cmd(dem, out), work / JOURNAL, KILL_AFTER_BLOCKS)
    assert not out.exists()  # nothing published
    assert (work / FINGERPRINT).is_file()
    journaled = len(read_journal(work).blocks)
    assert journaled >= KILL_AFTER_BLOCKS
    before = _journaled_tiles(work, clean)
    assert before

    # (c) changed options or inputs: refused, one line naming what differs, exit 2, work kept
    err = _error(_run(_cmd(dem, out, "--resume", "--ramp", "earth")))
    assert "cannot resume" in err and "--ramp was 'terrain', now 'earth'" in err, err
    st = dem.stat()
    os.utime(dem, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    try:
        r = _run(_cmd(dem, out, "--resume"))
    finally:
        os.utime(dem, ns=(st.st_atime_ns, st.st_mtime_ns))
    err = _error(r)
    assert re.search(rf"input {re.escape(str(dem.resolve()))} changed \(mtime_ns {st.st_mtime_ns} -> ", err), err
    assert len(read_journal(work).blocks) == journaled and not out.exists()

    # a second ingest into the same out while one runs is refused
    lock = WorkLock(out.parent / f"{work.name}.lock", str(out))
    try:
        r = _run(_cmd(dem, out, "--resume"))
    finally:
        lock.release()
    assert "another ingest into" in _error(r)

    # the resumed run
    r = _run(_cmd(dem, out, "--resume"))
    assert r.returncode == 0, r.stderr
    m = re.search(r"resume: (\d+)/(\d+) blocks \((\d+) tiles\) already written, (\d+) to run", r.stderr)
    assert m, r.stderr
    assert int(m.group(1)) == journaled and int(m.group(4)) == int(m.group(2)) - journaled
    assert f"{journaled} of {m.group(2)} blocks resumed" in r.stderr
    # (b) the journaled blocks' files were not written again (same mtime after the rename)
    for p, mtime in before.items():
        assert (out / p.relative_to(work)).stat().st_mtime_ns == mtime, p
    assert not work.exists() and not list(tmp_path.glob(".*staging*"))
    # (a) the same tiles, byte for byte, and the same ranges
    assert not (d := _differing(_files(out), _files(clean))), f"{len(d)} tiles differ: {d[:12]}"
    assert TileSet(out).ranges() == TileSet(clean).ranges()
    assert TileSet(out).metadata["tile_count"] == TileSet(clean).metadata["tile_count"]


def test_resume_with_nothing_to_resume_just_runs(dem, clean, tmp_path):
    out = tmp_path / "fresh"
    r = _run(_cmd(dem, out, "--resume"))
    assert r.returncode == 0, r.stderr
    assert "nothing to resume" in r.stderr
    assert not (d := _differing(_files(out), _files(clean))), f"{len(d)} tiles differ: {d[:12]}"


def test_a_stale_work_folder_is_replaced_without_resume(dem, clean, tmp_path):
    out = tmp_path / "set"
    work = work_folder(out)
    _kill_after_blocks(_cmd(dem, out), work / JOURNAL, 2)
    r = _run(_cmd(dem, out))
    assert r.returncode == 0, r.stderr
    assert "replacing a stale work folder" in r.stderr and "resume:" not in r.stderr
    assert not (d := _differing(_files(out), _files(clean))), f"{len(d)} tiles differ: {d[:12]}"


def test_a_killed_pmtiles_ingest_resumes(dem, clean, tmp_path):
    out = tmp_path / "set.pmtiles"
    tmp = tmp_path / ".set.pmtiles.ingest"
    _kill_after_blocks(_cmd(dem, out), work_folder(tmp / "set") / JOURNAL, KILL_AFTER_BLOCKS)
    assert not out.exists() and not colour_archive_path(out).exists()
    journaled = len(read_journal(work_folder(tmp / "set")).blocks)
    assert "--hillshade was False, now True" in _error(_run(_cmd(dem, out, "--resume", "--hillshade")))
    r = _run(_cmd(dem, out, "--resume"))
    assert r.returncode == 0, r.stderr
    assert re.search(rf"resume: {journaled}/\d+ blocks", r.stderr), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set.color.pmtiles", "set.pmtiles"]
    for layer, path in (("height", out), ("color", colour_archive_path(out))):
        with P.Reader(path) as rd:
            got = dict(rd.tiles())
        want = {(z, x, y): tile_path(clean, layer, z, x, y).read_bytes() for z, x, y in folder_tiles(clean, layer)}
        d = _differing(got, want)
        assert not d, f"{layer}: {len(d)} tiles differ: {d[:12]}"


def test_ctrl_c_keeps_the_work_folder_for_resume(dem, tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C): the run stops, nothing is published,
    the work folder and its journal stay, the lock goes, and the log says how to continue."""
    out = tmp_path / "set"
    work = work_folder(out)
    proc = subprocess.Popen(_cmd(dem, out), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while _blocks_in(work / JOURNAL) < 2:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode != 0
    assert "interrupted: the work folder .set.staging is kept; run the same command with --resume" in err.decode()
    assert not out.exists() and len(read_journal(work).blocks) >= 2
    assert not (tmp_path / ".set.staging.lock").exists()


def test_progress_off_a_terminal_shows_done_total_rate_and_time_left():
    """The log reporter (stderr not a terminal): the tiles step's first line, then a line every
    every_s seconds with the rate and the time left, and the last; a resumed run's tiles are
    not counted in the rate."""
    import io

    from ingest.cli import _Reporter

    buf = io.StringIO()
    rep = _Reporter(buf, every_s=0.05)
    rep(0.05, "resume: 2/10 blocks (200 tiles) already written, 8 to run")
    rep(0.1, "tiles: 200/1000")
    time.sleep(0.06)
    rep(0.2, "tiles: 300/1000")
    rep(0.21, "tiles: 310/1000")  # within every_s of the last line: not logged
    time.sleep(0.06)
    rep(0.95, "tiles: 1000/1000")
    rep(0.96, "write: set")
    lines = buf.getvalue().splitlines()
    tiles = [ln for ln in lines if "tiles: " in ln and "resume" not in ln]
    assert [ln.split("] ")[1].split(",")[0] for ln in tiles] == ["tiles: 200/1000", "tiles: 300/1000",
                                                                 "tiles: 1000/1000"], lines
    m = re.search(r"tiles: 300/1000, ([\d.]+) tiles/s, (\d+)s left", tiles[1])
    assert m, tiles[1]
    rate, left = float(m.group(1)), int(m.group(2))
    assert 100 / 5 < rate < 100 / 0.06 and abs(left - 700 / rate) <= 1  # 100 tiles in >= 60 ms
    assert tiles[2].endswith("0s left") and lines[-1].endswith("write: set")
