"""The height texture and its max mips: one R32F texture, level 0 the samples (power-of-two
padded with void), levels 1..L the max of 2 x 2 cells of the level below, built in place by the
maxmip_reduce pass (web/shaders/README.md, "The max-mip chain").

Texture order: row 0 = south (``Scene.heights``); void is VOID_HEIGHT, far below any terrain, so a
max over a void sample is the max of the others. Call with the context current (``egl.current()``).
"""
from __future__ import annotations

import numpy as np
from OpenGL import GLES3 as gl

from .gpu import check_fbo, renderer, texture
from .modes import SURFACES
from .scene import Scene

VOID_HEIGHT = np.float32(-1.0e30)
"""What the height texture holds where a sample is void (NaN) or padding (texels)."""

REDUCE_MAX_OF_CHILDREN = 2
"""maxmip_reduce's ``uReduceMode`` above level 1 (0, 1 at level 1: SURFACES, the leaf cells' max)."""


def upload_heights(scene: Scene) -> int:
    """The height texture (unit 0): R32F with levels 0..scene.levels of scene.chain_size, level 0
    the samples (NaN -> VOID_HEIGHT; the power-of-two padding void too). build_maxmip() fills the
    levels above."""
    rows, cols = scene.heights.shape
    px, py = scene.chain_size
    level0 = np.full((py, px), VOID_HEIGHT, np.float32)
    level0[:rows, :cols] = np.where(np.isfinite(scene.heights), scene.heights, VOID_HEIGHT)
    tex = texture(px, py, gl.GL_R32F, scene.levels + 1)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 4)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, px, py, gl.GL_RED, gl.GL_FLOAT, level0)
    return tex


def build_maxmip(scene: Scene, heights_tex: int) -> int:
    """The max mips of the height texture by the reduction pass, levels 1..L: level 1 the max of
    2 x 2 leaf cells (per surface model), each level above the max of its 2 x 2 children."""
    r = renderer()
    px, py = scene.chain_size
    fbo = gl.glGenFramebuffers(1)
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
    gl.glUseProgram(r.reduce.handle)
    gl.glBindVertexArray(r.vao)
    gl.glDisable(gl.GL_CULL_FACE)
    gl.glDisable(gl.GL_DEPTH_TEST)
    gl.glDrawBuffers(1, [gl.GL_COLOR_ATTACHMENT0])
    gl.glUniform1i(r.reduce.loc("uSource"), 0)
    gl.glUniform1i(r.reduce.loc("uWrap"), int(scene.wrap))
    gl.glUniform2i(r.reduce.loc("uCells"), *scene.cells)
    rows, cols = scene.heights.shape
    gl.glActiveTexture(gl.GL_TEXTURE0)
    gl.glBindTexture(gl.GL_TEXTURE_2D, heights_tex)
    try:
        for k in range(1, scene.levels + 1):
            w, h = max(px >> k, 1), max(py >> k, 1)
            gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, heights_tex, k)
            check_fbo(f"max-mip level {k}")
            gl.glViewport(0, 0, w, h)
            # sample only level k-1: no feedback loop with level k (texelFetch's lod counts from the base level)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, k - 1)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, k - 1)
            if k == 1:
                gl.glUniform1i(r.reduce.loc("uReduceMode"), SURFACES[scene.surface])
                gl.glUniform2i(r.reduce.loc("uSourceSize"), cols, rows)
            else:
                gl.glUniform1i(r.reduce.loc("uReduceMode"), REDUCE_MAX_OF_CHILDREN)
                gl.glUniform2i(r.reduce.loc("uSourceSize"), max(px >> (k - 1), 1), max(py >> (k - 1), 1))
            gl.glDrawArrays(gl.GL_TRIANGLES, 0, 3)
    finally:
        gl.glBindTexture(gl.GL_TEXTURE_2D, heights_tex)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, 0)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, scene.levels)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
    return heights_tex


def read_chain(scene: Scene, chain: int) -> list[np.ndarray]:
    """Read every level of the height texture back (float32, row 0 = south, VOID_HEIGHT void):
    level 0 the samples (padded), levels 1.. the max mips."""
    fbo = gl.glGenFramebuffers(1)
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
    out = []
    px, py = scene.chain_size
    for k in range(scene.levels + 1):
        w, h = max(px >> k, 1), max(py >> k, 1)
        gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, chain, k)
        check_fbo(f"read level {k}")
        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
        buf = np.empty((h, w, 4), np.float32)
        gl.glReadPixels(0, 0, w, h, gl.GL_RGBA, gl.GL_FLOAT, buf)
        out.append(buf[..., 0].copy())
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
    gl.glDeleteFramebuffers(1, [fbo])
    return out
