"""Render one frame of a heights array through EGL with the stream program, and read it back.

``render(heights_texels, colour, camera, mode=..., surface=..., size=...) -> RenderResult``.
Heights come north-up (row 0 = north, as readers and tile mosaics give them) in TEXELS (metres x
exaggeration / ground metres per texel), NaN for void. One path (issue 13 item 5): the array is a
one-level cut of 256^2 pages (``array_cut``) drawn by web/shaders/stream.fragment.glsl
(``stream_render.render_cut``), the program that draws tile sets at any budget; a small array is
the case of one page. Frame: x east from the array's west edge, y north from its south edge, z up,
texels; voxel cell (i, j) covers [j, j+1] x [i, i+1]; bilinear samples at texel centres
(sample j at x = j + 0.5: half a texel east and north of the retired single-texture program's
x = j; array_cut). The dump arrays are what the shader saw and did, per pixel, image row 0 = top
(frame.RenderResult).
"""
from __future__ import annotations

import math

import numpy as np

from .array_cut import array_cut
from .errors import RenderError
from .frame import RenderResult
from .modes import DEBUG
from . import scene_params as P
from .scene import make_scene


def render(heights_texels: np.ndarray, colour: np.ndarray | None, camera: dict, *,
           mode: str = "maxmip", surface: str = "bilinear", size: tuple[int, int] = (320, 200),
           wrap: bool = False, debug: str = "none", classic_steps: int | None = None,
           heat_max: float | None = None, max_steps: int | None = None, repeats: int = 1,
           depth_probe: float | None = None, samples: int = 1, program=None) -> RenderResult:
    """Render heights (texels, north-up, NaN void) seen by ``camera`` (a CAMERA.json dict).

    size: (width, height) pixels. camera may carry ``light`` ({kind: sun|point, direction |
    position, shadows: none|hard|translucent|penumbra, ambient, translucency, penumbra_k}) and
    ``water`` ({level (texels), colour, tint}); its ``exaggeration`` is NOT applied here (the
    caller converts metres to texels, see inputs.load_input). max_steps / classic_steps override
    the iteration budgets (max_steps: one descent's, nodes and cells together; tests of the
    exhausted counter). repeats: draw the frame that many times and report the fastest draw as
    draw_seconds (benchmarks). depth_probe: clear the depth buffer to this value and draw with
    GL_LESS, so that only fragments whose gl_FragDepth is nearer are ``drawn`` (the test of
    gl_FragDepth). samples: anti-aliasing, the mean of that many jittered draws. program: draw
    with this linked stream program instead of the one specialised for the settings (the
    unspecialised program in tests, another revision's shader in benchmarks); every uniform is set
    either way. wrap: a tileable map repeated around (power-of-two sides). Safe to call from any thread: the GL work holds the shared EGL context.
    """
    from .stream_render import render_cut   # OpenGL loads only when render_cut draws

    if debug not in DEBUG:
        raise RenderError(f"debug must be one of {sorted(DEBUG)}, got {debug!r}")
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise RenderError(f"size must be positive, got {size!r}")
    scene = make_scene(heights_texels, camera, mode=mode, surface=surface, wrap=wrap, classic_steps=classic_steps,
                       max_steps=max_steps)
    cut = array_cut(heights_texels, colour, surface, wrap=wrap)
    heat = float(heat_max or P.heat_max(int(math.log2(cut.pyramid.tile_size)), surface))
    r = render_cut(cut, camera, size=(width, height), mode=mode, max_steps=scene.max_steps,
                   classic_steps=scene.classic_steps, debug=debug, heat_max=heat, program=program, repeats=repeats,
                   depth_probe=depth_probe, samples=samples)
    return RenderResult(
        image=r.image, origin=r.origin, direction=r.direction, hit=r.hit, t=r.t, position=r.position,
        fetches=r.fetches, exhausted=r.exhausted, water=r.water, light=r.light, drawn=r.drawn, zoom=r.zoom,
        scene=scene, gl_renderer=r.gl_renderer, seconds=r.seconds, draw_seconds=r.draw_seconds, heat_max=heat)
