"""Anti-aliasing by accumulation: edge error against a 64-sample reference, per sample count.

For each view (golden cameras of tests/render/render_cases.py, and San Francisco North's DEM) the
stream program draws the picture with N = 1, 2, 4, 8, 16, 32 samples (server/headless/accumulate.py:
the mean of N draws at the R2 offsets aa_jitter(k), k < N) and with 64 (the reference; the N-sample
pictures are its prefixes, as the viewer's progressive mean is). Two error measures, RGB 0..255:

- edge: the mean absolute difference over the silhouette and ridge pixels of the centre sample's
  dump (accumulate.edge_pixels: hit-mask changes and depth jumps > 5 %, grown by one pixel);
- worst5: over the 5 % of pixels where the 1-sample and 64-sample pictures differ most.

and the fitted slope of log(edge error) against log(N) for N <= 32 (-0.5 would be 1/sqrt(N)).
Also the draw time per sample (glFinish around each draw; on llvmpipe here, so not a GPU figure).
Writes bench/results/aa.json and bench/results/aa.png (the error curves, and the middle of each view
at 1, 16 and 64 samples: before and after). ``python bench/bench_aa.py [--size 160x120]``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("EGL_PLATFORM", "surfaceless")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from server.headless import stream_render as S  # noqa: E402
from server.headless.accumulate import edge_error, edge_pixels  # noqa: E402
from server.headless.array_cut import array_cut  # noqa: E402
from tests.render import render_cases as rc  # noqa: E402

RESULTS = REPO / "bench" / "results"
COUNTS = (1, 2, 4, 8, 16, 32)
REFERENCE = 64


def views() -> dict[str, tuple]:
    """name -> (cut, camera, mode)."""
    g = rc.golden_views()
    out = {}
    for name in ("hills_sun_water_maxmip_bilinear", "walls_point_translucent_dda_voxel"):
        h, colour, camera, kw = g[name]
        out[name] = (array_cut(h, colour, kw["surface"]), camera, kw["mode"])
    sf = rc.san_francisco()
    if sf is not None:
        cam = dict(rc.cameras_for(sf)["perspective"], light={"kind": "sun", "direction": [0.5, 0.3, 0.4], "shadows": "hard"})
        out["san_francisco_north_sun_maxmip_bilinear"] = (array_cut(sf, None, "bilinear"), cam, "maxmip")
    return out


def run(size: tuple[int, int]) -> dict:
    records = []
    crops = {}   # view -> {samples: image}
    renderer = None
    for name, (cut, camera, mode) in views().items():
        t0 = time.perf_counter()
        ref = S.render_cut(cut, camera, size=size, mode=mode, samples=REFERENCE)
        renderer = ref.gl_renderer
        edges = edge_pixels(ref.hit, ref.t)
        pics = {n: S.render_cut(cut, camera, size=size, mode=mode, samples=n) for n in COUNTS}
        d1 = np.abs(pics[1].image[..., :3].astype(np.float64) - ref.image[..., :3]).max(axis=2)
        worst = d1 >= np.quantile(d1, 0.95)
        errs = {n: edge_error(p.image, ref.image, edges) for n, p in pics.items()}
        worst5 = {n: edge_error(p.image, ref.image, worst) for n, p in pics.items()}
        slope = float(np.polyfit(np.log(COUNTS), np.log([max(errs[n], 1e-9) for n in COUNTS]), 1)[0])
        records.append({
            "view": name, "mode": mode, "surface": cut.surface, "size": list(size), "reference_samples": REFERENCE,
            "edge_pixels": float(edges.mean()), "edge_error": {str(n): errs[n] for n in COUNTS},
            "worst5_error": {str(n): worst5[n] for n in COUNTS},
            "interior_error_1": edge_error(pics[1].image, ref.image, ~edges & ref.hit),
            "edge_error_ratio_1_over_16": errs[1] / max(errs[16], 1e-9),
            "loglog_slope": slope,
            "draw_seconds_per_sample": ref.draw_seconds / REFERENCE,
            "wall_s": time.perf_counter() - t0,
        })
        crops[name] = {"1": pics[1].image, "16": pics[16].image, "64": ref.image}
        print(json.dumps({k: records[-1][k] for k in ("view", "edge_error", "loglog_slope", "edge_error_ratio_1_over_16")}))
    return {"gl_renderer": renderer, "counts": list(COUNTS), "command": " ".join(sys.argv), "records": records}, crops


def plot(report: dict, crops: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(crops)
    fig = plt.figure(figsize=(13, 1.6 + 2.2 * len(names)))
    grid = fig.add_gridspec(len(names), 5, width_ratios=[2.2, 0.15, 1, 1, 1])
    ax = fig.add_subplot(grid[:, 0])
    n = np.array(report["counts"], float)
    for r in report["records"]:
        e = [r["edge_error"][str(int(c))] for c in n]
        ax.plot(n, e, "o-", label=f"{r['view']} (slope {r['loglog_slope']:.2f})")
    e0 = report["records"][0]["edge_error"]["1"]
    ax.plot(n, e0 / np.sqrt(n), "k--", lw=0.8, label="1/sqrt(N) from the first view's N = 1")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("samples per pixel N")
    ax.set_ylabel(f"edge error vs {REFERENCE} samples (mean |RGB|, 0..255)")
    ax.legend(fontsize=7)
    ax.set_title(f"{report['records'][0]['size'][0]}x{report['records'][0]['size'][1]}, {report['gl_renderer']}", fontsize=8)
    for row, name in enumerate(names):
        h, w = crops[name]["1"].shape[:2]
        ys, xs = slice(h // 4, h // 4 + h // 2), slice(w // 4, w // 4 + w // 2)   # the middle, enlarged
        for i, k in enumerate(("1", "16", "64")):
            a = fig.add_subplot(grid[row, 2 + i])
            a.imshow(crops[name][k][ys, xs], interpolation="nearest")
            a.set_title(f"{name[:28]}: {k} sample{'s' if k != '1' else ''}", fontsize=7)
            a.axis("off")
    fig.suptitle("progressive anti-aliasing: edge error per sample count; before (1 sample) and after (16; 64 the reference)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=lambda s: tuple(int(v) for v in s.lower().split("x")), default=(160, 120))
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    t0 = time.perf_counter()
    report, crops = run(args.size)
    report["bench_wall_s"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "aa.json").write_text(json.dumps(report, indent=1))
    plot(report, crops, args.out / "aa.png")
    print(f"wrote {args.out / 'aa.json'} and aa.png in {report['bench_wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
