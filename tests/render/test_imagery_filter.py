"""Filtered colour at the colour's own resolution (issue 15 item 2, docs/imagery.md "Sampling"):
albedoAt() in web/shaders/_stream_surface.glsl against its CPU twin tests/render/colour_reference.py.

The set: a 512^2-texel window at Zh = 16 (2 x 2 pages of 256^2, all drawn), colour max zoom 18; a
flat surface at z = 5 frame units (so every surface normal is (0, 0, 1) and the lighting of a hit
is the constant ambient + (1 - ambient) L.z). Refinement colour tiles: the four z17 children of
the south-west page and the four z18 children of its south-west child.

Tolerances (stated):
- (a) GPU against the twin: the shaded colour of every decidable hit pixel (the twin's colour node
  the same under footprint x (1 +- 1e-4) and p +- 1e-3: else the pixel sits on a level or quadrant
  switch and is not decidable) within 2/255 per channel (the RGBA8 rounding, 0.5/255, plus float32
  positions and log2); each of z16, z17, z18 serves at least 3 % of the hits;
- (b) continuity across a colour page border with a resident same-zoom neighbour (two drawn z16
  pages; two z17 refinement tiles), straight down at 1/8 frame unit a pixel over per-texel noise:
  the step between the two pixels either side of the border <= (pixel / texel) x the largest
  texel-to-texel difference + 2/255 (what bilinear across the border allows); the same cut with
  its neighbour fields cleared (a clamped seam) steps by more than that;
- reflections: the colour of a reflected hit is the twin's at the footprint of the whole path eye ->
  water -> hit, within 2/255 on every decidable reflected pixel over a deep bed;
- (c) close-up: a checkerboard of 1-frame-unit squares seen at 1/16 frame unit a pixel has >= 2.5x
  the gradient energy with the z18 refinement than without it (the z16 page: the squares are 1
  texel, blurred over 16 pixels; at z18 over 4); far: the same checkerboard on a z16 page (1 texel
  squares) at 3.3 frame units a pixel renders within 2/255 of its mean (the mips), where the
  nearest texel (the old texelFetch) is off by about half the contrast and the same cut without
  mips (levels 1.. the level-0 texels subsampled, what an unfiltered fetch would read) fails the bound.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ingest.synthetic import make_terrain
from server.headless import stream_render as S
from tests.render import colour_reference as CR
from tests.render import render_cases as rc

pytestmark = [pytest.mark.gl]

ZH = 16
TJ = {"bounds": list(make_terrain(512, maxzoom=ZH).bounds), "minzoom": ZH - 1, "maxzoom": ZH,
      "color_tiles": ["colour/{z}/{x}/{y}.png"], "color_maxzoom": ZH + 2}
Z0 = 5.0
TOL = 2.0 / 255
SUN = (0.3, 0.2, 0.93)
AMBIENT = 0.4


def _pyramid():
    return S.pyramid_from_tilejson(TJ)


def _keys(p):
    """The drawn z16 pages, and the keys of the refinement tiles by origin."""
    drawn = S.one_zoom(p, ZH)
    at = {p.origin(*d): d for d in drawn}
    sw = at[(0.0, 0.0)]
    kids = [(ZH + 1, 2 * sw[1] + dx, 2 * sw[2] + dy) for dx, dy in S.QUADRANTS]
    k0 = kids[0]
    grand = [(ZH + 2, 2 * k0[1] + dx, 2 * k0[2] + dy) for dx, dy in S.QUADRANTS]
    return drawn, at, kids, grand


def _texel_centres(p, key):
    """Frame x (T,) and y (T,) of the tile's texel centres, y row 0 = north (a page's row order)."""
    T = p.tile_size
    ox, oy = p.origin(*key)
    t = p.texel(key[0])
    x = ox + (np.arange(T) + 0.5) * t
    y = (oy + (np.arange(T) + 0.5) * t)[::-1]
    return x, y


def _content(kind: str):
    """colour(p, key) -> T x T x 4 uint8, row 0 north."""
    def levels(p, key):
        # distinct per zoom: z16 reddish, z17 greenish, z18 bluish noise (seeded by the tile)
        T = p.tile_size
        rng = np.random.default_rng(hash(key) % (1 << 32))
        base = {ZH: (200, 60, 40), ZH + 1: (50, 190, 60), ZH + 2: (40, 70, 210)}[key[0]]
        c = np.clip(np.array(base)[None, None, :] + rng.integers(-40, 41, (T, T, 3)), 0, 255)
        return np.concatenate([c, np.full((T, T, 1), 255)], axis=2).astype(np.uint8)

    def noise(p, key):
        T = p.tile_size
        rng = np.random.default_rng(1 + hash(key) % (1 << 32))
        return np.concatenate([rng.integers(0, 256, (T, T, 3)), np.full((T, T, 1), 255)], axis=2).astype(np.uint8)

    def checker(p, key):
        x, y = _texel_centres(p, key)
        odd = (np.floor(x)[None, :] + np.floor(y)[:, None]) % 2 == 1
        v = np.where(odd, 225, 30).astype(np.uint8)
        return np.stack([v, v, v, np.full_like(v, 255)], axis=2)

    return {"levels": levels, "noise": noise, "checker": checker}[kind]


def make_cut(kind: str, surface: str = "bilinear", refine: str = "both") -> S.Cut:
    """The test cut: flat at Z0, colour ``kind``; refine: "both" (z17 and z18), "z17", "none"."""
    p = _pyramid()
    drawn, _, kids, grand = _keys(p)
    T = p.tile_size
    col = _content(kind)
    keys = {"both": kids + grand, "z17": kids, "none": []}[refine]
    flat = np.full((T, T), Z0)
    return S.build_cut(p, drawn, lambda z, x, y: flat, surface, scale=1.0,
                       colour=lambda z, x, y: col(p, (z, x, y)), refine={k: col(p, k) for k in keys})


def _down(cx, cy, size, px, **extra):
    """Orthographic straight down at px frame units a pixel, the image centred at (cx, cy)."""
    return dict({"projection": "orthographic", "eye": [cx, cy, Z0 + 40.0], "target": [cx, cy, 0.0],
                 "up": [0, 1, 0], "ortho_height": px * size[1], "atmosphere": False}, **extra)


def _render(cut, cam, size, **kw):
    return S.render_cut(cut, cam, size=size, mode="maxmip", atmosphere=False, **kw)


@pytest.mark.parametrize("surface", ["bilinear", "voxel"])
def test_filtered_colour_equals_the_cpu_twin(surface):
    """A low perspective view over the refined corner: near pixels take z18, then z17, far ones the
    z16 pages' mips; the lit colour equals the twin's albedo x the flat surface's light."""
    rc.gl_context_or_skip()
    cut = make_cut("levels", surface)
    size = (96, 72)
    cam = {"projection": "perspective", "eye": [20.0, 10.0, Z0 + 9.0], "target": [150.0, 120.0, Z0 - 12.0],
           "fovy_deg": 50, "atmosphere": False}
    r = _render(cut, cam, size, sun=SUN, ambient=AMBIENT)
    sun = np.array(SUN) / np.linalg.norm(SUN)
    k = AMBIENT + (1 - AMBIENT) * sun[2]
    w = CR.footprint(cam, size, r.t)
    got = r.image[..., :3].astype(np.float64) / 255.0
    err, zs, undecided = [], {}, 0
    for i, j in zip(*np.nonzero(r.hit)):
        p = r.position[i, j].astype(np.float64)
        node = int(r.node[i, j])
        n = CR.colour_node(cut, node, p, w[i, j])
        alts = {CR.colour_node(cut, node, p + np.array([dx, dy, 0.0]), w[i, j] * f)
                for dx in (-1e-3, 1e-3) for dy in (-1e-3, 1e-3) for f in (1 - 1e-4, 1 + 1e-4)}
        if alts != {n}:
            undecided += 1
            continue
        want = CR.colour_at(cut, node, p, w[i, j]) * k
        err.append(np.abs(got[i, j] - want).max())
        z = int(cut.colour_table.table[n, 1, 2])
        zs[z] = zs.get(z, 0) + 1
    err = np.array(err)
    hits = int(r.hit.sum())
    # the fetch cost: the same view without colour (the geometry's fetches; the old nearest-texel
    # albedoAt read two node fields on top of them and counted no colour texel)
    bare = make_cut("levels", surface)
    bare.colour = bare.colour_table = bare.colour_levels = None
    rb = _render(bare, cam, size, sun=SUN, ambient=AMBIENT)
    geo, new = float(rb.fetches[r.hit].mean()), float(r.fetches[r.hit].mean())
    print({"surface": surface, "hits": hits, "undecided": undecided, "pixels_by_colour_zoom": zs,
           "max_err_255": float(err.max() * 255), "mean_fetches_per_hit": {"geometry": geo, "nearest": geo + 2,
                                                                          "filtered": new}})
    assert np.array_equal(rb.hit, r.hit) and new >= geo + 6      # field 7, the node, four texels at least
    assert hits > 0.5 * r.hit.size and undecided <= 0.02 * hits
    assert set(zs) == {ZH, ZH + 1, ZH + 2} and min(zs.values()) >= 0.03 * hits, zs
    assert err.max() <= TOL, np.sort(err)[-5:] * 255


def test_reflected_colour_takes_the_whole_path_as_footprint():
    """Water at z = 6 over the flat floor west of x = 100, a plateau (z = 30) east of it: the reflected
    rays hit the plateau's wall, and their colour (distinct per zoom) is the twin's at the footprint of
    the whole path eye -> water -> hit (about 0.95 frame units: z17 there; the reflected leg alone
    would pick z18). Ambient 1 and a very dark water tint: a pixel is water colour x (1 - F) + the
    reflected albedo x F (Schlick, F0 = 0.02), within 2/255."""
    rc.gl_context_or_skip()
    p = _pyramid()
    drawn, _, kids, grand = _keys(p)
    col = _content("levels")

    def page(z, x, y):
        xs, _ = _texel_centres(p, (z, x, y))
        return np.broadcast_to(np.where(xs >= 100.0, 30.0, Z0), (p.tile_size, p.tile_size))

    cut = S.build_cut(p, drawn, page, "bilinear", scale=1.0, colour=lambda z, x, y: col(p, (z, x, y)),
                      refine={k: col(p, k) for k in kids + grand})
    size = (96, 72)
    water = (0.05, 0.1, 0.3)
    cam = {"projection": "perspective", "eye": [30.0, 60.0, 9.0], "target": [100.0, 62.0, 5.5], "fovy_deg": 50,
           "atmosphere": False, "water": {"level": 6.0, "colour": list(water), "tint": 50.0}}
    r = _render(cut, cam, size, ambient=1.0)
    spread = CR.pixel_spread(cam, size)
    got = r.image[..., :3].astype(np.float64) / 255.0
    err, zs, undecided = [], {}, 0
    deep = ~r.hit | (r.t - r.water_t > 0.2)        # the bed is the water colour (exp(-50 x 0.2) < 5e-5)
    for i, j in zip(*np.nonzero(r.water & np.isfinite(r.reflect_t) & deep)):
        o, d = r.origin[i, j].astype(np.float32), r.direction[i, j].astype(np.float32)
        pw = o + d * np.float32(r.water_t[i, j])
        rd = np.array([d[0], d[1], -d[2]], np.float32)
        pr = (pw + np.array([0, 0, 1e-3], np.float32) + rd * np.float32(r.reflect_t[i, j])).astype(np.float64)
        w = spread * (float(r.water_t[i, j]) + float(r.reflect_t[i, j]))
        node = CR.drawn_node_at(cut, pr)
        n = CR.colour_node(cut, node, pr, w)
        alts = {CR.colour_node(cut, node, pr + np.array([dx, dy, 0.0]), w * f)
                for dx in (-1e-3, 1e-3) for dy in (-1e-3, 1e-3) for f in (1 - 1e-3, 1 + 1e-3)}
        if alts != {n}:
            undecided += 1
            continue
        fres = 0.02 + 0.98 * (1.0 - min(1.0, max(0.0, -float(d[2])))) ** 5
        want = np.array(water) * (1 - fres) + CR.colour_at(cut, node, pr, w) * fres
        err.append(np.abs(got[i, j] - want).max())
        z = int(cut.colour_table.table[n, 1, 2])
        zs[z] = zs.get(z, 0) + 1
    err = np.array(err)
    print({"reflected_pixels": len(err) + undecided, "undecided": undecided, "by_colour_zoom": zs,
           "max_err_255": float(err.max() * 255)})
    assert len(err) >= 200 and undecided <= 0.05 * len(err) and zs.get(ZH + 1, 0) >= 0.5 * len(err), zs
    assert err.max() <= TOL, np.sort(err)[-5:] * 255


def _seam_steps(r, seam_col: int) -> np.ndarray:
    """|colour step| (0..1) between pixel columns seam_col - 1 and seam_col, every row and channel."""
    img = r.image[..., :3].astype(np.float64) / 255.0
    assert r.hit.all()
    return np.abs(img[:, seam_col] - img[:, seam_col - 1])


@pytest.mark.parametrize("where", ["z16 pages", "z17 refinement tiles"])
def test_colour_is_continuous_across_a_page_border(where):
    """Straight down over a border of two resident same-zoom colour tiles (per-texel noise): the step
    across it is what bilinear filtering between the two border texels allows; clearing the
    neighbour fields (a clamped seam) breaks it."""
    rc.gl_context_or_skip()
    cut = make_cut("noise", refine="z17")
    px, size = 1.0 / 8, (32, 48)
    # x = 256 between the NW and NE z16 pages (no refinement there); x = 128 between the z17 NW and
    # NE children of the south-west page
    cx, cy, texel = (256.0, 400.0, 1.0) if where == "z16 pages" else (128.0, 190.0, 0.5)
    cam = _down(cx, cy, size, px)
    r = _render(cut, cam, size, ambient=1.0)
    zs = {int(cut.colour_table.table[CR.colour_node(cut, int(n), p, px), 1, 2])
          for n, p in zip(r.node.ravel(), r.position.reshape(-1, 3).astype(np.float64))}
    assert zs == {ZH if texel == 1.0 else ZH + 1}, zs
    bound = px / texel * 1.0 + TOL            # the noise spans 0..255: its largest texel difference ~ 1
    steps = _seam_steps(r, size[0] // 2)
    inner = np.abs(np.diff(r.image[..., :3].astype(np.float64) / 255.0, axis=1)).max()
    clamped = make_cut("noise", refine="z17")
    clamped.colour_table.table[:, 2:4] = -1.0
    rcl = _render(clamped, cam, size, ambient=1.0)
    csteps = _seam_steps(rcl, size[0] // 2)
    print({"where": where, "bound_255": bound * 255, "seam_max_255": steps.max() * 255, "inner_max_255": inner * 255,
           "clamped_seam_max_255": csteps.max() * 255})
    assert steps.max() <= bound and inner <= bound
    assert csteps.max() > 2 * bound


def _energy(img: np.ndarray) -> float:
    g = img[..., 0].astype(np.float64) / 255.0
    return float((np.diff(g, axis=0) ** 2).sum() + (np.diff(g, axis=1) ** 2).sum())


def test_refinement_sharpens_a_close_up():
    """1/16 frame unit a pixel over the z18 corner: the checkerboard's edges are 4 pixels wide with the
    refinement, 16 without (the z16 page), so the gradient energy is >= 2.5x."""
    rc.gl_context_or_skip()
    size, px = (64, 64), 1.0 / 16
    cam = _down(60.3, 61.7, size, px)
    fine = _render(make_cut("checker"), cam, size, ambient=1.0)
    coarse = _render(make_cut("checker", refine="none"), cam, size, ambient=1.0)
    ef, ec = _energy(fine.image), _energy(coarse.image)
    span = lambda r: int(r.image[..., 0].max()) - int(r.image[..., 0].min())  # noqa: E731
    print({"energy_refined": ef, "energy_page": ec, "ratio": ef / ec, "contrast": [span(fine), span(coarse)]})
    assert ef >= 2.5 * ec
    assert span(fine) >= 0.95 * (225 - 30)


def test_far_checkerboard_renders_its_mean():
    """3.3 frame units a pixel over a 1-texel checkerboard (a z16 page): the mips give its mean; the
    nearest texel aliases; a cut without mips fails the same bound."""
    rc.gl_context_or_skip()
    size, px = (48, 48), 3.3
    cam = _down(384.0, 384.0, size, px)
    cut = make_cut("checker", refine="none")
    r = _render(cut, cam, size, ambient=1.0)
    mean = cut.colour_levels[2][0, ..., 0].mean() / 255.0      # the page's 4 x 4 means (all equal)
    got = r.image[..., 0].astype(np.float64) / 255.0
    near = np.array([CR.nearest_at(cut, int(n), p.astype(np.float64))[0]
                     for n, p in zip(r.node.ravel(), r.position.reshape(-1, 3))])
    nomip = make_cut("checker", refine="none")
    top = len(nomip.colour_levels) - 1
    for k in range(1, top + 1):
        nomip.colour_levels[k] = np.ascontiguousarray(nomip.colour_levels[0][:, ::1 << k, ::1 << k])
    rn = _render(nomip, cam, size, ambient=1.0)
    gotn = rn.image[..., 0].astype(np.float64) / 255.0
    dev, dev_near, dev_nomip = (float(np.abs(a - mean).max()) for a in (got, near, gotn))
    print({"mean_255": mean * 255, "max_dev_255": dev * 255, "var_255": float(got.var() * 255 ** 2),
           "nearest_max_dev_255": dev_near * 255, "nearest_var_255": float(near.var() * 255 ** 2),
           "no_mips_max_dev_255": dev_nomip * 255})
    assert r.hit.all()
    assert dev <= TOL
    assert dev_near > 0.3 and dev_nomip > 0.3


def test_colour_mips_round_the_2x2_mean():
    """colour_mips: level k+1 = (a + b + c + d + 2) >> 2 of level k, alpha too, down to 1 x 1."""
    rng = np.random.default_rng(7)
    a = rng.integers(0, 256, (3, 8, 8, 4)).astype(np.uint8)
    lv = S.colour_mips(a)
    assert [m.shape for m in lv] == [(3, s, s, 4) for s in (8, 4, 2, 1)] and np.array_equal(lv[0], a)
    for k in range(3):
        v = lv[k].astype(np.int64)
        want = (v[:, 0::2, 0::2] + v[:, 0::2, 1::2] + v[:, 1::2, 0::2] + v[:, 1::2, 1::2] + 2) >> 2
        assert np.array_equal(lv[k + 1], want)
    assert S.colour_mips(np.array([[[[1, 2, 3, 4]]]], np.uint8))[-1].shape == (1, 1, 1, 4)
    with pytest.raises(S.RenderError, match="power of two"):
        S.colour_mips(np.zeros((6, 6, 4), np.uint8))


def test_colour_table_order_neighbours_and_bad_refinement():
    """build_colour_table: drawn tiles first (layer = page layer), then four slots per refined entry,
    breadth first; refinement layers in table order whatever order they are given; same-zoom resident
    neighbours; one-line errors naming a bad refinement tile."""
    p = _pyramid()
    drawn, at, kids, grand = _keys(p)
    ct = S.build_colour_table(p, drawn, grand[::-1] + kids[::-1])
    L = len(drawn)
    sw = drawn.index(at[(0.0, 0.0)])
    assert ct.nodes[:L] == drawn and ct.nodes[L:L + 4] == kids and ct.nodes[L + 4:] == grand
    assert ct.refinement == kids + grand and [ct.layer_of[k] for k in kids + grand] == list(range(L, L + 8))
    t = ct.table
    assert tuple(t[sw, 1, :2]) == (L, 4) and tuple(t[L, 1, :2]) == (L + 4, 4) and t[L + 1:L + 4, 1, 1].max() == 0
    assert t[L, 0, 2] == 0.5 and t[L + 4, 0, 2] == 0.25 and tuple(t[L + 3, 0, :2]) == (128.0, 128.0)
    # the z17 SW child: E neighbour the SE child, N the NW child, NE the NE child; W, S outside the set
    assert list(t[L, 2]) == [-1, L + 1, -1, L + 2] and list(t[L, 3]) == [-1, -1, -1, L + 3]
    # the drawn SW page: E and N neighbours the drawn pages there
    assert t[sw, 2, 1] == drawn.index(at[(256.0, 0.0)]) and t[sw, 2, 3] == drawn.index(at[(0.0, 256.0)])
    # only some of the children: absent slots have layer -1, neighbours -1
    part = S.build_colour_table(p, drawn, kids[:2])
    assert list(part.table[L:L + 4, 0, 3]) == [L, L + 1, -1, -1] and part.table[L + 2, 2:].max() == -1
    z, x, y = kids[0]
    for bad, msg in (([grand[0]], "no drawn or refinement parent"), ([drawn[0]], "is a drawn node"),
                     ([kids[0], kids[0]], "given twice"), ([(ZH + 3, 8 * x, 8 * y)], "above the colour max zoom"),
                     ([(ZH + 1, 2 * x - 2, y)], "outside the window")):
        with pytest.raises(S.RenderError, match=msg):
            S.build_colour_table(p, drawn, bad)
