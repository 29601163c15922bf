"""Tileable (wrapping) sets on the stream program (docs/streaming.md "Wrap"): the window repeats with
period (width, height) over the ray box (scene.json's box.wrapPeriods periods beyond every side),
the descent runs in every period copy the ray crosses (an outer 2-D DDA over copies), and a bilinear
sample beyond the window's edge is the one at the opposite edge where the level's texel divides the
period (stream_render.seam_source / cut_sample; the shader's sampleAt).

- the node table's wrap fields and the seam lookups (pure);
- GPU (web/shaders/stream.fragment.glsl, WRAP) against stream_reference.CutCaster(wrap=True) on a
  three-level cut (walls at level and copy borders), voxel and bilinear, dda and maxmip, a view across
  the seam and one that sees many copies: 0 mismatching rays on decidable pixels;
- classic over the copies against CutCaster.trace(classic=True) with wrap; hard shadows and water
  with reflections through the copies against test_stream_effects' light_at / water_at checks;
- one level at max zoom against the single-texture reference (tests/render/reference.py, wrap=True):
  the stream frame puts bilinear samples at texel centres, half a texel east and north of the single
  texture's, so the reference gets the rays shifted by (-1/2, -1/2, 0); a close view of the seam (most
  rays meet the cells that straddle it) and the many-copies view; and an array whose window is not
  whole pages (the seam inside a page: the lookup through the wrapped frame point).

Decidable as in test_stream_gpu (a +-DELTA sideways nudge of the ray origin leaves the reference's
answer unchanged). The reference casts dominate (one Python ray at a time): 32 x 24 pixels, a few
views; about 1.5 min in all on an idle 2-core box.
"""
from __future__ import annotations

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import scene_params as P
from server.headless import stream_render as S
from server.headless.array_cut import array_pyramid
from tests.render import reference as ref
from tests.render import render_cases as rc
from tests.render import stream_reference as SR
from tests.render.test_stream_gpu import AMBIGUOUS_POS, DELTA, POS_TOL, mixed_cut

pytestmark = [pytest.mark.gl, pytest.mark.slow]

SIZE = (32, 24)


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic set of 2,048^2 posts at z17 (z14..z17): its tiles fill the window at every zoom."""
    out = tmp_path_factory.mktemp("wrap") / "syn2048"
    write_synthetic(out, side=2048, seed=3)
    return TileSet(out)


def cameras(cut: S.Cut) -> dict[str, dict]:
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    lo, top = cut.z_floor, cut.z_top
    return {
        # low over the east part, looking east across the seam x = W into the next copy
        "seam": {"projection": "perspective", "eye": [0.8 * W, 0.45 * H, top + 0.3 * (top - lo)],
                 "target": [1.3 * W, 0.55 * H, lo + 0.5 * (top - lo)], "fovy_deg": 50},
        # from far outside the window, high: the set repeated (about 20 copies in view)
        "copies": {"projection": "perspective", "eye": [-1.2 * W, -0.9 * H, top + 0.9 * W],
                   "target": [0.9 * W, 1.1 * H, lo], "fovy_deg": 60},
        # a few texels around the north-east corner, obliquely: most rays meet the cells that straddle
        # the seams x = W and y = H (half in one copy's edge node, half in the next's)
        "seam_close": {"projection": "orthographic", "eye": [W + 3.1, H - 7.3, top + 4.0],
                       "target": [W - 0.3, H + 0.2, lo + 0.5 * (top - lo)], "ortho_height": 5.0},
    }


def _stats(r: S.StreamResult, hit, pos, amb) -> dict:
    gh = r.hit.ravel()
    ok = ~amb
    both = gh & hit & ok
    err = np.linalg.norm(r.position.reshape(-1, 3)[both].astype(np.float64) - pos[both], axis=1)
    return {"pixels": gh.size, "ambiguous": int(amb.sum()), "gpu_hits": int(gh.sum()), "ref_hits": int(hit.sum()),
            "hit_mismatch": int(((gh != hit) & ok).sum()), "max_pos_err": float(err.max()) if err.size else 0.0,
            "exhausted": int(r.exhausted.sum())}


def _assert(st: dict, tol: float = POS_TOL):
    assert st["exhausted"] == 0, st
    assert st["ambiguous"] <= 0.02 * st["pixels"] + 2, st
    assert st["hit_mismatch"] == 0, st
    assert st["max_pos_err"] <= tol, st
    assert st["ref_hits"] > 0.2 * st["pixels"], st


def _copies(pos: np.ndarray, hit: np.ndarray, cut: S.Cut) -> int:
    """How many period copies the hits fall in."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    return len({tuple(c) for c in np.floor(pos[hit][:, :2] / [W, H]).astype(int)})


# ---- the table and the seam (pure) -------------------------------------------------------------

def test_wrap_neighbours_and_seam_sources(syn):
    p = S.pyramid_from_tilejson(syn.tilejson)
    assert all(S.wrap_axes(p, z) == (True, True) for z in range(p.minzoom, p.maxzoom + 1))
    x0, y0, x1, y1 = p.ranges[-1]
    drawn = S.one_zoom(p, p.maxzoom)
    pages = lambda z, x, y: np.full((p.tile_size, p.tile_size), float(x - x0 + 10 * (y - y0)), np.float32)  # noqa: E731
    cut = S.build_cut(p, drawn, pages, "bilinear", scale=1.0, wrap=True)
    plain = S.build_cut(p, drawn, pages, "bilinear", scale=1.0)
    idx = {n: i for i, n in enumerate(cut.nodes)}
    layer = {d: i for i, d in enumerate(cut.drawn)}
    east = idx[(p.maxzoom, x1, y0)]
    # fields 4: W, E, S, N; the east edge's east neighbour is the west edge's tile, its north the south edge's
    assert cut.table[east, 4, 1] == layer[(p.maxzoom, x0, y0)] and plain.table[east, 4, 1] == -1
    assert cut.table[east, 4, 3] == layer[(p.maxzoom, x1, y1)] and plain.table[east, 4, 3] == -1
    # the seam's bilinear cells: the north-east tile's bound includes the south edge's samples across
    # the seam (plain: its own and its south neighbour's)
    assert cut.table[east, 1, 0] == (x1 - x0) + 10 * (y1 - y0) and plain.table[east, 1, 0] == (x1 - x0) + 10
    # seam sources: sample T of the east edge is sample 0 of the west edge; inside the window none
    T = p.tile_size
    assert S.seam_source(p, (p.maxzoom, x1, y0), T, 5) == (p.maxzoom, x0, y0, 0, 5)
    assert S.seam_source(p, (p.maxzoom, x1, y0), T - 1, 5) is None
    # a window that is not whole pages (an array of 150 x 100 texels in one 256^2 page, rows from the
    # north): the sample beyond the east edge inside the page comes from column 0, the one west of
    # column 0 from column 149; rows: page row q from the south, the window's south edge at q = 156
    a = array_pyramid(100, 150)
    assert S.seam_source(a, (0, 0, 0), 150, 200) == (0, 0, 0, 0, 200)
    assert S.seam_source(a, (0, 0, 0), -1, 200) == (0, 0, 0, 149, 200)
    assert S.seam_source(a, (0, 0, 0), 3, 155) == (0, 0, 0, 3, 255)
    assert S.seam_source(a, (0, 0, 0), 3, 156) is None


# ---- the GPU against the CutCaster port, multi-level ------------------------------------------

@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("camera", ["seam", "copies"])
def test_wrap_mixed_cut_matches_cutcaster(syn, surface, camera):
    """Three levels meeting in the middle and at the seams (walls at level and copy borders)."""
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, mixed_cut(p), surface, wrap=True)
    assert cut.wrap
    caster = SR.CutCaster(p, cut.drawn, cut.pages, cut.z_floor, surface, wrap=True)
    cam = cameras(cut)[camera]
    v = None
    for mode in ("dda", "maxmip"):
        r = S.render_cut(cut, cam, size=SIZE, mode=mode)
        if v is None:
            v = SR.cut_reference(caster, r.origin.reshape(-1, 3), r.direction.reshape(-1, 3), delta=DELTA,
                                 pos_tol=AMBIGUOUS_POS)
        st = dict(_stats(r, v.hit, v.position, v.ambiguous), mode=mode, copies=_copies(v.position, v.hit, cut),
                  zooms=sorted(set(v.zoom[v.hit].tolist())), mean_fetches=round(float(r.fetches.mean()), 1))
        print(camera, surface, st)
        _assert(st)
        assert st["copies"] >= (10 if camera == "copies" else 2), st
        assert len(st["zooms"]) >= 2, st


# ---- one level against the single-texture reference ------------------------------------------

def _single_texture(heights: np.ndarray, cut: S.Cut, r: S.StreamResult, surface: str):
    """reference.py with wrap on the max-zoom heightfield (row 0 south, frame units = texels): the
    GPU's rays shifted by (-1/2, -1/2, 0) for bilinear (samples at texel centres here, at integers
    there), the ray box the stream program's (the window and wrapPeriods periods beyond, z the cut's
    floor to its top); hits mapped back."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    shift = np.array([0.5, 0.5, 0.0]) if surface == "bilinear" else np.zeros(3)
    lo, hi = P.ray_box(0.0, 1.0, (W, H), wrap_size=(W, H))
    bmin = np.array([lo[0], lo[1], cut.z_floor - 1e-6]) - shift
    bmax = np.array([hi[0], hi[1], float(cut.table[0, 1, 0]) + 1e-6]) - shift
    v = ref.view_reference(heights, surface, r.origin.reshape(-1, 3).astype(np.float64) - shift,
                           r.direction.reshape(-1, 3).astype(np.float64), bmin, bmax, wrap=True, delta=DELTA)
    return v, v.position + shift


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("camera", ["seam_close", "copies"])
def test_wrap_one_level_matches_single_texture_reference(syn, surface, camera):
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    # heights x 0.02 (28 frame units of relief): the synthetic set's 2-texel waves are 100 units high,
    # too steep for a close view of the seam to be decidable
    cut = S.cut_from_tileset(syn, S.one_zoom(p, p.maxzoom), surface, wrap=True, exaggeration=0.02)
    heights = SR.flatten_voxel(p, cut.drawn, cut.pages)          # row 0 = south, frame units
    cam = cameras(cut)[camera]
    v = None
    for mode in ("dda", "maxmip"):
        r = S.render_cut(cut, cam, size=SIZE, mode=mode)
        if v is None:
            v, pos = _single_texture(heights, cut, r, surface)
        st = dict(_stats(r, v.hit, pos, v.ambiguous), mode=mode, copies=_copies(pos, v.hit, cut))
        print(camera, surface, st)
        _assert(st)
        assert st["copies"] >= (10 if camera == "copies" else 2), st


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_wrap_array_window_not_whole_pages(surface):
    """An array of 150 x 100 texels as one page (the window ends inside it, so the seam's samples
    come through the wrapped frame point, not a neighbour field): the one-level view across both
    seams equals the single-texture reference with wrap."""
    rc.gl_context_or_skip()
    rows, cols = 100, 150
    yy, xx = np.mgrid[0:rows, 0:cols]
    h = (6.0 + 3.0 * np.sin(2 * np.pi * xx / cols * 2) * np.cos(2 * np.pi * yy / rows * 3)
         + 0.8 * np.random.default_rng(5).random((rows, cols))).astype(np.float32)     # north-up, texels
    pyr = array_pyramid(rows, cols)
    T = pyr.tile_size
    padded = np.pad(h, ((0, T - rows), (0, T - cols)), mode="edge")
    cut = S.build_cut(pyr, S.one_zoom(pyr, pyr.maxzoom), lambda z, x, y: padded, surface, scale=1.0, wrap=True)
    lo, top = cut.z_floor, cut.z_top
    cam = {"projection": "perspective", "eye": [0.75 * cols, 0.7 * rows, top + 6.0],
           "target": [1.15 * cols, 1.2 * rows, lo + 0.4 * (top - lo)], "fovy_deg": 55}
    v = None
    for mode in ("dda", "maxmip"):
        r = S.render_cut(cut, cam, size=SIZE, mode=mode)
        if v is None:
            v, pos = _single_texture(h[::-1].astype(np.float64), cut, r, surface)
        st = dict(_stats(r, v.hit, pos, v.ambiguous), mode=mode, copies=_copies(pos, v.hit, cut))
        print(surface, st)
        _assert(st)
        assert st["copies"] >= 2, st


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_wrap_classic_matches_reference(syn, surface):
    """classic over the copies: every copy marches from the ray box's entry (the single texture's
    march), as CutCaster.trace(classic=True) with wrap."""
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, mixed_cut(p), surface, wrap=True)
    caster = SR.CutCaster(p, cut.drawn, cut.pages, cut.z_floor, surface, wrap=True)
    r = S.render_cut(cut, cameras(cut)["copies"], size=(24, 18), mode="classic", classic_steps=1 << 14)
    o, d = r.origin.reshape(-1, 3).astype(np.float64), r.direction.reshape(-1, 3).astype(np.float64)
    e = ref.perpendicular(d)
    hit = np.zeros(len(o), bool)
    pos = np.full((len(o), 3), np.nan)
    amb = np.zeros(len(o), bool)
    for i in range(len(o)):
        hs = [caster.trace(o[i] + e[i] * s, d[i], classic=True, classic_steps=1 << 14).first for s in (0.0, DELTA, -DELTA)]
        amb[i] = len({h is None for h in hs}) > 1
        if hs[0] is not None:
            hit[i], pos[i] = True, hs[0].position
    st = dict(_stats(r, hit, pos, amb), copies=_copies(pos, hit, cut))
    print(surface, st)
    _assert(st)
    assert st["copies"] >= 10, st


def test_wrap_shadows_and_water_match_reference(syn):
    """Shadow and reflected rays wrap too: hard shadows towards a low western sun (rays from the
    west part leave through x = 0 into the copy beyond, whose east edge shades them) and water with
    reflections, against light_at / water_at with the wrapping caster (test_stream_effects' checks)."""
    from tests.render import test_stream_effects as FX

    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, mixed_cut(p), "bilinear", wrap=True)
    _, st, d = FX._light_compare(cut, "maxmip", {"kind": "sun", "direction": [-0.8, 0.1, 0.25], "shadows": "hard"},
                                 size=SIZE)
    FX._assert_light(st, d, 1e-9)
    level = float(np.nanpercentile(cut.pages, 50))
    r, ws = FX._water_compare(cut, cameras(cut)["seam"], level, "maxmip")
    print(ws)
    assert r.exhausted.sum() == 0
    assert ws["undecidable"] <= 0.02 * ws["pixels"] + 2, ws
    assert ws["water_mismatch"] == 0 and ws["reflect_mismatch"] == 0, ws
    assert ws["water"] > 0.05 * ws["pixels"] and ws["reflect_hits"] > 5, ws
