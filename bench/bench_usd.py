"""USD export of the San Francisco North quad (466 x 370 posts, 30 m) to a usdz, and its
decimation against two peers in the same run.

1. End to end: ``export_usd(San_Fran_North.dem, sf.usdz, max_vertices=100_000)`` (read the DEM,
   exact-error RTIN, LocalCartesian, texture PNG, usdc, usdz package): median of --repeats runs,
   with the report's per-stage timings; also at smaller budgets. Target: under 2 s.
2. Quality: vertical error (metres, measured at every post by matplotlib's triangulation
   interpolator, not taken from any library's own claim) against vertex count, on a void-free
   257 x 257 window of the quad (the peers cannot cut voids), for
   - ours (``usdexport.decimate``: RTIN with exact per-triangle errors),
   - pymartini (Cython port of Mapbox's Martini: RTIN with the midpoint error estimate),
   - pydelatin (C++ greedy insertion, hmm/Delatin), and
   - plain subsampling (every k-th post, split into right triangles).
   And decimation time on the full quad (voids filled with 0 for the peers).

3. Real-world grids (``--part grids``): every shared DEM that reads, exported at the default
   budget, straight from the file and (for the thin ones) from the tile set the server exports
   from; and a 3000 x 3000 synthetic DEM to 100k vertices. Decimation side by side with the
   decimator before the block layout (``ingest/decimate.py`` at commit 76e00d9: one
   (2^k + 1)² square, padding void, numpy errors), on the same heights in the same run. Also
   vertices at 5 m on a smooth 257² grid and its 300² extension, before and after.

Writes bench/results/usd.json and usd.png (parts 1-2), usd_grids.json and usd_grids.png (part 3).
Usage: .venv/bin/python bench/bench_usd.py [--repeats 5] [--part all|quad|grids]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
DATA = Path(os.environ.get("HEIGHTCAST_TEST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "usgsdem"))


def measured_error(cols, rows, tris, heights, dem) -> float:
    """Max |mesh - dem| over every post the mesh covers (metres), mesh linear in grid space."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    interp = LinearTriInterpolator(Triangulation(np.asarray(cols, float), np.asarray(rows, float),
                                                 np.asarray(tris)), np.asarray(heights, float))
    rr, cc = np.mgrid[0:dem.shape[0], 0:dem.shape[1]]
    z = np.ma.filled(interp(cc.ravel().astype(float), rr.ravel().astype(float)), np.nan)
    return float(np.nanmax(np.abs(z - dem.ravel())))


def subsample_mesh(n: int, step: int):
    """Regular mesh over every step-th post of an n x n grid: (cols, rows, triangles)."""
    idx = np.arange(0, n, step)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    m = idx.shape[0]
    rr, cc = np.meshgrid(idx, idx, indexing="ij")
    v = np.arange(m * m).reshape(m, m)
    a, b, c, d = v[:-1, :-1].ravel(), v[:-1, 1:].ravel(), v[1:, :-1].ravel(), v[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    return cc.ravel(), rr.ravel(), tris


CPU_TIMES: list[float] = []


def timed(fn, repeats):
    """Median wall seconds over ``repeats`` runs (process CPU seconds go to CPU_TIMES)."""
    times = []
    CPU_TIMES.clear()
    out = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        CPU_TIMES.append(time.process_time() - c0)
    return statistics.median(times), times, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--part", choices=("all", "quad", "grids"), default="all")
    args = ap.parse_args()
    if args.part in ("all", "grids"):
        grids(args)
    if args.part == "grids":
        return

    from pydelatin import Delatin
    from pymartini import Martini

    from ingest import usgsdem
    from usdexport import decimate
    from usdexport.terrain import export_usd

    dem_path = DATA / "San_Fran_North.dem"
    result: dict = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                                "python": platform.python_version(),
                                "load_average_at_start": os.getloadavg()}, "input": str(dem_path)}

    # 1. End to end.
    export = []
    with tempfile.TemporaryDirectory() as tmp:
        for budget in (100_000, 30_000, 10_000):
            out = Path(tmp) / f"sf_{budget}.usdz"
            med, times, rep = timed(lambda: export_usd(dem_path, out, max_vertices=budget), args.repeats)
            export.append({"max_vertices": budget, "median_s": med, "times_s": times,
                           "median_cpu_s": statistics.median(CPU_TIMES),
                           "vertices": rep.vertices, "triangles": rep.triangles,
                           "max_error_m": rep.max_error_m, "timings_s": rep.timings,
                           "usdz_bytes": out.stat().st_size})
            print(f"export max_vertices={budget}: {med:.3f} s median ({statistics.median(CPU_TIMES):.3f} s CPU), "
                  f"{rep.vertices} vertices, "
                  f"max error {rep.max_error_m:.2f} m, stages {json.dumps({k: round(v, 3) for k, v in rep.timings.items()})}")
    result["export"] = export
    result["target_s"] = 2.0
    result["machine"]["load_average_after_export"] = os.getloadavg()

    grid = usgsdem.read(dem_path).to_grid()
    h = grid.elevation.astype(np.float64)
    result["posts"] = int(h.size)
    result["valid_posts"] = int(np.isfinite(h).sum())

    # 2a. Decimation time on the full quad, at one vertex count (~30k).
    filled = np.nan_to_num(h, nan=0.0).astype(np.float32)
    t_ours, _, mesh = timed(lambda: decimate.simplify(h, max_vertices=30_000), args.repeats)
    pad = np.zeros((513, 513), np.float32)
    pad[:h.shape[0], :h.shape[1]] = filled
    martini = Martini(513)

    def peer_martini():
        tile = martini.create_tile(pad)
        return tile.get_mesh(mesh.max_error)

    t_martini, _, (mv, _mt) = timed(peer_martini, args.repeats)
    t_delatin, _, dl = timed(lambda: Delatin(filled, max_points=mesh.vertex_count), args.repeats)
    result["decimation_full_quad"] = {
        "ours": {"median_s": t_ours, "vertices": mesh.vertex_count, "max_error_m": mesh.max_error,
                 "note": "voids cut out as holes; includes building the exact error hierarchy"},
        "pymartini": {"median_s": t_martini, "vertices": int(len(mv) // 2), "threshold_m": mesh.max_error,
                      "note": "voids filled with 0, grid zero-padded to 513 x 513"},
        "pydelatin": {"median_s": t_delatin, "vertices": int(dl.vertices.shape[0]),
                      "note": "voids filled with 0, max_points = our vertex count"},
        "ratio_ours_over_pymartini": t_ours / t_martini,
        "ratio_ours_over_pydelatin": t_ours / t_delatin,
    }
    print("decimation (full quad):", json.dumps(result["decimation_full_quad"], indent=1))

    # 2b. Error against vertex count on a void-free window.
    win = h[100:357, 60:317]
    assert np.isfinite(win).all()
    win32 = win.astype(np.float32)
    curves: dict[str, list] = {"ours": [], "pymartini": [], "pydelatin": [], "subsample": []}
    hier = decimate.build_hierarchy(win)
    tile = Martini(257).create_tile(win32)
    for t in (0.5, 1, 2, 4, 8, 16, 32):
        m = decimate.extract(hier, float(t))
        curves["ours"].append({"threshold_m": t, "vertices": m.vertex_count, "reported_m": m.max_error,
                               "measured_m": measured_error(m.cols, m.rows, m.triangles, m.heights, win)})
        v, tr = tile.get_mesh(float(t))
        v = v.reshape(-1, 2)
        curves["pymartini"].append({"threshold_m": t, "vertices": int(len(v)),
                                    "measured_m": measured_error(v[:, 0], v[:, 1], tr.reshape(-1, 3),
                                                                 win[v[:, 1], v[:, 0]], win)})
        d = Delatin(win32, max_error=float(t))
        dv = d.vertices  # (x = column, y = rows counted from the bottom, z)
        curves["pydelatin"].append({"threshold_m": t, "vertices": int(len(dv)),
                                    "measured_m": measured_error(dv[:, 0], (win.shape[0] - 1) - dv[:, 1],
                                                                 d.triangles, dv[:, 2], win)})
    for step in (2, 4, 8, 16, 32):
        c, r, tr = subsample_mesh(257, step)
        curves["subsample"].append({"step": step, "vertices": int(len(c)),
                                    "measured_m": measured_error(c, r, tr, win[r, c], win)})
    result["error_vs_vertices_window_257"] = curves
    for name, pts in curves.items():
        print(name, [(p["vertices"], round(p["measured_m"], 2)) for p in pts])

    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "usd.json").write_text(json.dumps(result, indent=1) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    stages = list(export[0]["timings_s"])
    left = np.zeros(len(export))
    labels = [f"{e['max_vertices'] // 1000}k budget\n({e['vertices']} v)" for e in export]
    for s in stages:
        vals = np.array([e["timings_s"].get(s, 0.0) for e in export])
        a1.barh(labels, vals, left=left, label=s)
        left += vals
    a1.axvline(2.0, color="red", ls="--", label="target 2 s")
    a1.set_xlabel("seconds (one run's stages; median total in the JSON)")
    a1.set_title(f"San Francisco North -> usdz ({platform.machine()}, {os.cpu_count()} cores)")
    a1.legend(fontsize=8)
    for name, style in (("ours", "o-"), ("pymartini", "s--"), ("pydelatin", "^-"), ("subsample", "x:")):
        pts = curves[name]
        a2.loglog([p["vertices"] for p in pts], [max(p["measured_m"], 1e-2) for p in pts], style, label=name)
    a2.set_xlabel("vertices")
    a2.set_ylabel("max vertical error at the posts, m (measured)")
    a2.set_title("257 x 257 void-free window")
    a2.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "usd.png", dpi=110)
    print("wrote", RESULTS / "usd.json", RESULTS / "usd.png")


BEFORE_COMMIT = "76e00d9"  # the last ingest/decimate.py before the block layout


def _decimator_before():
    """ingest/decimate.py as of BEFORE_COMMIT, imported from git as ``ingest.decimate_before``."""
    import importlib.util
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "show", f"{BEFORE_COMMIT}:ingest/decimate.py"], cwd=root, check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="heightcast-bench-")) / "decimate_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("ingest.decimate_before", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _synthetic(n: int) -> np.ndarray:
    """An n x n DEM (metres): two ridges systems and 1 m noise, deterministic."""
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:n, 0:n] / n
    return (500 * np.sin(6 * x) * np.cos(5 * y) + 200 * np.sin(23 * x + 3 * y)
            + rng.normal(0, 1, (n, n))).astype(np.float32)


def _clock(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def grids(args) -> None:
    """Part 3: real-world grids and a 3000² DEM, before / after, into usd_grids.json / .png."""
    from usdexport import decimate
    from ingest.crs import SourceCRS
    from ingest.grid import Grid
    from ingest.pipeline import run_ingest
    from usdexport.terrain import DEFAULT_MAX_VERTICES, export_usd, load_terrain

    before = _decimator_before()
    result: dict = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                                "load_average_at_start": os.getloadavg()},
                    "before": f"ingest/decimate.py at {BEFORE_COMMIT}", "cases": []}
    names = ["San_Fran_North.dem", "San_Fran_North_unblocked.dem", "jacksboro_geo.dem", "39079G6_truncated.dem",
             "4619old_truncated.dem", "record_1025_ending_with_linefeed.dem", "record_1025_crlf.dem",
             "usgsdem_with_spaces_after_byte_864.dem", "022gdeme_truncated", "114p01_0100_deme_truncated.dem",
             "fema06-140cm_2995441b_truncated.dem"]
    with tempfile.TemporaryDirectory(prefix="heightcast-bench-") as tmp:
        tmp = Path(tmp)
        inputs = [(n, DATA / n) for n in names]
        for n in ("4619old_truncated.dem", "record_1025_ending_with_linefeed.dem"):
            folder = tmp / (n + ".tiles")
            try:
                run_ingest([DATA / n], folder)
                inputs.append((n + " (tile set)", folder))
            except Exception as exc:  # noqa: BLE001 - reported, not fatal
                print(n, "ingest failed:", exc)
        big = Grid(elevation=_synthetic(3000), geotransform=(0, 10, 0, 0, 0, -10), crs=SourceCRS(system="local"),
                   source="synthetic 3000 x 3000")
        inputs.append(("synthetic 3000 x 3000", big))
        for label, src in inputs:
            case: dict = {"input": label}
            try:
                wall, cpu, rep = _clock(lambda: export_usd(src, tmp / "x.usdz"))
            except Exception as exc:  # noqa: BLE001 - refusals are part of the figure
                case["refused"] = " ".join(str(exc).split())
                print(f"{label}: refused: {case['refused']}")
                result["cases"].append(case)
                continue
            case.update(export_s=wall, export_cpu_s=cpu, vertices=rep.vertices, max_error_m=rep.max_error_m,
                        grid_shape=list(rep.grid_shape), timings_s=rep.timings,
                        padded_shape=list(decimate.padded_shape(*rep.grid_shape)[:2]))
            t = load_terrain(src)
            valid = np.isfinite(t.heights)
            rr = np.flatnonzero(valid.any(axis=1))
            cc = np.flatnonzero(valid.any(axis=0))
            h = t.heights[rr[0]:rr[-1] + 1, cc[0]:cc[-1] + 1]
            aw, ac, am = _clock(lambda: decimate.simplify(h, max_vertices=DEFAULT_MAX_VERTICES))
            case.update(after_decimate_s=aw, after_decimate_cpu_s=ac, after_vertices=am.vertex_count)
            side = before.pad_size(*h.shape)
            case["before_padded_side"] = side
            if side <= 4097:
                bw, bc, bm = _clock(lambda: before.simplify(h, max_vertices=DEFAULT_MAX_VERTICES))
                case.update(before_decimate_s=bw, before_decimate_cpu_s=bc, before_vertices=bm.vertex_count,
                            before_max_error_m=bm.max_error)
            print(f"{label}: {rep.grid_shape} -> padded {case['padded_shape']} (before {side}²): export "
                  f"{wall:.2f} s ({cpu:.2f} s CPU), decimate {aw:.2f} s ({ac:.2f} s CPU), {rep.vertices} v, "
                  f"{rep.max_error_m:.2f} m; before: decimate {case.get('before_decimate_s', float('nan')):.2f} s "
                  f"({case.get('before_decimate_cpu_s', float('nan')):.2f} s CPU), {case.get('before_vertices')} v, "
                  f"{case.get('before_max_error_m', float('nan')):.2f} m", flush=True)
            result["cases"].append(case)

    # Vertices at 5 m: a 257² smooth surface and its 300² extension (the far edges' cost).
    yy, xx = np.mgrid[0:300, 0:300]
    smooth = 300.0 * np.sin(xx / 60.0) * np.cos(yy / 45.0) + 0.002 * (xx - 150) ** 2
    eff = {}
    for name, mod in (("before", before), ("after", decimate)):
        eff[name] = {"257": mod.simplify(smooth[:257, :257], max_error=5.0).vertex_count,
                     "300": mod.simplify(smooth, max_error=5.0).vertex_count}
    result["edge_cost_smooth_5m"] = eff
    result["machine"]["load_average_at_end"] = os.getloadavg()
    print("vertices at 5 m, smooth 257² / 300²:", eff)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "usd_grids.json").write_text(json.dumps(result, indent=1) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [c for c in result["cases"] if "export_s" in c]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [3, 1]})
    y = np.arange(len(done))
    a1.barh(y - 0.2, [c["after_decimate_cpu_s"] for c in done], 0.4, label="decimate, after")
    a1.barh(y + 0.2, [c.get("before_decimate_cpu_s", np.nan) for c in done], 0.4,
            label=f"decimate, before ({BEFORE_COMMIT})")
    a1.plot([c["export_cpu_s"] for c in done], y, "k|", ms=14, label="whole export, after")
    a1.set_yticks(y, [f"{c['input']}\n{c['grid_shape'][0]}x{c['grid_shape'][1]}" for c in done], fontsize=7)
    a1.set_xscale("log")
    a1.set_xlabel(f"CPU seconds, 1 run (wall is in the JSON; load {result['machine']['load_average_at_start'][0]:.1f} "
                  f"at start on a shared machine)")
    a1.set_title(f"export_usd at {DEFAULT_MAX_VERTICES} vertices ({os.cpu_count()} cores)")
    a1.legend(fontsize=8)
    a2.bar(["257² b", "300² b", "257² a", "300² a"],
           [eff["before"]["257"], eff["before"]["300"], eff["after"]["257"], eff["after"]["300"]],
           color=["C1", "C1", "C0", "C0"])
    a2.set_ylabel("vertices at 5 m")
    a2.set_title("far edges: smooth surface")
    fig.tight_layout()
    fig.savefig(RESULTS / "usd_grids.png", dpi=110)
    print("wrote", RESULTS / "usd_grids.json", RESULTS / "usd_grids.png")


if __name__ == "__main__":
    main()
