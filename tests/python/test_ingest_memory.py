"""Peak memory of a real ``heightcast ingest`` does not grow with the input: 3DEP-like GeoTIFFs
(1/3 arc-second NAD83, 256 x 256 tiles, Deflate + floating-point predictor, GDAL_NODATA) of
4,000^2 and 8,000^2 float32 posts (64 MB and 256 MB of samples), written tile by tile so the
generator is bounded too; the resident set of the ingest process and all its workers is sampled
every 20 ms (psutil) while it runs.

``python tests/python/test_ingest_memory.py SIDE...`` prints the peaks as JSON (the numbers in the
report come from it).
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

if __name__ == "__main__":  # run as a script from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.helpers import REPO
import tifffile

from tests.python.test_geotiff_window import NODATA, THIRD_ARC_SECOND, _geokeys

HEIGHTCAST = Path(sys.executable).with_name("heightcast")
TILE = 256
BOUND_BYTES = 1.5 * 2**30  # issue 14: under 1.5 GB with the default workers on these 2-core machines


def _tile(side: int, ty: int, tx: int, col0: int = 0) -> np.ndarray:
    """One 256 x 256 tile of smooth hills + noise (metres), with a void block in some tiles;
    col0: the file's first column in a row of adjacent files (the hills continue across)."""
    r0, c0 = ty * TILE, tx * TILE + col0
    y, x = np.mgrid[r0:r0 + TILE, c0:c0 + TILE].astype(np.float64)
    z = 900 + 300 * np.sin(x / 397.0) * np.cos(y / 531.0) + 40 * np.sin((x + 2 * y) / 67.0)
    z += np.random.default_rng(ty * 100_003 + tx).normal(0, 0.3, z.shape)
    z = z.astype(np.float32)
    if (ty * 7 + tx) % 23 == 0:
        z[40:90, 100:160] = NODATA
    z[y >= side] = NODATA  # the partial edge tiles' padding (never read)
    z[x >= side + col0] = NODATA
    return z


def write_large_3dep(path: Path, side: int, index: int = 0) -> Path:
    """A side x side float32 3DEP-like GeoTIFF (1/3 arc-second NAD83, north-west corner at
    -123 + index x side/10800 degrees, 38 N: file ``index`` of a west-to-east row of adjacent
    quads), written from a generator of tiles (memory: a tile)."""
    n = -(-side // TILE)
    col0 = index * side
    tiles = (_tile(side, ty, tx, col0) for ty in range(n) for tx in range(n))
    gk = _geokeys(4269)
    tie = (0.0, 0.0, 0.0, -123.0 + col0 * THIRD_ARC_SECOND, 38.0, 0.0)
    extratags = [(33550, "d", 3, (THIRD_ARC_SECOND, THIRD_ARC_SECOND, 0.0), True), (33922, "d", 6, tie, True),
                 (34735, "H", len(gk), gk, True), (42113, "s", 0, str(int(NODATA)), True)]
    tifffile.imwrite(path, tiles, shape=(side, side), dtype=np.float32, tile=(TILE, TILE), bigtiff=side > 16000,
                     compression="adobe_deflate", predictor=3, extratags=extratags, photometric="minisblack",
                     metadata=None)
    return path


def peak_rss(cmd: list[str], interval: float = 0.02) -> tuple[int, int, float]:
    """Run ``cmd``; (exit code, peak bytes of the summed RSS of the process and all its
    descendants, seconds). Children are found afresh at every sample (workers come and go)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ps = psutil.Process(proc.pid)
    peak = 0
    done = threading.Event()

    def sample():
        nonlocal peak
        while not done.is_set():
            total = 0
            try:
                procs = [ps] + ps.children(recursive=True)
            except psutil.NoSuchProcess:
                break
            for p in procs:
                try:
                    total += p.memory_info().rss
                except psutil.NoSuchProcess:
                    pass
            peak = max(peak, total)
            time.sleep(interval)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    _, err = proc.communicate()
    done.set()
    th.join()
    if proc.returncode:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}): {err.decode()[-2000:]}")
    return proc.returncode, peak, time.perf_counter() - t0


def measure(side: int, tmp: Path, executor: str | None = None) -> dict:
    """Generate a side^2 file, ingest it with heightcast, and report peak RSS and the tile count."""
    src = write_large_3dep(tmp / f"dem{side}.tif", side)
    out = tmp / f"set{side}"
    cmd = [str(HEIGHTCAST), "ingest", str(src), "--out", str(out)]
    if executor:
        cmd += ["--executor", executor]
    _, peak, secs = peak_rss(cmd)
    tiles = sum(1 for _ in (out / "height").rglob("*.png"))
    meta = json.loads((out / "metadata.json").read_text())
    src.unlink()
    return {"side": side, "samples_mb": side * side * 4 / 1e6, "peak_rss_mb": peak / 1e6, "seconds": secs,
            "tiles": tiles, "meta": meta}


@pytest.mark.slow
def test_peak_rss_of_heightcast_ingest_does_not_grow_with_the_input(tmp_path):
    small = measure(4000, tmp_path)
    large = measure(8000, tmp_path)
    print(json.dumps({k: {kk: v for kk, v in r.items() if kk != "meta"} for k, r in
                      (("small", small), ("large", large))}))
    # the files were ingested whole: every zoom, heights in range
    assert large["tiles"] > 3 * small["tiles"] > 0
    for r in (small, large):
        assert 500 < r["meta"]["min"] < 600 and 1200 < r["meta"]["max"] < 1300, r["meta"]
        assert r["meta"]["void_count"] > 0
    # 4x the samples (256 MB vs 64 MB): the peak stays under the bound and within 150 MB of the
    # small file's (it was 2.3x the source grid before: about 600 MB more for the large one).
    assert large["peak_rss_mb"] * 1e6 < BOUND_BYTES, large
    assert large["peak_rss_mb"] < small["peak_rss_mb"] + 150, (small, large)


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        for s in sys.argv[1:] or ["4000", "8000"]:
            r = measure(int(s), Path(d))
            r.pop("meta")
            print(json.dumps(r), flush=True)
