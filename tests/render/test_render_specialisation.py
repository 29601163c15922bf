"""The specialised raycast programs draw exactly what the one unspecialised program draws.

render() links one program per (mode, surface, wrap, shadows, water, debug view) with #defines
(web/shaders/README.md, "Specialisation"); every other render test runs those. Here the same
frames are drawn with the program that reads all six from uniforms, and every dump array and the
image must be identical: specialisation removes code, it must not change a single pixel.
"""
from __future__ import annotations

import numpy as np
import pytest

from tests.render import render_cases as rc
from server.headless import egl
from server.headless import render as R
from server.headless.frame import RenderResult
from server.headless.gpu import renderer
from server.headless.scene import make_scene, specialisation

SIZE = (64, 48)


def _unspecialised():
    with egl.current():
        return renderer().raycast()


def _assert_same(a: RenderResult, b: RenderResult, label: str) -> None:
    for name in ("image", "hit", "fetches", "exhausted", "water", "light", "drawn"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(x, y), f"{label}: {name} differs on {int((x != y).sum())} values"
    for name in ("t", "position"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), f"{label}: {name} differs"


CASES = [
    # (label, map, mode, surface, wrap, camera light/water settings (and max_steps), debug view)
    ("classic-bilinear", "smooth", "classic", "bilinear", False, {}, "none"),
    ("dda-voxel-hard", "smooth", "dda", "voxel", False, {"light": {"shadows": "hard"}}, "none"),
    ("maxmip-bilinear-penumbra", "smooth", "maxmip", "bilinear", False, {"light": {"shadows": "penumbra"}}, "none"),
    ("maxmip-voxel-translucent-point", "smooth", "maxmip", "voxel", False,
     {"light": {"kind": "point", "position": [10.0, 50.0, 18.0], "shadows": "translucent"}}, "none"),
    ("dda-bilinear-water", "smooth", "dda", "bilinear", False, {"water": {"level": 4.0}}, "none"),
    ("maxmip-bilinear-wrap", "fractal", "maxmip", "bilinear", True, {"light": {"shadows": "hard"}}, "none"),
    ("maxmip-bilinear-heat", "smooth", "maxmip", "bilinear", False, {}, "heat"),
    ("dda-voxel-normals", "smooth", "dda", "voxel", False, {}, "normals"),
    ("maxmip-voxel-exhausted", "smooth", "maxmip", "voxel", False, {"max_steps": 6}, "exhausted"),
]


@pytest.mark.gl
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_specialised_program_draws_what_the_unspecialised_one_draws(case):
    rc.gl_context_or_skip()
    label, which, mode, surface, wrap, extra, debug = case
    h = rc.smooth_with_holes() if which == "smooth" else rc.fractal()
    extra = dict(extra)
    max_steps = extra.pop("max_steps", None)
    cam = dict(rc.cameras_for(h)["perspective"], **extra)
    kw = dict(mode=mode, surface=surface, size=SIZE, wrap=wrap, debug=debug, max_steps=max_steps)
    special = R.render(h, None, cam, **kw)
    general = R.render(h, None, cam, program=_unspecialised(), **kw)
    assert special.hit.any() and (~special.hit).any(), f"{label}: the view should show terrain and sky"
    if "water" in extra:
        assert special.water.any(), f"{label}: the view should show water"
    if max_steps is not None:
        assert special.exhausted.any(), f"{label}: a budget of {max_steps} steps should run out somewhere"
    _assert_same(special, general, label)


@pytest.mark.gl
def test_each_setting_links_its_own_program_once():
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["perspective"]
    r = renderer()
    R.render(h, None, cam, mode="dda", surface="voxel", size=(8, 8))
    with egl.current():
        a = r.raycast(specialisation(make_scene(h, cam, mode="dda", surface="voxel"), "none"))
        b = r.raycast(specialisation(make_scene(h, cam, mode="maxmip", surface="voxel"), "none"))
        again = r.raycast({"MODE": "1", "SURFACE": "0", "WRAP": "false", "SHADOWS": "0", "WATER": "false",
                           "DEBUG_VIEW": "0"})
    assert a is again, "the same settings must reuse the linked program"
    assert a.handle != b.handle, "a different mode must link a different program"


@pytest.mark.gl
def test_the_defines_replace_the_uniforms():
    """In a specialised program the six settings are constants: their uniforms do not exist (had the
    defines been lost, the program would still read them, and draw the same frames)."""
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = dict(rc.cameras_for(h)["perspective"], light={"shadows": "hard"}, water={"level": 4.0})
    with egl.current():
        special = renderer().raycast(specialisation(make_scene(h, cam, mode="maxmip", surface="bilinear"), "heat"))
        general = renderer().raycast()
        for name in ("uMode", "uSurface", "uWrap", "uShadowMode", "uWater", "uDebug"):
            assert special.loc(name) == -1, f"{name} is still a uniform of the specialised program"
            assert general.loc(name) != -1, f"{name} should be a uniform of the unspecialised program"


def test_specialisation_names_are_the_shaders():
    """Python's defines are exactly the names raycast.fragment.glsl lets the host fix
    (tests/web/specialisation.test.ts checks the browser's against the same file)."""
    import re

    from server.headless import programs

    src = (programs.SHADER_DIR / "raycast.fragment.glsl").read_text(encoding="utf-8")
    names = set(re.findall(r"^#ifndef (\w+)\n(?:.*\n)*?#define \1 u\w+\n#endif$", src, flags=re.M))
    assert names == {"MODE", "SURFACE", "WRAP", "SHADOWS", "WATER", "DEBUG_VIEW"}, names
    h = rc.smooth_with_holes()
    scene = make_scene(h, rc.cameras_for(h)["perspective"], mode="maxmip", surface="bilinear")
    assert set(specialisation(scene, "none")) == names
