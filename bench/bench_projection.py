"""UTM forward/reverse: our GeographicLib binding against pyproj (PROJ) on 10^7 points, same run.

Also State Plane LCC forward/reverse and the NAD27 -> WGS84 3-parameter shift on the same count.

Also times one Web Mercator tile warp (256 x 256 pixels: WGS84 -> NAD27 shift -> UTM -> bilinear)
through the fused C++ pass against the same chain composed from numpy and single binding calls,
the measurement behind keeping ``_geo.warp_mercator``.

Writes bench/results/projection.json and bench/results/projection.png.
Usage: .venv/bin/python bench/bench_projection.py [--points 10000000] [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def best_of(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from pyproj import Transformer

    from ingest import _geo
    from ingest import reproject as rp
    from ingest.crs import ELLIPSOIDS, SourceCRS
    from ingest.grid import Grid

    n, reps = args.points, args.repeats
    rng = np.random.default_rng(0)
    lon = rng.uniform(-126.0, -120.0, n)
    lat = rng.uniform(0.0, 84.0, n)
    e = ELLIPSOIDS["wgs84"]
    t = Transformer.from_crs("+proj=longlat +ellps=WGS84", "+proj=utm +zone=10 +ellps=WGS84 +units=m", always_xy=True)
    x, y = _geo.utm_forward(10, True, e.a, e.f, lon, lat)
    px, py = t.transform(lon, lat)
    agreement_m = float(np.max(np.hypot(x - px, y - py)))

    hw = os.cpu_count() or 1
    thread_counts = sorted({1, 2, hw})
    load_before = os.getloadavg()
    rows = []
    # State Plane (NAD83 California 3, LCC) and the NAD27 -> WGS84 3-parameter shift, same points
    # moved into California.
    clon = -120.5 + (lon + 123.0) / 3.0 * 2.5
    clat = 36.5 + lat / 84.0 * 2.5
    g80 = ELLIPSOIDS["grs80"]
    lcc_args = (g80.a, g80.f, 37.0 + 4 / 60, 38.0 + 26 / 60, 1.0, 36.5, -120.5, 2_000_000.0, 500_000.0)
    tl = Transformer.from_crs("+proj=longlat +ellps=GRS80", "+proj=lcc +lat_0=36.5 +lon_0=-120.5 "
                              f"+lat_1={38 + 26 / 60} +lat_2={37 + 4 / 60} +x_0=2000000 +y_0=500000 +ellps=GRS80",
                              always_xy=True)
    lx, ly = tl.transform(clon, clat)
    c66 = ELLIPSOIDS["clarke1866"]
    ts = Transformer.from_crs("+proj=longlat +ellps=clrk66 +towgs84=-8,160,176", "+proj=longlat +datum=WGS84",
                              always_xy=True)
    ops = [
        ("utm_forward", lambda: _geo.utm_forward(10, True, e.a, e.f, lon, lat), lambda: t.transform(lon, lat)),
        ("utm_reverse", lambda: _geo.utm_reverse(10, True, e.a, e.f, x, y),
         lambda: t.transform(x, y, direction="INVERSE")),
        ("lcc_forward", lambda: _geo.lcc_forward(*lcc_args, clon, clat), lambda: tl.transform(clon, clat)),
        ("lcc_reverse", lambda: _geo.lcc_reverse(*lcc_args, lx, ly), lambda: tl.transform(lx, ly, direction="INVERSE")),
        ("nad27_to_wgs84", lambda: _geo.datum_shift_3(c66.a, c66.f, e.a, e.f, -8.0, 160.0, 176.0, clon, clat),
         lambda: ts.transform(clon, clat)),
    ]
    for name, ours, theirs in ops:
        # Interleaved: each repeat times pyproj and then ours at each thread count back to back, so a
        # busy shared machine slows both alike; the per-repeat ratios are reported with their median.
        p_all: list[float] = []
        o_all: dict[int, list[float]] = {th: [] for th in thread_counts}
        for _ in range(reps):
            p_all.append(best_of(theirs, 1)[0])
            for th in thread_counts:
                _geo.set_threads(th)
                o_all[th].append(best_of(ours, 1)[0])
            _geo.set_threads(0)
        row = {"op": name, "points": n, "pyproj_s": min(p_all), "pyproj_all_s": p_all, "ours": {}}
        for th in thread_counts:
            ratios = [p / o for p, o in zip(p_all, o_all[th])]
            row["ours"][str(th)] = {"s": min(o_all[th]), "all_s": o_all[th],
                                    "speedup_vs_pyproj": float(np.median(ratios)), "ratios": ratios}
        rows.append(row)
        print(f"{name}: pyproj {n / row['pyproj_s'] / 1e6:.2f} Mpt/s; ours " +
              ", ".join(f"{th} thr {n / row['ours'][str(th)]['s'] / 1e6:.2f} Mpt/s "
                        f"(median ratio {row['ours'][str(th)]['speedup_vs_pyproj']:.2f}x)" for th in thread_counts))

    # --- one tile: fused C++ pass vs the same chain composed in numpy + binding calls
    gt = (540_000.0, 30.0, 0.0, 4_190_000.0, 0.0, -30.0)
    zgrid = rng.uniform(0, 300, (400, 400)).astype(np.float32)
    grid = Grid(zgrid, gt, SourceCRS("utm", datum="NAD27", zone=10))
    z, tx, ty = 13, 1308, 3165
    clarke = ELLIPSOIDS["clarke1866"]

    def composed():
        tlon, tlat = rp.tile_lonlat(z, tx, ty, 256)
        X, Y, Z = _geo.geocentric_forward(e.a, e.f, tlat.ravel(), tlon.ravel(), np.zeros(tlon.size))
        slat, slon, _ = _geo.geocentric_reverse(clarke.a, clarke.f, X + 8.0, Y - 160.0, Z - 176.0)
        sx, sy = _geo.utm_forward(10, True, clarke.a, clarke.f, slon, slat)
        return rp.sample_bilinear(grid, sx, sy).reshape(256, 256)

    fused = lambda: rp.warp_tile([grid], z, tx, ty)  # noqa: E731
    diff = float(np.nanmax(np.abs(composed() - fused())))
    tiles = {"tile_pixels": 256 * 256, "max_abs_diff_m": diff}
    for th in thread_counts:
        _geo.set_threads(th)
        f_best, _ = best_of(fused, 30)
        c_best, _ = best_of(composed, 30)
        tiles[str(th)] = {"fused_ms": f_best * 1e3, "composed_ms": c_best * 1e3, "ratio": c_best / f_best}
        print(f"tile warp, {th} thr: fused {f_best * 1e3:.2f} ms, composed {c_best * 1e3:.2f} ms "
              f"({c_best / f_best:.2f}x)")
    _geo.set_threads(0)

    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {
        "benchmark": "UTM zone 10 on WGS84, lon -126..-120, lat 0..84; best of repeats",
        "machine": {"cpus": hw, "platform": platform.platform(), "python": platform.python_version()},
        "geographiclib": _geo.geographiclib_version,
        "pyproj": __import__("pyproj").__version__, "proj": __import__("pyproj").proj_version_str,
        "repeats": reps, "max_disagreement_m": agreement_m, "results": rows, "tile_warp": tiles,
        "load_average_before_after": [load_before, os.getloadavg()],
        "command": "python bench/bench_projection.py " + f"--points {n} --repeats {reps}",
    }
    (RESULTS / "projection.json").write_text(json.dumps(out, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(14, 4.6), gridspec_kw={"width_ratios": [2.2, 1]})
    labels = ["pyproj"] + [f"ours {th} thr" for th in thread_counts]
    w = 0.8 / len(labels)
    for k, lab in enumerate(labels):
        vals = [n / (r["pyproj_s"] if k == 0 else r["ours"][str(thread_counts[k - 1])]["s"]) / 1e6 for r in rows]
        bars = ax.bar(np.arange(len(rows)) + k * w, vals, w, label=lab)
        ax.bar_label(bars, fmt="%.1f", fontsize=8)
    ax.set_xticks(np.arange(len(rows)) + w * (len(labels) - 1) / 2, [r["op"] for r in rows])
    ax.set_ylabel("million points / s (higher is better)")
    ax.set_title(f"{n:.0e} points ({hw} CPUs, load average {load_before[0]:.1f})")
    ax.legend(fontsize=8)
    tl = [str(th) for th in thread_counts]
    ax2.bar(np.arange(len(tl)) - 0.2, [tiles[t]["composed_ms"] for t in tl], 0.4, label="numpy + binding calls")
    ax2.bar(np.arange(len(tl)) + 0.2, [tiles[t]["fused_ms"] for t in tl], 0.4, label="fused C++ warp_mercator")
    ax2.set_xticks(np.arange(len(tl)), [f"{t} thr" for t in tl])
    ax2.set_ylabel("ms per 256x256 tile (lower is better)")
    ax2.set_title("one tile: WGS84 -> NAD27 -> UTM -> bilinear")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "projection.png", dpi=110)
    print(f"wrote {RESULTS / 'projection.json'} and projection.png; max disagreement {agreement_m * 1e3:.6f} mm")


if __name__ == "__main__":
    main()
