"""The GPU descent over a drawn cut (web/shaders/stream.fragment.glsl via
server/headless/stream_render.py) against the CPU references, pixel by pixel.

- one-level cuts: the GPU's first hits equal tests/render/reference.py's (today's single-texture
  reference) on the same heights — voxel, at max zoom and at a coarser zoom (frame / texel), on a
  synthetic set and on San Francisco North (a window that clips its tiles, voids);
- every cut (one level, multi-level, walls at every level border, a real DEM) against
  stream_reference.CutCaster (the port of cast.ts), voxel and bilinear, with cameras whose pixel
  grid crosses level borders (crack-free: 0 mismatching rays on decidable pixels).

Decidable as in test_render_vs_reference: a pixel is left out when the reference's answer changes
under a sideways nudge of the ray origin by DELTA frame units (hit/miss, or the hit point by more
than 0.05); those must stay under 1 % of the image. The GPU's own rays (origin and direction as
the shader computed them) are traced, so ray generation is not under test here.
"""
from __future__ import annotations

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import stream_render as S
from tests.helpers import TEST_DATA, require
from tests.render import reference as ref
from tests.render import render_cases as rc
from tests.render import stream_reference as SR

pytestmark = [pytest.mark.gl, pytest.mark.slow]   # EGL; 3-10 s a test (the CPU reference is one Python ray at a time)

SIZE = (64, 48)
DELTA = 1e-3         # frame units: the nudge that marks a ray undecidable in float32 (frames of ~1000 units)
AMBIGUOUS_POS = 0.05
POS_TOL = 4e-3       # frame units, GPU hit point against the reference's (2e-6 of the 2,048-unit frame:
                     # float32 positions there are 1.2e-4 apart; measured up to 2.0e-3 for bilinear)


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic set of 2,048^2 posts at z17 (z14..z17, 85 tiles, colour)."""
    out = tmp_path_factory.mktemp("stream") / "syn2048"
    write_synthetic(out, side=2048, seed=3)
    return TileSet(out)


@pytest.fixture(scope="module")
def sf(tmp_path_factory):
    """San Francisco North (30 m posts, a void collar) ingested: z10..z13, its window clips its tiles."""
    src = TEST_DATA / "San_Fran_North.dem"
    require(src.is_file(), f"{src} (the shared USGS DEM test data)")
    from ingest.pipeline import run_ingest

    return TileSet(run_ingest([src], tmp_path_factory.mktemp("stream") / "sf", executor="threads:2"))


def mixed_cut(p: S.Pyramid) -> list[tuple[int, int, int]]:
    """Three levels below a 2 x 2 block of z = maxzoom - 2: NW drawn whole, NE as its four
    children, SW as children with its south-east child split once more, SE as all 16 grandchildren
    (so coarse|fine borders of one and two levels run through the middle of the set)."""
    z = p.maxzoom - 2
    x0, y0, x1, y1 = p.ranges[z - p.minzoom]
    assert (x1 - x0, y1 - y0) == (1, 1)
    kids = lambda z, x, y: [(z + 1, 2 * x + dx, 2 * y + dy) for dy in (0, 1) for dx in (0, 1)]  # noqa: E731
    out = [(z, x0, y0)] + kids(z, x0 + 1, y0)
    sw = kids(z, x0, y0 + 1)
    out += sw[:3] + kids(*sw[3])
    for k in kids(z, x0 + 1, y0 + 1):
        out += kids(*k)
    return out


def border_cameras(p: S.Pyramid, lo: float, top: float) -> dict[str, dict]:
    """Low views whose pixel grid crosses the set's middle lines (where mixed_cut's levels meet)."""
    W, H = p.win.width, p.win.height
    mid = lo + 0.55 * (top - lo)
    return {
        "across_x": {"projection": "perspective", "eye": [0.2 * W, 0.75 * H, top + 0.1 * (top - lo)],
                     "target": [0.8 * W, 0.7 * H, mid], "fovy_deg": 45},
        "across_y": {"projection": "perspective", "eye": [0.75 * W, 0.05 * H, top + 0.05 * (top - lo)],
                     "target": [0.7 * W, 0.9 * H, mid], "fovy_deg": 45},
        # (not along a rational slope: a 4:3 one puts whole rows of rays exactly through texel corners)
        "ortho_down_the_border": {"projection": "orthographic", "eye": [0.5 * W - 0.37 * W, 0.17 * H, top + 0.6 * W],
                                  "target": [0.5 * W, 0.5 * H, mid], "ortho_height": 0.3 * H},
    }


def compare(cut: S.Cut, cam: dict, size=SIZE, mode: str = "maxmip"):
    """Render, cast the GPU's rays with CutCaster, return (result, reference, stats)."""
    return compare_modes(cut, cam, size, (mode,))[0]


def compare_modes(cut: S.Cut, cam: dict, size=SIZE, modes=("dda", "maxmip")):
    """compare() for each mode (the reference cast once: every mode renders the same rays)."""
    rc.gl_context_or_skip()
    out, v = [], None
    for mode in modes:
        r = S.render_cut(cut, cam, size=size, mode=mode)
        if v is None:
            caster = SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, cut.surface)
            v = SR.cut_reference(caster, r.origin.reshape(-1, 3), r.direction.reshape(-1, 3), delta=DELTA,
                                 pos_tol=AMBIGUOUS_POS)
            rays = (r.origin.copy(), r.direction.copy())
        assert np.array_equal(r.origin, rays[0]) and np.array_equal(r.direction, rays[1])
        gh = r.hit.ravel()
        ok = ~v.ambiguous
        both = gh & v.hit & ok
        err = np.linalg.norm(r.position.reshape(-1, 3)[both].astype(np.float64) - v.position[both], axis=1)
        st = {"mode": mode, "pixels": gh.size, "ambiguous": int(v.ambiguous.sum()), "gpu_hits": int(gh.sum()),
              "ref_hits": int(v.hit.sum()), "hit_mismatch": int(((gh != v.hit) & ok).sum()),
              "max_pos_err": float(err.max()) if err.size else 0.0, "pos_err_over_tol": int((err > POS_TOL).sum()),
              "zoom_mismatch": int((r.zoom.ravel()[both] != v.zoom[both]).sum()), "exhausted": int(r.exhausted.sum()),
              "zooms": sorted(set(v.zoom[v.hit].tolist())), "mean_fetches": float(r.fetches.mean())}
        out.append((r, v, st))
    return out


def assert_agrees(st: dict, min_hits: float = 0.05):
    assert st["exhausted"] == 0, st
    assert st["ambiguous"] <= 0.01 * st["pixels"], st
    assert st["hit_mismatch"] == 0, st
    assert st["pos_err_over_tol"] == 0, st
    assert st["zoom_mismatch"] == 0, st
    assert st["ref_hits"] > min_hits * st["pixels"], f"view sees almost no terrain: {st}"


# ---- one level against today's single-texture reference ---------------------------------

def _one_level_reference(ts: TileSet, cut: S.Cut, z: int, r: S.StreamResult):
    """reference.py on the mosaic of zoom z cropped to its window, in that zoom's texels: the GPU
    rays mapped there (frame -> (frame - offset) / texel), hits mapped back to frame units."""
    p = cut.pyramid
    metres, _, _ = ts.mosaic(z)
    wz = S.window_for_bounds(ts.bounds, z)
    x0, y0 = ts.tile_range(z)[:2]
    crop = metres[wz.py0 - y0 * 256: wz.py0 - y0 * 256 + wz.height, wz.px0 - x0 * 256: wz.px0 - x0 * 256 + wz.width]
    t = p.texel(z)
    frame = (crop.astype(np.float64) * cut.scale).astype(np.float32)[::-1]     # as build_cut scales pages
    off = np.array([wz.px0 * t - p.win.px0, p.win.height - ((wz.py0 + wz.height) * t - p.win.py0), 0.0])
    o = (r.origin.reshape(-1, 3).astype(np.float64) - off) / t
    d = r.direction.reshape(-1, 3).astype(np.float64) / t
    bmin = (np.array([0.0, 0.0, cut.z_floor - 1e-6]) - off) / t
    bmax = (np.array([p.win.width, p.win.height, cut.z_top + 1e-6]) - off) / t
    v = ref.view_reference(frame.astype(np.float64) / t, "voxel", o, d, bmin, bmax, delta=DELTA / t)
    return v, v.position * t + off


@pytest.mark.parametrize("camera", ["perspective", "ortho", "grazing", "inside"])
@pytest.mark.parametrize("which,dz", [("syn", 0), ("syn", 1), ("sf", 0)], ids=["syn-z17", "syn-z16", "sf-z13"])
def test_one_level_voxel_matches_single_texture_reference(which, dz, camera, request):
    rc.gl_context_or_skip()
    ts = request.getfixturevalue(which)
    p = S.pyramid_from_tilejson(ts.tilejson)
    z = p.maxzoom - dz
    cut = S.cut_from_tileset(ts, S.one_zoom(p, z), "voxel", exaggeration=1.0 if which == "syn" else 4.0)
    cam = SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top)[camera]
    v = None
    for mode in ("dda", "maxmip"):
        r = S.render_cut(cut, cam, size=SIZE, mode=mode)
        if v is None:
            v, pos = _one_level_reference(ts, cut, z, r)
        gh = r.hit.ravel()
        ok = ~v.ambiguous
        both = gh & v.hit & ok
        err = np.linalg.norm(r.position.reshape(-1, 3)[both] - pos[both], axis=1)
        st = {"mode": mode, "ambiguous": int(v.ambiguous.sum()), "hits": int(gh.sum()),
              "mismatch": int(((gh != v.hit) & ok).sum()), "max_err": float(err.max()) if err.size else 0.0,
              "exhausted": int(r.exhausted.sum())}
        assert st["exhausted"] == 0, st
        assert st["ambiguous"] <= 0.01 * gh.size, st
        assert st["mismatch"] == 0, st
        assert st["max_err"] <= POS_TOL, st
        assert st["hits"] > 0.05 * gh.size, st
        assert set(np.unique(r.zoom[r.hit])) == {z} and (r.zoom[~r.hit] == -1).all()


# ---- every cut against the CutCaster port ------------------------------------------------

@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("camera", ["perspective", "grazing", "inside", "across_x", "across_y", "ortho_down_the_border"])
def test_mixed_cut_matches_cutcaster(syn, surface, camera):
    p = S.pyramid_from_tilejson(syn.tilejson)
    drawn = mixed_cut(p)
    cut = S.cut_from_tileset(syn, drawn, surface)
    cams = dict(SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top),
                **border_cameras(p, cut.z_floor, cut.z_top))
    runs = compare_modes(cut, cams[camera])
    for r, v, st in runs:
        print(camera, surface, st)
        assert_agrees(st)
        if camera.startswith("across") or camera.startswith("ortho"):
            assert len(st["zooms"]) >= 2, st          # the view really spans a level border
        assert r.resident_bytes == len(drawn) * 699_048 == cut.resident_bytes     # heights + chain + colour with mips
    # the max chain skips cells: fewer fetches than every cell's
    assert runs[1][2]["mean_fetches"] < runs[0][2]["mean_fetches"], [st for _, _, st in runs]


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("seed", [1, 2])
def test_walls_at_every_level_border_match_cutcaster(syn, surface, seed):
    """Random cuts whose pages step up by 3 texels a level (every level border is a wall), with
    holes: the grazing and border views must hit every wall the reference hits."""
    p = S.pyramid_from_tilejson(syn.tilejson)
    rng = np.random.default_rng(seed)
    drawn = SR.random_cut(p, rng, p_split=0.5)
    cut = S.build_cut(p, drawn, SR.level_offset_pages(p, drawn, rng), surface)
    assert len({d[0] for d in drawn}) >= 2
    cams = dict(SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top),
                **border_cameras(p, cut.z_floor, cut.z_top))
    for name in ("grazing", "across_x", "across_y", "perspective"):
        for _, _, st in compare_modes(cut, cams[name]):
            print(name, surface, st)
            assert_agrees(st), name


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_real_dem_mixed_cut_matches_cutcaster(sf, surface):
    p = S.pyramid_from_tilejson(sf.tilejson)
    drawn = SR.random_cut(p, np.random.default_rng(4), p_split=0.6)
    assert len({d[0] for d in drawn}) >= 2, drawn
    cut = S.cut_from_tileset(sf, drawn, surface, exaggeration=4.0)
    assert np.isnan(cut.pages).any()        # the void collar
    cams = dict(SR.cameras_for_frame(p.win.width, p.win.height, cut.z_floor, cut.z_top),
                **border_cameras(p, cut.z_floor, cut.z_top))
    for name in ("perspective", "grazing", "across_x"):
        for _, _, st in compare_modes(cut, cams[name]):
            print(name, surface, st)
            assert_agrees(st, min_hits=0.02), name


# ---- hard shadows through the same descent ------------------------------------------------

SUN = np.array([-0.6, 0.3, 0.6]) / np.linalg.norm([-0.6, 0.3, 0.6])   # behind the across_x camera, 42 deg up


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_hard_shadows_match_cutcaster_across_borders(syn, surface):
    """Shadow rays from the GPU's hit points towards a low sun, cast with CutCaster: the GPU's
    lit/shadowed answer agrees on every decidable pixel, and some shadows fall across node borders
    (occluder and receiver in different drawn nodes)."""
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(syn.tilejson)
    cut = S.cut_from_tileset(syn, mixed_cut(p), surface)
    cam = border_cameras(p, cut.z_floor, cut.z_top)["across_x"]
    caster = SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, surface)
    for mode in ("dda", "maxmip"):
        r = S.render_cut(cut, cam, size=SIZE, mode=mode, shadows="hard", sun=SUN)
        v = SR.cut_reference(caster, r.origin.reshape(-1, 3), r.direction.reshape(-1, 3), delta=DELTA, pos_tol=AMBIGUOUS_POS)
        idx = np.nonzero(r.hit.ravel() & v.hit & ~v.ambiguous)[0]
        pos = r.position.reshape(-1, 3).astype(np.float64)
        gpu_lit = r.light.ravel()
        stats = {"mode": mode, "pixels": len(idx), "undecidable": 0, "mismatch": 0, "shadowed": 0, "across": 0}
        for i in idx:
            view = caster.cast(r.origin.reshape(-1, 3)[i], r.direction.reshape(-1, 3)[i])
            nrm, tie, _ = caster.hit_normal(r.origin.reshape(-1, 3)[i], r.direction.reshape(-1, 3)[i], view)
            o = pos[i] + nrm * 1e-3
            e = SR.perpendicular(SUN[None])[0]
            hits = [caster.cast(o + e * s, SUN) for s in (0.0, DELTA, -DELTA)]
            if tie or len({h is None for h in hits}) > 1:
                stats["undecidable"] += 1
                continue
            shadowed = hits[0] is not None
            stats["mismatch"] += int(shadowed != (gpu_lit[i] == 0.0))
            stats["shadowed"] += int(shadowed)
            stats["across"] += int(shadowed and hits[0].node != view.node)
        print(surface, stats)
        assert stats["mismatch"] == 0, stats
        assert stats["undecidable"] <= 0.01 * stats["pixels"] + 2, stats
        assert 0.1 * stats["pixels"] < stats["shadowed"] < 0.9 * stats["pixels"], stats
        assert stats["across"] > 0, stats
