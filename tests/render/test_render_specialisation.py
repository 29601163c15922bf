"""The specialised stream programs draw exactly what the one unspecialised stream program draws.

render() (the stream program over an array's one-level cut) links one program per setting fixed by
#defines (stream_render._program: mode, surface, shadows, water, debug view, ...; web/shaders/
README.md, "Specialisation"); every other render test runs those. Here the same frames are drawn
with the program that reads them all from uniforms, and every dump array and the image must be
identical: specialisation removes code, it must not change a single pixel.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from tests.render import render_cases as rc
from server.headless import egl
from server.headless import render as R
from server.headless import stream_render as S
from server.headless.frame import RenderResult
from server.headless.programs import SHADER_DIR, link_program

SIZE = (64, 48)
_GENERAL: dict = {}


def _unspecialised():
    with egl.current():
        if "p" not in _GENERAL:
            _GENERAL["p"] = link_program("stream")
        return _GENERAL["p"]


def _assert_same(a: RenderResult, b: RenderResult, label: str) -> None:
    for name in ("image", "hit", "fetches", "exhausted", "water", "light", "drawn"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(x, y), f"{label}: {name} differs on {int((x != y).sum())} values"
    for name in ("t", "position"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), f"{label}: {name} differs"


CASES = [
    # (label, map, mode, surface, camera light/water settings (and max_steps), debug view)
    ("classic-bilinear", "smooth", "classic", "bilinear", {}, "none"),
    ("dda-voxel-hard", "smooth", "dda", "voxel", {"light": {"shadows": "hard"}}, "none"),
    ("maxmip-bilinear-penumbra", "smooth", "maxmip", "bilinear", {"light": {"shadows": "penumbra"}}, "none"),
    ("maxmip-voxel-translucent-point", "smooth", "maxmip", "voxel",
     {"light": {"kind": "point", "position": [10.0, 50.0, 18.0], "shadows": "translucent"}}, "none"),
    ("dda-bilinear-water", "smooth", "dda", "bilinear", {"water": {"level": 4.0}}, "none"),
    ("maxmip-bilinear-wrap", "fractal", "maxmip", "bilinear", {"light": {"shadows": "hard"}, "wrap": True}, "none"),
    ("maxmip-bilinear-heat", "smooth", "maxmip", "bilinear", {}, "heat"),
    ("dda-voxel-normals", "smooth", "dda", "voxel", {}, "normals"),
    ("maxmip-voxel-exhausted", "smooth", "maxmip", "voxel", {"max_steps": 6}, "exhausted"),
]


@pytest.mark.gl
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_specialised_program_draws_what_the_unspecialised_one_draws(case):
    rc.gl_context_or_skip()
    label, which, mode, surface, extra, debug = case
    h = rc.smooth_with_holes() if which == "smooth" else rc.fractal()
    extra = dict(extra)
    max_steps = extra.pop("max_steps", None)
    wrap = extra.pop("wrap", False)
    cam = dict(rc.cameras_for(h)["perspective"], **extra)
    kw = dict(mode=mode, surface=surface, size=SIZE, debug=debug, max_steps=max_steps, wrap=wrap)
    special = R.render(h, None, cam, **kw)
    general = R.render(h, None, cam, program=_unspecialised(), **kw)
    assert special.hit.any() and (~special.hit).any(), f"{label}: the view should show terrain and sky"
    if "water" in extra:
        assert special.water.any(), f"{label}: the view should show water"
    if max_steps is not None:
        assert special.exhausted.any(), f"{label}: a budget of {max_steps} steps should run out somewhere"
    _assert_same(special, general, label)


def _host_defines() -> set[str]:
    """The #define names render() specialises the stream program by (the keys of the programs it linked)."""
    return {name for key in S._PROGRAMS for name, _ in key}


@pytest.mark.gl
def test_each_setting_links_its_own_program_once():
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["perspective"]
    R.render(h, None, cam, mode="dda", surface="voxel", size=(8, 8))
    n = len(S._PROGRAMS)
    R.render(h, None, cam, mode="dda", surface="voxel", size=(8, 8))
    assert len(S._PROGRAMS) == n, "the same settings must reuse the linked program"
    R.render(h, None, cam, mode="maxmip", surface="voxel", size=(8, 8))
    keys = {k: p for k, p in S._PROGRAMS.items()}
    dda = [p for k, p in keys.items() if dict(k).get("MODE") == "1" and dict(k).get("SURFACE") == "0"]
    mm = [p for k, p in keys.items() if dict(k).get("MODE") == "2" and dict(k).get("SURFACE") == "0"]
    assert dda and mm and {p.handle for p in dda}.isdisjoint({p.handle for p in mm}), \
        "a different mode must link a different program"


@pytest.mark.gl
def test_the_defines_replace_the_uniforms():
    """In a specialised program the settings are constants: their uniforms do not exist (had the
    defines been lost, the program would still read them, and draw the same frames)."""
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = dict(rc.cameras_for(h)["perspective"], light={"shadows": "hard"}, water={"level": 4.0})
    R.render(h, None, cam, mode="maxmip", surface="bilinear", size=(8, 8), debug="heat")
    key = next(k for k in S._PROGRAMS if dict(k).get("DEBUG_VIEW") == "1" and dict(k).get("WATER") == "true")
    special, general = S._PROGRAMS[key], _unspecialised()
    with egl.current():
        for name in ("uMode", "uSurface", "uShadowMode", "uWater", "uDebug"):
            assert special.loc(name) == -1, f"{name} is still a uniform of the specialised program"
            assert general.loc(name) != -1, f"{name} should be a uniform of the unspecialised program"


@pytest.mark.gl
def test_specialisation_names_are_the_shaders():
    """The host's defines are exactly the names stream.fragment.glsl lets the host fix
    (tests/web/specialisation.test.ts checks the browser's against the same file)."""
    rc.gl_context_or_skip()
    src = (SHADER_DIR / "stream.fragment.glsl").read_text(encoding="utf-8")
    names = set(re.findall(r"^#ifndef (\w+)\n(?:.*\n)*?#define \1 u\w+\n#endif$", src, flags=re.M))
    assert {"MODE", "SURFACE", "SHADOWS", "WATER", "DEBUG_VIEW"} <= names, names
    h = rc.smooth_with_holes()
    R.render(h, None, rc.cameras_for(h)["perspective"], mode="maxmip", surface="bilinear", size=(8, 8))
    assert _host_defines() == names
