"""Smooth shading on the bilinear surface of the stream program (issue 15 item 1): normalAt() in
web/shaders/_stream_surface.glsl against its CPU twin tests/render/normal_reference.py, through
the normals debug view (DEBUG_VIEW 3: colour = n / 2 + 1/2, RGBA8).

The set: a smooth synthetic surface (sines of 23..37 texel wavelengths, frame units) on a
1,024^2-texel window at z17 (4 x 4 pages of 256^2), drawn as one z16 page (the north-west quarter)
and twelve z17 pages, so same-zoom page borders and z16|z17 level borders both cross the set.

Tolerances (stated):
- GPU normal against the twin: max |component| difference <= 2.5 / 255 x 2 (the debug view's
  8-bit quantisation, as test_stream_effects) on every decidable surface hit, over both zooms and
  beside holes (one-sided differences; a hole across a page border too);
- continuity: rays straight down at x = edge -+ EPS (y = edge -+ EPS) on either side of the cell
  edges (the sample columns / rows) of z17 pages, 96 edges across a same-zoom page border: the jump
  |n(+) - n(-)| (max component) of the GPU's normals <= JUMP (two quantised normals and the change
  over 2 EPS), of the twin's (float64, at -+ TWIN_EPS = 1e-6) <= TWIN_JUMP = 1e-4; the old patch normal (normal_reference.
  patch_normal) at the same points jumps by more than JUMP on most of those edges;
- banding: the lit top-down image (no shadows, one constant albedo) along rows across 40 cells at
  4 pixels a cell: the RMS of the second difference of the GPU's row <= BAND levels of 255; the
  same points shaded with the patch normal (CPU) >= 3 BAND.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ingest.synthetic import make_terrain
from server.headless import stream_render as S
from tests.render import normal_reference as NR
from tests.render import render_cases as rc
from tests.render import stream_reference as SR

pytestmark = [pytest.mark.gl]

TJ = {"bounds": list(make_terrain(1024, maxzoom=17).bounds), "minzoom": 15, "maxzoom": 17}
EPS = 0.01           # frame units either side of an edge (float32 positions near 800 hold ~6e-5)
TWIN_EPS = 1e-6      # the same for the twin (float64)
TWIN_JUMP = 1e-4
JUMP = 0.02          # ~5 / 255: two 8-bit normals (1 / 255 each) and the change over 2 EPS
GPU_TOL = 2.5 / 255 * 2
BAND = 1.5           # levels of 255
SUN = np.array([0.55, 0.25, 0.8]) / np.linalg.norm([0.55, 0.25, 0.8])
AMBIENT = 0.25
GREY = 230


def height(x, y):
    """The smooth surface, frame units, at frame point (x, y)."""
    return (20.0 + 6.0 * np.sin(2 * np.pi * x / 37 + 0.3) * np.cos(2 * np.pi * y / 29)
            + 4.0 * np.sin(2 * np.pi * (x - 0.6 * y) / 23))


HOLES = [(700.0, 230.0, 740.0, 250.0), (760.0, 100.0, 775.0, 110.0)]   # frame x0, y0, x1, y1 (the 2nd across x = 768)


def smooth_cut(surface: str = "bilinear", holes: bool = False) -> S.Cut:
    """The test set: ``height`` sampled at texel centres, the NW z16 quarter and twelve z17 pages,
    one grey albedo; ``holes``: void samples in the HOLES rectangles."""
    p = S.pyramid_from_tilejson(TJ)
    z = p.maxzoom - 1
    x0, y0, _, _ = p.ranges[z - p.minzoom]
    drawn = [(z, x0, y0)]                                    # NW quarter at z16
    for dx, dy in ((1, 0), (0, 1), (1, 1)):
        drawn += [(z + 1, 2 * (x0 + dx) + a, 2 * (y0 + dy) + b) for b in (0, 1) for a in (0, 1)]
    T = p.tile_size

    def page(z, x, y):                                       # metres, row 0 = north
        ox, oy = p.origin(z, x, y)
        ts = p.texel(z)
        c = ox + (np.arange(T) + 0.5) * ts
        r = oy + (np.arange(T) + 0.5) * ts
        h = height(c[None, :], r[:, None])
        for x0, y0, x1, y1 in HOLES if holes else ():
            h[np.ix_((r >= y0) & (r < y1), (c >= x0) & (c < x1))] = np.nan
        return (h * p.metres_per_texel)[::-1]

    grey = np.full((T, T, 4), GREY, np.uint8)
    return S.build_cut(p, drawn, page, surface, colour=lambda z, x, y: grey)


@pytest.fixture(scope="module")
def cut():
    return smooth_cut()


@pytest.fixture(scope="module")
def caster(cut):
    return SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, cut.surface)


def _down(cx: float, cy: float, size, top: float, lo: float, **extra) -> dict:
    """Orthographic, straight down, one frame unit a pixel (size[1] pixels = ortho_height), image
    centre at (cx, cy): pixel (i, r) (r from the top) sees x = cx + i + 1/2 - W/2."""
    return dict({"projection": "orthographic", "eye": [cx, cy, top + 50.0], "target": [cx, cy, lo],
                 "up": [0, 1, 0], "ortho_height": float(size[1])}, **extra)


def _normals(r: S.StreamResult) -> np.ndarray:
    return r.image[..., :3].astype(np.float64) / 255.0 * 2.0 - 1.0


def _hit_at(caster, x: float, y: float):
    """The CutHit of the ray straight down onto (x, y)."""
    h = caster.cast((x, y, caster.top + 10.0), (0.0, 0.0, -1.0))
    assert h is not None, (x, y)
    return h


def test_gpu_normals_equal_the_cpu_twin(cut, caster):
    """An oblique view over both zooms and their borders: the normals view equals smooth_normal at
    the reference's hits within GPU_TOL on every decidable pixel that hit the surface (not a wall
    or the box's face: hitNormal's), and differs from the old patch normal (so this test can tell
    them apart)."""
    rc.gl_context_or_skip()
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    cam = {"projection": "perspective", "eye": [0.15 * W, -0.1 * H, cut.z_top + 0.25 * W],
           "target": [0.55 * W, 0.5 * H, cut.z_floor], "fovy_deg": 40}
    r = S.render_cut(cut, cam, size=(64, 48), mode="maxmip", debug="normals")
    v = SR.cut_reference(caster, r.origin.reshape(-1, 3), r.direction.reshape(-1, 3), delta=1e-3, pos_tol=0.05)
    got = _normals(r).reshape(-1, 3)
    o, d = r.origin.reshape(-1, 3).astype(np.float64), r.direction.reshape(-1, 3).astype(np.float64)
    idx = np.nonzero(r.hit.ravel() & v.hit & ~v.ambiguous)[0]
    err, old, zooms, other = [], [], set(), 0
    for i in idx:
        h = caster.cast(o[i], d[i])
        if caster.hit_normal(o[i], d[i], h)[2] != "surface":
            other += 1                        # a wall or box-entry hit (hitNormal's, not normalAt's)
            continue
        n = NR.smooth_normal(caster, h)
        err.append(np.abs(got[i] - n).max())
        old.append(np.abs(got[i] - NR.patch_normal(caster, h)).max())
        zooms.add(h.z)
    err, old = np.array(err), np.array(old)
    print({"pixels": len(idx), "walls_and_entries": other, "max_err": float(err.max()), "old_max": float(old.max()),
           "old_over_tol": int((old > GPU_TOL).sum()), "zooms": sorted(zooms)})
    assert len(err) > 0.5 * r.hit.size and other <= 0.01 * len(idx) and zooms == {16, 17}
    assert err.max() <= GPU_TOL, np.sort(err)[-5:]
    assert (old > GPU_TOL).sum() > 0.2 * len(err)


def test_gpu_normals_beside_holes_equal_the_cpu_twin():
    """Straight down over two holes (one inside a page, one across the z17 page border x = 768):
    beside a hole a sample's gradient is one-sided; the normals view equals smooth_normal within
    GPU_TOL on every decidable surface hit, and the one-sided samples are among them."""
    rc.gl_context_or_skip()
    cut = smooth_cut(holes=True)
    caster = SR.CutCaster(cut.pyramid, cut.drawn, cut.pages, cut.z_floor, cut.surface)
    size = (60, 90)
    r = S.render_cut(cut, _down(745.3, 175.3, (size[0] * 2, size[1] * 2), cut.z_top, cut.z_floor), size=size,
                     mode="maxmip", debug="normals")
    v = SR.cut_reference(caster, r.origin.reshape(-1, 3), r.direction.reshape(-1, 3), delta=1e-3, pos_tol=0.05)
    got = _normals(r).reshape(-1, 3)
    o, d = r.origin.reshape(-1, 3).astype(np.float64), r.direction.reshape(-1, 3).astype(np.float64)
    err, beside = [], 0
    for i in np.nonzero(r.hit.ravel() & v.hit & ~v.ambiguous)[0]:
        h = caster.cast(o[i], d[i])
        if caster.hit_normal(o[i], d[i], h)[2] != "surface":
            continue
        err.append(np.abs(got[i] - NR.smooth_normal(caster, h)).max())
        x, y = h.position[:2]
        beside += int(any(x0 - 2 <= x < x1 + 2 and y0 - 2 <= y < y1 + 2 for x0, y0, x1, y1 in HOLES))
    err = np.array(err)
    print({"surface_hits": len(err), "beside_holes": beside, "max_err": float(err.max()),
           "missed": int((~r.hit).sum())})
    assert (~r.hit).sum() > 50 and beside > 30 and len(err) > 0.8 * r.hit.sum()
    assert err.max() <= GPU_TOL, np.sort(err)[-5:]


def _pairs(cut, caster, axis: int, at: float):
    """Top-down renders on either side (-+ EPS along ``axis``, 0: x, 1: y) of the lines k + ``at``
    (at 1/2: the z17 cell edges, where the samples sit; at 0: the cell middles, among them the
    z17 page border at x = 768 / y = 256), 96 lines centred on that border, the other axis at cell
    fractions 1/4. Returns per pair the GPU normals' jump, the twin's and the patch normal's
    (float64, at the line -+ TWIN_EPS), the pairs whose two sides lie in different pages, and
    those within 2 of the border."""
    rc.gl_context_or_skip()
    long, short = 96, 24
    size = (long, short) if axis == 0 else (short, long)
    border = [768.0, 256.0][axis]
    out = []
    for s in (-EPS, EPS):
        c = [768.25, 256.25]
        c[axis] = border + 0.5 - at + s
        out.append(S.render_cut(cut, _down(c[0], c[1], size, cut.z_top, cut.z_floor), size=size, mode="dda",
                                debug="normals"))
    a, b = out
    assert a.hit.all() and b.hit.all() and (a.zoom == 17).all() and (b.zoom == 17).all()
    pa, pb = a.position.reshape(-1, 3).astype(np.float64), b.position.reshape(-1, 3).astype(np.float64)
    line = np.round(pa[:, axis] - at) + at
    assert (pa[:, axis] < line).all() and (pb[:, axis] > line).all()
    assert np.abs(pb[:, axis] - pa[:, axis] - 2 * EPS).max() < 1e-3
    na, nb = _normals(a).reshape(-1, 3), _normals(b).reshape(-1, 3)
    twin, patch = [], []
    for i in range(len(pa)):
        xa, xb = pa[i, :2].copy(), pa[i, :2].copy()       # the twin at the line -+ TWIN_EPS
        xa[axis], xb[axis] = line[i] - TWIN_EPS, line[i] + TWIN_EPS
        ha, hb = _hit_at(caster, *xa), _hit_at(caster, *xb)
        twin.append(np.abs(NR.smooth_normal(caster, ha) - NR.smooth_normal(caster, hb)).max())
        patch.append(np.abs(NR.patch_normal(caster, ha) - NR.patch_normal(caster, hb)).max())
    across = a.node.ravel() != b.node.ravel()
    return np.abs(na - nb).max(axis=1), np.array(twin), np.array(patch), across, np.abs(line - border) < 2.0


@pytest.mark.parametrize("axis", [0, 1], ids=["x", "y"])
def test_normals_continuous_across_cell_edges(cut, caster, axis):
    """Across every cell edge (the sample lines), those next to a same-zoom page border included
    (their gradients take the neighbour page's samples): the GPU normal's jump <= JUMP, the twin's
    <= 1e-3; the old patch normal jumps by more than JUMP on most edges."""
    gpu, twin, patch, across, near = _pairs(cut, caster, axis, 0.5)
    st = {"pairs": len(gpu), "gpu_max": float(gpu.max()), "gpu_near_border_max": float(gpu[near].max()),
          "twin_max": float(twin.max()), "patch_median": float(np.median(patch)), "patch_max": float(patch.max()),
          "patch_share_over_bound": float((patch > JUMP).mean())}
    print(st)
    assert near.sum() >= 4 * 24 and not across.any()
    assert gpu.max() <= JUMP, st
    assert twin.max() <= TWIN_JUMP, st
    assert (patch > JUMP).mean() > 0.5 and np.median(patch) > JUMP, st


@pytest.mark.parametrize("axis", [0, 1], ids=["x", "y"])
def test_normals_continuous_across_a_page_border(cut, caster, axis):
    """Across the cell middles, the z17 page border among them (the hit changes node there): the
    GPU normal's jump <= JUMP, the twin's <= 1e-3, at the border too."""
    gpu, twin, patch, across, near = _pairs(cut, caster, axis, 0.0)
    st = {"pairs": len(gpu), "border_pairs": int(across.sum()), "gpu_max": float(gpu.max()),
          "gpu_border_max": float(gpu[across].max()), "twin_border_max": float(twin[across].max()),
          "twin_max": float(twin.max())}
    print(st)
    assert across.sum() == 24, st                 # one line of pixel pairs straddles the border
    assert gpu.max() <= JUMP and twin.max() <= TWIN_JUMP, st


def test_level_border_jump_is_the_surface_step(cut, caster):
    """At a z16|z17 border each node keeps its own samples: the twin's normal on either side of
    x = 512 (TWIN_EPS away) is each node's own (reported, no bound: the surface itself steps there);
    on the z17 side the border samples beyond the page are missing (no same-zoom neighbour), so
    its gradients there are one-sided."""
    ys = 640.3 + np.arange(40) * 7.13
    jumps = []
    for y in ys:
        ha, hb = _hit_at(caster, 512.0 - TWIN_EPS, y), _hit_at(caster, 512.0 + TWIN_EPS, y)
        assert (ha.z, hb.z) == (16, 17)
        jumps.append(np.abs(NR.smooth_normal(caster, ha) - NR.smooth_normal(caster, hb)).max())
    print({"level_border_jump_median": float(np.median(jumps)), "max": float(np.max(jumps))})
    assert np.isfinite(jumps).all()


def _shade(n: np.ndarray) -> np.ndarray:
    """The lit grey with no shadows (shade(): albedo x (ambient + (1 - ambient) max(n.L, 0))), 0..255."""
    return np.round(GREY * (AMBIENT + (1 - AMBIENT) * np.maximum(n @ SUN, 0.0)))


def test_no_cell_grid_banding_in_a_lit_render(cut, caster):
    """Top-down, 4 pixels a cell, a sun and no shadows: along rows across 40 z17 cells the lit
    image's second difference (the grid shows as a kink at every cell edge) stays under BAND, while
    the patch normal's shading of the same points is kinked at every edge."""
    rc.gl_context_or_skip()
    size = (160, 8)
    cam = _down(768.3, 256.3, (size[0] / 4, size[1] / 4), cut.z_top, cut.z_floor,
                light={"kind": "sun", "direction": SUN.tolist(), "shadows": "none", "ambient": AMBIENT})
    r = S.render_cut(cut, cam, size=size, mode="dda")
    assert r.hit.all() and (r.zoom == 17).all()
    gpu = r.image[..., :3].astype(np.float64).mean(axis=2)
    pos = r.position.astype(np.float64)
    old, new = np.empty(size[::-1]), np.empty(size[::-1])
    for k in range(size[1]):
        for i in range(size[0]):
            h = _hit_at(caster, *pos[k, i, :2])
            old[k, i] = _shade(NR.patch_normal(caster, h))
            new[k, i] = _shade(NR.smooth_normal(caster, h))
    rms = lambda img: float(np.sqrt((np.diff(img, 2, axis=1) ** 2).mean()))  # noqa: E731
    corr = float(np.corrcoef(gpu.ravel(), new.ravel())[0, 1])
    st = {"gpu_rms_d2": rms(gpu), "twin_rms_d2": rms(new), "patch_rms_d2": rms(old), "corr_gpu_twin": corr,
          "gpu_std": float(gpu.std())}
    print(st)
    assert gpu.std() > 10, st                     # the light varies over the hills
    assert corr > 0.99, st                        # the GPU shades as the twin's normal does
    assert rms(gpu) <= BAND and rms(new) <= BAND, st
    assert rms(old) >= 3 * BAND, st
