"""Benchmark: fetches per pixel and frame time of the three traversal modes (`make bench`).

Fixed views of the San Francisco North quad (466 x 370, GDAL's reading), the Jacksboro DEM
(344 x 403), a 1201^2 crop and the full 4096^2 tileable fractal, at 1280 x 720, bilinear surface,
no shadows (view rays only), each in classic, dda and maxmip. Records mean/max texel fetches per pixel,
the draw time on this machine's GL (fastest of --repeats draws) (GL_RENDERER recorded: llvmpipe here, the vendor driver through
EGL on a GPU machine), the share of pixels where classic differs from the exact image, and checks the
goals: maxmip >= 5x fewer mean fetches than dda on the 1201^2 map, >= 20x on 4096^2, and under
4 log2(N) per pixel, and whether the draw-time ratio dda / maxmip meets the same 5x / 20x (frame
time falling in proportion; on llvmpipe it follows loop steps rather than fetches, see
web/shaders/README.md "Specialisation"). The frames are render.render's: the stream program over the
map's one-level cut of 256^2 pages (server/headless/array_cut.py; fetches count page texels and
node-table texels), programs specialised per mode as the renderer draws them. Writes bench/results/render.json and bench/results/render.png (the frames go to
bench/results/tmp/).

    .venv/bin/python bench/bench_render.py [--size 1280x720] [--fetch-size WxH]

--fetch-size renders the fetch counts at a smaller size too (the mean per pixel barely depends on
it) for quick runs; by default every figure comes from the 1280 x 720 frame. --maps NAME,... keeps
a subset of the maps. --baseline REV also draws dda and maxmip with the stream shader of git
revision REV (its web/shaders files) in the same run (interleaved with the current shader, same
GL), for before/after figures: records under "baseline". REV's stream shader must expect the
textures and node table this host binds (stream_render's layout); the single-texture program
(raycast.fragment.glsl) has no host any more. --breakdown WxH (default 320x180; 0 skips it)
renders each case again at that size with the stream program's FETCH_KIND / FETCH_CAST_ONLY
defines (_stream_cast.glsl) and records where the fetches go: node-table fields, page samples
(level 0) and max-chain nodes, all of them and those of the traversal alone (inside castCut, the
view rays here; the rest is the hit's normal and box tests), under "breakdown" in each record.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from server.headless import render as R  # noqa: E402
from server.headless import stream_render as S  # noqa: E402
from server.headless.frame import RenderResult, write_png  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "usgsdem" / "reference"
RESULTS = REPO / "bench" / "results"
FRAMES = RESULTS / "tmp"        # the rendered frames, for looking at (git-ignored)
MODES = ("classic", "dda", "maxmip")


def maps() -> dict[str, np.ndarray]:
    """name -> heights in texels (north-up). Real DEMs from GDAL's readings; the fractal from ingest."""
    out = {}
    sf = DATA / "San_Fran_North.dem.npy"
    if sf.is_file():
        out["san_francisco_466x370"] = np.load(sf).astype(np.float32) / np.float32(30.0)   # 30 m posts
    jb = DATA / "jacksboro_geo.dem.npy"
    if jb.is_file():
        # 3 arc-second posts at 36.6 N: 74 m east-west, 93 m north-south; the mean for square texels
        lat = 36.59
        ground = 0.5 * (3 / 3600 * math.pi / 180 * 6371008.8 * (1 + math.cos(math.radians(lat))))
        out["jacksboro_403x344"] = np.load(jb).astype(np.float32) / np.float32(ground)
    from ingest.fractal import spectral_terrain

    frac = spectral_terrain(4096, seed=11, relief=3000.0) / np.float32(30.0)      # 30 m texels
    out["fractal_crop_1201"] = np.ascontiguousarray(frac[:1201, :1201])
    out["fractal_4096"] = frac
    return out


def view(h: np.ndarray) -> dict:
    """A fixed oblique view from the south-west: eye above the map's edge, about 15 degrees down."""
    rows, cols = h.shape
    valid = h[np.isfinite(h)]
    top, mid = float(valid.max()), float(np.median(valid))
    n = float(max(rows, cols))
    return {"projection": "perspective", "eye": [0.35 * cols, -0.05 * rows, top + 0.12 * n],
            "target": [0.55 * cols, 0.6 * rows, mid], "up": [0, 0, 1], "fovy_deg": 50}


def differs(classic: RenderResult, exact: RenderResult) -> dict:
    img = np.abs(classic.image[..., :3].astype(int) - exact.image[..., :3].astype(int)).max(axis=-1)
    geo = (classic.hit != exact.hit)
    both = classic.hit & exact.hit
    d = np.zeros(classic.hit.shape)
    d[both] = np.linalg.norm(classic.position[both] - exact.position[both], axis=-1)
    geo |= d > 0.5
    return {"image_share": float((img > 12).mean()), "geometry_share": float(geo.mean())}


_BASELINES: dict = {}


def host_defines(h: np.ndarray, cam: dict, mode: str) -> dict[str, str]:
    """The #defines render() specialises the stream program by for ``mode`` (bilinear, no shadows,
    no water, no debug view): a tiny frame drawn, its program's key."""
    R.render(h, None, cam, mode=mode, surface="bilinear", size=(2, 2))
    code = str(S.MODES[mode])
    for key in S._PROGRAMS:
        d = dict(key)
        if d.get("MODE") == code and d.get("SURFACE") == "1" and d.get("DEBUG_VIEW") == "0" \
                and d.get("SHADOWS") == "0" and d.get("WATER") == "false":
            return d
    raise SystemExit(f"no stream program was linked for {mode}")


def baseline_program(rev: str, defines: dict[str, str]):
    """The stream program linked from web/shaders at git revision ``rev`` (a temporary copy of
    every file there), with the current renderer's specialisation ``defines``."""
    import subprocess
    import tempfile

    from server.headless import egl, programs

    key = (rev, tuple(sorted(defines.items())))
    if key in _BASELINES:
        return _BASELINES[key]
    tmp = Path(tempfile.mkdtemp(prefix="heightcast-shaders-"))
    names = subprocess.run(["git", "-C", str(REPO), "ls-tree", "--name-only", f"{rev}:web/shaders/"], check=True,
                           capture_output=True, text=True).stdout.split()
    if "stream.fragment.glsl" not in names:
        raise SystemExit(f"--baseline {rev}: no web/shaders/stream.fragment.glsl at that revision")
    for name in names:
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:web/shaders/{name}"], check=True,
                              capture_output=True, text=True).stdout
        (tmp / name).write_text(text)
    old = programs.SHADER_DIR
    programs.SHADER_DIR = tmp
    try:
        with egl.current():
            _BASELINES[key] = programs.link_program("stream", defines)
            return _BASELINES[key]
    finally:
        programs.SHADER_DIR = old


KINDS = {"node": "1", "page": "2", "chain": "3"}
"""FETCH_KIND codes of _stream_cast.glsl's fetch counting."""
_COUNTING: dict = {}


def breakdown(h: np.ndarray, cam: dict, mode: str, size: tuple[int, int]) -> dict:
    """Mean fetches per pixel by kind (KINDS), all and inside castCut only ("cast_" keys), at
    ``size``: the renderer's program for ``mode`` linked with FETCH_KIND / FETCH_CAST_ONLY."""
    from server.headless import egl, programs

    spec = host_defines(h, cam, mode)
    out: dict = {"size": list(size)}
    for cast in (False, True):
        for name, code in KINDS.items():
            defines = {**spec, "FETCH_KIND": code, "FETCH_CAST_ONLY": "true" if cast else "false"}
            key = tuple(sorted(defines.items()))
            if key not in _COUNTING:
                with egl.current():
                    _COUNTING[key] = programs.link_program("stream", defines)
            prog = _COUNTING[key]
            r = R.render(h, None, cam, mode=mode, surface="bilinear", size=size, program=prog)
            out[("cast_" if cast else "") + name] = float(r.fetches.mean())
    out["all"] = out["node"] + out["page"] + out["chain"]
    out["cast_all"] = out["cast_node"] + out["cast_page"] + out["cast_chain"]
    return out


def run(size: tuple[int, int], fetch_size: tuple[int, int] | None, repeats: int = 3,
        only: list[str] | None = None, baseline: str | None = None,
        breakdown_size: tuple[int, int] | None = (320, 180)) -> dict:
    from server.headless import egl

    ctx = egl.context()
    records = []
    base_records = []
    for name, h in maps().items():
        if only and name not in only:
            continue
        n = max(h.shape)
        cam = view(h)
        results = {}
        for mode in MODES:
            if baseline and mode != "classic":
                spec = host_defines(h, cam, mode)
                b = R.render(h, None, cam, mode=mode, surface="bilinear", size=size, repeats=repeats,
                             program=baseline_program(baseline, spec))
                base_records.append({"map": name, "mode": mode, "rev": baseline, "mean_fetches": float(b.fetches.mean()),
                                     "draw_s": b.draw_seconds, "exhausted": int(b.exhausted.sum())})
                print(f"{name:24s} {mode:8s} mean {base_records[-1]['mean_fetches']:8.1f} fetches/px  "
                      f"draw {b.draw_seconds:6.2f} s  (baseline {baseline})", flush=True)
            t0 = time.perf_counter()
            r = R.render(h, None, cam, mode=mode, surface="bilinear", size=size, repeats=repeats)
            fr = R.render(h, None, cam, mode=mode, surface="bilinear", size=fetch_size) if fetch_size else r
            results[mode] = r
            rec = {"map": name, "n": n, "mode": mode, "size": list(size),
                   "fetch_size": list(fetch_size or size),
                   "mean_fetches": float(fr.fetches.mean()), "max_fetches": int(fr.fetches.max()),
                   "mean_fetches_hit": float(fr.fetches[fr.hit].mean()) if fr.hit.any() else 0.0,
                   "exhausted": int(fr.exhausted.sum()), "hit_share": float(r.hit.mean()),
                   "draw_s": r.draw_seconds, "total_s": r.seconds, "wall_s": time.perf_counter() - t0}
            if breakdown_size:
                rec["breakdown"] = breakdown(h, cam, mode, breakdown_size)
            records.append(rec)
            print(f"{name:24s} {mode:8s} mean {rec['mean_fetches']:8.1f} max {rec['max_fetches']:6d} fetches/px  "
                  f"draw {rec['draw_s']:6.2f} s  exhausted {rec['exhausted']}", flush=True)
            if breakdown_size:
                b = rec["breakdown"]
                print(f"{'':24s} {'':8s} by kind at {b['size'][0]}x{b['size'][1]}: node {b['node']:.1f} page {b['page']:.1f} "
                      f"chain {b['chain']:.1f}; in castCut node {b['cast_node']:.1f} page {b['cast_page']:.1f} "
                      f"chain {b['cast_chain']:.1f}", flush=True)
            write_png(r.image, FRAMES / f"render_{name}_{mode}.png")
        cmp = differs(results["classic"], results["maxmip"])
        for rec in records:
            if rec["map"] == name and rec["mode"] == "classic":
                rec.update({"classic_differs_" + k: v for k, v in cmp.items()})
        print(f"{name:24s} classic differs from exact on {100 * cmp['image_share']:.1f}% of pixels (image), "
              f"{100 * cmp['geometry_share']:.1f}% (hit/miss or > 0.5 texel)", flush=True)

    goals = []
    by = {(r["map"], r["mode"]): r for r in records}
    for name, need in (("fractal_crop_1201", 5.0), ("fractal_4096", 20.0)):
        if (name, "dda") in by:
            dda, mm = by[(name, "dda")], by[(name, "maxmip")]
            ratio = dda["mean_fetches"] / mm["mean_fetches"]
            bound = 4 * math.log2(mm["n"])
            goals.append({"map": name, "dda_over_maxmip_fetches": ratio, "goal_ratio": need, "ratio_met": ratio >= need,
                          "maxmip_mean_fetches": mm["mean_fetches"], "bound_4log2N": bound,
                          "bound_met": mm["mean_fetches"] < bound,
                          "dda_over_maxmip_draw_time": dda["draw_s"] / mm["draw_s"],
                          # "frame time falls in proportion": the draw-time ratio against the same goal
                          "draw_time_ratio_met": dda["draw_s"] / mm["draw_s"] >= need})
    for rec in records:
        if rec["mode"] == "maxmip" and rec["map"] not in ("fractal_crop_1201", "fractal_4096"):
            dda = by[(rec["map"], "dda")]
            goals.append({"map": rec["map"], "dda_over_maxmip_fetches": dda["mean_fetches"] / rec["mean_fetches"],
                          "maxmip_mean_fetches": rec["mean_fetches"], "bound_4log2N": 4 * math.log2(rec["n"]),
                          "dda_over_maxmip_draw_time": dda["draw_s"] / rec["draw_s"],
                          "bound_met": rec["mean_fetches"] < 4 * math.log2(rec["n"])})
    return {"gl_renderer": ctx.renderer, "gl_version": ctx.version, "surface": "bilinear", "shadows": "none",
            "draw_repeats": repeats, "command": " ".join(sys.argv),
            "records": records, "goals": goals, "baseline": base_records}


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["map"] for r in report["records"]))
    by = {(r["map"], r["mode"]): r for r in report["records"]}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(len(names))
    for i, mode in enumerate(MODES):
        axes[0].bar(x + (i - 1) * 0.27, [by[(n, mode)]["mean_fetches"] for n in names], 0.27, label=mode)
        axes[1].bar(x + (i - 1) * 0.27, [by[(n, mode)]["draw_s"] for n in names], 0.27, label=mode)
    bounds = [4 * math.log2(by[(n, "maxmip")]["n"]) for n in names]
    axes[0].scatter(x + 0.27, bounds, marker="_", s=400, color="k", label="4 log2 N")
    for ax, title in ((axes[0], "mean texel fetches per pixel"), (axes[1], "draw time per frame (s)")):
        ax.set_xticks(x, [n.replace("_", "\n", 1) for n in names], fontsize=8)
        ax.set_yscale("log")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.suptitle(f"heightcast ray caster, bilinear, {report['records'][0]['size'][0]}x{report['records'][0]['size'][1]}, "
                 f"{report['gl_renderer']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parse = lambda s: tuple(int(v) for v in s.lower().split("x"))  # noqa: E731
    ap.add_argument("--size", type=parse, default=(1280, 720))
    ap.add_argument("--fetch-size", type=parse, default=None)
    ap.add_argument("--repeats", type=int, default=3, help="draws per frame; the fastest is reported")
    ap.add_argument("--maps", default=None, help="comma-separated subset of the map names")
    ap.add_argument("--baseline", default=None, help="git revision whose stream shader is drawn alongside")
    ap.add_argument("--breakdown", type=parse, default=(320, 180),
                    help="size of the fetch breakdown renders (WxH; 0 skips them)")
    args = ap.parse_args()
    FRAMES.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = run(args.size, args.fetch_size, args.repeats, args.maps.split(",") if args.maps else None, args.baseline,
                 args.breakdown if all(args.breakdown) else None)
    report["bench_wall_s"] = time.perf_counter() - t0
    (RESULTS / "render.json").write_text(json.dumps(report, indent=1))
    plot(report, RESULTS / "render.png")
    for g in report["goals"]:
        print(json.dumps(g))
    print(f"wrote {RESULTS / 'render.json'} and render.png in {report['bench_wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
