"""classic, soft shadows, the point light, water reflections and the debug views of the GPU descent
(web/shaders/stream.fragment.glsl via server/headless/stream_render.py) against the CPU reference
(stream_reference.CutCaster.trace, light_at, water_at), pixel by pixel, on multi-level cuts whose
levels meet in the middle of the view (test_stream_gpu.mixed_cut), and on a one-level cut against
the single-texture CPU reference (tests/render/reference.py) and render()'s array cut.

Decidable as in test_stream_gpu: a view pixel is left out when a +-DELTA sideways nudge of its ray
changes the reference's answer; a shadow (reflected) ray likewise when a nudge of its origin does.
Those must stay under 1 % (+2) of the pixels. The GPU's own rays and hit points are traced.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import render as R
from server.headless import stream_render as S
from tests.helpers import TEST_DATA, require
from tests.render import reference as ref
from tests.render import render_cases as rc
from tests.render import stream_reference as SR
from tests.render.test_stream_gpu import AMBIGUOUS_POS, DELTA, POS_TOL, border_cameras, mixed_cut

pytestmark = [pytest.mark.gl, pytest.mark.slow]   # EGL; the CPU reference is one Python ray at a time

SIZE = (48, 36)
SUN = [-0.6, 0.3, 0.6]                            # behind the across_x camera, 42 degrees up


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic set of 2,048^2 posts at z17 (z14..z17, colour)."""
    out = tmp_path_factory.mktemp("effects") / "syn2048"
    write_synthetic(out, side=2048, seed=3)
    return TileSet(out)


@pytest.fixture(scope="module")
def cuts(syn):
    """mixed_cut of the set (three levels meeting in the middle), per surface."""
    p = S.pyramid_from_tilejson(syn.tilejson)
    return {s: S.cut_from_tileset(syn, mixed_cut(p), s) for s in ("voxel", "bilinear")}


def _caster(cut: S.Cut) -> SR.CutCaster:
    return SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, cut.surface, wrap=cut.wrap)


def _camera(cut: S.Cut, name: str = "across_x", **extra) -> dict:
    return dict(border_cameras(cut.pyramid, cut.z_floor, cut.z_top)[name], **extra)


def _view(caster: SR.CutCaster, r: S.StreamResult, *, classic: bool = False):
    """Per pixel: the reference's trace of the GPU ray and whether a nudge changes it."""
    o, d = r.origin.reshape(-1, 3).astype(np.float64), r.direction.reshape(-1, 3).astype(np.float64)
    e = ref.perpendicular(d)
    out, amb = [], np.zeros(len(o), bool)
    for i in range(len(o)):
        hs = [caster.trace(o[i] + e[i] * s, d[i], classic=classic).first for s in (0.0, DELTA, -DELTA)]
        out.append(hs[0])
        if len({h is None for h in hs}) > 1:
            amb[i] = True
        elif hs[0] is not None:
            p0 = np.array(hs[0].position)
            amb[i] = max(np.linalg.norm(np.array(h.position) - p0) for h in hs[1:]) > AMBIGUOUS_POS
    return out, amb


# ---- classic ---------------------------------------------------------------------------------

@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_classic_matches_reference_across_level_borders(cuts, surface):
    """classic marches fixed steps of the drawn node's texel through the descent: the GPU's hits
    are the reference march's on every decidable pixel, at two or more zooms; its budget binds."""
    rc.gl_context_or_skip()
    cut = cuts[surface]
    caster = _caster(cut)
    r = S.render_cut(cut, _camera(cut), size=SIZE, mode="classic", classic_steps=1 << 14)
    view, amb = _view(caster, r, classic=True)
    gh = r.hit.ravel()
    rh = np.array([h is not None for h in view])
    ok = ~amb
    pos = r.position.reshape(-1, 3)
    both = np.nonzero(gh & rh & ok)[0]
    err = np.array([np.linalg.norm(pos[i] - np.array(view[i].position)) for i in both])
    zooms = {view[i].z for i in both}
    st = {"pixels": gh.size, "ambiguous": int(amb.sum()), "hits": int(gh.sum()),
          "mismatch": int(((gh != rh) & ok).sum()), "max_err": float(err.max()), "zooms": sorted(zooms),
          "exhausted": int(r.exhausted.sum())}
    print(surface, st)
    assert st["exhausted"] == 0, st
    assert st["ambiguous"] <= 0.01 * gh.size + 2, st
    assert st["mismatch"] == 0, st
    assert st["max_err"] <= POS_TOL, st
    assert len(zooms) >= 2 and st["hits"] > 0.3 * gh.size, st
    assert (r.zoom.ravel()[both] == np.array([view[i].z for i in both])).all()
    # the fixed iteration count: a short budget runs out on the long rays
    short = S.render_cut(cut, _camera(cut), size=SIZE, mode="classic", classic_steps=16)
    assert 0 < short.exhausted.sum() and short.hit.sum() < r.hit.sum()


def test_classic_on_one_level_tile_cut_equals_the_array_cut(syn):
    """The two ways a one-level voxel picture reaches the stream program march alike: the tile
    set's own pages at max zoom (cut_from_tileset) and the same heights flattened to one array and
    re-paged by render()'s array_cut (pages from the array's corner, not the tiles'). Classic's
    fixed steps start at the root box's entry, so a box or page offset between the two would move
    its samples: the pictures must agree ray for ray (was: the retired single-texture march)."""
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, S.one_zoom(p, p.maxzoom), "voxel")
    cam = SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top)["perspective"]
    r = S.render_cut(cut, cam, size=SIZE, mode="classic", classic_steps=1 << 14)
    heights = SR.flatten_voxel(p, cut.drawn, cut.pages)          # row 0 = south, frame units = texels
    arr = R.render(heights[::-1].astype(np.float32), None, cam, mode="classic", surface="voxel", size=SIZE,
                   classic_steps=1 << 14)
    assert arr.exhausted.sum() == 0 and r.exhausted.sum() == 0
    assert 0.1 < r.hit.mean() < 0.99
    assert np.array_equal(arr.hit, r.hit)
    both = arr.hit & r.hit
    gap = np.linalg.norm(arr.position[both].astype(np.float64) - r.position[both], axis=1)
    assert gap.max() < 1e-3, gap.max()


# ---- shadows ---------------------------------------------------------------------------------

def _light_compare(cut: S.Cut, mode: str, light: dict, *, size=SIZE):
    """GPU light visibility against light_at at the reference's own hit of each decidable pixel."""
    rc.gl_context_or_skip()
    caster = _caster(cut)
    cam = _camera(cut, light=light)
    r = S.render_cut(cut, cam, size=size, mode=mode, classic_steps=1 << 14)
    fx = r.scene
    view, amb = _view(caster, r, classic=mode == "classic")
    gl = r.light.ravel()
    pos = r.position.reshape(-1, 3).astype(np.float64)
    st = {"mode": mode, "shadows": fx.shadows, "kind": fx.light_kind, "pixels": 0, "undecidable": 0,
          "mismatch": 0, "max_diff": 0.0, "dark": 0, "partial": 0, "across": 0}
    diffs = []
    for i in np.nonzero(r.hit.ravel() & ~amb)[0]:
        h = view[i]
        if h is None:
            continue
        st["pixels"] += 1
        nrm, tie, _ = caster.hit_normal(r.origin.reshape(-1, 3)[i], r.direction.reshape(-1, 3)[i], h)
        v, a = SR.light_at(caster, pos[i], nrm, kind=fx.light_kind, light=fx.light, shadows=fx.shadows,
                           translucency=fx.translucency, penumbra_k=fx.penumbra_k,
                           penumbra_min_t=fx.penumbra_min_t, classic=mode == "classic")
        if tie or a:
            st["undecidable"] += 1
            continue
        diffs.append(abs(v - gl[i]))
        st["dark"] += int(v == 0.0)
        st["partial"] += int(0.0 < v < 1.0)
        if v < 1.0:
            # the shadow ray's first occluder (or, for a penumbra, the view hit) in another node
            L = (np.asarray(fx.light) - pos[i]) if fx.light_kind == "point" else np.asarray(fx.light)
            tl = float(np.linalg.norm(L)) if fx.light_kind == "point" else math.inf
            L = L / np.linalg.norm(L)
            occ = caster.trace(pos[i] + nrm * SR.SHADOW_OFFSET, L, t_max=tl).first
            st["across"] += int(occ is not None and occ.node != h.node)
    d = np.array(diffs)
    st["max_diff"] = float(d.max()) if d.size else 0.0
    st["exhausted"] = int(r.exhausted.sum())
    return r, st, d


def _assert_light(st, d, tol):
    print(st)
    assert st["exhausted"] == 0, st
    # 1.5 %: the smooth bilinear normal (issue 15) offsets a shadow ray less far from the exact
    # surface where it departs from the patch's (cos >= 0.24 on this rough set), so the +-DELTA
    # nudge (= SHADOW_OFFSET) leaves more of them undecided (bilinear point light: 13 of 948, 4 before)
    assert st["undecidable"] <= 0.015 * st["pixels"] + 2, st
    assert (d > tol).sum() == 0, st
    assert 0.1 * st["pixels"] < st["dark"] + st["partial"] < 0.9 * st["pixels"], st
    assert st["across"] > 0, st


@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_translucent_shadows_match_reference(cuts, mode):
    _, st, d = _light_compare(cuts["voxel"], mode, {"kind": "sun", "direction": SUN, "shadows": "translucent",
                                                    "translucency": 0.25})
    _assert_light(st, d, 1e-3)
    assert st["partial"] > 5, st


@pytest.mark.parametrize("surface,mode", [("voxel", "dda"), ("voxel", "maxmip"), ("bilinear", "maxmip")])
def test_penumbra_matches_reference(cuts, surface, mode):
    r, st, d = _light_compare(cuts[surface], mode, {"kind": "sun", "direction": SUN, "shadows": "penumbra"})
    _assert_light(st, d, 0.02)
    assert st["partial"] > 20, st


def test_penumbra_maxmip_equals_dda(cuts):
    """maxmip's penumbra node skips (in the descent and in the page chain) are exact."""
    rc.gl_context_or_skip()
    cut = cuts["bilinear"]
    cam = _camera(cut, light={"kind": "sun", "direction": SUN, "shadows": "penumbra"})
    a = S.render_cut(cut, cam, size=SIZE, mode="dda")
    b = S.render_cut(cut, cam, size=SIZE, mode="maxmip")
    assert np.array_equal(a.hit, b.hit)
    soft = (a.light > 0) & (a.light < 1)
    assert soft.sum() > 20
    np.testing.assert_allclose(a.light[a.hit], b.light[b.hit], atol=2e-3)
    assert b.fetches.mean() < a.fetches.mean()


@pytest.mark.parametrize("surface,mode", [("voxel", "maxmip"), ("bilinear", "dda"), ("voxel", "classic")])
def test_point_light_hard_shadows_match_reference(cuts, surface, mode):
    cut = cuts[surface]
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    pos = [0.1 * W, 0.85 * H, cut.z_top + 0.05 * (cut.z_top - cut.z_floor)]
    _, st, d = _light_compare(cut, mode, {"kind": "point", "position": pos, "shadows": "hard"})
    if mode != "classic":
        _assert_light(st, d, 1e-9)
        return
    # classic's hit is a sample already below the surface, so its shadow ray's first sample (at
    # t = 0) is too: nearly everything is in shadow, as the retired single-texture classic did
    # (98 % on its smooth_with_holes view); the descent agrees with the reference on every pixel
    print(st)
    assert st["exhausted"] == 0 and (d > 1e-9).sum() == 0 and st["dark"] > 0.9 * st["pixels"], st


# ---- water and its reflection ------------------------------------------------------------------

def _key_at(caster: SR.CutCaster, x: float, y: float):
    return next((k for k, n in caster.drawn_at.items()
                 if n.rect[0] <= x < n.rect[2] and n.rect[1] <= y < n.rect[3]), None)


def _water_compare(cut: S.Cut, cam: dict, level: float, mode: str):
    """GPU water flags and reflected hits against water_at / the reference's reflected rays."""
    rc.gl_context_or_skip()
    caster = _caster(cut)
    surface = cut.surface
    cam = dict(cam, water={"level": level, "tint": 0.05})
    r = S.render_cut(cut, cam, size=SIZE, mode=mode)
    view, amb = _view(caster, r)
    o, d = r.origin.reshape(-1, 3).astype(np.float64), r.direction.reshape(-1, 3).astype(np.float64)
    e = ref.perpendicular(d)
    gw, gtr = r.water.ravel(), r.reflect_t.ravel()
    st = {"surface": surface, "mode": mode, "pixels": 0, "water": 0, "undecidable": 0, "water_mismatch": 0,
          "reflect_mismatch": 0, "reflect_hits": 0, "reflect_err": 0.0, "across_zoom": 0}
    for i in np.nonzero(~amb)[0]:
        st["pixels"] += 1
        tws = []
        for s in (0.0, DELTA, -DELTA):
            oo = o[i] + e[i] * s
            h = caster.trace(oo, d[i]).first
            tws.append(SR.water_at(caster, oo, d[i], None if h is None else h.t, level))
        if len({tw is None for tw in tws}) > 1:
            st["undecidable"] += 1
            continue
        tw = tws[0]
        st["water_mismatch"] += int((tw is not None) != gw[i])
        if tw is None or not gw[i]:
            continue
        st["water"] += 1
        ro, rd = SR.reflected_ray(o[i], d[i], tw)
        er = ref.perpendicular(rd[None])[0]
        hs = [caster.trace(ro + er * s, rd).first for s in (0.0, DELTA, -DELTA)]
        if len({h is None for h in hs}) > 1 or (hs[0] is not None and max(
                np.linalg.norm(np.array(h.position) - np.array(hs[0].position)) for h in hs[1:]) > AMBIGUOUS_POS):
            st["undecidable"] += 1
            continue
        hr = hs[0]
        st["reflect_mismatch"] += int((hr is not None) != np.isfinite(gtr[i]))
        if hr is not None and np.isfinite(gtr[i]):
            st["reflect_hits"] += 1
            st["reflect_err"] = max(st["reflect_err"], abs(float(gtr[i]) - hr.t) * float(np.linalg.norm(rd)))
            wk = _key_at(caster, *(o[i] + d[i] * tw)[:2])
            st["across_zoom"] += int(wk is not None and wk[0] != hr.z)
    return r, st


@pytest.mark.parametrize("surface,mode", [("voxel", "maxmip"), ("bilinear", "dda"), ("bilinear", "maxmip")])
def test_water_and_reflections_match_reference(cuts, surface, mode):
    """The water flag (the view ray meets the plane first, over a bed) equals water_at on every
    decidable pixel; the reflected ray, cast through the descent, hits what the reference's
    reflected ray hits (hit or miss, and where), some of them in a node of another zoom than the
    water point's (the reflection crosses level borders)."""
    cut = cuts[surface]
    level = float(np.nanpercentile(cut.pages, 50))
    # across_y: south to north across z17 | z16 | z15
    r, st = _water_compare(cut, _camera(cut, "across_y"), level, mode)
    print(st)
    assert r.exhausted.sum() == 0
    assert st["undecidable"] <= 0.01 * st["pixels"] + 2, st
    assert st["water_mismatch"] == 0 and st["reflect_mismatch"] == 0, st
    assert st["reflect_err"] <= POS_TOL * 10, st          # t of a ray from a float32 water point
    assert 0.05 * st["pixels"] < st["water"] < 0.9 * st["pixels"], st
    assert st["reflect_hits"] > 10 and st["across_zoom"] > 0, st
    # water pixels are bluer than the dry terrain (the reflection and the tint, not the terrain)
    img = r.image[..., :3].astype(float)
    wet, dry = r.water, r.hit & ~r.water
    assert img[wet][:, 2].mean() - img[wet][:, 0].mean() > img[dry][:, 2].mean() - img[dry][:, 0].mean()


# ---- one level against reference.py's one-array CPU reference -----------------------------------

@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_one_level_shadows_and_water_match_single_texture_reference(syn, mode):
    """A one-level voxel cut at max zoom is one texture in the same frame: the descent's hard,
    translucent and penumbra light and its water flag equal reference.py's (light_reference,
    view_reference's water) over that texture with the root's box, on every decidable pixel."""
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, S.one_zoom(p, p.maxzoom), "voxel")
    heights = SR.flatten_voxel(p, cut.drawn, cut.pages)            # texture order, frame units = texels
    top = float(np.nanmax(heights))
    level = float(np.nanpercentile(heights, 30))
    bmin = np.array([0.0, 0.0, cut.z_floor - 1e-6])
    bmax = np.array([p.win.width, p.win.height, top + 1e-6])
    cam = SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top)["perspective"]
    for shadows, tol in (("hard", 0.0), ("translucent", 1e-3), ("penumbra", 0.02)):
        light = {"kind": "sun", "direction": [0.3, 0.15, 0.94], "shadows": shadows, "translucency": 0.25}
        r = S.render_cut(cut, dict(cam, light=light, water={"level": level}), size=SIZE, mode=mode)
        v = ref.view_reference(heights, "voxel", r.origin, r.direction, bmin, np.r_[bmax[:2], max(top, level) + 1e-6],
                               delta=DELTA, water_level=level)
        ok = ~v.ambiguous
        assert np.array_equal(r.water.ravel()[ok], v.water[ok]), shadows
        assert 0.05 < v.water.mean() < 0.9
        both = r.hit.ravel() & v.hit & ok
        pos = v.position[both]
        cell = v.cell[both]
        nrm = ref.normals(heights, "voxel", False, pos, cell)
        # a voxel normal is the nearest face: near a tie the float32 shader may take the other
        f = pos[:, :2] - cell
        hv = heights[cell[:, 1], cell[:, 0]]
        dist = np.sort(np.stack([np.abs(pos[:, 2] - hv), f[:, 0], 1 - f[:, 0], f[:, 1], 1 - f[:, 1]], axis=1), axis=1)
        tie = dist[:, 1] - dist[:, 0] < 1e-3
        fx = r.scene
        lv, amb = ref.light_reference(heights, "voxel", pos, cell, bmin, bmax, kind="sun", light=fx.light,
                                      shadows=shadows, translucency=fx.translucency, penumbra_k=fx.penumbra_k,
                                      penumbra_min_t=fx.penumbra_min_t, delta=DELTA, normal=nrm)
        if shadows == "penumbra":
            # reference.py flags any change of the (continuous) penumbra as ambiguous: decide by the
            # hard shadow's ambiguity instead and compare within tol
            _, amb = ref.light_reference(heights, "voxel", pos, cell, bmin, bmax, kind="sun", light=fx.light,
                                         shadows="hard", delta=DELTA, normal=nrm)
        gl = r.light.ravel()[both]
        good = ~amb & ~tie
        bad = np.abs(gl - lv) > tol + 1e-6
        print(mode, shadows, {"pixels": int(both.sum()), "undecidable": int((~good).sum()),
                              "mismatch": int((bad & good).sum()), "max_diff": float(np.abs(gl - lv)[good].max()),
                              "shadowed": int((lv < 1).sum()), "water": int(r.water.sum())})
        assert (~good).sum() <= 0.01 * good.size + 2, shadows
        assert (bad & good).sum() == 0, shadows
        assert 0.05 * good.size < (lv < 1).sum() < 0.95 * good.size, shadows
        if shadows != "hard":
            assert ((lv > 0) & (lv < 1)).sum() > 10, shadows          # partial light exists


# ---- debug views -----------------------------------------------------------------------------

def test_debug_views_heat_exhausted_normals(cuts):
    """uDebug (scene.json enums.debug): 1 the fetch heat map (brighter where the dump counts more fetches), 2
    the budget-exhausted pixels in red, 3 the hit's shading normal as n / 2 + 1/2 (black on a miss),
    equal to normal_at at the reference's hits."""
    rc.gl_context_or_skip()
    cut = cuts["bilinear"]
    cam = _camera(cut)
    heat = S.render_cut(cut, cam, size=SIZE, mode="dda", debug="heat", heat_max=400.0)
    lum = heat.image[..., :3].astype(float).sum(axis=2)[heat.drawn]
    f = heat.fetches[heat.drawn]
    lo, hi = f < np.percentile(f, 25), f > np.percentile(f, 75)
    assert lum[hi].mean() > lum[lo].mean() + 30, (lum[hi].mean(), lum[lo].mean())
    short = S.render_cut(cut, cam, size=SIZE, mode="maxmip", debug="exhausted", max_steps=40)
    red = (short.image[..., 0] == 255) & (short.image[..., 1] == 0) & (short.image[..., 2] == 0)
    assert short.exhausted.any() and np.array_equal(red[short.drawn], short.exhausted[short.drawn])
    nv = S.render_cut(cut, cam, size=SIZE, mode="maxmip", debug="normals")
    assert (nv.image[~nv.hit & nv.drawn][:, :3] == 0).all()
    caster = _caster(cut)
    o, d = nv.origin.reshape(-1, 3), nv.direction.reshape(-1, 3)
    got = nv.image.reshape(-1, 4)[:, :3].astype(float) / 255.0 * 2.0 - 1.0
    idx = np.nonzero(nv.hit.ravel())[0][::7]
    errs = []
    for i in idx:
        h = caster.cast(o[i], d[i])
        if h is None:
            continue
        n, _ = caster.normal_at(h)
        errs.append(np.abs(got[i] - n).max())
    errs = np.array(errs)
    assert len(errs) > 50 and (errs <= 2.5 / 255 * 2).mean() >= 0.97, np.sort(errs)[-10:]


# ---- max chains by the maxmip_reduce pass --------------------------------------------------------

@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_gpu_built_chains_equal_the_cpu_rule(cuts, surface):
    """build_chains_gpu (maxmip_reduce per layer over the host's leaf_max) gives every layer's
    levels exactly max_chain(leaf_max) (the rule node_table.test.ts holds the TypeScript packing
    to), and the frame drawn over them equals the one over the uploaded CPU chains."""
    rc.gl_context_or_skip()
    cut = cuts[surface]
    probe: list = []
    cam = _camera(cut)
    g = S.render_cut(cut, cam, size=SIZE, mode="maxmip", chains="gpu", chain_probe=probe)
    assert len(probe) == len(cut.drawn)
    for i, levels in enumerate(probe):
        want = S.max_chain(S.leaf_max(cut, i))
        assert len(levels) == len(want)
        for k, (a, b) in enumerate(zip(levels, want), start=1):
            np.testing.assert_array_equal(a, b, err_msg=f"layer {i} level {k}")
    c = S.render_cut(cut, cam, size=SIZE, mode="maxmip", chains="cpu")
    assert np.array_equal(g.image, c.image) and np.array_equal(g.fetches, c.fetches)


# ---- a real DEM: voids (the San Francisco North collar), a window that clips its tiles -----------

@pytest.fixture(scope="module")
def sf_cut(tmp_path_factory):
    """San Francisco North ingested (z10..z13, 30 m posts, a void collar), a random bilinear cut."""
    src = TEST_DATA / "San_Fran_North.dem"
    require(src.is_file(), f"{src} (the shared USGS DEM test data)")
    from ingest.pipeline import run_ingest

    ts = TileSet(run_ingest([src], tmp_path_factory.mktemp("effects") / "sf", executor="threads:2"))
    p = S.pyramid_from_tilejson(ts.tilejson)
    drawn = SR.random_cut(p, np.random.default_rng(4), p_split=0.6)
    cut = S.cut_from_tileset(ts, drawn, "bilinear", exaggeration=4.0)
    assert len({d[0] for d in drawn}) >= 2 and np.isnan(cut.pages).any()
    return cut


def test_real_dem_penumbra_and_water_match_reference(sf_cut):
    """Penumbra light and water over a real DEM with voids (no water over a hole) through a
    multi-level cut: 0 mismatches on decidable pixels."""
    _, st, d = _light_compare(sf_cut, "maxmip", {"kind": "sun", "direction": SUN, "shadows": "penumbra"})
    print(st)
    assert st["exhausted"] == 0 and st["undecidable"] <= 0.01 * st["pixels"] + 2, st
    assert (d > 0.02).sum() == 0 and st["dark"] + st["partial"] > 20, st
    # off the bay's flat 0 m samples (a plane on them ties with the terrain everywhere)
    level = float(np.nanpercentile(sf_cut.pages, 50)) + 0.37
    r, st = _water_compare(sf_cut, _camera(sf_cut, "across_x"), level, "maxmip")
    print(st)
    assert st["undecidable"] <= 0.01 * st["pixels"] + 2, st
    assert st["water_mismatch"] == 0 and st["reflect_mismatch"] == 0, st
    assert 0.02 * st["pixels"] < st["water"], st


# ---- wall and box-entry normals, gl_FragDepth --------------------------------------------------

@pytest.fixture(scope="module")
def wall_cuts(syn):
    """A random cut of the set whose pages step up 8 frame units a level (every level border is a
    wall) with holes, per surface."""
    p = S.pyramid_from_tilejson(syn.tilejson)
    rng = np.random.default_rng(1)
    drawn = SR.random_cut(p, rng, p_split=0.5)
    pages = SR.level_offset_pages(p, drawn, rng, step=8.0)
    return {s: S.build_cut(p, drawn, pages, s) for s in ("voxel", "bilinear")}


def _side_camera(cut: S.Cut) -> dict:
    """From outside the west face at mid height: many rays enter the box under the terrain."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    lo, top = cut.z_floor, cut.z_top
    return {"projection": "perspective", "eye": [-0.01 * W, 0.45 * H, lo + 0.5 * (top - lo)],
            "target": [0.5 * W, 0.55 * H, lo + 0.45 * (top - lo)], "fovy_deg": 50}


def _low_camera(cut: S.Cut) -> dict:
    """Low over the south-west, along the set: rays cross level borders just above the lower side."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    lo, top = cut.z_floor, cut.z_top
    return {"projection": "perspective", "eye": [0.05 * W, 0.2 * H, top + 0.5],
            "target": [0.9 * W, 0.8 * H, lo + 0.3 * (top - lo)], "fovy_deg": 40}


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_wall_and_entry_normals_match_reference(wall_cuts, surface):
    """hitNormal(): a hit at the ray box's entry takes the entered face's normal, a bilinear hit
    that came in under its patch (at a node border beside a lower node, or out of a hole) the
    entered side's; the normals view equals CutCaster.hit_normal on every decidable such pixel
    (surface normals: test_debug_views_heat_exhausted_normals)."""
    rc.gl_context_or_skip()
    cut = wall_cuts[surface]
    caster = _caster(cut)
    cams = {"side": _side_camera(cut), "low": _low_camera(cut)}
    st = {"entry": 0, "wall": 0, "surface": 0, "undecidable": 0, "mismatch": 0}
    for mode in ("dda", "maxmip"):
        for name, cam in cams.items():
            nv = S.render_cut(cut, cam, size=SIZE, mode=mode, debug="normals")
            assert nv.exhausted.sum() == 0
            o, d = nv.origin.reshape(-1, 3).astype(np.float64), nv.direction.reshape(-1, 3).astype(np.float64)
            e = ref.perpendicular(d)
            got = nv.image.reshape(-1, 4)[:, :3].astype(float) / 255.0 * 2.0 - 1.0
            for i in np.nonzero(nv.hit.ravel())[0]:
                answers = []
                for s in (0.0, DELTA, -DELTA):
                    h = caster.cast(o[i] + e[i] * s, d[i])
                    answers.append(None if h is None else caster.hit_normal(o[i] + e[i] * s, d[i], h))
                if any(a is None or a[1] for a in answers) or len({a[2] for a in answers}) > 1:
                    st["undecidable"] += 1
                    continue
                n, _, kind = answers[0]
                st[kind] += 1
                if kind != "surface":
                    st["mismatch"] += int(np.abs(got[i] - n).max() > 2.5 / 255 * 2)
    print(surface, st)
    assert st["mismatch"] == 0, st
    assert st["undecidable"] <= 0.02 * (st["entry"] + st["wall"] + st["surface"]) + 4, st
    assert st["entry"] > 20, st
    if surface == "bilinear":
        assert st["wall"] > 20, st


def test_frag_depth_is_the_hit_or_the_water_in_front(cuts):
    """gl_FragDepth: drawn over a depth buffer cleared to D with GL_LESS, exactly the pixels whose
    hit (or water point, where the water is in front) projects nearer than D survive, as computed
    in numpy from the dumped positions and the view-projection; a miss writes 1.0 (never drawn)."""
    rc.gl_context_or_skip()
    cut = cuts["bilinear"]
    cam = _camera(cut, "across_y", water={"level": float(np.nanpercentile(cut.pages, 40))})
    full = S.render_cut(cut, cam, size=SIZE, mode="maxmip")
    wt = np.where(full.water, full.water_t, 0.0)
    p = np.where(full.water[..., None], full.origin + full.direction * wt[..., None], full.position)
    clip = np.concatenate([p, np.ones(p.shape[:2] + (1,))], axis=-1) @ full.view_proj.T
    depth = np.where(full.hit | full.water, clip[..., 2] / clip[..., 3] * 0.5 + 0.5, 1.0)
    d = float(np.median(depth[full.hit | full.water]))
    probe = S.render_cut(cut, cam, size=SIZE, mode="maxmip", depth_probe=d)
    expect = full.drawn & (depth < d)
    margin = np.abs(depth - d) > 1e-6          # 24-bit depth: skip pixels within its resolution
    assert full.water.sum() > 20 and (~full.hit & full.drawn).sum() > 20
    assert 0.2 < expect.sum() / (full.hit | full.water).sum() < 0.8
    assert np.array_equal(probe.drawn[margin], expect[margin])
    assert not (probe.drawn & ~full.hit & ~full.water).any()     # misses: depth 1.0
