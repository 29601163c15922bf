"""Shared by the benchmarks: run a command and measure its whole process tree.

``measure(cmd)`` gives wall seconds, CPU seconds (user + system of the process and every descendant)
and the peak of the summed resident set size (RSS) of the tree, sampled every ``interval`` seconds
with psutil; descendants are found afresh at each sample (pool workers come and go) from
/proc/PID/task/TID/children. Summed RSS
counts pages shared between processes (libraries, a forkserver's preloaded modules) once per
process, so it overstates the true footprint a little: the conservative reading of a memory bound.

CPU time: the last user + system seen for each process of the tree (a process's own figure,
threads included), or the rusage of the direct child and the descendants it waited for (exact,
from ``wait4``) where that is larger. Either misses at most one interval of a process that was not
waited for.
"""
from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

import psutil


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants, from /proc/PID/task/TID/children (Linux): a walk of the tree
    only, where psutil's ``children(recursive=True)`` reads every process of the machine at each
    sample (a busy shared machine: a quarter of a core at 50 samples a second)."""
    out, todo = [], [pid]
    while todo:
        q = todo.pop()
        out.append(q)
        try:
            for task in os.listdir(f"/proc/{q}/task"):
                with open(f"/proc/{q}/task/{task}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except OSError:  # gone meanwhile
            pass
    return out


def measure(cmd: list[str], *, interval: float = 0.02, cwd: Path | str | None = None,
            env: dict | None = None) -> dict:
    """Run ``cmd`` to completion; ``{"wall_s", "cpu_s", "peak_rss_bytes", "load_avg_1m"}``
    (seconds, seconds, bytes, the 1-minute load average when it ended). Raises SystemExit with the
    tail of its stderr if it fails."""
    err = tempfile.TemporaryFile()
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=err)
    procs: dict[int, psutil.Process] = {}
    peak = 0
    cpu_seen: dict[int, float] = {}
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid == p.pid:
            break
        total = 0
        for pid in _tree(p.pid):
            try:
                q = procs.get(pid) or procs.setdefault(pid, psutil.Process(pid))
                with q.oneshot():
                    total += q.memory_info().rss
                    t = q.cpu_times()
                cpu_seen[pid] = t.user + t.system
            except psutil.Error:
                procs.pop(pid, None)
        peak = max(peak, total)
        time.sleep(interval)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)  # reaped here by wait4, not by Popen
    cpu = max(sum(cpu_seen.values()), ru.ru_utime + ru.ru_stime)
    if p.returncode != 0:
        err.seek(0)
        tail = err.read().decode(errors="replace")[-2000:]
        raise SystemExit(f"command failed ({p.returncode}): {' '.join(map(str, cmd))}\n{tail}")
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "peak_rss_bytes": peak,
            "load_avg_1m": round(os.getloadavg()[0], 2)}


def du(path: Path | str) -> dict:
    """Disk use of a file or folder, as ``du`` reports it: ``apparent_bytes`` (the sum of file
    sizes, ``du -sB1 --apparent-size``), ``allocated_bytes`` (blocks the file system holds,
    ``du -sB1``) and ``files`` (the number of regular files: inodes a copy must create)."""
    def one(*flags: str) -> int:
        out = subprocess.run(["du", "-sB1", *flags, str(path)], capture_output=True, text=True, check=True).stdout
        return int(out.split()[0])

    p = Path(path)
    files = 1 if p.is_file() else sum(1 for q in p.rglob("*") if q.is_file())
    return {"apparent_bytes": one("--apparent-size"), "allocated_bytes": one(), "files": files}
