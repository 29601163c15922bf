"""The Python residency (server/headless/stream) against the TypeScript one (web/src/stream), and
the v= reader against hash.ts: tests/render/stream_cases.mjs runs the TypeScript on the same
cases in a node subprocess (through Vite's module runner) and this compares, exactly, every
update's queue and evictions, the wanted and drawn keys, the resident set and its bytes.

Two levels: **rules** (``run_py(payload, ts)``: Python's Residency on the TypeScript's own camera
and ground scale, so every float the rules use is the same bit for bit: everything must agree
exactly), and **end to end** (``run_py(payload)``: Python parses v= and builds the camera itself;
its sin/cos/tan/log come from the C library, V8's from fdlibm, which differ in the last bit for a
few per cent of arguments, so the camera agrees to ~1e-15 and the cut exactly unless two nodes tie
to the last bit: mirror images in a view straight along an axis).

The set is the 32,768^2-post synthetic set's pyramid (ingest.synthetic's default geometry; only
its TileJSON matters here) and a small real-shaped one; cameras are v= strings near and far,
oblique, top-down, orthographic, from outside the set, small and large budgets, a sequence that
zooms in, out and pans on one Residency (eviction and LRU order), and updates capped per step.
"""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess

import pytest

from ingest.synthetic import make_terrain
from ingest.tileset import make_tilejson
from server.headless.stream import Residency, parse_view, select
from server.headless.stream.budget import MIB, bytes_per_page
from server.headless.stream.hashview import StreamView, js_number
from server.headless.stream.quadtree import pyramid_from_tilejson
from server.headless.stream.view import SceneBox, ViewState, stream_camera
from tests.helpers import REPO, require

SCRIPT = REPO / "tests" / "render" / "stream_cases.mjs"

TERRAIN = make_terrain(32768)
BIG_TJ = make_tilejson("syn32k", TERRAIN.bounds, TERRAIN.minzoom, TERRAIN.maxzoom)
BIG_MD = {"min": 81.06, "max": 1641.75}
W, S, E, N = TERRAIN.bounds
LON, LAT = (W + E) / 2, (S + N) / 2


def v(lon=LON, lat=LAT, h=500.0, dist=20000.0, az=-90.0, el=30.0, fov=45.0) -> str:
    return ",".join(repr(float(t)) for t in (lon, lat, h, dist, az, el, fov))


def run_ts(payload: dict) -> dict:
    require(shutil.which("node") is not None and (REPO / "node_modules" / "vite").is_dir(), "node and npm install")
    p = subprocess.run(["node", str(SCRIPT)], input=json.dumps(payload), capture_output=True, text=True, cwd=REPO,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def _finite(x: float):
    """As stream_cases.mjs writes a number: Infinity as the string (JSON has none)."""
    return x if math.isfinite(x) else ("Infinity" if x > 0 else "-Infinity")


def run_py(payload: dict, ts: dict | None = None) -> dict:
    """What stream_cases.mjs does, with the Python modules; with ``ts`` (its output), on its
    cameras and ground scale (the rules alone)."""
    P = pyramid_from_tilejson(payload["tilejson"])
    if ts is not None:
        assert dataclasses.asdict(P.win) == {"zoom": ts["pyramid"]["win"]["zoom"], "tile_size": ts["pyramid"]["win"]["tileSize"],
                                             **{k: ts["pyramid"]["win"][k] for k in ("px0", "py0", "width", "height")}}
        assert P.metres_per_texel == pytest.approx(ts["pyramid"]["metresPerTexel"], rel=1e-14)
        P = dataclasses.replace(P, metres_per_texel=ts["pyramid"]["metresPerTexel"])
    ranges = payload.get("ranges") or {}
    out = {"cases": []}
    for c in payload["cases"]:
        scale = c["exaggeration"] / P.metres_per_texel
        hr = (payload["min"] * scale, payload["max"] * scale)
        box = SceneBox(P.win.width, P.win.height, hr[0], hr[1])
        r = Residency(P, height_range=hr, budget_mb=c["budgetMB"], sse=c["sse"],
                      max_requests=c.get("maxRequests", math.inf))

        def range_of(key):
            m = ranges.get(key)
            return (m[0] * scale, m[1] * scale) if m else None

        up_front = c.get("rangesUpFront", False)
        if up_front:
            for key in ranges:
                r.set_subtree_range(key, range_of(key))

        steps = []
        for j, s in enumerate(c["steps"]):
            if "frame" in s:
                f = s["frame"]
                vs = ViewState(tuple(f["target"]), f["distance"], f["azimuth"], f["elevation"], f["fovy"], f["projection"])
            else:
                vs = parse_view(s["v"], s.get("ortho", False)).to_frame(P, c["exaggeration"])
            cam = stream_camera(vs, c["width"], c["height"], box, strict=c.get("strict", False))
            if ts is not None:
                t = ts["cases"][len(out["cases"])]["steps"][j]
                cam = dataclasses.replace(cam, eye=tuple(t["eye"]), view_proj=tuple(t["viewProj"]), pixel_scale=t["pixelScale"])
            trace = []
            u = r.update(cam)
            peak = u.resident_bytes + u.pending_bytes
            i = 1
            while i < s.get("updates", 10000) and u.queue:
                trace.append({"queue": [n.key for n in u.queue], "evict": u.evict})
                for n in u.queue:
                    r.landed(n.key, None if up_front else range_of(n.key))
                u = r.update(cam)
                peak = max(peak, u.resident_bytes + u.pending_bytes)
                i += 1
            trace.append({"queue": [n.key for n in u.queue], "evict": u.evict})
            steps.append({"trace": trace, "wanted": [n.key for n in u.wanted], "drawn": [n.key for n in u.drawn],
                          "needed": u.needed, "resident": sorted(r.resident_keys()), "pending": sorted(r.pending_keys()),
                          "residentBytes": u.resident_bytes, "pendingBytes": u.pending_bytes, "peakBytes": peak,
                          "complete": u.complete, "holes": u.holes, "texelPx": [_finite(n.texel_px) for n in u.drawn],
                          "eye": list(cam.eye), "viewProj": list(cam.view_proj), "pixelScale": cam.pixel_scale,
                          "capacity": r.capacity})
        out["cases"].append({"steps": steps})
    return out


def case(steps, budget=192.0, sse=1.0, width=1920, height=1080, exaggeration=1.0, **kw) -> dict:
    return {"budgetMB": budget, "sse": sse, "width": width, "height": height, "exaggeration": exaggeration,
            "steps": steps, **kw}


BIG_CASES = [
    case([{"v": v(dist=60000.0, el=45.0)}]),                                    # the whole set from the south
    case([{"v": v(dist=60000.0, el=45.0)}], budget=64.0, width=1280, height=720),
    case([{"v": v(h=1000.0, dist=2000.0, el=10.0)}], budget=64.0),             # low oblique: budget-bound
    case([{"v": v(dist=30000.0, el=89.5), "ortho": True}], budget=64.0),       # top-down orthographic
    case([{"v": v(lon=W - 0.05, lat=S - 0.05, dist=8000.0, az=45.0, el=20.0)}], budget=48.0),  # from outside
    case([{"v": v(dist=5000.0, el=25.0, az=10.0)}], sse=2.0, strict=True, exaggeration=2.0, width=800, height=600),
    case([{"v": v(dist=40000.0, el=50.0)},                                      # zoom in, out, pan: eviction
          {"v": v(h=800.0, dist=3000.0, el=15.0)},
          {"v": v(dist=40000.0, el=50.0), "updates": 2},
          {"v": v(lon=LON + 0.08, lat=LAT - 0.05, h=800.0, dist=3000.0, el=15.0, az=120.0)},
          {"v": v(lon=LON - 0.1, h=600.0, dist=1500.0, el=5.0, az=-30.0), "updates": 3}],
         budget=24.0, maxRequests=7, width=1024, height=768),
]


@pytest.fixture(scope="module")
def big():
    payload = {"tilejson": BIG_TJ, **BIG_MD, "cases": BIG_CASES, "hashes": HASHES}
    ts = run_ts(payload)
    return payload, ts, run_py(payload, ts)


def _same_steps(ts: dict, py: dict, exact_camera: bool = True) -> None:
    for i, (a, b) in enumerate(zip(ts["cases"], py["cases"], strict=True)):
        for j, (x, y) in enumerate(zip(a["steps"], b["steps"], strict=True)):
            where = f"case {i} step {j}"
            assert y["trace"] == x["trace"], where  # every update's requests and evictions, in order
            for k in ("wanted", "drawn", "needed", "resident", "pending", "residentBytes", "pendingBytes",
                      "peakBytes", "complete", "holes"):
                assert y[k] == x[k], f"{where}: {k}"
            if exact_camera:  # the same inputs: the same floats
                assert (y["eye"], y["viewProj"], y["pixelScale"], y["texelPx"]) == \
                    (x["eye"], x["viewProj"], x["pixelScale"], x["texelPx"]), where
            else:
                assert y["eye"] == pytest.approx(x["eye"], rel=1e-12, abs=1e-9), where
                assert y["viewProj"] == pytest.approx(x["viewProj"], rel=1e-10, abs=1e-12), where
                assert [t for t in y["texelPx"] if isinstance(t, str)] == [t for t in x["texelPx"] if isinstance(t, str)]
                assert [t for t in y["texelPx"] if not isinstance(t, str)] == pytest.approx(
                    [t for t in x["texelPx"] if not isinstance(t, str)], rel=1e-10), where
                assert y["pixelScale"] == pytest.approx(x["pixelScale"], rel=1e-14), where


def test_residency_matches_typescript_on_the_32k_set(big):
    payload, ts, py = big
    assert ts["pyramid"]["win"]["width"] == 32768
    _same_steps(ts, py)
    steps = [s for c in py["cases"] for s in c["steps"]]
    # the cases exercise what they claim: a budget-bound view, evictions, partial convergence
    assert any(s["complete"] for s in steps) and any(not s["complete"] for s in steps)
    assert any(t["evict"] for s in steps for t in s["trace"])
    assert len({len(s["drawn"]) for s in steps}) > 3
    for c, out in zip(payload["cases"], py["cases"]):
        for s in out["steps"]:
            assert s["peakBytes"] <= c["budgetMB"] * MIB  # resident + pending, at every update
            assert not s["holes"]


def test_end_to_end_from_v_strings_matches_typescript_on_the_32k_set(big):
    """Python builds the camera from the v= string itself (C-library sin/cos/tan/log): these
    cameras have no last-bit ties, so the cut is the TypeScript's exactly."""
    payload, ts, _ = big
    _same_steps(ts, run_py(payload), exact_camera=False)


HASHES = [{"v": v()}, {"v": v(az=45.0, el=-10.0), "ortho": True}, {"v": " 1 , 2 ,3,4,5,6,7"},
          {"v": "0x10,37,+500,1e3,.5,5.,90"}, {"v": "-122%2C37%2C500%2C1000%2C0%2C30%2C45"},
          {"v": "-122,37,,1000,-190,30,45"}, {"v": "-122,37,500,1000,270.5,30,179.9"},
          {"v": "-122,37,500,1000,-450,30,1e-3"}, {"v": "-122,37,500,1000,360,89.5,45"},
          # what the viewer ignores: Python raises
          {"v": "1,2,3"}, {"v": "1,2,3,4,5,6,7,8"}, {"v": "-122,37,500,0,0,30,45"}, {"v": "-122,37,500,10,0,30,180"},
          {"v": "-122,37,500,10,0,30,0"}, {"v": "a,37,500,10,0,30,45"}, {"v": "1_0,37,500,10,0,30,45"},
          {"v": "-0x10,37,500,10,0,30,45"}, {"v": "Infinity,37,500,10,0,30,45"}, {"v": "1e400,37,500,10,0,30,45"},
          {"v": "nan,37,500,10,0,30,45"}, {"v": "-122,37,500,-5,0,30,45"}, {"v": ""}, {"v": "\u0661,37,500,10,0,30,45"}]


def test_parse_view_matches_hash_ts(big):
    payload, ts, _ = big
    P = pyramid_from_tilejson(BIG_TJ)
    accepted = 0
    for h, g, f in zip(HASHES, ts["hashes"], ts["frames"], strict=True):
        if g is None:
            with pytest.raises(ValueError, match="view"):
                parse_view(h["v"], h.get("ortho", False))
            continue
        accepted += 1
        sv = parse_view(h["v"], h.get("ortho", False))
        assert (sv.lon, sv.lat, sv.height, sv.distance, sv.azimuth, sv.elevation, sv.fovy, sv.projection) == (
            g["target"]["lon"], g["target"]["lat"], g["target"]["height"], g["distance"], g["azimuth"],
            g["elevation"], g["fovy"], g["projection"]), h
        fv = sv.to_frame(P)
        assert list(fv.target) == pytest.approx(f["target"], rel=1e-12, abs=1e-9), h
        assert fv.distance == pytest.approx(f["distance"], rel=1e-14), h
        assert (fv.azimuth, fv.elevation, fv.fovy, fv.projection) == (f["azimuth"], f["elevation"], f["fovy"], f["projection"])
    assert 5 <= accepted < len(HASHES)


def test_js_number_reads_as_javascript_does():
    assert [js_number(s) for s in ("", " 12 ", "0x1f", "0b11", "0o17", "+.5", "5.", "-1e-3")] == \
        [0, 12, 31, 3, 15, 0.5, 5, -0.001]
    assert all(math.isnan(js_number(s)) for s in ("1_0", "-0x1", "nan", "inf", "1e", "e5", "1,2", "0x", "\u0661", ".e5"))


class _Set:
    """A tile set's two documents (select needs nothing else when the set has no ranges file)."""

    def __init__(self, tj, md):
        self.tilejson, self.metadata = tj, md


@pytest.mark.parametrize("budget", [16.0, 64.0, 192.0])
def test_select_is_the_converged_typescript_cut_and_stays_in_budget(budget):
    views = [v(dist=60000.0, el=45.0), v(h=1000.0, dist=2000.0, el=10.0), v(dist=4000.0, el=60.0, az=200.0)]
    payload = {"tilejson": BIG_TJ, **BIG_MD, "hashes": [],
               "cases": [case([{"v": s}], budget=budget, width=960, height=540) for s in views]}
    ts = run_ts(payload)
    for s, out in zip(views, ts["cases"]):
        sel = select(_Set(BIG_TJ, BIG_MD), parse_view(s), 960, 540, budget_mb=budget)
        t = out["steps"][0]
        assert [f"{z}/{x}/{y}" for z, x, y in sel.drawn] == t["drawn"]
        assert [f"{z}/{x}/{y}" for z, x, y in sel.wanted] == t["wanted"]
        assert sorted(sel.resident) == t["resident"] and sel.resident_bytes == t["residentBytes"]
        assert sel.complete == t["complete"] and not sel.holes
        assert sel.resident_bytes == sel.pages * bytes_per_page(256) <= budget * MIB
        assert sel.fetched >= sel.pages and sel.updates >= 2
    # determinism: the same camera gives the same selection
    a = select(_Set(BIG_TJ, BIG_MD), parse_view(views[1]), 960, 540, budget_mb=budget)
    b = select(_Set(BIG_TJ, BIG_MD), parse_view(views[1]), 960, 540, budget_mb=budget)
    assert (a.drawn, a.resident, a.fetched) == (b.drawn, b.resident, b.fetched)


def test_select_rejects_bad_input_naming_the_value():
    s = _Set(BIG_TJ, BIG_MD)
    view = parse_view(v())
    for kw, msg in (({"budget_mb": 0}, "budget"), ({"budget_mb": float("nan")}, "budget"), ({"sse": -1}, "sse"),
                    ({"budget_mb": 0.1}, "coarsest level")):
        with pytest.raises(ValueError, match=msg):
            select(s, view, 100, 100, **kw)
    with pytest.raises(ValueError, match="0 x 100"):
        select(s, view, 0, 100)
    with pytest.raises(ValueError, match="min/max"):
        select(_Set(BIG_TJ, {}), view, 100, 100)
    assert isinstance(view, StreamView)


@pytest.fixture(scope="module")
def synthetic_set(tmp_path_factory):
    from ingest.synthetic import write_synthetic
    from ingest.tileset import TileSet

    out = tmp_path_factory.mktemp("stream") / "syn2k"
    write_synthetic(out, 2048, seed=7)
    return TileSet(out)


@pytest.mark.slow  # writes a 2,048^2 synthetic set (~5 s)
def test_subtree_ranges_reach_residency_the_same_way_in_both(synthetic_set):
    """A real tile set with ranges.json, given to both sides on landed and all up front (what
    select() does with TileSet.ranges()): the same cuts; the ranges matter, and knowing them up
    front never fetches more than learning them page by page."""
    ts = synthetic_set
    t = ts.metadata
    lon, lat = (ts.bounds[0] + ts.bounds[2]) / 2, (ts.bounds[1] + ts.bounds[3]) / 2
    views = [v(lon, lat, h=t["max"] + 50, dist=600.0, el=3.0), v(lon, lat, h=t["min"], dist=900.0, el=12.0, az=30.0),
             v(lon, lat, h=t["max"], dist=2500.0, el=35.0)]
    ranges = {k: list(r) for k, r in ts.ranges().items()}
    base = {"tilejson": ts.tilejson, "min": t["min"], "max": t["max"], "hashes": []}
    runs = {}
    for name, rg, up in (("plain", {}, False), ("landed", ranges, False), ("upfront", ranges, True)):
        payload = {**base, "ranges": rg,
                   "cases": [case([{"v": s}], budget=32.0, width=1280, height=720, rangesUpFront=up) for s in views]}
        runs[name] = run_ts(payload)
        _same_steps(runs[name], run_py(payload, runs[name]))
    differs = 0
    for i, s in enumerate(views):
        sel = select(ts, parse_view(s), 1280, 720, budget_mb=32.0)
        plain, landed, up = (runs[k]["cases"][i]["steps"][0] for k in ("plain", "landed", "upfront"))
        # end to end: the same pages (these views look straight north, so mirror-image nodes tie
        # to the last bit and may swap places in the order; the sets agree)
        assert sorted(f"{z}/{x}/{y}" for z, x, y in sel.drawn) == sorted(up["drawn"])
        assert sorted(sel.resident) == up["resident"] and sel.resident_bytes == up["residentBytes"]
        assert sel.fetched == sum(len(q["queue"]) for q in up["trace"])
        differs += up["needed"] != plain["needed"]
        assert up["needed"] <= plain["needed"] and landed["needed"] <= plain["needed"]  # tighter boxes: never more nodes
        assert sel.fetched <= sum(len(q["queue"]) for q in landed["trace"])
    assert differs > 0


def test_camera_json_is_the_views_eye_and_target_for_the_headless_renderer():
    from server.headless.camera import parse_camera

    s = _Set(BIG_TJ, BIG_MD)
    for ortho in (False, True):
        sel = select(s, parse_view(v(h=1000.0, dist=5000.0, el=30.0, az=0.0), ortho), 320, 240, budget_mb=32.0)
        cam = parse_camera(sel.camera_json())
        fv = sel.view
        assert cam.projection == fv.projection and list(cam.target) == list(fv.target)
        # the eye is distance away at bearing 90 (hash az 0 = east) and 30 deg up
        d = cam.eye - cam.target
        assert math.hypot(*d) == pytest.approx(fv.distance, rel=1e-12)
        assert d[0] > 0 and abs(d[1]) < 1e-6 * fv.distance and d[2] == pytest.approx(fv.distance * 0.5, rel=1e-12)
        assert list(cam.eye) == list(sel.camera.eye)
        if ortho:
            assert cam.ortho_height * sel.camera.pixel_scale == pytest.approx(240, rel=1e-12)
        else:
            assert cam.fovy_deg == 45.0
