"""Benchmark: end-to-end ingest (read -> reproject -> every zoom written) against GDAL + rio-rgbify.

Input: San Francisco North (../shared/data/usgsdem) resampled by GDAL to a 4 m UTM grid (about
2775 x 3496 posts, 9.7 M) and written back as a USGS DEM with ``gdal_translate -of USGSDEM``.

- ours: ``heightcast``'s ``run_ingest`` (USGS DEM reader, GeographicLib warp, Terrarium height tiles
  AND hillshaded colour tiles, every zoom, tilejson/metadata), local process pool.
- peer: ``gdalwarp -t_srs EPSG:3857 -r bilinear`` (the same pinned NAD27 shift) then
  ``rio rgbify -b -32768 -i 1/256`` — the linear base/interval encoding with those two numbers *is*
  Terrarium (h = (R*65536 + G*256 + B)/256 - 32768) — for the same zooms, PNG tiles into an
  MBTiles file. rio-rgbify's tiles are 512 x 512 (fixed in its code), so it runs one zoom lower
  (min-1 .. max-1): the same pixels on the ground as our 256 x 256 tiles. rio-rgbify 0.4.0 (the PyPI release) lives in a throwaway venv (RGBIFY_VENV,
  default /tmp/rgbify-venv) with rasterio 1.3.8 and numpy<2, and one line patched: its
  ``transform_bounds(..., densify_pts=0)`` is refused by GDAL >= 3.4, so we pass 21. The peer
  writes height tiles only; ours writes height and colour tiles.

Both run in the same invocation, alternating, best of ``--repeat``. Peak memory is the sum of PSS over the
process tree (sampled every 50 ms); CPU time is user+sys of the tree. The machine is shared, so
the CPU-time ratio is the steadier figure. Writes bench/results/ingest.json and ingest.png.

``--scale SIDE`` instead: peak RSS (summed over the process tree, every 20 ms) and wall time of
``heightcast ingest`` with its default workers on 1 and 3 adjacent generated 3DEP-like GeoTIFFs of
SIDE^2 float32 each (1/3 arc-second NAD83, 256^2 tiles, Deflate + predictor 3; written tile by
tile, ``tests/python/test_ingest_memory.py``). Writes bench/results/ingest_scale.json.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("HEIGHTCAST_TEST_DATA", REPO.parent / "shared" / "data" / "usgsdem"))
RESULTS = REPO / "bench" / "results"
RGBIFY_VENV = Path(os.environ.get("RGBIFY_VENV", "/tmp/rgbify-venv"))
S_SRS = "+proj=utm +zone=10 +ellps=clrk66 +towgs84=-8,160,176 +units=m +no_defs"

OURS = r"""
import sys
from ingest.pipeline import run_ingest
src, out = sys.argv[1], sys.argv[2]
run_ingest([src], out)  # the path goes straight in: ingest.sources picks the reader
"""


def run_measured(cmd: list[str], **kw) -> tuple[float, float, int]:
    """Run ``cmd``; return (wall seconds, CPU seconds (user+sys summed over the process tree),
    peak memory bytes: the sum of PSS over the process tree, sampled every 50 ms).

    PSS (proportional set size) splits pages shared between processes (the forkserver's
    preloaded modules, shared libraries) among them, so the sum does not count them twice.
    """
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, **kw)
    proc = psutil.Process(p.pid)
    peak = 0
    # Last user+sys seen per process of the tree (its own, not its children's): forkserver
    # workers are not waited for by our child, so RUSAGE_CHILDREN alone would miss them, and
    # a pool that is waited for would be counted twice if we added the two accountings.
    cpu_seen: dict[int, float] = {}
    while p.poll() is None:
        try:
            procs = proc.children(recursive=True)
        except psutil.Error:
            procs = []
        total = 0
        for q in [proc] + procs:
            try:
                total += q.memory_full_info().pss
                t = q.cpu_times()
                cpu_seen[q.pid] = t.user + t.system
            except psutil.Error:
                pass
        peak = max(peak, total)
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    cpu = sum(cpu_seen.values())  # misses at most the last 50 ms of each process
    if p.returncode != 0:
        raise SystemExit(f"command failed ({p.returncode}): {' '.join(cmd)}")
    return wall, cpu, peak


def ensure_rio() -> Path:
    rio = RGBIFY_VENV / "bin" / "rio"
    if not rio.exists():
        subprocess.run(["/usr/bin/python3", "-m", "venv", str(RGBIFY_VENV)], check=True)
        subprocess.run([str(RGBIFY_VENV / "bin" / "pip"), "install", "-q", "rio-rgbify==0.4.0",
                        "rasterio==1.3.8", "numpy<2"], check=True)
    mb = next(RGBIFY_VENV.glob("lib/python3*/site-packages/rio_rgbify/mbtiler.py"))
    text = mb.read_text()
    if "densify_pts=0)" in text:
        mb.write_text(text.replace("densify_pts=0)", "densify_pts=21)"))
    return rio


def make_dem(work: Path, spacing: float) -> Path:
    tif, dem = work / "big.tif", work / "big.dem"
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-tr", str(spacing), str(spacing), "-r", "cubic",
                    str(DATA / "San_Fran_North.dem"), str(tif)], check=True)
    subprocess.run(["gdal_translate", "-q", "-of", "USGSDEM", "-co", "PRODUCT=DEFAULT", str(tif), str(dem)],
                   check=True)
    tif.unlink()
    return dem


def peer_vs_ours_heights(ours: Path, mbtiles: Path, z: int) -> dict:
    """p95 |ours - peer| over common valid pixels at our max zoom ``z`` (peer's 512-px tiles at
    z - 1 against our 2 x 2 tiles at z; both decoded)."""
    sys.path.insert(0, str(REPO))
    from ingest.tiles import decode_terrarium
    from ingest.tileset import TileSet, read_png

    ts = TileSet(ours)
    con = sqlite3.connect(mbtiles)
    diffs = []
    tmp = Path(tempfile.mkdtemp())
    for x, tms_y, blob in con.execute("select tile_column, tile_row, tile_data from tiles where zoom_level=?",
                                      (z - 1,)):
        y = (1 << (z - 1)) - 1 - tms_y
        (tmp / "t.png").write_bytes(blob)
        peer = read_png(tmp / "t.png")
        ph = decode_terrarium(peer[..., :3])
        if peer.shape[2] == 4:
            ph[peer[..., 3] == 0] = np.nan
        ph[ph <= -32767] = np.nan  # rio-rgbify writes nodata as 0 -> -32768 m
        oh = np.block([[ts.height_tile(z, 2 * x + i, 2 * y + j) for i in (0, 1)] for j in (0, 1)])
        ok = np.isfinite(ph) & np.isfinite(oh)
        if ok.any():
            diffs.append(np.abs(ph[ok] - oh[ok]))
    shutil.rmtree(tmp)
    d = np.concatenate(diffs) if diffs else np.array([np.nan])
    return {"pixels": int(d.size), "p95_abs_diff_m": float(np.percentile(d, 95)), "median_abs_diff_m": float(np.median(d))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=4.0, help="metres per post of the test DEM")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--scale", type=int, metavar="SIDE", help="peak RSS at 1 and 3 generated files of SIDE^2 instead")
    args = ap.parse_args()
    if args.scale:
        return scale(args.scale)
    for tool in ("gdalwarp", "gdal_translate"):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} not found (apt-get install gdal-bin)")
    rio = ensure_rio()
    work = Path(tempfile.mkdtemp(prefix="bench-ingest-"))
    try:
        dem = make_dem(work, args.spacing)
        sys.path.insert(0, str(REPO))
        from ingest.usgsdem import read

        g = read(dem).to_grid()
        rows, cols = g.shape
        grid_bytes = rows * cols * 4
        del g
        py = sys.executable
        # The fixed budget: the same pipeline and executor on a small input (San Francisco North
        # at its own 30 m, a 0.7 MB grid): interpreters, modules, in-flight tiles.
        _, _, small_pss = run_measured([py, "-c", OURS, str(DATA / "San_Fran_North.dem"), str(work / "small")],
                                       cwd=REPO)
        runs = []
        for i in range(args.repeat):
            out = work / f"ours{i}"
            ow, oc, opss = run_measured([py, "-c", OURS, str(dem), str(out)], cwd=REPO)
            meta = json.loads((out / "metadata.json").read_text())
            minz, maxz = meta["minzoom"], meta["maxzoom"]
            warped, mbt = work / f"w{i}.tif", work / f"peer{i}.mbtiles"
            ww, wc, wpss = run_measured(["gdalwarp", "-q", "-overwrite", "-s_srs", S_SRS, "-t_srs", "EPSG:3857",
                                         "-r", "bilinear", "-ot", "Float32", str(dem), str(warped)])
            rw, rc, rpss = run_measured([str(rio), "rgbify", "-b", "-32768", "-i", "0.00390625",
                                         "--min-z", str(max(minz - 1, 0)), "--max-z", str(maxz - 1),
                                         "--format", "png", "-j", str(os.cpu_count() or 2),
                                         str(warped), str(mbt)], stderr=subprocess.DEVNULL)
            runs.append({"ours_wall_s": ow, "ours_cpu_s": oc, "ours_peak_pss": opss,
                         "gdalwarp_wall_s": ww, "gdalwarp_cpu_s": wc, "rgbify_wall_s": rw, "rgbify_cpu_s": rc,
                         "peer_wall_s": ww + rw, "peer_cpu_s": wc + rc, "peer_peak_pss": max(wpss, rpss)})
            print(json.dumps(runs[-1]), flush=True)
        best = int(np.argmin([r["ours_wall_s"] for r in runs]))
        pbest = int(np.argmin([r["peer_wall_s"] for r in runs]))
        agree = peer_vs_ours_heights(work / f"ours{best}", work / f"peer{pbest}.mbtiles", maxz)
        con = sqlite3.connect(work / f"peer{pbest}.mbtiles")
        peer_tiles = con.execute("select count(*) from tiles").fetchone()[0]
        o, pr = runs[best], runs[pbest]
        result = {
            "input": {"file": f"San_Fran_North resampled to {args.spacing} m, USGS DEM", "rows": rows, "cols": cols,
                      "posts": rows * cols, "grid_float32_bytes": grid_bytes, "bytes": dem.stat().st_size},
            "zooms": [minz, maxz], "zooms_peer_512px": [max(minz - 1, 0), maxz - 1],
            "tiles_ours": meta["tile_count"], "tiles_peer_512px": peer_tiles,
            "runs": runs,
            "best_ours_wall_s": o["ours_wall_s"], "best_peer_wall_s": pr["peer_wall_s"],
            "speedup_wall": pr["peer_wall_s"] / o["ours_wall_s"],
            "speedup_cpu": pr["peer_cpu_s"] / o["ours_cpu_s"], "goal_speedup": 3.0,
            "speedup_wall_per_run": [r["peer_wall_s"] / r["ours_wall_s"] for r in runs],
            "speedup_cpu_per_run": [r["peer_cpu_s"] / r["ours_cpu_s"] for r in runs],
            "memory": {"ours_peak_pss_bytes": o["ours_peak_pss"], "peer_peak_pss_bytes": pr["peer_peak_pss"],
                       "fixed_budget_pss_bytes": small_pss,
                       "ours_above_fixed_over_grid": (o["ours_peak_pss"] - small_pss) / grid_bytes,
                       "bound": "peak PSS - fixed budget (same run on a 0.7 MB grid) < 4 x grid float32"},
            "agreement_max_zoom": agree,
            "machine": {"cpus": os.cpu_count(), "load_avg_at_end": os.getloadavg()},
            "command": "python bench/bench_ingest.py " + " ".join(sys.argv[1:]),
        }
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "ingest.json").write_text(json.dumps(result, indent=1) + "\n")
        plot(result)
        print(json.dumps({k: result[k] for k in ("best_ours_wall_s", "best_peer_wall_s", "speedup_wall",
                                                 "speedup_cpu", "speedup_wall_per_run", "speedup_cpu_per_run")},
                         indent=1))
        print(json.dumps(result["memory"], indent=1))
        print(json.dumps(agree))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def scale(side: int, counts: tuple[int, ...] = (1, 3)) -> None:
    """Peak RSS of ``heightcast ingest`` on 1 and 3 adjacent generated SIDE^2 GeoTIFFs."""
    sys.path.insert(0, str(REPO))
    from tests.python.test_ingest_memory import HEIGHTCAST, peak_rss, write_large_3dep

    work = Path(tempfile.mkdtemp(prefix="bench-ingest-scale-"))
    try:
        files = [write_large_3dep(work / f"q{i}.tif", side, i) for i in range(max(counts))]
        runs = []
        for n in counts:
            out = work / f"set{n}"
            _, peak, secs = peak_rss([str(HEIGHTCAST), "ingest", *map(str, files[:n]), "--out", str(out)])
            tiles = sum(1 for _ in (out / "height").rglob("*.png"))
            runs.append({"files": n, "side": side, "samples_mb": n * side * side * 4 / 1e6,
                         "peak_rss_mb": round(peak / 1e6, 1), "wall_s": round(secs, 2), "tiles": tiles,
                         "tiles_per_s": round(tiles / secs, 1)})
            print(json.dumps(runs[-1]), flush=True)
            shutil.rmtree(out)
        result = {"runs": runs, "workers": "default (one per CPU)",
                  "machine": {"cpus": os.cpu_count(), "load_avg_at_end": os.getloadavg()},
                  "command": f"python bench/bench_ingest.py --scale {side}"}
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "ingest_scale.json").write_text(json.dumps(result, indent=1) + "\n")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def plot(r: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o = min(r["runs"], key=lambda x: x["ours_wall_s"])
    p = min(r["runs"], key=lambda x: x["peer_wall_s"])
    fig, (a, c, b) = plt.subplots(1, 3, figsize=(13, 4))
    for ax, kind in ((a, "wall"), (c, "cpu")):
        ax.bar(["heightcast\n(height+colour)"], [o[f"ours_{kind}_s"]], color="#2a7")
        ax.bar(["gdalwarp +\nrio rgbify"], [p[f"gdalwarp_{kind}_s"]], color="#888", label="gdalwarp")
        ax.bar(["gdalwarp +\nrio rgbify"], [p[f"rgbify_{kind}_s"]], bottom=[p[f"gdalwarp_{kind}_s"]],
               color="#c64", label="rio rgbify")
        ax.set_ylabel(f"{kind} seconds")
        ax.set_title(f"{kind}: {r['speedup_' + kind]:.1f}x")
        ax.legend()
    fig.suptitle(f"{r['input']['posts'] / 1e6:.1f} M posts, z{r['zooms'][0]}-{r['zooms'][1]}, "
                 f"{r['machine']['cpus']} CPUs, load {r['machine']['load_avg_at_end'][0]:.1f}")
    m = r["memory"]
    b.bar(["heightcast", "peer\n(max step)", "fixed\nbudget", "fixed +\n4 x grid"],
          [m["ours_peak_pss_bytes"] / 2**20, m["peer_peak_pss_bytes"] / 2**20, m["fixed_budget_pss_bytes"] / 2**20,
           (m["fixed_budget_pss_bytes"] + 4 * r["input"]["grid_float32_bytes"]) / 2**20],
          color=["#2a7", "#c64", "#ccc", "#999"])
    b.set_ylabel("peak PSS of the process tree, MiB")
    fig.tight_layout()
    fig.savefig(RESULTS / "ingest.png", dpi=110)


if __name__ == "__main__":
    main()
