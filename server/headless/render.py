"""Render one frame of a heightfield through EGL with the web/shaders programs, and read it back.

``render(heights_texels, colour, camera, mode=..., surface=..., size=...) -> RenderResult``.
Heights come north-up (row 0 = north, as readers and tile mosaics give them) in TEXELS (metres x
exaggeration / ground metres per texel), NaN for void; they are flipped on upload so that the
texture's row 0 is the southern row (heightfield y grows north). The dump arrays are what the
shader saw and did, per pixel, image row 0 = top (frame.RenderResult).
"""
from __future__ import annotations

import time

import numpy as np
from OpenGL import GLES3 as gl

from . import egl
from .camera import Camera, parse_camera, pixel_rays, view_projection
from .errors import RenderError
from .frame import NOT_DRAWN_T, RenderResult, decode
from .gpu import check_fbo, renderer, texture
from .maxmip import build_maxmip, upload_heights
from .modes import DEBUG
from .programs import Program
from . import scene_params as P
from .scene import Scene, draw_box, make_scene, specialisation


def upload_colour(colour: np.ndarray | None, shape: tuple[int, int]) -> int:
    """RGBA8 colour texture (unit 2), north-up input flipped to row 0 = south."""
    rows, cols = shape
    if colour is None:
        data = np.full((1, 1, 4), 255, np.uint8)
    else:
        c = np.asarray(colour)
        if c.shape[:2] != (rows, cols) or c.ndim != 3 or c.shape[2] not in (3, 4) or c.dtype != np.uint8:
            raise RenderError(f"colour must be uint8 {rows} x {cols} x 3|4 like the heights, got {c.dtype} {c.shape}")
        if c.shape[2] == 3:
            c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
        data = np.ascontiguousarray(c[::-1])
    tex = texture(data.shape[1], data.shape[0], gl.GL_RGBA8)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, data.shape[1], data.shape[0], gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, data)
    return tex


def set_raycast_uniforms(prog, scene: Scene, cam: Camera, size: tuple[int, int], vp: np.ndarray,
                         has_colour: bool, debug: str, heat_max: float) -> None:
    """Every uniform of raycast.fragment.glsl / box.vertex.glsl: the samplers here, the values from
    ``scene_params.raycast_uniforms`` (the rules of web/shaders/scene.json, the browser's too)."""
    gl.glUniform1i(prog.loc("uHeights"), 0)
    gl.glUniform1i(prog.loc("uColour"), 2)
    P.set_uniforms(prog, P.raycast_uniforms(scene, cam, size, vp, has_colour, debug, heat_max))


def render(heights_texels: np.ndarray, colour: np.ndarray | None, camera: dict, **kwargs) -> RenderResult:
    """Render heights (texels, north-up, NaN void) seen by ``camera`` (a CAMERA.json dict).

    Keyword arguments as for ``_render`` below (mode, surface, size, wrap, debug, ...). Safe to call
    from any thread: the GL work holds the shared EGL context (egl.current()).
    """
    with egl.current():
        return _render(heights_texels, colour, camera, **kwargs)


def _render(heights_texels: np.ndarray, colour: np.ndarray | None, camera: dict, *,
           mode: str = "maxmip", surface: str = "bilinear", size: tuple[int, int] = (320, 200),
           wrap: bool = False, debug: str = "none", classic_steps: int | None = None,
           heat_max: float | None = None, max_steps: int | None = None, repeats: int = 1,
           depth_probe: float | None = None, program: Program | None = None) -> RenderResult:
    """Render heights (texels, north-up, NaN void) seen by ``camera`` (a CAMERA.json dict).

    size: (width, height) pixels. camera may carry ``light`` ({kind: sun|point, direction |
    position, shadows: none|hard|translucent|penumbra, ambient, translucency, penumbra_k}) and
    ``water`` ({level (texels), colour, tint}); its ``exaggeration`` is NOT applied here (the
    caller converts metres to texels, see inputs.load_input). max_steps / classic_steps override
    the iteration budgets (tests of the exhausted counter). repeats: draw the frame that many
    times and report the fastest draw as draw_seconds (benchmarks). depth_probe: clear the depth
    buffer to this value and draw with GL_LESS, so that only fragments whose gl_FragDepth is
    nearer are ``drawn`` (the test of gl_FragDepth). program: draw with this raycast program
    instead of the one specialised for the scene (the unspecialised program in tests, another
    revision's shader in benchmarks); every uniform is set either way.
    """
    if debug not in DEBUG:
        raise RenderError(f"debug must be one of {sorted(DEBUG)}, got {debug!r}")
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise RenderError(f"size must be positive, got {size!r}")
    cam = parse_camera(camera)
    scene = make_scene(heights_texels, camera, mode=mode, surface=surface, wrap=wrap, classic_steps=classic_steps,
                       max_steps=max_steps)
    r = renderer()
    t_start = time.perf_counter()
    textures = []
    fbo = gl.glGenFramebuffers(1)
    rbs = gl.glGenRenderbuffers(5)
    try:
        htex = build_maxmip(scene, upload_heights(scene))   # one texture: samples and their max mips
        textures.append(htex)
        ctex = upload_colour(colour, scene.heights.shape)
        textures.append(ctex)

        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        formats = [gl.GL_RGBA8, gl.GL_RGBA32F, gl.GL_RGBA32F, gl.GL_RGBA32F]
        for i, fmt in enumerate(formats):
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[i])
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, width, height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0 + i, gl.GL_RENDERBUFFER, rbs[i])
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[4])
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, width, height)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER, rbs[4])
        attachments = [gl.GL_COLOR_ATTACHMENT0 + i for i in range(4)]
        gl.glDrawBuffers(4, attachments)
        check_fbo("raycast target")
        gl.glViewport(0, 0, width, height)
        gl.glClearBufferfv(gl.GL_COLOR, 0, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 1, np.array([0, 0, 0, NOT_DRAWN_T], np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 2, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 3, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_DEPTH, 0, np.array([1.0 if depth_probe is None else depth_probe], np.float32))

        vp = view_projection(cam, (width, height), *draw_box(scene))
        prog = program or r.raycast(specialisation(scene, debug))
        gl.glUseProgram(prog.handle)
        heat_max = float(heat_max or P.heat_max(scene.levels, surface))
        set_raycast_uniforms(prog, scene, cam, (width, height), vp, colour is not None, debug, heat_max)
        for unit, tex in ((0, htex), (2, ctex)):
            gl.glActiveTexture(gl.GL_TEXTURE0 + unit)
            gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
        gl.glEnable(gl.GL_CULL_FACE)
        gl.glCullFace(getattr(gl, "GL_" + P.cull_face()))   # the box's back faces, eye inside or out
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthFunc(getattr(gl, "GL_" + P.RASTER["raycastDepthFunc"]) if depth_probe is None else gl.GL_LESS)
        gl.glBindVertexArray(r.vao)
        draw_seconds = float("inf")
        for _ in range(max(1, int(repeats))):
            gl.glFinish()
            t_draw = time.perf_counter()
            gl.glDrawArrays(gl.GL_TRIANGLES, 0, 36)
            gl.glFinish()
            draw_seconds = min(draw_seconds, time.perf_counter() - t_draw)

        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        image = _read_target(0, width, height, gl.GL_UNSIGNED_BYTE, np.uint8)
        ot, df, pf = (_read_target(i, width, height, gl.GL_FLOAT, np.float32) for i in (1, 2, 3))
        gl.glFinish()
        seconds = time.perf_counter() - t_start
    finally:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
        gl.glDeleteRenderbuffers(5, rbs)
        if textures:
            gl.glDeleteTextures(len(textures), textures)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_DEPTH_TEST)

    rays = pixel_rays(cam, np.linalg.inv(vp), (width, height))
    return decode(image, ot, df, pf, rays, scene, gl_renderer=r.ctx.renderer, seconds=seconds,
                  draw_seconds=draw_seconds, heat_max=heat_max)


def _read_target(i: int, width: int, height: int, typ: int, dtype) -> np.ndarray:
    """Colour attachment ``i`` of the bound framebuffer as H x W x 4 ``dtype``, row 0 = top."""
    gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0 + i)
    buf = np.empty((height, width, 4), dtype=dtype)
    gl.glReadPixels(0, 0, width, height, gl.GL_RGBA, typ, buf)
    return buf[::-1].copy()
