"""Refinement colour pages headless (issue 15 item 2, docs/imagery.md "Refinement selection" and
"Budget"): ``server.headless.stream.imagery.refine_colour``, the budget's L/E split and the
committed fixture the TypeScript port is held to.

Selection (pure geometry, on a 5 x 5-tile window at Zh = 14 with colour to Zc = 16,
tests/render/gen_imagery_fixture.py's set): a close view refines to Zc near the camera and not far
from it; every refined tile is on screen (the clip test) and its parent's texel projected to more than
sse pixels, a drawn Zh node left unrefined is far or has no child on screen; E is respected and the rule
stops at the first refinement that does not fit; the order is deterministic and that of decreasing
projected size; Zc = Zh or E = 0 refines nothing; the bytes stay in the budget.

End to end (GL, 160 x 120, seconds): a one-tile set at Zh = 12 with colour to Zc = 14 (a
checkerboard whose squares are half a height texel, written here with ingest.tileset's
write_tile and a TileJSON color_maxzoom) rendered headless from 30 frame units: with the
refinement pages (zooms 13, 14) the picture's high-frequency energy (mean |RGB difference| of
adjacent pixels) is > 20x that of the same render with E = 0 (the Zh tile is the squares' uniform
mean; measured ~700x on llvmpipe, printed with -s), at the same mean colour; from 400 frame units
no refinement is selected and the picture is that of E = 0, bit for bit; ``heightcast render
--view`` reports the pages, their zooms and bytes (text and --json).
"""
from __future__ import annotations

import json
import math
import os
from types import SimpleNamespace

import pytest

from server.headless.stream import MIB, select
from server.headless.stream.budget import bytes_per_page, colour_layer_bytes, layers_for
from server.headless.stream.imagery import refine_colour, refinement_children, refinement_texel_px, refinement_visible
from server.headless.stream.quadtree import node_key, node_rect, pyramid_from_tilejson
from server.headless.stream.view import ViewState, closest_distance
from tests.helpers import REPO
from tests.render import gen_imagery_fixture as G
from tests.render import render_cases as rc

CLOSE = G.view(700, 600, 40, 120, 30, 20)
SIZE = (640, 480)


def _select(v=CLOSE, size=SIZE, zc=16, budget=192.0, sse=1.0, capacity=None):
    tj = G.tilejson(zc=zc)
    return select(SimpleNamespace(tilejson=tj, metadata=G.METADATA), v, *size, budget_mb=budget, sse=sse,
                  refinement_capacity=capacity)


def _ranges(sel):
    return {node_key(*d): r for d, r in zip(sel.drawn, sel.drawn_ranges)}


def _parent_of(k, zh, sel):
    """The drawn Zh node a refinement tile lies in, and its z-range."""
    z, x, y = k
    d = (zh, x >> (z - zh), y >> (z - zh))
    return d, _ranges(sel)[node_key(*d)]


def test_budget_numbers():
    assert bytes_per_page(256) == 699_048 == 2 * colour_layer_bytes(256)       # docs/imagery.md "Budget"
    assert bytes_per_page(256, colour=False) == 349_524
    assert layers_for(192, 256) == (math.floor(192 * MIB / 699_048), 0) == (288, 0)
    assert layers_for(192, 256, fine=True) == (192, 192)                         # 192 MiB / 1,048,572 B
    assert layers_for(192, 256, fine=True, max_layers=256) == (128, 128)         # L + E <= the device's layers
    assert layers_for(192, 256, colour=False) == (576, 0)
    with pytest.raises(ValueError, match="fine needs colour"):
        layers_for(192, 256, colour=False, fine=True)


def test_close_view_refines_to_zc_near_the_camera_and_not_far():
    sel = _select()
    p = sel.pyramid
    assert p.maxzoom == 14 and sel.colour_maxzoom == 16 and sel.refinement_capacity == 192
    ref = sel.refinement
    assert {z for z, _, _ in ref} == {15, 16}, ref
    eye = sel.camera.eye
    for k in ref:
        # the parent refined into k projected a texel to more than sse: it is near enough
        parent = (k[0] - 1, k[1] >> 1, k[2] >> 1)
        _, zr = _parent_of(k, p.maxzoom, sel)
        assert refinement_texel_px(p, sel.camera, *parent, zr) > 1.0
    # the drawn Zh nodes left unrefined are farther than the refined ones (texel px <= sse)
    refined_zh = {_parent_of(k, p.maxzoom, sel)[0] for k in ref}
    unrefined = [d for d in sel.drawn if d[0] == p.maxzoom and d not in refined_zh]
    assert unrefined, "some drawn Zh node is too far to refine"

    def on_screen(parent, zr):
        return [c for c in refinement_children(p, *parent) if refinement_visible(p, sel.camera, *c, zr)]

    # a drawn Zh node is left unrefined because it is far (texel px <= sse) or none of its children is on screen
    far = [d for d in unrefined if refinement_texel_px(p, sel.camera, *d, _ranges(sel)[node_key(*d)]) <= 1.0]
    off = [d for d in unrefined if d not in far]
    assert far, "some drawn Zh node is too far to refine"
    assert all(not on_screen(d, _ranges(sel)[node_key(*d)]) for d in off), off
    z16 = [k for k in ref if k[0] == 16]
    far16 = max(closest_distance(eye, _box(p, k)) for k in z16)
    far_unrefined = min(closest_distance(eye, _box(p, d)) for d in far)
    assert far16 < far_unrefined
    # every refined tile has all its on-screen in-window siblings too (a refinement adds all of them),
    # and none off screen
    for k in ref:
        parent = (k[0] - 1, k[1] >> 1, k[2] >> 1)
        zr = _parent_of(k, p.maxzoom, sel)[1]
        assert refinement_visible(p, sel.camera, *k, zr)
        assert set(on_screen(parent, zr)) <= set(ref)


def _box(p, k):
    from server.headless.stream.view import Box3

    r = node_rect(p, *k)
    return Box3(r.x0, r.x1, r.y0, r.y1, 0.0, 0.0)


def test_capacity_is_respected_and_the_rule_stops_at_the_first_that_does_not_fit():
    full = _select().refinement
    for cap in (1, 3, 4, 12, 13, 30):
        part = _select(capacity=cap).refinement
        assert len(part) <= cap
        assert part == full[:len(part)]                    # the same order, cut where a group no longer fits
        assert len(part) > cap - 4                         # stopped only because the next 1..4 did not fit
    assert _select(capacity=3).refinement == ()            # the first refinement needs 4 children


def test_order_is_deterministic_and_by_decreasing_projected_size():
    a, b = _select(), _select()
    assert a.refinement == b.refinement and len(set(a.refinement)) == len(a.refinement)
    p, cam = a.pyramid, a.camera
    # the groups are refined in non-increasing parent texel px (their children may be larger than later parents
    # only where ties break by z, y, x)
    pxs = []
    for i in range(0, len(a.refinement), 4):
        k = a.refinement[i]
        parent = (k[0] - 1, k[1] >> 1, k[2] >> 1)
        pxs.append(refinement_texel_px(p, cam, *parent, _parent_of(k, p.maxzoom, a)[1]))
    assert all(x >= y for x, y in zip(pxs, pxs[1:])), pxs
    # orthographic: every texel of a zoom projects alike, so ties break by z, y, x ascending
    o = _select(G.view(640, 640, 30, 90, 0, 90, 45, "orthographic"), (320, 240))
    firsts = [(k[0], k[2] >> 1, k[1] >> 1) for k in o.refinement[::4]]
    z15 = [f for f in firsts if f[0] == 15]
    assert z15 == sorted(z15)


def test_nothing_refined_when_zc_is_zh_or_far_or_no_layers():
    same = _select(zc=14)
    assert same.refinement == () and same.refinement_capacity == 0 and same.colour_maxzoom == 14
    assert _select(capacity=0).refinement == ()
    far = _select(G.view(640, 640, 30, 6000, 0, 40), (320, 240))
    assert far.refinement == () and far.refinement_capacity == 192
    # the height cut does not depend on E
    assert _select(capacity=0).drawn == _select().drawn


def test_bytes_in_budget_and_the_summary():
    sel = _select(budget=64)
    L, E = layers_for(64, 256, fine=True)
    s = sel.summary()
    assert s["refinement"] == len(sel.refinement) <= E and s["refinement_capacity"] == E == 64
    assert s["refinement_bytes"] == len(sel.refinement) * colour_layer_bytes(256)
    assert s["resident_bytes"] == sel.pages * 699_048 + s["refinement_bytes"] <= 64 * MIB
    assert sel.pages <= L and s["refinement_zooms"] == sorted({z for z, _, _ in sel.refinement})


def test_bad_arguments_are_named():
    sel = _select()
    p = sel.pyramid
    with pytest.raises(ValueError, match="color_maxzoom must be an integer 14..20, got 13"):
        refine_colour(p, 13, sel.drawn, sel.camera, 1.0, 4, _ranges(sel))
    with pytest.raises(ValueError, match="capacity must be an integer >= 0, got -1"):
        refine_colour(p, 16, sel.drawn, sel.camera, 1.0, -1, _ranges(sel))
    with pytest.raises(ValueError, match="has no z-range"):
        refine_colour(p, 16, sel.drawn, sel.camera, 1.0, 4, {})
    with pytest.raises(ValueError, match="refinement capacity must be an integer >= 0, got -2"):
        _select(capacity=-2)
    with pytest.raises(ValueError, match="budget must be a positive number of MiB, got 'x'"):
        _select(budget="x")
    tj = dict(G.tilejson(), color_maxzoom=21)
    with pytest.raises(ValueError, match="color_maxzoom must be an integer 14..20"):
        pyramid_from_tilejson(tj)


def test_fixture_is_current():
    """tests/web/fixtures/imagery_selection.json is what the generator writes (rerun it after a change)."""
    committed = json.loads(G.FIXTURE.read_text(encoding="utf-8"))
    assert committed == json.loads(G.text()), "rerun .venv/bin/python tests/render/gen_imagery_fixture.py"
    names = [c["name"] for c in committed["cases"]]
    counts = {c["name"]: len(c["expected"]) for c in committed["cases"]}
    assert counts["far"] == 0 and counts["Zc = Zh"] == 0 and counts["close oblique"] > 0, counts
    assert len(names) == len(set(names))


# ---- end to end: a tile set whose colour is finer than its heights, rendered headless --------------

ZH, ZC = 12, 14
TILE = (ZH, 940, 1630)           # one height tile near Jacksboro, TX


def _write_fine_set(root):
    """One height tile at Zh = 12 (gentle hills, 300..340 m) and colour to Zc = 14: a checkerboard of
    squares 2 Zc texels (half a height texel) wide, box-filtered down (so the Zh+1 tiles still
    show it, 1 texel a square, and the Zh tile is its uniform mean). Written with ingest.tileset's
    write_tile and a TileJSON with color_maxzoom, as ingest --image writes one."""
    import numpy as np

    from ingest.tiles import encode_terrarium, tile_bounds_lonlat
    from ingest.tileset import make_tilejson, write_json, write_tile

    z, x, y = TILE
    b = tile_bounds_lonlat(z, x, y)
    tj = make_tilejson("fine-imagery", (b.xmin, b.ymin, b.xmax, b.ymax), ZH, ZH)
    tj["color_maxzoom"] = ZC
    T = 256
    jj, ii = np.meshgrid(np.arange(T), np.arange(T))
    hills = 320 + 20 * np.sin(jj / 40.0) * np.cos(ii / 33.0)
    write_tile(root, "height", z, x, y, encode_terrarium(hills.astype(np.float32), alpha=False))
    n = 1 << (ZC - ZH)                                        # Zc tiles a side
    big = np.zeros((n * T, n * T, 4), np.uint8)
    r, c = np.meshgrid(np.arange(n * T), np.arange(n * T), indexing="ij")
    q = ((r // 2) + (c // 2)) % 2
    big[..., 0] = np.where(q, 230, 30)
    big[..., 1] = np.where(q, 200, 60)
    big[..., 2] = np.where(q, 40, 160)
    big[..., 3] = 255
    level = big
    for zz in range(ZC, ZH - 1, -1):
        k = 1 << (zz - ZH)
        for ty in range(k):
            for tx in range(k):
                write_tile(root, "color", zz, x * k + tx, y * k + ty, level[ty * T:(ty + 1) * T, tx * T:(tx + 1) * T])
        if zz > ZH:
            v = level.astype(np.uint16)
            level = ((v[0::2, 0::2] + v[0::2, 1::2] + v[1::2, 0::2] + v[1::2, 1::2] + 2) >> 2).astype(np.uint8)
    write_json(root / "tilejson.json", tj)
    write_json(root / "metadata.json", {"name": "fine-imagery", "min": 300.0, "max": 340.0,
                                        "bounds": tj["bounds"], "minzoom": ZH, "maxzoom": ZH,
                                        "colour": {"source": "checkerboard", "maxzoom": ZC}})
    return root


@pytest.fixture(scope="module")
def fine_set(tmp_path_factory):
    return _write_fine_set(tmp_path_factory.mktemp("fine") / "fine-imagery")


W, H = 160, 120
NEAR = ViewState((128.0, 128.0, 10.7), 30.0, 20.0, 35.0, 45.0)     # 30 frame units (Zh texels) from the ground
FAR = ViewState((128.0, 128.0, 10.7), 400.0, 20.0, 35.0, 45.0)     # the whole tile, a Zh texel < 1 pixel


def _render(root, v, capacity=None):
    from server.headless import stream_render as SR
    from ingest.tileset import TileSet

    sel = select(TileSet(root), v, W, H, refinement_capacity=capacity)
    r = SR.render_tileset(root, sel.drawn, sel.camera_json(), surface="bilinear", refinement=sel.refinement,
                          size=(W, H))
    return sel, r


def _high_frequency(r) -> float:
    """Mean |RGB difference| of horizontally and vertically adjacent hit pixels (0..765)."""
    import numpy as np

    img = r.image[..., :3].astype(np.float64)
    dx = np.abs(np.diff(img, axis=1)).sum(-1)[r.hit[:, 1:] & r.hit[:, :-1]]
    dy = np.abs(np.diff(img, axis=0)).sum(-1)[r.hit[1:] & r.hit[:-1]]
    return float(np.concatenate([dx, dy]).mean())


@pytest.mark.gl
def test_close_view_shows_the_imagery_finer_than_the_heights(fine_set):
    import numpy as np

    rc.gl_context_or_skip()
    sel, fine = _render(fine_set, NEAR)
    sel0, coarse = _render(fine_set, NEAR, capacity=0)
    assert sel.drawn == sel0.drawn == ((ZH, TILE[1], TILE[2]),)          # one height page either way
    assert sel0.refinement == () and len(sel.refinement) > 0
    assert {z for z, _, _ in sel.refinement} == {ZH + 1, ZC}
    assert sel.resident_bytes == 699_048 + len(sel.refinement) * colour_layer_bytes(256) <= sel.budget_bytes
    assert fine.hit.all() and coarse.hit.all()
    hf, hf0 = _high_frequency(fine), _high_frequency(coarse)
    print(f"\n# close view {W}x{H}: {len(sel.refinement)} refinement pages (zooms "
          f"{sorted({z for z, _, _ in sel.refinement})}); high-frequency energy {hf:.2f} vs {hf0:.2f} with E = 0: "
          f"ratio {hf / max(hf0, 1e-9):.0f}")
    assert hf > 20 * max(hf0, 1.0), (hf, hf0)       # the checkerboard appears only with the refinement pages
    # the refinement keeps the mean colour (the Zh tile is the box-filtered mean of the Zc squares)
    m, m0 = fine.image[..., :3].reshape(-1, 3).mean(0), coarse.image[..., :3].reshape(-1, 3).mean(0)
    assert np.abs(m - m0).max() < 12, (m, m0)


@pytest.mark.gl
def test_far_view_selects_no_refinement_and_the_picture_is_unchanged(fine_set):
    import numpy as np

    rc.gl_context_or_skip()
    sel, far = _render(fine_set, FAR)
    sel0, far0 = _render(fine_set, FAR, capacity=0)
    assert sel.refinement == () and sel.refinement_capacity == 192 and sel.summary()["refinement"] == 0
    assert sel.resident_bytes == 699_048
    assert far.hit.mean() > 0.25                     # the tile fills a good part of the picture
    assert np.array_equal(far.image, far0.image)


@pytest.mark.gl
def test_cli_reports_the_refinement_pages(fine_set, tmp_path):
    import subprocess
    import sys

    from ingest.tiles import tile_bounds_lonlat

    rc.gl_context_or_skip()
    b = tile_bounds_lonlat(*TILE)
    view = f"{(b.xmin + b.xmax) / 2!r},{(b.ymin + b.ymax) / 2!r},320,1000,20,35,45"
    cmd = [sys.executable, "-m", "server.cli", "render", str(fine_set), f"--view={view}", "--size", "64x48",
           "--out", str(tmp_path / "f.png")]
    env = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
    text = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert text.returncode == 0, text.stderr
    js = subprocess.run(cmd + ["--json"], capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert js.returncode == 0, js.stderr
    s = json.loads(js.stdout)
    assert s["colour_maxzoom"] == ZC and s["refinement"] > 0 and s["refinement_capacity"] == 192
    assert s["refinement_bytes"] == s["refinement"] * 349_524
    assert s["resident_bytes"] == s["pages"] * 699_048 + s["refinement_bytes"] <= s["budget_bytes"]
    assert f"{s['refinement']} refinement colour pages of 192 (zooms {s['refinement_zooms']}" in text.stdout, text.stdout
    # --imagery off (the viewer's ?imagery=0): no refinement layers, the whole budget for pages, the
    # picture the E = 0 one; without --view it is refused like the other streaming options
    off = subprocess.run(cmd + ["--json", "--imagery", "off"], capture_output=True, text=True, env=env, cwd=REPO,
                         timeout=120)
    assert off.returncode == 0, off.stderr
    o = json.loads(off.stdout)
    assert o["refinement"] == 0 and o["refinement_capacity"] == 0 and o["refinement_bytes"] == 0
    assert o["budget_bytes"] == s["budget_bytes"] and o["pages"] == s["pages"]
    alone = subprocess.run([sys.executable, "-m", "server.cli", "render", str(fine_set), "--imagery", "off",
                            "--out", str(tmp_path / "g.png")], capture_output=True, text=True, env=env, cwd=REPO,
                           timeout=120)
    assert alone.returncode == 2 and "--imagery" in alone.stderr and "need --view" in alone.stderr, alone.stderr
