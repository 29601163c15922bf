"""Refinement colour pages headless (issue 15 item 2, docs/imagery.md "Refinement selection" and
"Budget"): ``server.headless.stream.imagery.refine_colour``, the budget's L/E split and the
committed fixture the TypeScript port is held to.

Selection (pure geometry, on a 5 x 5-tile window at Zh = 14 with colour to Zc = 16,
tests/render/gen_imagery_fixture.py's set): a close view refines to Zc near the camera and not far
from it; every refined tile's texel projected to more than sse pixels; E is respected and the rule
stops at the first refinement that does not fit; the order is deterministic and that of decreasing
projected size; Zc = Zh or E = 0 refines nothing; the bytes stay in the budget.
"""
from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from server.headless.stream import MIB, select
from server.headless.stream.budget import bytes_per_page, colour_layer_bytes, layers_for
from server.headless.stream.imagery import refine_colour, refinement_children, refinement_texel_px
from server.headless.stream.quadtree import node_key, node_rect, pyramid_from_tilejson
from server.headless.stream.view import closest_distance
from tests.render import gen_imagery_fixture as G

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
    for d in unrefined:
        assert refinement_texel_px(p, sel.camera, *d, _ranges(sel)[node_key(*d)]) <= 1.0
    z16 = [k for k in ref if k[0] == 16]
    far16 = max(closest_distance(eye, _box(p, k)) for k in z16)
    far_unrefined = min(closest_distance(eye, _box(p, d)) for d in unrefined)
    assert far16 < far_unrefined
    # every refined tile has all its in-window siblings too (a refinement adds all children)
    for k in ref:
        parent = (k[0] - 1, k[1] >> 1, k[2] >> 1)
        assert set(refinement_children(p, *parent)) <= set(ref)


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
