"""USD export of the San Francisco North quad (466 x 370 posts, 30 m) to a usdz, and its
decimation against two peers in the same run.

1. End to end: ``export_usd(San_Fran_North.dem, sf.usdz, max_vertices=100_000)`` (read the DEM,
   exact-error RTIN, LocalCartesian, texture PNG, usdc, usdz package): median of --repeats runs,
   with the report's per-stage timings; also at smaller budgets. Target: under 2 s.
2. Quality: vertical error (metres, measured at every post by matplotlib's triangulation
   interpolator, not taken from any library's own claim) against vertex count, on a void-free
   257 x 257 window of the quad (the peers cannot cut voids), for
   - ours (``ingest.decimate``: RTIN with exact per-triangle errors),
   - pymartini (Cython port of Mapbox's Martini: RTIN with the midpoint error estimate),
   - pydelatin (C++ greedy insertion, hmm/Delatin), and
   - plain subsampling (every k-th post, split into right triangles).
   And decimation time on the full quad (voids filled with 0 for the peers).

Writes bench/results/usd.json and bench/results/usd.png.
Usage: .venv/bin/python bench/bench_usd.py [--repeats 5]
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
    args = ap.parse_args()

    from pydelatin import Delatin
    from pymartini import Martini

    from ingest import decimate, usgsdem
    from ingest.usd import export_usd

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


if __name__ == "__main__":
    main()
