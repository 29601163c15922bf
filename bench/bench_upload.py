"""Upload of a 1 GB file: the server's peak resident memory while it streams the body to disk.

    .venv/bin/python bench/bench_upload.py [--gib 1.0]

Starts ``heightcast serve`` on a free loopback port and POSTs a 1 GiB body (a real USGS DEM's bytes,
San Francisco North, then blank padding, generated on the fly in 1 MiB chunks with a declared
Content-Length) while sampling the server process's RSS every 20 ms with psutil. The peer, in
the same run: writing the same bytes to a file in the same folder from Python (the disk's ceiling
for the upload rate). The queued ingest job is cancelled by deleting the dataset right after the
202. Writes bench/results/bench_upload.json and .png. Goal: peak RSS < 200 MB.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results"
DEM = Path(os.environ.get("HEIGHTCAST_TEST_DATA", REPO.parent / "shared" / "data" / "usgsdem")) / "San_Fran_North.dem"
CHUNK = 1 << 20
TOKEN = "bench-token-0123456789abcdef"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def body(total: int, head: bytes):
    yield head
    sent = len(head)
    blank = b" " * CHUNK
    while sent < total:
        n = min(CHUNK, total - sent)
        yield blank[:n]
        sent += n


class RssSampler(threading.Thread):
    def __init__(self, pid: int, period: float = 0.02):
        super().__init__(daemon=True)
        self.proc = psutil.Process(pid)
        self.period = period
        self.samples: list[tuple[float, int]] = []
        self.stop = threading.Event()
        self.t0 = time.perf_counter()

    def run(self):
        while not self.stop.is_set():
            try:
                self.samples.append((time.perf_counter() - self.t0, self.proc.memory_info().rss))
            except psutil.Error:
                return
            time.sleep(self.period)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gib", type=float, default=1.0, help="upload size in GiB (default 1)")
    args = ap.parse_args()
    total = int(args.gib * (1 << 30))
    if not DEM.exists():
        sys.exit(f"bench_upload: {DEM} not found (set HEIGHTCAST_TEST_DATA)")
    head = DEM.read_bytes()
    tmp = Path(tempfile.mkdtemp(prefix="bench_upload_"))
    proc = None
    try:
        # the peer: the same bytes straight to disk
        t = time.perf_counter()
        with open(tmp / "peer.bin", "wb") as f:
            for chunk in body(total, head):
                f.write(chunk)
            f.flush()
            os.fsync(f.fileno())
        peer_s = time.perf_counter() - t
        (tmp / "peer.bin").unlink()

        port = free_port()
        env = {**os.environ, "HEIGHTCAST_TOKEN": TOKEN, "HEIGHTCAST_SAMPLES": "0"}
        log = open(tmp / "server.log", "wb")
        proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--data", str(tmp / "data"),
                                 "--port", str(port), "--workers", "1", "--log-level", "warning"],
                                cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
        base = f"http://127.0.0.1:{port}"
        for _ in range(600):
            try:
                httpx.get(base + "/openapi.json", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        time.sleep(1.0)  # let start-up settle before the idle reading
        idle_rss = psutil.Process(proc.pid).memory_info().rss
        sampler = RssSampler(proc.pid)
        sampler.start()
        t = time.perf_counter()
        r = httpx.post(base + "/api/datasets", params={"filename": "big.dem"}, content=body(total, head),
                       headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/octet-stream",
                                "Content-Length": str(total)}, timeout=600)
        upload_s = time.perf_counter() - t
        sampler.stop.set()
        sampler.join()
        assert r.status_code == 202, r.text
        stored = (tmp / "data" / "uploads").glob("*.dem")
        stored_size = max((p.stat().st_size for p in stored), default=0)
        httpx.delete(f"{base}/api/datasets/{r.json()['id']}", headers={"Authorization": f"Bearer {TOKEN}"})
        peak = max(s for _, s in sampler.samples)
        mib = total / (1 << 20)
        result = {
            "benchmark": "1 GiB upload: server peak RSS",
            "command": "python bench/bench_upload.py " + " ".join(sys.argv[1:]),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
            "bytes": total, "stored_bytes": stored_size,
            "server_idle_rss_mb": idle_rss / 1e6, "server_peak_rss_mb": peak / 1e6,
            "upload_s": upload_s, "upload_mib_per_s": mib / upload_s,
            "peer_disk_write_s": peer_s, "peer_disk_mib_per_s": mib / peer_s,
            "ratio_upload_to_disk_rate": (mib / upload_s) / (mib / peer_s),
            "goal": {"peak_rss_mb": 200, "met": peak / 1e6 < 200},
            "samples": len(sampler.samples),
        }
        print(f"uploaded {mib:.0f} MiB in {upload_s:.1f} s ({mib / upload_s:.0f} MiB/s; disk write alone "
              f"{mib / peer_s:.0f} MiB/s, ratio {result['ratio_upload_to_disk_rate']:.2f}); server RSS idle "
              f"{idle_rss / 1e6:.0f} MB, peak {peak / 1e6:.0f} MB (goal < 200 MB: "
              f"{'met' if result['goal']['met'] else 'NOT met'}); stored {stored_size} bytes")
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "bench_upload.json").write_text(json.dumps(result, indent=2) + "\n")
        plot(sampler.samples, result, RESULTS / "bench_upload.png")
        print(f"wrote {RESULTS / 'bench_upload.json'} and .png")
        return 0 if stored_size == total else 1
    finally:
        if proc and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(tmp, ignore_errors=True)


def plot(samples, result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.plot([t for t, _ in samples], [s / 1e6 for _, s in samples], lw=1.2, label="server RSS")
    ax.axhline(200, color="tab:red", ls="--", lw=1, label="goal 200 MB")
    ax.set_xlabel("seconds into the upload")
    ax.set_ylabel("RSS (MB)")
    ax.set_ylim(0, max(250, result["server_peak_rss_mb"] * 1.2))
    ax.set_title(f"{result['bytes'] / (1 << 30):.1f} GiB upload at {result['upload_mib_per_s']:.0f} MiB/s "
                 f"(disk alone {result['peer_disk_mib_per_s']:.0f} MiB/s); peak {result['server_peak_rss_mb']:.0f} MB",
                 fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
