"""Tile serving: requests/s and latency of ``heightcast serve`` beside nginx on the same tile files.

    .venv/bin/python bench/bench_tiles.py [--duration 10] [--connections 32] [--tiles N] [--no-archive]

Makes the sample tile sets (``ingest.samples.write_samples``) in a temporary data folder, starts the
server on a free loopback port (its tile cache warmed by one pass over every URL) and nginx in the
foreground on another (one worker process, like the server's one process; ``sendfile`` and
``open_file_cache`` on), each serving the same files under the same URL paths. Debian's ``wrk``
loads each in turn with a Lua script that walks the list of tile URLs round-robin (bounded: fixed
duration and connection count; ``--latency`` percentiles). Writes bench/results/bench_tiles.json
and .png. Goal: >= 2000 requests/s with p99 < 50 ms on 2 cores; the ratio to nginx is reported.

Archive mode (default; ``--no-archive`` skips it; issue 14): the same sets converted to PMTiles
archives (``heightcast convert``) and laid out as a ``--tile-format pmtiles`` server stores a
dataset, served by ``heightcast serve --tile-format pmtiles``; the same URL list is loaded, with the
server's tile cache (every tile fits: both storages answer from memory) and without it
(``HEIGHTCAST_TILE_CACHE_BYTES=0``: each request reads the folder's PNG or the archive's bytes).
Each server runs alone while wrk loads it; every tile's bytes are checked equal across them.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results"
sys.path.insert(0, str(REPO / "tests" / "python"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            httpx.get(url, timeout=1.0)
            return
        except httpx.TransportError:
            time.sleep(0.1)
    raise RuntimeError(f"{url} did not answer within {timeout} s")


def parse_wrk(text: str) -> dict:
    """wrk --latency output -> requests/s, p50/p90/p99 in ms, request and error counts."""
    unit = {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 6e4}

    def ms(v: str) -> float:
        m = re.fullmatch(r"([\d.]+)(us|ms|s|m)", v)
        return float(m.group(1)) * unit[m.group(2)]

    out = {"requests_per_s": float(re.search(r"Requests/sec:\s+([\d.]+)", text).group(1)),
           "requests": int(re.search(r"(\d+) requests in", text).group(1))}
    for pct in ("50", "90", "99"):
        out[f"p{pct}_ms"] = ms(re.search(rf"^\s+{pct}%\s+(\S+)", text, re.M).group(1))
    errors = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
    out["non_2xx"] = int(errors.group(1)) if errors else 0
    sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    out["socket_errors"] = sum(map(int, sock.groups())) if sock else 0
    return out


LUA = """
local paths = {}
for line in io.lines("%s") do paths[#paths + 1] = line end
local counter = 0
request = function()
  counter = counter + 1
  return wrk.format("GET", paths[(counter %% #paths) + 1])
end
"""

NGINX = """
daemon off;
{user}worker_processes 1;
pid {tmp}/nginx.pid;
error_log {tmp}/nginx-error.log warn;
events {{ worker_connections 4096; }}
http {{
    access_log off;
    sendfile on;
    tcp_nopush on;
    keepalive_requests 1000000;
    open_file_cache max=20000 inactive=60s;
    open_file_cache_valid 60s;
    client_body_temp_path {tmp}/body;
    proxy_temp_path {tmp}/proxy;
    fastcgi_temp_path {tmp}/fastcgi;
    uwsgi_temp_path {tmp}/uwsgi;
    scgi_temp_path {tmp}/scgi;
    types {{ image/png png; application/json json; }}
    server {{
        listen 127.0.0.1:{port};
{locations}
    }}
}}
"""


def run_wrk(base: str, paths_file: Path, duration: int, connections: int) -> dict:
    script = paths_file.with_suffix(".lua")
    script.write_text(LUA % paths_file)
    cmd = ["wrk", "-t1", f"-c{connections}", f"-d{duration}s", "--latency", "-s", str(script), base]
    text = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=duration + 30).stdout
    return parse_wrk(text) | {"raw": text}


def archive_layout(folder: Path, dest: Path) -> None:
    """``dest``: the tile set ``folder`` laid out as a ``--tile-format pmtiles`` server stores a dataset
    (``tiles.pmtiles`` + ``tiles.color.pmtiles`` made by ``heightcast convert``, with the folder's
    tilejson.json, metadata.json and ranges.json beside them; no height/ or color/ trees)."""
    dest.mkdir(parents=True)
    heightcast = Path(sys.executable).with_name("heightcast")
    subprocess.run([str(heightcast), "convert", str(folder), str(dest / "tiles.pmtiles")], check=True,
                   capture_output=True)
    for name in ("tilejson.json", "metadata.json", "ranges.json"):
        if (folder / name).is_file():
            shutil.copy2(folder / name, dest / name)


class Server:
    """``heightcast serve`` over ``data`` on a free loopback port, one process (``--workers 1``)."""

    def __init__(self, data: Path, log: Path, connections: int, *, args: tuple = (), env: dict | None = None):
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "HEIGHTCAST_TOKEN": "bench-token-0123456789abcdef", "HEIGHTCAST_SAMPLES": "0",
               **(env or {})}
        self.log = open(log, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--data", str(data),
                                      "--port", str(self.port), "--workers", "1", "--log-level", "warning",
                                      # wrk's connections all come from 127.0.0.1: let them all in
                                      "--max-connections-per-client", str(max(64, connections + 8)), *args],
                                     cwd=REPO, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        wait_http(self.base + "/openapi.json")

    def settle(self, timeout: float = 60.0) -> None:
        """Wait (bounded) until the server and its job workers are idle: adopting the sets queues a
        thumbnail job each, whose CPU would otherwise fall into the first wrk run."""
        import psutil

        ps = psutil.Process(self.proc.pid)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            procs = [ps] + ps.children(recursive=True)
            for q in procs:
                q.cpu_percent(None)
            time.sleep(1.0)
            if sum(q.cpu_percent(None) for q in procs if q.is_running()) < 5.0:
                return

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()


def tile_paths(base: str, data: Path, limit: int) -> tuple[list[str], list[str], dict]:
    """URL paths of every tile of the sets this server lists (set name order, height then colour,
    each layer's files in sorted order, at most ``limit``); nginx ``location`` lines for the folder
    sets; {dataset name: id}."""
    datasets = sorted(httpx.get(base + "/api/datasets").json(), key=lambda d: d["name"])
    paths, locations = [], []
    for ds in datasets:
        folder = data / "samples" / ds["name"]  # write_samples' folders, adopted by name
        prefix = f"/api/datasets/{ds['id']}/"
        locations.append(f"        location {prefix} {{ alias {folder}/; "
                         f"add_header Cache-Control \"public, max-age=31536000, immutable\"; }}")
        for layer in ("height", "color"):
            for png in sorted((folder / layer).rglob("*.png")):
                paths.append(prefix + str(png.relative_to(folder)))
    return paths[:limit], locations, {d["name"]: d["id"] for d in datasets}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=10, help="seconds per wrk run (default 10)")
    ap.add_argument("--connections", type=int, default=32, help="wrk connections (default 32)")
    ap.add_argument("--tiles", type=int, default=2000, help="at most this many tile URLs (default 2000)")
    ap.add_argument("--no-archive", action="store_true",
                    help="skip the archive mode (the same sets served from PMTiles archives)")
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder for bench_tiles.json and .png")
    args = ap.parse_args()
    for tool in ("wrk", "nginx"):
        if not shutil.which(tool) and not Path(f"/usr/sbin/{tool}").exists():
            sys.exit(f"bench_tiles: {tool} not found (Debian packages wrk, nginx-light)")
    nginx_bin = shutil.which("nginx") or "/usr/sbin/nginx"

    tmp = Path(tempfile.mkdtemp(prefix="bench_tiles_"))
    servers, procs = [], []
    try:
        data = tmp / "data"
        t0 = time.perf_counter()
        from ingest.samples import write_samples

        write_samples(data)
        print(f"samples ingested in {time.perf_counter() - t0:.1f} s", flush=True)
        if not args.no_archive:  # the same sets as archives, in a second data folder
            for folder in sorted(p for p in (data / "samples").iterdir() if (p / "tilejson.json").is_file()):
                archive_layout(folder, tmp / "data_archive" / "samples" / folder.name)

        # (label, data folder, extra serve args, env): each loaded in turn, the others stopped
        cold = {"HEIGHTCAST_TILE_CACHE_BYTES": "0"}
        runs = [("heightcast", data, (), {})]
        if not args.no_archive:
            runs += [("heightcast_archive", tmp / "data_archive", ("--tile-format", "pmtiles"), {}),
                     ("heightcast_cold", data, (), cold),
                     ("heightcast_archive_cold", tmp / "data_archive", ("--tile-format", "pmtiles"), cold)]
        results, reference, paths = {}, None, []
        for label, d, extra, env in runs:
            srv = Server(d, tmp / f"{label}.log", args.connections, args=extra, env=env)
            servers.append(srv)
            try:
                p, locations, _ = tile_paths(srv.base, data, args.tiles)
                if label == "heightcast":
                    paths, folder_locations = p, locations
                with httpx.Client(base_url=srv.base) as c:  # warm the tile cache; every URL works
                    bodies = [c.get(q) for q in p]
                assert all(b.status_code == 200 for b in bodies), f"{label}: a tile URL failed"
                got = [b.content for b in bodies]
                if reference is None:
                    reference = got
                # the same tiles, byte for byte, whatever the storage
                assert got == reference, f"{label} serves other bytes than the folder server"
                srv.settle()
                pf = tmp / f"{label}_paths.txt"
                pf.write_text("\n".join(p) + "\n")
                print(f"{label}: {len(p)} tile URLs; wrk {args.connections} connections x {args.duration} s",
                      flush=True)
                results[label] = run_wrk(srv.base, pf, args.duration, args.connections)
            finally:
                srv.stop()
        tile_bytes = sum(map(len, reference))

        nport = free_port()
        conf = tmp / "nginx.conf"
        for sub in ("body", "proxy", "fastcgi", "uwsgi", "scgi"):
            (tmp / sub).mkdir()
        user = "user root;\n" if os.geteuid() == 0 else ""  # else workers drop to nobody: no access to tmp
        conf.write_text(NGINX.format(tmp=tmp, port=nport, locations="\n".join(folder_locations), user=user))
        procs.append(subprocess.Popen([nginx_bin, "-c", str(conf), "-p", str(tmp)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        nbase = f"http://127.0.0.1:{nport}"
        wait_http(nbase + "/")
        with httpx.Client(base_url=nbase) as c:
            bad = [p for p in paths[:50] if c.get(p).status_code != 200]
            assert not bad, f"nginx does not serve {bad[:3]}"
        pf = tmp / "nginx_paths.txt"
        pf.write_text("\n".join(paths) + "\n")
        results["nginx"] = run_wrk(nbase, pf, args.duration, args.connections)

        for name, r in results.items():
            print(f"{name:>24}: {r['requests_per_s']:8.0f} req/s  p50 {r['p50_ms']:.2f} ms  "
                  f"p99 {r['p99_ms']:.2f} ms  non-2xx {r['non_2xx']}  socket errors {r['socket_errors']}")
        server = results["heightcast"]
        ratio = server["requests_per_s"] / results["nginx"]["requests_per_s"]
        goal = server["requests_per_s"] >= 2000 and server["p99_ms"] < 50 and server["non_2xx"] == 0
        print(f"heightcast / nginx = {ratio:.2f}; goal (>= 2000 req/s, p99 < 50 ms): "
              f"{'met' if goal else 'NOT met'}")

        result = {
            "benchmark": "tile serving on loopback (wrk)",
            "command": "python bench/bench_tiles.py " + " ".join(sys.argv[1:]),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "python": platform.python_version(), "load_avg_at_end": os.getloadavg()},
            "tiles": len(paths), "mean_tile_bytes": tile_bytes / len(paths),
            "connections": args.connections, "duration_s": args.duration, "wrk_threads": 1,
            **{name: {k: v for k, v in r.items() if k != "raw"} for name, r in results.items()},
            "ratio_requests_per_s": ratio, "goal": {"requests_per_s": 2000, "p99_ms": 50, "met": goal},
        }
        if not args.no_archive:
            a, ac, fc = (results[k] for k in ("heightcast_archive", "heightcast_archive_cold", "heightcast_cold"))
            result["archive_mode"] = {
                "note": "the same sets served from PMTiles archives (heightcast convert; serve --tile-format "
                        "pmtiles) and from folders; every tile's bytes checked equal. warm: the server's tile "
                        "cache holds every tile (default 128 MiB), so both answer from memory; cold: "
                        "HEIGHTCAST_TILE_CACHE_BYTES=0, every request reads the folder's file or the archive",
                "archive_over_folder_requests_per_s_warm": a["requests_per_s"] / server["requests_per_s"],
                "archive_over_folder_requests_per_s_cold": ac["requests_per_s"] / fc["requests_per_s"],
                "p99_ms": {"folder_warm": server["p99_ms"], "archive_warm": a["p99_ms"],
                           "folder_cold": fc["p99_ms"], "archive_cold": ac["p99_ms"]},
            }
        args.results.mkdir(parents=True, exist_ok=True)
        (args.results / "bench_tiles.json").write_text(json.dumps(result, indent=2) + "\n")
        plot(result, args.results / "bench_tiles.png")
        print(f"wrote {args.results / 'bench_tiles.json'} and .png")
        return 0
    finally:
        for srv in servers:
            srv.stop()
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
        shutil.rmtree(tmp, ignore_errors=True)


LABELS = {"heightcast": "folder", "heightcast_archive": "archive", "heightcast_cold": "folder\nno cache",
          "heightcast_archive_cold": "archive\nno cache", "nginx": "nginx\n(folder)"}
COLOURS = {"heightcast": "tab:blue", "heightcast_archive": "tab:green", "heightcast_cold": "#9cf",
           "heightcast_archive_cold": "#9d9", "nginx": "tab:gray"}


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in LABELS if n in result]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
    x = range(len(names))
    a.bar(x, [result[n]["requests_per_s"] for n in names], color=[COLOURS[n] for n in names])
    a.axhline(2000, color="tab:red", ls="--", lw=1, label="goal 2000 req/s")
    a.set_xticks(list(x), [LABELS[n] for n in names], fontsize=8)
    a.set_ylabel("requests / s")
    title = f"throughput (heightcast folder / nginx {result['ratio_requests_per_s']:.2f})"
    if "archive_mode" in result:
        m = result["archive_mode"]
        title += (f"\narchive / folder: {m['archive_over_folder_requests_per_s_warm']:.2f} warm, "
                  f"{m['archive_over_folder_requests_per_s_cold']:.2f} without the cache")
    a.set_title(title, fontsize=9)
    a.legend(loc="upper left", fontsize=8)
    for i, pct in enumerate(("p50_ms", "p90_ms", "p99_ms")):
        b.bar([j + (i - 1) * 0.25 for j in x], [result[n][pct] for n in names], width=0.25, label=pct[:3])
    b.axhline(50, color="tab:red", ls="--", lw=1, label="p99 goal 50 ms")
    b.set_xticks(list(x), [LABELS[n] for n in names], fontsize=8)
    b.set_ylabel("latency (ms)")
    b.set_title("latency (heightcast: one process)", fontsize=9)
    b.legend(fontsize=8)
    fig.suptitle(f"{result['tiles']} tiles, {result['connections']} connections, {result['duration_s']} s each, "
                 f"{result['machine']['cpus']} CPUs (shared), load {result['machine']['load_avg_at_end'][0]:.1f}",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
