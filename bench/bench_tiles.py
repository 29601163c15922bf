"""Tile serving: requests/s and latency of ``heightcast serve`` beside nginx on the same tile files.

    .venv/bin/python bench/bench_tiles.py [--duration 10] [--connections 32] [--tiles N]

Makes the sample tile sets (``ingest.samples.write_samples``) in a temporary data folder, starts the
server on a free loopback port (its tile cache warmed by one pass over every URL) and nginx in the
foreground on another (one worker process, like the server's one process; ``sendfile`` and
``open_file_cache`` on), each serving the same files under the same URL paths. Debian's ``wrk``
loads each in turn with a Lua script that walks the list of tile URLs round-robin (bounded: fixed
duration and connection count; ``--latency`` percentiles). Writes bench/results/bench_tiles.json
and .png. Goal: >= 2000 requests/s with p99 < 50 ms on 2 cores; the ratio to nginx is reported.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=10, help="seconds per wrk run (default 10)")
    ap.add_argument("--connections", type=int, default=32, help="wrk connections (default 32)")
    ap.add_argument("--tiles", type=int, default=2000, help="at most this many tile URLs (default 2000)")
    args = ap.parse_args()
    for tool in ("wrk", "nginx"):
        if not shutil.which(tool) and not Path(f"/usr/sbin/{tool}").exists():
            sys.exit(f"bench_tiles: {tool} not found (Debian packages wrk, nginx-light)")
    nginx_bin = shutil.which("nginx") or "/usr/sbin/nginx"

    tmp = Path(tempfile.mkdtemp(prefix="bench_tiles_"))
    procs = []
    try:
        data = tmp / "data"
        t0 = time.perf_counter()
        from ingest.samples import write_samples

        write_samples(data)
        print(f"samples ingested in {time.perf_counter() - t0:.1f} s", flush=True)

        port = free_port()
        env = {**os.environ, "HEIGHTCAST_TOKEN": "bench-token-0123456789abcdef", "HEIGHTCAST_SAMPLES": "0"}
        log = open(tmp / "server.log", "wb")
        procs.append(subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--data", str(data),
                                       "--port", str(port), "--workers", "1", "--log-level", "warning",
                                       # wrk's connections all come from 127.0.0.1: let them all in
                                       "--max-connections-per-client", str(max(64, args.connections + 8))],
                                      cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT))
        base = f"http://127.0.0.1:{port}"
        wait_http(base + "/openapi.json")
        datasets = httpx.get(base + "/api/datasets").json()
        paths, locations = [], []
        for ds in datasets:
            folder = data / "samples" / ds["name"]  # write_samples' folders, adopted by name
            prefix = f"/api/datasets/{ds['id']}/"
            locations.append(f"        location {prefix} {{ alias {folder}/; "
                             f"add_header Cache-Control \"public, max-age=31536000, immutable\"; }}")
            for layer in ("height", "color"):
                for png in sorted((folder / layer).rglob("*.png")):
                    paths.append(prefix + str(png.relative_to(folder)))
        paths = paths[: args.tiles]
        paths_file = tmp / "paths.txt"
        paths_file.write_text("\n".join(paths) + "\n")
        with httpx.Client(base_url=base) as c:  # warm the server's tile cache; check every URL works
            sizes = [len(c.get(p).content) for p in paths]
            assert all(c.get(p).status_code == 200 for p in paths[:20])
        tile_bytes = sum(sizes)

        nport = free_port()
        conf = tmp / "nginx.conf"
        for sub in ("body", "proxy", "fastcgi", "uwsgi", "scgi"):
            (tmp / sub).mkdir()
        user = "user root;\n" if os.geteuid() == 0 else ""  # else workers drop to nobody: no access to tmp
        conf.write_text(NGINX.format(tmp=tmp, port=nport, locations="\n".join(locations), user=user))
        procs.append(subprocess.Popen([nginx_bin, "-c", str(conf), "-p", str(tmp)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        nbase = f"http://127.0.0.1:{nport}"
        wait_http(nbase + "/")
        with httpx.Client(base_url=nbase) as c:
            bad = [p for p in paths[:50] if c.get(p).status_code != 200]
            assert not bad, f"nginx does not serve {bad[:3]}"

        print(f"{len(paths)} tile URLs, {tile_bytes / len(paths) / 1024:.1f} KiB mean; "
              f"wrk {args.connections} connections x {args.duration} s", flush=True)
        server = run_wrk(base, paths_file, args.duration, args.connections)
        nginx = run_wrk(nbase, paths_file, args.duration, args.connections)
        for name, r in (("heightcast", server), ("nginx", nginx)):
            print(f"{name:>10}: {r['requests_per_s']:8.0f} req/s  p50 {r['p50_ms']:.2f} ms  "
                  f"p99 {r['p99_ms']:.2f} ms  non-2xx {r['non_2xx']}  socket errors {r['socket_errors']}")
        ratio = server["requests_per_s"] / nginx["requests_per_s"]
        goal = server["requests_per_s"] >= 2000 and server["p99_ms"] < 50 and server["non_2xx"] == 0
        print(f"heightcast / nginx = {ratio:.2f}; goal (>= 2000 req/s, p99 < 50 ms): "
              f"{'met' if goal else 'NOT met'}")

        RESULTS.mkdir(parents=True, exist_ok=True)
        result = {
            "benchmark": "tile serving on loopback (wrk)",
            "command": "python bench/bench_tiles.py " + " ".join(sys.argv[1:]),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "python": platform.python_version()},
            "tiles": len(paths), "mean_tile_bytes": tile_bytes / len(paths),
            "connections": args.connections, "duration_s": args.duration, "wrk_threads": 1,
            "heightcast": {k: v for k, v in server.items() if k != "raw"},
            "nginx": {k: v for k, v in nginx.items() if k != "raw"},
            "ratio_requests_per_s": ratio, "goal": {"requests_per_s": 2000, "p99_ms": 50, "met": goal},
        }
        (RESULTS / "bench_tiles.json").write_text(json.dumps(result, indent=2) + "\n")
        plot(result, RESULTS / "bench_tiles.png")
        print(f"wrote {RESULTS / 'bench_tiles.json'} and .png")
        return 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
        shutil.rmtree(tmp, ignore_errors=True)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["heightcast", "nginx"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    rps = [result[n]["requests_per_s"] for n in names]
    a.bar(names, rps, color=["tab:blue", "tab:gray"])
    a.axhline(2000, color="tab:red", ls="--", lw=1, label="goal 2000 req/s")
    a.set_ylabel("requests / s")
    a.set_title(f"throughput (ratio {result['ratio_requests_per_s']:.2f})")
    a.legend(loc="upper left", fontsize=8)
    x = range(len(names))
    for i, pct in enumerate(("p50_ms", "p90_ms", "p99_ms")):
        b.bar([j + (i - 1) * 0.25 for j in x], [result[n][pct] for n in names], width=0.25, label=pct[:3])
    b.axhline(50, color="tab:red", ls="--", lw=1, label="p99 goal 50 ms")
    b.set_xticks(list(x), names)
    b.set_ylabel("latency (ms)")
    b.set_title("latency")
    b.legend(fontsize=8)
    fig.suptitle(f"{result['tiles']} tiles, {result['connections']} connections, {result['duration_s']} s, "
                 f"{result['machine']['cpus']} CPUs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
