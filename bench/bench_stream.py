"""Benchmark: streaming the tile pyramid (issue 13, "Show it"; docs/streaming.md) headless (`make bench`).

Two sets: the 32,768^2-post synthetic set (``python -m ingest.synthetic --side 32768 --out
/tmp/syn32k``, ~400 s on the shared 2-core box; given with --syn32k, generated there with
``--executor processes`` when missing) and a real DEM, San Francisco North (30 m posts, ingested
here with ``heightcast ingest ../shared/data/usgsdem/San_Fran_North.dem --out DIR``). Views: the
viewer's default fitted view (camera.ts defaultView + fitView, computed by the viewer's own
TypeScript in tests/render/stream_views.mjs and carried as the URL hash's v= value) and a low
oblique one. Every number comes from ``heightcast render TILESET --view=... --budget-mb N --sse PX
--json --dump`` (the headless host: server/headless/stream select + stream_render) or from
``heightcast render`` without --view (one zoom as an array: render()'s one-level cut through the same
stream program; the single-texture program until this session), in subprocesses, as a user runs them.

(a) GPU bytes resident (--json resident_bytes: pages x 611,668 B of heights + max chain + colour)
    against the budget, 16..192 MiB, both views, both sets.
(b) Tiles and bytes (height + colour PNG files as served) fetched for the default view at 192 MiB
    against loading the whole max zoom, and against the retired single-texture viewer's rule (every
    tile of the finest zoom whose mosaic fits 8192^2 texels: dataset.ts zoomPlan, deleted in this
    session; MAX_TEXELS below keeps it for the comparison); the ratio must be >= 10 on the 32k set.
(c) Mean texel + node-table fetches per pixel (the dump's ``fetches``; view rays, maxmip, bilinear)
    of the default view and of a low view (z17 nearest) against log2 of the side, synthetic sets 1,024^2..32,768^2 (seed 1): for
    each, exactly the pages the view selects are written (ingest.synthetic tiles mode, from the
    virtual set's selection; same bytes as the whole set's tiles) and rendered; a least-squares
    line a + b log2 N with its residuals; beside it the one-zoom array path (``single_*``: the whole
    max zoom as render()'s one-level cut) where the headless host takes the set (side <= 4,096:
    server/headless/inputs MAX_SIDE), same camera.
(d) San Francisco North at one zoom (z13, 768^2): the stream path at sse 1 px and the one-zoom
    array render of the same camera (``single_*``; the streaming frame's camera moved into the array
    frame, heights by the same scale through the camera's exaggeration), once with the half-texel
    move written for the retired single texture (its sample j stood at x = j; render()'s array cut
    now puts it at x = j + 1/2 as the stream does) and once with the camera NOT moved; per pixel: hits,
    hit-position error (frame units: max-zoom texels), RGB difference, zoom of the streamed hit.
(e) Browser time from the TileJSON to the first and the converged frame, loopback, Chromium with
    SwiftShader (tests/browser/stream_timing.mjs; the default budget, each set's default view at the
    browser tests' 610 x 420 canvas); --no-browser leaves it out.

Timings on this machine's GL are llvmpipe's (GL_RENDERER recorded): indicative only; the fetch
counts, bytes and pixel differences do not depend on the GL. Writes bench/results/stream.json and
bench/results/stream.png (frames and dumps in bench/results/tmp/stream/).

    .venv/bin/python bench/bench_stream.py [--syn32k /tmp/syn32k] [--size 1280x720] [--fetch-size 640x360]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ingest import synthetic as SYN  # noqa: E402
from ingest.cli_options import image_size  # noqa: E402
from ingest.tiles import ground_resolution, mercator_to_lonlat, tile_bounds  # noqa: E402
from ingest.tileset import TileSet  # noqa: E402
from server.headless.inputs import MAX_SIDE  # noqa: E402
from server.headless.stream import MIB, bytes_per_page, parse_view, select  # noqa: E402
from server.headless.stream.quadtree import pyramid_from_tilejson  # noqa: E402

RESULTS = REPO / "bench" / "results"
WORK = RESULTS / "tmp" / "stream"
SF_DEM = REPO.parent / "shared" / "data" / "usgsdem" / "San_Fran_North.dem"
BUDGETS = (16, 32, 64, 128, 192)
SIDES = (1024, 2048, 4096, 8192, 16384, 32768)
MAX_TEXELS = 8192           # the retired single-texture viewer's rule (dataset.ts zoomPlan, deleted in this session): the finest zoom whose mosaic fits 8192^2
ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
HEIGHTCAST = [sys.executable, "-m", "server.cli"]


def sh(args: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    p = subprocess.run(args, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({p.returncode}): {p.stderr.strip()[-2000:]}")
    return p


# ---- views ------------------------------------------------------------------------------------

def default_views(tilejson: dict, lo: float, hi: float, sizes: list[tuple[int, int]]) -> list[str]:
    """The viewer's default fitted view of a set for each canvas size, as v= values (its TypeScript)."""
    payload = {"tilejson": tilejson, "min": lo, "max": hi, "sizes": [list(s) for s in sizes]}
    p = subprocess.run(["node", str(REPO / "tests" / "render" / "stream_views.mjs")], input=json.dumps(payload),
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        raise SystemExit(f"stream_views.mjs failed: {p.stderr.strip()[-2000:]}")
    return [v["v"] for v in json.loads(p.stdout)["views"]]


def low_view(tilejson: dict, height_m: float, distance_m: float) -> str:
    """A low oblique view: eye ``distance_m`` from a point ``height_m`` up over the set's centre,
    10 degrees down, looking north-east (v= azimuth -135: the eye to the south-west)."""
    w, s, e, n = tilejson["bounds"]
    return f"{(w + e) / 2:.7f},{(s + n) / 2:.7f},{height_m:g},{distance_m:g},-135,10,50"


def stream_render(folder: Path, view: str, name: str, size: tuple[int, int], budget_mb: float, sse: float = 1.0,
                  dump: bool = False) -> tuple[dict, dict | None]:
    """``heightcast render FOLDER --view=V --budget-mb B --sse S --json [--dump]`` -> (summary, dump)."""
    WORK.mkdir(parents=True, exist_ok=True)
    out, npz = WORK / f"{name}.png", WORK / f"{name}.npz"
    args = [*HEIGHTCAST, "render", str(folder), f"--view={view}", "--budget-mb", f"{budget_mb:g}", "--sse", f"{sse:g}",
            "--json", "--size", f"{size[0]}x{size[1]}", "--out", str(out)]
    if dump:
        args += ["--dump", str(npz)]
    t0 = time.perf_counter()
    s = json.loads(sh(args).stdout)
    s["wall_seconds"] = time.perf_counter() - t0
    return s, (dict(np.load(npz)) if dump else None)


# ---- one zoom as an array (once the single texture): the same camera -------------------------

def single_texture_camera(ts: TileSet, zoom: int, cam: dict, shift: bool = True) -> dict:
    """A streaming-frame camera (``Selection.camera_json``: max-zoom texels, samples at texel
    centres, y north from the window's south edge) in the frame of the one-zoom array of
    ``zoom`` (``server.headless.inputs.load_input``: the zoom's whole tiles, row 0 south; the shift
    assumes the retired single texture's sample j at x = j, render() now draws it at j + 1/2), with the exaggeration that gives heights the same scale: a similarity (scale 1/s, s =
    2^(maxzoom - zoom), then a translation), so eye, target and fovy carry over. ``shift=False``
    keeps the streaming frame's numbers as they are but for the scale (the half-texel shift)."""
    p = pyramid_from_tilejson(ts.tilejson)
    s = float(1 << (p.maxzoom - zoom))
    x0, y0, _, y1 = ts.tile_range(zoom)
    rows = (y1 - y0 + 1) * p.tile_size
    win = p.win
    half = 0.5 if shift else 0.0

    def move(q):
        gx = (win.px0 + q[0]) / s                   # global pixel coordinate at `zoom` (sample j's centre: j + 1/2)
        gy = (win.py0 + win.height - q[1]) / s      # rows from the north
        return [gx - half - x0 * p.tile_size, rows - (gy - half - y0 * p.tile_size), q[2] / s]

    out = dict(cam, eye=move(cam["eye"]), target=move(cam["target"]))
    # single heights: metres * k / ground (load_input); wanted: metres / (metres_per_texel * s)
    out["exaggeration"] = single_ground(ts, zoom) / (p.metres_per_texel * s)
    return out


def single_ground(ts: TileSet, zoom: int) -> float:
    """load_input's ground metres per texel of the zoom's mosaic (at the mosaic's central latitude)."""
    x0, y0, x1, y1 = ts.tile_range(zoom)
    nw, se = tile_bounds(zoom, x0, y0), tile_bounds(zoom, x1, y1)
    _, lat = mercator_to_lonlat(0.5 * (nw.xmin + se.xmax), 0.5 * (se.ymin + nw.ymax))
    return ground_resolution(zoom, float(lat))


def single_to_frame(ts: TileSet, zoom: int, q: np.ndarray, shift: bool = True) -> np.ndarray:
    """Points (..., 3) of the single texture's frame back in the streaming frame (the inverse of
    ``single_texture_camera``'s map)."""
    p = pyramid_from_tilejson(ts.tilejson)
    s = float(1 << (p.maxzoom - zoom))
    x0, y0, _, y1 = ts.tile_range(zoom)
    rows = (y1 - y0 + 1) * p.tile_size
    half = 0.5 if shift else 0.0
    gx = q[..., 0] + half + x0 * p.tile_size
    gy = rows - q[..., 1] + half + y0 * p.tile_size
    return np.stack([gx * s - p.win.px0, p.win.py0 + p.win.height - gy * s, q[..., 2] * s], axis=-1)


def single_render(folder: Path, camera: dict, name: str, size: tuple[int, int], zoom: int) -> tuple[dict, dict]:
    WORK.mkdir(parents=True, exist_ok=True)
    cam, out, npz = WORK / f"{name}.camera.json", WORK / f"{name}.png", WORK / f"{name}.npz"
    cam.write_text(json.dumps(camera))
    t0 = time.perf_counter()
    p = sh([*HEIGHTCAST, "render", str(folder), "--camera", str(cam), "--zoom", str(zoom), "--size",
            f"{size[0]}x{size[1]}", "--out", str(out), "--dump", str(npz)])
    return {"wall_seconds": time.perf_counter() - t0, "stdout": p.stdout.strip()}, dict(np.load(npz))


def finest_fitting_zoom(ts: TileSet) -> int:
    for z in range(ts.maxzoom, ts.minzoom - 1, -1):
        x0, y0, x1, y1 = ts.tile_range(z)
        if (x1 - x0 + 1) * 256 <= MAX_TEXELS and (y1 - y0 + 1) * 256 <= MAX_TEXELS:
            return z
    return ts.minzoom


def void_near(ts: TileSet, zoom: int, q: np.ndarray, r: int) -> np.ndarray:
    """For frame points ``q`` (n, 3): is a void sample of ``zoom``'s mosaic within ``r`` texels?"""
    p = pyramid_from_tilejson(ts.tilejson)
    h = ts.mosaic(zoom)[0]
    void = ~np.isfinite(h)
    grown = void.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            grown |= np.roll(np.roll(void, dy, 0), dx, 1)
    s = float(1 << (p.maxzoom - zoom))
    x0, y0, _, _ = ts.tile_range(zoom)
    col = np.floor((p.win.px0 + q[:, 0]) / s - x0 * p.tile_size).astype(int)
    row = np.floor((p.win.py0 + p.win.height - q[:, 1]) / s - y0 * p.tile_size).astype(int)
    ok = (col >= 0) & (row >= 0) & (col < h.shape[1]) & (row < h.shape[0])
    out = np.ones(len(q), bool)     # outside the mosaic: beyond the data
    out[ok] = grown[row[ok], col[ok]]
    return out


def image_of(png: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB")).astype(np.int16)


def tile_bytes(folder: Path, keys) -> int:
    """Bytes of the height and colour PNG files of ``keys`` ((z, x, y)) in a tile set folder (what
    the server sends for them, headers aside)."""
    n = 0
    for z, x, y in keys:
        for d in ("height", "color"):
            f = folder / d / str(z) / str(x) / f"{y}.png"
            if f.is_file():
                n += f.stat().st_size
    return n


def zoom_tiles(ts: TileSet, z: int) -> list[tuple[int, int, int]]:
    x0, y0, x1, y1 = ts.tile_range(z)
    return [(z, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]


def keys_of(resident) -> list[tuple[int, int, int]]:
    return [tuple(int(t) for t in k.split("/")) for k in resident]


# ---- the sets -----------------------------------------------------------------------------------

def syn32k(path: Path) -> Path:
    if not (path / "tilejson.json").is_file():
        print(f"generating the 32,768^2 set: python -m ingest.synthetic --side 32768 --out {path} --executor processes")
        sh([sys.executable, "-m", "ingest.synthetic", "--side", "32768", "--out", str(path), "--executor", "processes"],
           timeout=3600)
    return path


def sf_north() -> Path:
    out = WORK / "sf_north"
    if not (out / "tilejson.json").is_file():
        if out.exists():
            shutil.rmtree(out)
        sh([*HEIGHTCAST, "ingest", str(SF_DEM), "--out", str(out)])
    return out


# ---- (a), (b) -------------------------------------------------------------------------------------

def residency(name: str, folder: Path, size: tuple[int, int], low: tuple[float, float]) -> dict:
    ts = TileSet(folder)
    views = {"default": default_views(ts.tilejson, ts.metadata["min"], ts.metadata["max"], [size])[0],
             "low_oblique": low_view(ts.tilejson, *low)}
    rows = []
    for vname, v in views.items():
        for b in BUDGETS:
            s, _ = stream_render(folder, v, f"{name}_{vname}_{b}", size, b)
            rows.append({"view": vname, "budget_mb": b, "budget_bytes": b * MIB, "resident_bytes": s["resident_bytes"],
                         "within_budget": s["resident_bytes"] <= b * MIB, "pages": s["pages"], "drawn": s["drawn"],
                         "wanted": s["wanted"], "complete": s["complete"], "fetched": s["fetched"], "zooms": s["zooms"],
                         "mean_fetches": s["mean_fetches"], "render_seconds": s["render_seconds"],
                         "select_seconds": s["select_seconds"]})
            print(f"  {name} {vname} {b:3d} MiB: {s['resident_bytes'] / MIB:6.1f} MiB resident, {s['pages']} pages "
                  f"({s['drawn']} drawn of {s['wanted']} wanted, zooms {s['zooms']}, complete {s['complete']})")
    # (b) the default view at the default budget: every page it fetched is resident (nothing evicted)
    sel = select(ts, parse_view(views["default"]), *size, budget_mb=192)
    assert sel.fetched == sel.pages, (sel.fetched, sel.pages)   # so the resident keys are the fetched ones
    fetched = keys_of(sel.resident)
    fine = zoom_tiles(ts, ts.maxzoom)
    z_today = finest_fitting_zoom(ts)
    today = zoom_tiles(ts, z_today)
    got = tile_bytes(folder, fetched)
    dl = {"view": views["default"], "budget_mb": 192, "size": list(size), "tiles_fetched": len(fetched),
          "bytes_fetched": got, "fine_zoom": ts.maxzoom, "fine_tiles": len(fine), "fine_bytes": tile_bytes(folder, fine),
          "today_zoom": z_today, "today_tiles": len(today), "today_bytes": tile_bytes(folder, today),
          "zooms_fetched": sorted({k[0] for k in fetched})}
    dl["ratio_tiles_fine"] = dl["fine_tiles"] / dl["tiles_fetched"]
    dl["ratio_bytes_fine"] = dl["fine_bytes"] / got
    dl["ratio_bytes_today"] = dl["today_bytes"] / got
    print(f"  {name} default view: {len(fetched)} tiles, {got / 1e6:.2f} MB fetched; whole z{ts.maxzoom}: "
          f"{len(fine)} tiles, {dl['fine_bytes'] / 1e6:.1f} MB ({dl['ratio_bytes_fine']:.0f}x bytes); "
          f"today's z{z_today}: {len(today)} tiles, {dl['today_bytes'] / 1e6:.1f} MB ({dl['ratio_bytes_today']:.1f}x)")
    return {"folder": str(folder), "views": views, "size": list(size), "residency": rows, "download": dl,
            "page_bytes": bytes_per_page(256)}


# ---- (c) fetches per pixel against log2 N ---------------------------------------------------------

def fetches_vs_side(size: tuple[int, int]) -> dict:
    """(c): sets of side 1,024..32,768 over one terrain (the 32,768^2 set's function, seed 1:
    ``ingest.synthetic.window`` squares whose north-west tile is the big set's centre tile, and the
    big set itself), two views each: the set's default fitted view, and one low view fixed on the
    ground (800 m from a point at the big set's height bound over the smallest set's centre, 15
    degrees down, the eye to the north-west: z17 nearest, the same terrain in every set)."""
    big = SYN.make_terrain(SIDES[-1], seed=1)
    cx, cy = big.x0 + big.tiles // 2, big.y0 + big.tiles // 2
    small = SYN.window(big, cx, cy, SIDES[0] // 256)
    w, so, e, n = small.bounds
    lo, hi = SYN.height_bounds(big)
    low = f"{(w + e) / 2:.7f},{(so + n) / 2:.7f},{hi:.0f},800,135,15,50"
    rows = {"default": [], "low": []}
    for side in SIDES:
        terrain = big if side == big.side else SYN.window(big, cx, cy, side // 256)
        v_set = SYN.VirtualSet(terrain, f"syn{side}")
        md = v_set.metadata
        views = {"default": default_views(v_set.tilejson, md["min"], md["max"], [size])[0], "low": low}
        sels = {k: select(v_set, parse_view(v), *size, budget_mb=192) for k, v in views.items()}
        sub = WORK / f"syn{side}_view"
        if sub.exists():
            shutil.rmtree(sub)
        need = set().union(*(keys_of(sel.resident) for sel in sels.values()))
        SYN.write_synthetic(sub, terrain=terrain, tiles=SYN.with_ancestors(need, terrain.minzoom))
        whole = WORK / f"syn{side}_window_z17"
        if side <= MAX_SIDE and not (whole / "tilejson.json").is_file():
            SYN.write_synthetic(whole, terrain=terrain, zooms=[17])
        for k, v in views.items():
            sel = sels[k]
            s, d = stream_render(sub, v, f"fetch_{k}_{side}", size, 192, dump=True)
            assert s["drawn"] == len(sel.drawn), (s, sel.summary())   # the subset selects what the whole set would
            f, hit = d["fetches"].astype(np.float64), d["hit"].astype(bool)
            row = {"side": side, "log2_side": math.log2(side), "view": v, "pages": s["pages"], "zooms": s["zooms"],
                   "minzoom": terrain.minzoom, "mean_fetches": float(f.mean()),
                   "mean_fetches_hits": float(f[hit].mean()), "hit_share": float(hit.mean()),
                   "render_seconds": s["render_seconds"]}
            if side <= MAX_SIDE:     # today's headless single texture (up to 4,096^2): the whole max zoom, same camera
                ts = TileSet(whole)
                _, e2 = single_render(whole, single_texture_camera(ts, 17, sel.camera_json()), f"fetch_{k}_{side}_single",
                                      size, 17)
                fe, he = e2["fetches"].astype(np.float64), e2["hit"].astype(bool)
                row.update(single_mean_fetches=float(fe.mean()), single_mean_fetches_hits=float(fe[he].mean()),
                           single_hit_share=float(he.mean()))
            rows[k].append(row)
            print(f"  {k:7s} side {side:5d}: {row['mean_fetches']:6.1f} fetches/pixel ({row['mean_fetches_hits']:.1f} on "
                  f"hits), {s['pages']} pages, zooms {s['zooms']}" +
                  (f"; single texture {row['single_mean_fetches']:.1f} ({row['single_mean_fetches_hits']:.1f} on hits)"
                   if "single_mean_fetches" in row else ""))
    out = {"size": list(size), "views": {}}
    for k, rs in rows.items():
        x = np.array([r["log2_side"] for r in rs])
        fit = {"fit_hits": line_fit(x, np.array([r["mean_fetches_hits"] for r in rs])),
               "fit_all_pixels": line_fit(x, np.array([r["mean_fetches"] for r in rs]))}
        single = [r for r in rs if "single_mean_fetches_hits" in r]
        if len(single) >= 2:
            fit["single_fit_hits"] = line_fit(np.array([r["log2_side"] for r in single]),
                                              np.array([r["single_mean_fetches_hits"] for r in single]))
        out["views"][k] = {"rows": rs, **fit}
    out["note"] = ("sse 1 px, 192 MiB, maxmip, bilinear, view rays only; fetches: page texels and node-table texels per "
                   "pixel (stream_render's count); mean_fetches over every pixel (sky included), mean_fetches_hits over "
                   "terrain pixels; single_*: today's single texture (headless, up to 4,096^2, the whole z17) with the "
                   "same camera. One terrain (the 32,768^2 set's function): squares of it from its centre tile south-east, "
                   "and the whole. default: each set's fitted view (the cut ~1 texel a pixel, coarser as the set grows); "
                   "low: one view on the ground, native z17 nearest, so rays descend the quadtree from minzoom = 17 - "
                   "log2(side / 256) to z17 over the same terrain")
    return out


def line_fit(x: np.ndarray, y: np.ndarray) -> dict:
    """Least squares y = a + b x, with r^2 and the largest residual."""
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    ss = float(((y - y.mean()) ** 2).sum())
    return {"a": float(a), "b_per_doubling": float(b), "r2": 1.0 - float((resid ** 2).sum()) / ss if ss > 0 else 1.0,
            "max_abs_residual": float(np.abs(resid).max())}


# ---- (d) one zoom as an array vs the stream path ---------------------------------------------------

def pixel_difference(folder: Path, size: tuple[int, int]) -> dict:
    ts = TileSet(folder)
    v = default_views(ts.tilejson, ts.metadata["min"], ts.metadata["max"], [size])[0]
    s, d = stream_render(folder, v, "sf_stream_sse1", size, 192, 1.0, dump=True)
    sel = select(ts, parse_view(v), *size, budget_mb=192, sse=1.0)
    z = finest_fitting_zoom(ts)
    a = image_of(WORK / "sf_stream_sse1.png")
    out = {"view": v, "size": list(size), "stream": {k: s[k] for k in ("pages", "zooms", "hits", "resident_bytes")},
           "single_zoom": z, "cases": {}}
    for shift in (True, False):
        name = "camera_moved_half_texel" if shift else "camera_numbers_unchanged"
        cam = single_texture_camera(ts, z, sel.camera_json(), shift)
        _, e = single_render(folder, cam, f"sf_single_{name}", size, z)
        b = image_of(WORK / f"sf_single_{name}.png")
        hs, he = d["hit"].astype(bool), e["hit"].astype(bool)
        both = hs & he
        ps = d["position"][..., :3].astype(np.float64)
        pe = single_to_frame(ts, z, e["position"][..., :3].astype(np.float64), shift=True)
        err = np.linalg.norm(ps - pe, axis=-1)[both]
        horiz = np.linalg.norm((ps - pe)[..., :2], axis=-1)[both]
        rgb = np.abs(a - b).max(axis=-1)
        fine = both & (d["zoom"] == ts.maxzoom)
        # where the two disagree on a hit: within 2 texels of a void sample (the edge of the valid data)?
        either = (hs != he)
        q = np.where(he[..., None], pe, ps)[either]
        near = void_near(ts, z, q, 2)
        by_zoom = {}
        for zz in sorted(set(np.unique(d["zoom"][both]).tolist())):
            k = (d["zoom"][both] == zz)
            by_zoom[str(zz)] = {"pixels": int(k.sum()), "median": float(np.median(err[k])),
                                "p99": float(np.percentile(err[k], 99))}
        out["cases"][name] = {
            "camera": cam, "pixels": int(hs.size), "stream_hits": int(hs.sum()), "single_hits": int(he.sum()),
            "hit_mismatch": int((hs != he).sum()), "hit_mismatch_share": float((hs != he).mean()),
            "position_error_frame_units": {"median": float(np.median(err)), "p99": float(np.percentile(err, 99)),
                                           "max": float(err.max()), "median_horizontal": float(np.median(horiz))},
            "rgb_max_channel_diff": {"mean": float(rgb.mean()), "share_over_8": float((rgb > 8).mean()),
                                     "share_over_32": float((rgb > 32).mean()), "max": int(rgb.max())},
            "position_error_by_stream_zoom": by_zoom,
            "hit_mismatch_within_2_texels_of_a_void": int(near.sum()),
            "stream_only_hits": int((hs & ~he).sum()), "single_only_hits": int((he & ~hs).sum()),
            "pixels_hit_at_max_zoom": int(fine.sum()),
        }
        c = out["cases"][name]
        print(f"  SF North, {name}: {c['hit_mismatch']} of {c['pixels']} pixels hit in one only, position error median "
              f"{c['position_error_frame_units']['median']:.3f} p99 {c['position_error_frame_units']['p99']:.3f} texels, "
              f"RGB mean {c['rgb_max_channel_diff']['mean']:.2f}, {100 * c['rgb_max_channel_diff']['share_over_8']:.2f} % > 8")
    return out


# ---- (e) the browser ------------------------------------------------------------------------------

BROWSER_CANVAS = (610, 420)   # tests/browser/harness.mjs's viewport less the 290 px catalogue column


def browser_timings(big: Path, sf: Path, runs: int = 2) -> dict:
    """(e): TileJSON -> first frame and -> converged frame in Chromium (tests/browser/stream_timing.mjs)
    at the viewer's default budget, each set's default fitted view at the harness's canvas. The 32k
    set is served as the tiles that view can fetch (tests/stream_big.py; /tmp/syn32k predates
    ranges.json), San Francisco North as ingested."""
    from tests import stream_big   # the repository root is on sys.path (above)

    out = {}
    ts = TileSet(big)
    v32 = default_views(ts.tilejson, ts.metadata["min"], ts.metadata["max"], [BROWSER_CANVAS])[0]
    sub = WORK / "syn32k_default_view"
    if sub.exists():
        shutil.rmtree(sub)
    stream_big.write_view_set(sub, v32, *BROWSER_CANVAS, budget_mb=192)
    tsf = TileSet(sf)
    vsf = default_views(tsf.tilejson, tsf.metadata["min"], tsf.metadata["max"], [BROWSER_CANVAS])[0]
    for name, folder, v in (("synthetic_32768", sub, v32), ("san_francisco_north", sf, vsf)):
        p = subprocess.run(["node", str(REPO / "tests" / "browser" / "stream_timing.mjs"), str(folder), "--view", v,
                            "--budget", "192", "--runs", str(runs)], cwd=REPO, capture_output=True, text=True, timeout=900)
        if p.returncode != 0:
            out[name] = {"error": p.stderr.strip()[-1500:]}
            print(f"  {name}: browser run failed: {p.stderr.strip()[-300:]}")
            continue
        r = json.loads(p.stdout)
        out[name] = r
        for run in r["runs"]:
            print(f"  {name}: first frame {run['firstFrameMs']:.0f} ms, converged {run['convergedMs']:.0f} ms after the "
                  f"TileJSON; {run['tilesFetched']} tiles, {run['bytesDownloaded'] / 1e6:.2f} MB ({r['renderer']})")
    return out


# ---- the plot and the run --------------------------------------------------------------------------

def plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    for (name, res), colour in zip(r["sets"].items(), ("#2a7", "#c63")):
        for vname, style in (("default", "-o"), ("low_oblique", "--s")):
            rows = [x for x in res["residency"] if x["view"] == vname]
            ax.plot([x["budget_mb"] for x in rows], [x["resident_bytes"] / MIB for x in rows], style, color=colour,
                    label=f"{name}, {vname.replace('_', ' ')}")
    ax.plot([0, max(BUDGETS)], [0, max(BUDGETS)], ":", color="#777", label="budget")
    ax.set_xlabel("budget (MiB)")
    ax.set_ylabel("GPU bytes resident (MiB)")
    ax.set_title("(a) resident vs budget", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[1]
    names, fetched, fine = [], [], []
    for name, res in r["sets"].items():
        dl = res["download"]
        names.append(name)
        fetched.append(dl["bytes_fetched"] / 1e6)
        fine.append(dl["fine_bytes"] / 1e6)
    xs = np.arange(len(names))
    ax.bar(xs - 0.2, fetched, 0.4, label="default view, streamed", color="#2a7")
    ax.bar(xs + 0.2, fine, 0.4, label="whole max zoom", color="#777")
    for i, name in enumerate(names):
        ax.text(xs[i], max(fetched[i], fine[i]), f"{r['sets'][name]['download']['ratio_bytes_fine']:.3g}x", ha="center",
                va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_xticks(xs, names)
    ax.set_ylabel("MB of height + colour tiles")
    ax.set_title("(b) bytes downloaded", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[2]
    for k, colour in (("low", "#2a7"), ("default", "#36c")):
        c = r["fetches_vs_side"]["views"][k]
        x = [row["log2_side"] for row in c["rows"]]
        ax.plot(x, [row["mean_fetches_hits"] for row in c["rows"]], "-o", color=colour, label=f"streamed, {k} view")
        single = [(row["log2_side"], row["single_mean_fetches_hits"]) for row in c["rows"] if "single_mean_fetches" in row]
        if single:
            ax.plot(*zip(*single), "--s", color=colour, alpha=0.6, label=f"single texture today, {k} view")
        f = c["fit_hits"]
        ax.plot(x, [f["a"] + f["b_per_doubling"] * v for v in x], ":", color=colour,
                label=f"{f['a']:.1f} + {f['b_per_doubling']:.2f} log2 N (r2 {f['r2']:.2f})")
    ax.set_xlabel("log2 side N (posts)")
    ax.set_ylabel("mean fetches per terrain pixel")
    ax.set_title("(c) fetches per pixel vs log2 N, sse 1", fontsize=9)
    ax.legend(fontsize=6)
    d = r["one_texture"]["cases"]
    moved, same = d["camera_moved_half_texel"], d["camera_numbers_unchanged"]
    e = []
    for name, res in r["browser"].get("sets", {}).items():
        if "runs" in res:
            first = np.median([x["firstFrameMs"] for x in res["runs"]]) / 1000
            conv = np.median([x["convergedMs"] for x in res["runs"]]) / 1000
            e.append(f"{name} {first:.1f} s / {conv:.1f} s")
    fig.suptitle(f"streaming headless on {r['gl_renderer']} (timings indicative only). (d) SF North, sse 1 vs the single "
                 f"texture: hit position {moved['position_error_frame_units']['median']:.3f} texel median with the camera "
                 f"moved half a texel, {same['position_error_frame_units']['median']:.3f} without"
                 + (f"\n(e) Chromium/SwiftShader, TileJSON to first / converged frame: {'; '.join(e)}" if e else ""),
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--syn32k", type=Path, default=Path("/tmp/syn32k"),
                    help="the 32,768^2 synthetic set (generated there when missing, ~400 s)")
    ap.add_argument("--size", type=image_size, default=(1280, 720), help="canvas for (a), (b), (d)")
    ap.add_argument("--fetch-size", type=image_size, default=(640, 360), help="canvas for (c)")
    ap.add_argument("--no-browser", action="store_true", help="leave out (e), the Chromium timings")
    ap.add_argument("--replot", action="store_true", help="only redraw stream.png from stream.json")
    a = ap.parse_args(argv)
    if a.replot:
        plot(json.loads((RESULTS / "stream.json").read_text()), RESULTS / "stream.png")
        return 0
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    big, sf = syn32k(a.syn32k), sf_north()
    print("(a, b) residency and downloads")
    sets = {"synthetic_32768": residency("syn32k", big, a.size, (1000.0, 2000.0)),
            "san_francisco_north": residency("sf", sf, a.size, (100.0, 2000.0))}
    print("(c) fetches per pixel")
    fetch = fetches_vs_side(a.fetch_size)
    print("(d) one texture")
    one = pixel_difference(sf, a.size)
    print("(e) browser")
    browser = browser_timings(big, sf) if not a.no_browser else {"measured": False, "why": "--no-browser"}
    gl = json.loads(sh([*HEIGHTCAST, "render", str(sf), f"--view={sets['san_francisco_north']['views']['default']}",
                        "--json", "--size", "8x8", "--out", str(WORK / "gl.png")]).stdout)["gl_renderer"]
    result = {
        "gl_renderer": gl,
        "timings_note": "seconds are this machine's GL (llvmpipe: CPU rasteriser on a shared 2-core box): indicative "
                        "only; fetch counts, bytes and pixel differences do not depend on the GL",
        "sets": sets,
        "ratio_goal_32k": {"goal": ">= 10x fewer bytes than the whole max zoom",
                           "bytes": sets["synthetic_32768"]["download"]["ratio_bytes_fine"],
                           "met": sets["synthetic_32768"]["download"]["ratio_bytes_fine"] >= 10},
        "fetches_vs_side": fetch,
        "one_texture": one,
        "browser": {"sets": browser, "canvas": list(BROWSER_CANVAS),
                    "note": "Debian's Chromium, WebGL2 on SwiftShader (a CPU rasteriser) on the shared 2-core box: "
                            "milliseconds from the TileJSON's arrival to the first frame drawn and to the first "
                            "converged frame (state().stream firstFrameMs / convergedMs); indicative only"},
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
        "load_average_1min_before_after": [load0, os.getloadavg()[0]],
        "seconds": time.perf_counter() - t0,
        "commands": {"bench": ".venv/bin/python bench/bench_stream.py --syn32k /tmp/syn32k",
                     "32k set": "python -m ingest.synthetic --side 32768 --out /tmp/syn32k [--executor processes]",
                     "sf": f"heightcast ingest {SF_DEM} --out {WORK / 'sf_north'}"},
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "stream.json").write_text(json.dumps(result, indent=1))
    plot(result, RESULTS / "stream.png")
    print(f"wrote {RESULTS / 'stream.json'} and stream.png in {result['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
