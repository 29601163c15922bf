"""Shadows and water against the CPU reference, per pixel.

Hard shadows (sun and point light) and translucent shadows: the light visibility at every hit the
GPU and the reference agree on must match, except where nudging the shadow ray's origin by 2e-4
texel changes the reference's answer (counted; under 1 % of the lit-or-shadowed pixels). Penumbra:
zero wherever the hard shadow is shadowed, and within 0.02 of the reference elsewhere. Water: the
per-pixel 'view ray met the water first' flag matches the reference.
"""
from __future__ import annotations

import numpy as np
import pytest

from tests.render import render_cases as rc
from tests.render import reference as ref
from server.headless import render as R

pytestmark = pytest.mark.gl   # every test here draws through EGL

SIZE = (96, 72)


def light_compare(h, cam, mode, surface, shadows, light):
    cam = dict(cam, light=dict(light, shadows=shadows))
    r = R.render(h, None, cam, mode=mode, surface=surface, size=SIZE)
    s, f = r.scene, ref.frame_of(r)
    v = f.view(r.origin, r.direction)
    both = r.hit.ravel() & v.hit & ~v.ambiguous
    nrm = f.hit_normals(r.origin.reshape(-1, 3)[both].astype(np.float64),
                        r.direction.reshape(-1, 3)[both].astype(np.float64), v.t[both], v.cell[both])
    lv, amb = f.light(v.position[both], v.cell[both], normal=nrm, kind=s.light_kind, light=s.light,
                      shadows=shadows, translucency=s.translucency, penumbra_k=s.penumbra_k,
                      penumbra_min_t=s.penumbra_min_t)
    gl = r.light.ravel()[both].astype(np.float64)
    return r, gl, lv, amb


SUN = {"kind": "sun", "direction": [0.55, 0.25, 0.35]}


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("mode", ["dda", "maxmip"])
@pytest.mark.parametrize("light", ["sun", "point"])
def test_hard_shadows_match_reference(mode, surface, light):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["perspective"]
    spec = SUN if light == "sun" else {"kind": "point", "position": [10.0, 50.0, 18.0]}
    r, gl, lv, amb = light_compare(h, cam, mode, surface, "hard", spec)
    shadowed = lv < 0.5
    assert 0.05 < shadowed.mean() < 0.95, f"the view should show both lit and shadowed terrain ({shadowed.mean():.3f})"
    assert amb.sum() <= 0.01 * amb.size, amb.sum()
    bad = ((gl < 0.5) != shadowed) & ~amb
    assert bad.sum() == 0, f"{bad.sum()} of {bad.size} pixels lit/shadowed differently"
    assert r.exhausted.sum() == 0


@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_translucent_shadows_match_reference(mode):
    rc.gl_context_or_skip()
    h = rc.walls()
    cam = rc.cameras_for(h)["perspective"]
    r, gl, lv, amb = light_compare(h, cam, mode, "voxel", "translucent", dict(SUN, translucency=0.25))
    partial = (lv > 0) & (lv < 1)
    assert partial.sum() > 20, "walls one texel thick should let some light through"
    assert amb.sum() <= 0.01 * amb.size
    assert np.abs(gl - lv)[~amb].max() <= 1e-3


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_penumbra_matches_reference_and_is_dark_in_hard_shadow(surface):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["perspective"]
    _, hard, hard_ref, amb_h = light_compare(h, cam, "maxmip", surface, "hard", SUN)
    rd, pen_dda, _, _ = light_compare(h, cam, "dda", surface, "penumbra", SUN)
    rm, pen, pen_ref, amb = light_compare(h, cam, "maxmip", surface, "penumbra", SUN)
    ok = ~amb & ~amb_h
    assert np.all(pen[(hard_ref < 0.5) & ok] == 0.0)
    soft = (pen_ref > 0) & (pen_ref < 1)
    assert soft.sum() > 20, "a penumbra should exist"
    assert np.abs(pen - pen_ref)[ok].max() <= 0.02
    # maxmip's penumbra skip test is exact: same answer as visiting every cell
    np.testing.assert_allclose(pen, pen_dda, atol=2e-3)


@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_water_flag_matches_reference(mode):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    level = float(np.nanpercentile(h, 40))
    cam = dict(rc.cameras_for(h)["perspective"], water={"level": level, "tint": 0.1})
    r = R.render(h, None, cam, mode=mode, surface="bilinear", size=SIZE)
    v = ref.frame_of(r).view(r.origin, r.direction, water_level=level)
    ok = ~v.ambiguous
    assert 0.05 < v.water.mean() < 0.9
    assert np.array_equal(r.water.ravel()[ok], v.water[ok])
    # water pixels are bluer than the dry terrain around them (reflection + tint, not terrain)
    img = r.image[..., :3].astype(float)
    wet, dry = r.water, r.hit & ~r.water
    assert img[wet][:, 2].mean() - img[wet][:, 0].mean() > img[dry][:, 2].mean() - img[dry][:, 0].mean()
