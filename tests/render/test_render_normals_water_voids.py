"""Two shading fixes against the CPU reference, per pixel.

Normals at the box's cut faces: a camera below the terrain sees the box's bottom face (the view
ray is inside the terrain when it enters the box), and a camera low beside the map sees its side
faces; the normal there is the face's, not the surface's (reference.hit_normals). Bilinear walls
seen through a hole: a ray that enters a cell under its patch from a void cell hits the cell's side,
whose normal it takes. Checked through the normals debug view (colour = n * 0.5 + 0.5) for both
surface models and both exact modes.

Water over voids: voids are holes, and a hole holds no water (reference.bed_exists): the per-pixel
water flag matches the reference, and pixels whose view ray meets the plane over the void are dry.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tests.render import render_cases as rc
from tests.render import reference as ref
from server.headless import frame
from server.headless import render as R

pytestmark = pytest.mark.gl   # every test here draws through EGL

SIZE = (96, 72)


def normals_compare(h, cam, mode, surface):
    """The normals view against reference.hit_normals on the pixels where both hit (and the
    reference is decidable): got and expected normals, the box-entry mask, and the rays and
    reference hits of those pixels (o, d, t, cell) for further checks."""
    r = R.render(h, None, cam, mode=mode, surface=surface, size=SIZE, debug="normals")
    f = ref.frame_of(r)
    v = f.view(r.origin, r.direction)
    both = r.hit.ravel() & v.hit & ~v.ambiguous
    if surface == "bilinear":       # the smooth normal's edge samples are host detail (StreamFrame.edge_distance)
        t0, _ = f.box_interval(r.origin, r.direction)
        entry = (t0 > 0) & (v.t <= t0)
        both &= entry | ~(v.hit & (f.edge_distance(v.position) < 1.5))
    o = r.origin.reshape(-1, 3).astype(np.float64)[both]
    d = r.direction.reshape(-1, 3).astype(np.float64)[both]
    n = f.hit_normals(o, d, v.t[both], v.cell[both])
    t0, _ = f.box_interval(o, d)
    entry = (t0 > 0) & (v.t[both] <= t0)
    got = r.image[..., :3].reshape(-1, 3)[both].astype(float) / 255.0 * 2.0 - 1.0
    return SimpleNamespace(got=got, n=n, entry=entry, o=o, d=d, t=v.t[both], cell=v.cell[both], frame=f)


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_normals_seen_from_below_the_terrain(mode, surface):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    rows, cols = h.shape
    low = float(np.nanmin(h))
    cam = {"projection": "perspective", "eye": [cols * 0.45, rows * 0.4, low - 30.0],
           "target": [cols * 0.5, rows * 0.5, low + 5.0], "up": [0, 1, 0], "fovy_deg": 70}
    c = normals_compare(h, cam, mode, surface)
    # most hits are on the bottom face; some go up through the hole and meet the terrain inside
    assert c.entry.mean() > 0.5 and (~c.entry).sum() > 10
    assert np.all(c.n[c.entry] == [0.0, 0.0, -1.0])
    assert np.abs(c.got - c.n).max() <= 2.5 / 255 * 2


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_normals_on_the_side_faces(surface):
    rc.gl_context_or_skip()
    h = rc.fractal()
    rows, cols = h.shape
    low, top = float(np.nanmin(h)), float(np.nanmax(h))
    cam = {"projection": "perspective", "eye": [-25.0, -20.0, low + 0.4 * (top - low)],
           "target": [cols * 0.5, rows * 0.5, low + 0.3 * (top - low)], "up": [0, 0, 1], "fovy_deg": 60}
    c = normals_compare(h, cam, "maxmip", surface)
    side = c.entry & (c.n[:, 2] == 0)
    assert side.sum() > 100
    assert np.abs(c.got - c.n).max() <= 2.5 / 255 * 2


@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_bilinear_walls_seen_through_a_hole(mode):
    """Rays that go down into a large hole and on under the surface enter the cells beyond it
    through their open sides: those hits take the side's normal (reference.wall_normals), every
    other hit the patch normal, as the reference says."""
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    h[10:46, 20:52] = np.nan                      # a hole much larger than the hills are high
    rows, cols = h.shape
    top = float(np.nanmax(h))
    cam = {"projection": "perspective", "eye": [cols * 0.5, rows * 0.5 + 8.0, top + 12.0],
           "target": [cols * 0.5, rows * 0.5 - 14.0, 0.0], "up": [0, 0, 1], "fovy_deg": 70}
    c = normals_compare(h, cam, mode, "bilinear")
    wall, _ = c.frame.wall_normals(c.o, c.d, c.t, c.cell)
    wall &= ~c.entry
    assert wall.sum() > 50, f"the view should see the hole's far walls ({wall.sum()} pixels)"
    assert (~wall & ~c.entry).sum() > 50, "and the surface around the hole"
    assert np.all(c.n[wall][:, 2] == 0.0) and np.all(np.abs(c.n[wall]).sum(axis=1) == 1.0)
    assert np.abs(c.got - c.n).max() <= 2.5 / 255 * 2


@pytest.mark.parametrize("camera", ["perspective", "grazing"])
def test_classic_hits_keep_the_patch_normal(camera):
    """classic's hits are samples already below the surface, not cell entries: none may take a wall's
    horizontal normal (on the grazing view, entering through the box's x face, its samples all lie on
    cell sides)."""
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)[camera]
    r = R.render(h, None, cam, mode="classic", surface="bilinear", size=SIZE, debug="normals")
    o = r.origin[r.hit].astype(np.float64)
    d = r.direction[r.hit].astype(np.float64)
    t0, _ = ref.box_interval(r.scene.box_min, r.scene.box_max, o, d)
    inner = r.t[r.hit] > t0 + 1e-3                     # not on the box's cut faces
    nz = r.image[..., 2][r.hit].astype(float) / 255.0 * 2.0 - 1.0
    assert inner.sum() > 200, inner.sum()
    assert nz[inner].min() > 0.05, f"{int((nz[inner] <= 0.05).sum())} classic hits shaded as walls"


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_no_water_over_voids(mode, surface):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    h[5:30, 8:40] = np.nan                        # a large hole reaching below the water level
    level = float(np.nanpercentile(h, 60))
    cam = dict(rc.cameras_for(h)["perspective"], water={"level": level, "tint": 0.1})
    r = R.render(h, None, cam, mode=mode, surface=surface, size=SIZE)
    f = ref.frame_of(r)
    v = f.view(r.origin, r.direction, water_level=level)
    ok = ~v.ambiguous
    assert np.array_equal(r.water.ravel()[ok], v.water[ok])
    # the view rays that meet the plane inside the box before the terrain, over the hole
    o = r.origin.reshape(-1, 3).astype(np.float64)
    d = r.direction.reshape(-1, 3).astype(np.float64)
    t0, t1 = f.box_interval(o, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        tw = (level - o[:, 2]) / d[:, 2]
    plane = (o[:, 2] > level) & (d[:, 2] < 0) & (tw >= t0) & (tw <= t1) & (~v.hit | (tw < v.t))
    pw = o + d * np.where(plane, tw, 0.0)[:, None]
    over_void = plane & ~f.bed_exists(pw)
    assert over_void.sum() > 50, "the view should see the plane over the hole"
    assert not r.water.ravel()[over_void & ok].any()
    assert r.water.mean() > 0.05


@pytest.mark.parametrize("tint", [0.0, 0.2])
def test_water_colour_is_schlick_fresnel_of_bed_and_sky(tint):
    """Over a flat bed the reflected ray always sees the sky, so every water pixel must equal
    mix(mix(bed, water colour, 1 - exp(-tint * depth)), sky(reflected), F), F = 0.02 + 0.98 (1 - cos)^5,
    with bed the same pixel rendered dry and depth the path length below the surface (texels)."""
    rc.gl_context_or_skip()
    n = 48
    h = np.zeros((n, n), np.float32)
    y, x = np.mgrid[0:n, 0:n]
    colour = np.zeros((n, n, 4), np.uint8)
    colour[..., 0] = 60 + 120 * ((x // 6 + y // 6) % 2)
    colour[..., 1] = 90 + 2 * x
    colour[..., 2] = 40 + 2 * y
    colour[..., 3] = 255
    level, wc = 3.0, (0.05, 0.18, 0.28)
    base = {"projection": "perspective", "eye": [-20.0, -25.0, 30.0], "target": [n / 2, n / 2, 0.0],
            "up": [0, 0, 1], "fovy_deg": 50}
    dry = R.render(h, colour, base, mode="maxmip", surface="bilinear", size=SIZE)
    wet = R.render(h, colour, dict(base, water={"level": level, "tint": tint, "colour": list(wc)}),
                   mode="maxmip", surface="bilinear", size=SIZE)
    px = wet.water & dry.hit & wet.hit
    assert px.sum() > 500
    d = wet.direction[px].astype(np.float64)
    o = wet.origin[px].astype(np.float64)
    tw = (level - o[:, 2]) / d[:, 2]
    depth = wet.t[px].astype(np.float64) - tw
    bed = dry.image[px][:, :3] / 255.0
    bed = bed + (np.array(wc) - bed) * (1 - np.exp(-tint * depth))[:, None]
    cosi = np.clip(-d[:, 2], 0, 1)
    f = 0.02 + 0.98 * (1 - cosi) ** 5
    refl = d * [1, 1, -1]
    sky = frame.sky(refl[None])[0, :, :3] / 255.0
    expect = bed + (sky - bed) * f[:, None]
    got = wet.image[px][:, :3] / 255.0
    assert np.abs(got - expect).max() <= 2.5 / 255
