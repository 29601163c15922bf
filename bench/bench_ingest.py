"""Benchmark: end-to-end ingest (read -> reproject -> every zoom written) against GDAL + rio-rgbify.

Input: San Francisco North (../shared/data/usgsdem) resampled by GDAL to a 4 m UTM grid (about
2775 x 3496 posts, 9.7 M) and written back as a USGS DEM with ``gdal_translate -of USGSDEM``.

- ours: ``heightcast``'s ``run_ingest`` (USGS DEM reader, GeographicLib warp, Terrarium height tiles
  AND colour tiles (albedo by default since issue 15; ingest.json was measured with hillshaded
  ones), every zoom, tilejson/metadata), local process pool.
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

``--scale SIDE`` instead (issue 14): generated 3DEP-like GeoTIFFs of SIDE^2 float32 each
(1/3 arc-second NAD83, 256^2 tiles, Deflate + predictor 3, GDAL_NODATA; written tile by tile,
``tests/python/test_ingest_memory.py``), adjacent west to east, in a temporary folder under /tmp.
On one file, in the same run: ``heightcast ingest`` (default workers) and the peer — ``gdalwarp
-t_srs EPSG:3857 -multi`` to a tiled GeoTIFF, then ``rio rgbify`` to MBTiles at the same ground
resolution — wall time, CPU time and peak RSS of each process tree (``bench/_measure.py``), tiles/s,
p95 height difference on a sample of max-zoom tiles; ours with ``--executor processes:N`` for N in
``--workers`` (how the memory bound scales with workers); ours on ``--counts`` files (default 1, 3,
6: 0.4, 1.2 and 2.4 GB of samples at 10,012^2) against the 1.5 GB bound; the one-file tile set's
size as a folder, as archives from ``heightcast convert`` and as archives written by ``--out
NAME.pmtiles`` (apparent and allocated, as ``du`` reports). No ``pmtiles`` CLI here, so the
peer's archive is its MBTiles file (also one file). Writes bench/results/ingest_scale.json and
.png; run it alone and under ``nice`` on a shared machine (about 15 min at 10,012^2):

    nice .venv/bin/python bench/bench_ingest.py --scale 10012
"""
from __future__ import annotations

import argparse
import hashlib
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import du, measure  # noqa: E402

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


def peer_vs_ours_heights(ours: Path, mbtiles: Path, z: int, limit: int | None = None) -> dict:
    """p95 |ours - peer| over common valid pixels at our max zoom ``z`` (peer's 512-px tiles at
    z - 1 against our 2 x 2 tiles at z; both decoded); ``limit``: at most that many of the peer's
    tiles, evenly spaced in its list."""
    sys.path.insert(0, str(REPO))
    from ingest.tiles import decode_terrarium
    from ingest.tileset import TileSet, read_png

    ts = TileSet(ours)
    con = sqlite3.connect(mbtiles)
    diffs = []
    tmp = Path(tempfile.mkdtemp())
    rows = con.execute("select tile_column, tile_row, tile_data from tiles where zoom_level=? "
                       "order by tile_column, tile_row", (z - 1,)).fetchall()
    if limit and len(rows) > limit:
        rows = rows[:: -(-len(rows) // limit)]
    for x, tms_y, blob in rows:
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
    ap.add_argument("--scale", type=int, metavar="SIDE",
                    help="instead: the scale benchmark on generated 3DEP-like GeoTIFFs of SIDE^2 (10012 in the issue)")
    ap.add_argument("--counts", default="1,3,6", help="--scale: file counts to ingest (default 1,3,6)")
    ap.add_argument("--workers", default="1,2", help="--scale: worker counts on one file (default 1,2)")
    ap.add_argument("--no-peer", action="store_true", help="--scale: skip gdalwarp + rio rgbify")
    ap.add_argument("--results", type=Path, default=RESULTS, help="--scale: folder for the JSON and plot")
    args = ap.parse_args()
    if args.scale:
        counts = tuple(sorted({1, *map(int, args.counts.split(","))}))
        scale(args.scale, counts, tuple(map(int, args.workers.split(","))), peer=not args.no_peer,
              results=args.results)
        return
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


# -dstnodata -32768: 3DEP's nodata (-999999) is outside what rio rgbify can encode; -32768 m encodes as
# RGB 0, 0, 0 (what it writes for voids of a USGS DEM too)
PEER_WARP = ["gdalwarp", "-q", "-overwrite", "-t_srs", "EPSG:3857", "-r", "bilinear", "-ot", "Float32",
             "-dstnodata", "-32768", "-multi", "-wo", "NUM_THREADS=ALL_CPUS", "-co", "TILED=YES", "-co", "BIGTIFF=IF_SAFER"]


BOUND_MB = 1500.0  # issue 14: peak RSS under 1.5 GB with the default workers, whatever the input


def _mb(b: int | float) -> float:
    return round(b / 1e6, 1)


def _ours(files: list[Path], out: Path, executor: str | None = None) -> dict:
    """``heightcast ingest FILES --out OUT`` (a folder, or NAME.pmtiles), measured."""
    cmd = [str(Path(sys.executable).with_name("heightcast")), "ingest", *map(str, files), "--out", str(out)]
    if executor:
        cmd += ["--executor", executor]
    m = measure(cmd, cwd=REPO)
    meta = json.loads((out / "metadata.json").read_text()) if out.is_dir() else None
    r = {"files": len(files), "executor": executor or "default", "wall_s": m["wall_s"], "cpu_s": m["cpu_s"],
         "peak_rss_mb": _mb(m["peak_rss_bytes"]), "load_avg_1m_at_end": m["load_avg_1m"]}
    if meta is not None:
        height = sum(1 for _ in (out / "height").rglob("*.png"))
        colour = sum(1 for _ in (out / "color").rglob("*.png"))
        r |= {"zooms": [meta["minzoom"], meta["maxzoom"]], "colour": meta.get("colour"), "height_tiles": height, "colour_tiles": colour,
              "height_tiles_per_s": round(height / m["wall_s"], 1),
              "tiles_per_s_height_and_colour": round((height + colour) / m["wall_s"], 1)}
    return r


def _peer(src: Path, work: Path, zooms: list[int], rio: Path) -> dict:
    """gdalwarp to Web Mercator (tiled GeoTIFF), then rio rgbify (Terrarium encoding, 512-px PNG
    tiles one zoom lower than ours: the same ground pixels) into an MBTiles file; each measured."""
    warped, mbt = work / "peer_3857.tif", work / "peer.mbtiles"
    w = measure([*PEER_WARP, str(src), str(warped)])
    g = measure([str(rio), "rgbify", "-b", "-32768", "-i", "0.00390625", "--min-z", str(max(zooms[0] - 1, 0)),
                 "--max-z", str(zooms[1] - 1), "--format", "png", "-j", str(os.cpu_count() or 2),
                 str(warped), str(mbt)])
    con = sqlite3.connect(mbt)
    tiles = con.execute("select count(*) from tiles").fetchone()[0]
    con.close()
    wall, cpu = w["wall_s"] + g["wall_s"], w["cpu_s"] + g["cpu_s"]
    return {"gdalwarp": {"command": " ".join(PEER_WARP + ["SRC", "DST"]), "wall_s": w["wall_s"], "cpu_s": w["cpu_s"],
                         "peak_rss_mb": _mb(w["peak_rss_bytes"]), "output": du(warped)},
            "rgbify": {"wall_s": g["wall_s"], "cpu_s": g["cpu_s"], "peak_rss_mb": _mb(g["peak_rss_bytes"]),
                       "workers": os.cpu_count() or 2},
            "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
            "peak_rss_mb": _mb(max(w["peak_rss_bytes"], g["peak_rss_bytes"])),
            "zooms_512px": [max(zooms[0] - 1, 0), zooms[1] - 1], "tiles_512px": tiles,
            "tiles_256px_equivalent": 4 * tiles, "tiles_512px_per_s": round(tiles / wall, 1),
            "tiles_256px_equivalent_per_s": round(4 * tiles / wall, 1),
            "mbtiles": du(mbt), "load_avg_1m_at_end": g["load_avg_1m"]}


def _code_state() -> dict:
    """The commit and uncommitted changes under ingest/ and server/ (other sessions edit them while
    a long run goes on: the JSON says whether the code changed during the run)."""
    def git(*a: str) -> str:
        return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True).stdout.strip()

    return {"commit": git("rev-parse", "HEAD"),
            "ingest_server_tree": git("rev-parse", "HEAD:ingest") + " " + git("rev-parse", "HEAD:server"),
            "uncommitted_ingest_server": git("status", "--porcelain", "--", "ingest", "server").splitlines(),
            "uncommitted_diff_sha1": hashlib.sha1(git("diff", "HEAD", "--", "ingest", "server").encode()).hexdigest()}


def scale(side: int, counts: tuple[int, ...] = (1, 3, 6), workers: tuple[int, ...] = (1, 2), peer: bool = True,
          results: Path = RESULTS, agree_tiles: int = 150) -> dict:
    """Ingest at scale on generated 3DEP-like SIDE^2 float32 GeoTIFFs (adjacent, west to east).

    On file 1: heightcast (default workers) beside gdalwarp + rio rgbify (wall, CPU, peak RSS of
    each process tree, tiles/s), then ``--executor processes:N`` for each N of ``workers``;
    ``heightcast ingest`` at each count of ``counts`` files (peak RSS against the 1.5 GB bound);
    the one-file set as a folder, as converted archives (``heightcast convert``) and written
    straight to archives (``--out NAME.pmtiles``): sizes apparent and allocated. Writes
    ``results/ingest_scale.json`` and ``.png``; returns the result.
    """
    sys.path.insert(0, str(REPO))
    from tests.python.test_ingest_memory import write_large_3dep

    load_start = os.getloadavg()
    code_start = _code_state()
    rio = ensure_rio() if peer else None
    work = Path(tempfile.mkdtemp(prefix="bench-ingest-scale-"))  # /tmp: never the repository
    try:
        t0 = time.perf_counter()
        files = [write_large_3dep(work / f"q{i}.tif", side, i) for i in range(max(counts))]
        gen_s = time.perf_counter() - t0
        print(f"generated {len(files)} files of {side}^2 in {gen_s:.0f} s", flush=True)
        heightcast = str(Path(sys.executable).with_name("heightcast"))

        one = _ours(files[:1], work / "set1")
        print("ours, 1 file:", json.dumps(one), flush=True)
        peer_r = None
        if peer:
            peer_r = _peer(files[0], work, one["zooms"], rio)
            print("peer, 1 file:", json.dumps(peer_r), flush=True)

        # sizes: the same tiles as a folder and as archives (converted, and written straight)
        conv = measure([heightcast, "convert", str(work / "set1"), str(work / "conv.pmtiles")], cwd=REPO)
        direct = _ours(files[:1], work / "direct.pmtiles")
        sizes = {"folder": du(work / "set1"), "folder_height": du(work / "set1" / "height"),
                 "folder_colour": du(work / "set1" / "color"),
                 "archive_height": du(work / "conv.pmtiles"), "archive_colour": du(work / "conv.color.pmtiles"),
                 "archive_direct_height": du(work / "direct.pmtiles"),
                 "archive_direct_colour": du(work / "direct.color.pmtiles")}
        for k in ("apparent_bytes", "allocated_bytes"):
            sizes[f"archives_{k}"] = sizes["archive_height"][k] + sizes["archive_colour"][k]
            sizes[f"folder_over_archives_{k.split('_')[0]}"] = round(sizes["folder"][k] / sizes[f"archives_{k}"], 3)
        convert = {"wall_s": conv["wall_s"], "cpu_s": conv["cpu_s"], "peak_rss_mb": _mb(conv["peak_rss_bytes"])}
        print("sizes:", json.dumps(sizes), flush=True)
        agree = None
        if peer:
            agree = peer_vs_ours_heights(work / "set1", work / "peer.mbtiles", one["zooms"][1], limit=agree_tiles)
            print("agreement:", json.dumps(agree), flush=True)
            (work / "peer.mbtiles").unlink()
            (work / "peer_3857.tif").unlink()
        for name in ("conv.pmtiles", "conv.color.pmtiles", "direct.pmtiles", "direct.color.pmtiles"):
            (work / name).unlink()

        by_workers = []
        for n in workers:
            r = _ours(files[:1], work / f"w{n}", f"processes:{n}")
            shutil.rmtree(work / f"w{n}")
            by_workers.append(r | {"workers": n})
            print(f"ours, 1 file, {n} workers:", json.dumps(r), flush=True)
        by_files = [one]
        for n in counts:
            if n == 1:
                continue
            r = _ours(files[:n], work / f"set{n}")
            shutil.rmtree(work / f"set{n}")
            by_files.append(r)
            print(f"ours, {n} files:", json.dumps(r), flush=True)

        peaks = [r["peak_rss_mb"] for r in by_files]
        wk = sorted(by_workers, key=lambda r: r["workers"])
        per_worker = None
        if len(wk) >= 2:
            per_worker = round((wk[-1]["peak_rss_mb"] - wk[0]["peak_rss_mb"]) / (wk[-1]["workers"] - wk[0]["workers"]), 1)
        code_end = _code_state()
        result = {
            "code": {"at_start": code_start, "at_end": code_end,
                     "ingest_server_changed_during_run": any(code_start[k] != code_end[k] for k in
                                                             ("ingest_server_tree", "uncommitted_diff_sha1"))},
            "benchmark": "ingest at scale: generated 3DEP-like GeoTIFFs (1/3 arc-second NAD83 float32, 256^2 tiles, "
                         "Deflate + predictor 3, GDAL_NODATA), adjacent west to east",
            "command": "nice python bench/bench_ingest.py " + " ".join(sys.argv[1:]),
            "side": side, "file_bytes": [f.stat().st_size for f in files], "generate_s": round(gen_s, 1),
            "samples_mb_per_file": _mb(side * side * 4),
            "one_file": {"ours": one, "peer": peer_r,
                         "ratio_wall_peer_over_ours": round(peer_r["wall_s"] / one["wall_s"], 2) if peer else None,
                         "ratio_cpu_peer_over_ours": round(peer_r["cpu_s"] / one["cpu_s"], 2) if peer else None,
                         "ratio_peak_rss_peer_over_ours": round(peer_r["peak_rss_mb"] / one["peak_rss_mb"], 2)
                         if peer else None,
                         "agreement_max_zoom": agree,
                         "note": "ours writes height AND colour tiles (256 px; colour as one_file.ours.colour says), "
                                 "the peer height tiles only (512 px, one zoom lower: the same ground pixels)"},
            "by_files": by_files,
            "by_workers_one_file": by_workers,
            "memory": {"bound_mb": BOUND_MB,
                       "bound_note": "issue 14: 1.5 GB with the default workers (the slow test allows 1.5 GiB; "
                                     "this is the stricter 1.5e9 bytes)",
                       "peak_rss_mb_by_files": dict(zip(map(str, counts), peaks)),
                       "samples_mb_by_files": {str(n): _mb(n * side * side * 4) for n in counts},
                       "max_over_min_peak": round(max(peaks) / min(peaks), 3),
                       "within_bound": max(peaks) < BOUND_MB,
                       "peak_rss_mb_per_extra_worker": per_worker,
                       "default_workers": os.cpu_count() or 1},
            "sizes": sizes, "convert_folder_to_archives": convert, "ingest_one_file_to_archives": direct,
            "machine": {"cpus": os.cpu_count(), "load_avg_at_start": load_start, "load_avg_at_end": os.getloadavg(),
                        "note": "2 cores shared with other sessions' tests; run under nice"},
        }
        results.mkdir(parents=True, exist_ok=True)
        (results / "ingest_scale.json").write_text(json.dumps(result, indent=1) + "\n")
        plot_scale(result, results / "ingest_scale.png")
        print(json.dumps(result["memory"], indent=1))
        return result
    finally:
        shutil.rmtree(work, ignore_errors=True)


def plot_scale(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.4))
    o, p = r["one_file"]["ours"], r["one_file"]["peer"]
    labels, x = ["wall s", "CPU s"], np.arange(2)
    a.bar(x - 0.2, [o["wall_s"], o["cpu_s"]], 0.4, color="#2a7", label="heightcast (height + colour)")
    if p:
        a.bar(x + 0.2, [p["gdalwarp"]["wall_s"], p["gdalwarp"]["cpu_s"]], 0.4, color="#888", label="gdalwarp")
        a.bar(x + 0.2, [p["rgbify"]["wall_s"], p["rgbify"]["cpu_s"]], 0.4,
              bottom=[p["gdalwarp"]["wall_s"], p["gdalwarp"]["cpu_s"]], color="#c64", label="rio rgbify")
        a.set_title(f"one {r['side']}² file: peer / ours = {r['one_file']['ratio_wall_peer_over_ours']:.1f}x wall, "
                    f"{r['one_file']['ratio_cpu_peer_over_ours']:.1f}x CPU", fontsize=9)
    a.set_xticks(x, labels)
    a.set_ylabel("seconds")
    a.set_ylim(0, a.get_ylim()[1] * 1.3)
    a.legend(fontsize=8, loc="upper left")

    files = [q["files"] for q in r["by_files"]]
    b.plot(files, [q["peak_rss_mb"] for q in r["by_files"]], "o-", color="#2a7", label="heightcast, default workers")
    for q in r["by_workers_one_file"]:
        b.plot([1], [q["peak_rss_mb"]], "s", ms=7, label=f"heightcast, {q['workers']} worker(s)")
    if p:
        b.plot([1], [p["peak_rss_mb"]], "^", color="#c64", ms=8, label="gdalwarp / rio rgbify (max step)")
    b.axhline(r["memory"]["bound_mb"], color="tab:red", ls="--", lw=1, label="bound 1.5 GB")
    b2 = b.twinx()
    b2.bar(files, [r["memory"]["samples_mb_by_files"][str(n)] for n in files], width=0.5, color="#ddd", zorder=0)
    b2.set_ylabel("input samples, MB (grey bars)")
    b.set_zorder(b2.get_zorder() + 1)
    b.patch.set_visible(False)
    b.set_xlabel("input files")
    b.set_ylabel("peak RSS of the process tree, MB")
    b.set_ylim(0, max(r["memory"]["bound_mb"] * 1.1, max(q["peak_rss_mb"] for q in r["by_files"]) * 1.2))
    b.set_xticks(files)
    b.set_title("peak RSS vs input size", fontsize=9)
    b.legend(fontsize=7, loc="center right")

    s = r["sizes"]
    names = ["folder", "archives\n(convert)", "archives\n(direct)"]
    app = [s["folder"]["apparent_bytes"], s["archives_apparent_bytes"],
           s["archive_direct_height"]["apparent_bytes"] + s["archive_direct_colour"]["apparent_bytes"]]
    alloc = [s["folder"]["allocated_bytes"], s["archives_allocated_bytes"],
             s["archive_direct_height"]["allocated_bytes"] + s["archive_direct_colour"]["allocated_bytes"]]
    x = np.arange(3)
    c.bar(x - 0.2, [v / 1e6 for v in app], 0.4, label="apparent (du --apparent-size)", color="#59c")
    c.bar(x + 0.2, [v / 1e6 for v in alloc], 0.4, label="allocated (du -B1)", color="#237")
    c.set_xticks(x, names)
    c.set_ylabel("MB")
    c.set_title(f"one file's tile set: {s['folder']['files']} files vs 2", fontsize=9)
    c.legend(fontsize=8)
    m = r["machine"]
    fig.suptitle(f"{r['side']}² float32 3DEP-like GeoTIFFs, {m['cpus']} CPUs (shared), "
                 f"load {m['load_avg_at_start'][0]:.1f} -> {m['load_avg_at_end'][0]:.1f}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
