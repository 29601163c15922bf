"""The issue-14 benchmarks run end to end in a tiny mode and write what they claim (not timed).

- ``bench/bench_ingest.py --scale``: two generated 3DEP-like GeoTIFFs of 600^2, one and two workers,
  without the peer (rio rgbify lives in a venv made from PyPI, which a test must not need);
- ``bench/bench_tiles.py``: folder, archive, both without the tile cache, and nginx, 1 s of wrk each.

Each writes its JSON and plot into the test's own folder (``--results``), never bench/results.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.helpers import REPO

pytestmark = pytest.mark.slow
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(args: list[str], timeout: float) -> None:
    r = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]


def test_bench_ingest_scale_tiny(tmp_path):
    _run(["bench/bench_ingest.py", "--scale", "600", "--counts", "1,2", "--workers", "1", "--no-peer",
          "--results", str(tmp_path)], timeout=600)
    r = json.loads((tmp_path / "ingest_scale.json").read_text())
    assert (tmp_path / "ingest_scale.png").read_bytes()[:8] == PNG_MAGIC
    one, two = r["by_files"]
    assert (one["files"], two["files"]) == (1, 2)
    # the second file lies east of the first: more tiles, the same zooms
    assert two["height_tiles"] > one["height_tiles"] > 0 and two["zooms"] == one["zooms"]
    assert one["colour_tiles"] == one["height_tiles"]
    assert r["one_file"]["peer"] is None and r["one_file"]["ratio_wall_peer_over_ours"] is None
    (w1,) = r["by_workers_one_file"]
    assert w1["workers"] == 1 and w1["executor"] == "processes:1" and w1["height_tiles"] == one["height_tiles"]
    m = r["memory"]
    assert m["peak_rss_mb_by_files"] == {"1": one["peak_rss_mb"], "2": two["peak_rss_mb"]}
    assert 0 < max(m["peak_rss_mb_by_files"].values()) < m["bound_mb"] and m["within_bound"]
    s = r["sizes"]
    # the folder: one file per tile plus tilejson, metadata and ranges; an archive is one file
    assert s["folder"]["files"] == one["height_tiles"] + one["colour_tiles"] + 3
    assert s["folder_height"]["files"] == one["height_tiles"] and s["archive_height"]["files"] == 1
    # converted and written-straight archives hold the same tiles: the same size within 1 %
    for layer in ("height", "colour"):
        a, d = s[f"archive_{layer}"]["apparent_bytes"], s[f"archive_direct_{layer}"]["apparent_bytes"]
        assert abs(a - d) < 0.01 * a, (layer, a, d)
    assert s["archives_apparent_bytes"] < s["folder"]["apparent_bytes"]
    assert len(r["machine"]["load_avg_at_end"]) == 3


def test_bench_tiles_tiny(tmp_path):
    _run(["bench/bench_tiles.py", "--duration", "1", "--connections", "4", "--tiles", "40",
          "--results", str(tmp_path)], timeout=600)
    r = json.loads((tmp_path / "bench_tiles.json").read_text())
    assert (tmp_path / "bench_tiles.png").read_bytes()[:8] == PNG_MAGIC
    assert r["tiles"] == 40
    for name in ("heightcast", "heightcast_archive", "heightcast_cold", "heightcast_archive_cold", "nginx"):
        run = r[name]
        assert run["requests"] > 0 and run["non_2xx"] == 0 and run["socket_errors"] == 0, (name, run)
        assert 0 < run["p50_ms"] <= run["p99_ms"], (name, run)
    m = r["archive_mode"]
    assert m["archive_over_folder_requests_per_s_cold"] == pytest.approx(
        r["heightcast_archive_cold"]["requests_per_s"] / r["heightcast_cold"]["requests_per_s"])
    assert m["p99_ms"]["archive_cold"] == r["heightcast_archive_cold"]["p99_ms"]
