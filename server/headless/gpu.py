"""The GL objects the renderer makes once per process, in the shared EGL context, and the two
small helpers every GL step uses (a texture with fixed sampling, a framebuffer check).

``renderer()`` returns the process's ``Renderer``: the max-mip reduction program (the stream pages'
chains) and the empty vertex array the draws use (their vertex shaders make the vertices from
gl_VertexID; the stream programs are stream_render's, by specialisation). Call it with the context current
(``egl.current()``).
"""
from __future__ import annotations

from OpenGL import GLES3 as gl

from . import egl
from .errors import FramebufferError
from .programs import link_program


class Renderer:
    """Programs and the empty vertex array, made once per process in the shared context."""

    def __init__(self) -> None:
        self.ctx = egl.context()
        self.reduce = link_program("maxmip_reduce")
        self.vao = gl.glGenVertexArrays(1)


_RENDERER: Renderer | None = None


def renderer() -> Renderer:
    """The process's Renderer (made on first use, in the shared context)."""
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = Renderer()
    return _RENDERER


def texture(w: int, h: int, fmt: int, levels: int = 1) -> int:
    """A w x h 2-D texture of ``levels`` levels in ``fmt``, bound to the active unit: nearest
    sampling (nearest mip), clamped at the edges."""
    tex = gl.glGenTextures(1)
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
    gl.glTexStorage2D(gl.GL_TEXTURE_2D, levels, fmt, w, h)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER,
                       gl.GL_NEAREST_MIPMAP_NEAREST if levels > 1 else gl.GL_NEAREST)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_NEAREST)
    for p in (gl.GL_TEXTURE_WRAP_S, gl.GL_TEXTURE_WRAP_T):
        gl.glTexParameteri(gl.GL_TEXTURE_2D, p, gl.GL_CLAMP_TO_EDGE)
    return tex


def check_fbo(label: str) -> None:
    """Raise FramebufferError unless the bound framebuffer is complete."""
    status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
    if status != gl.GL_FRAMEBUFFER_COMPLETE:
        raise FramebufferError(f"{label}: framebuffer incomplete (0x{int(status):x})")
