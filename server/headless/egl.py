"""An OpenGL ES 3 context without a window: EGL, surfaceless (Mesa) or device platform (vendor).

The platform (PYOPENGL_PLATFORM=egl, EGL_PLATFORM=surfaceless for Mesa) is chosen by the package's
``__init__`` before any module here imports ``OpenGL``.
"""
from __future__ import annotations

import contextlib
import ctypes
import threading

from OpenGL import EGL
from OpenGL import GLES3 as gl

from .errors import EglUnavailable

_CONTEXT: "EglContext | None" = None
_LOCK = threading.RLock()
_DEPTH = threading.local()


class EglContext:
    """A current GLES 3 context with no surface (render into framebuffer objects only)."""

    def __init__(self) -> None:
        self._egl = EGL
        major, minor = EGL.EGLint(), EGL.EGLint()

        def initialise(display) -> bool:
            # PyOpenGL raises EGLError where EGL returns EGL_FALSE; either means "not this one"
            try:
                return bool(display) and bool(EGL.eglInitialize(display, ctypes.pointer(major), ctypes.pointer(minor)))
            except Exception:  # noqa: BLE001
                return False

        display = EGL.eglGetDisplay(EGL.EGL_DEFAULT_DISPLAY)
        if not initialise(display):
            try:
                display = self._device_display()
            except Exception as exc:  # noqa: BLE001
                raise EglUnavailable(f"no EGL display: default display failed, device platform: {exc}") from None
            if not initialise(display):
                raise EglUnavailable("eglInitialize failed on the default and the device displays")
        self.display = display
        self.egl_version = (major.value, minor.value)
        if not EGL.eglBindAPI(EGL.EGL_OPENGL_ES_API):
            raise EglUnavailable("eglBindAPI(EGL_OPENGL_ES_API) failed")
        attribs = (EGL.EGLint * 5)(EGL.EGL_RENDERABLE_TYPE, 0x40, EGL.EGL_SURFACE_TYPE, 0, EGL.EGL_NONE)
        config = EGL.EGLConfig()
        count = EGL.EGLint()
        # 0x40 = EGL_OPENGL_ES3_BIT; SURFACE_TYPE 0: no window/pbuffer needed
        if not EGL.eglChooseConfig(display, attribs, ctypes.pointer(config), 1, ctypes.pointer(count)) or count.value < 1:
            config = EGL.EGLConfig()   # EGL_KHR_no_config_context
        ctx_attribs = (EGL.EGLint * 5)(EGL.EGL_CONTEXT_MAJOR_VERSION, 3, EGL.EGL_CONTEXT_MINOR_VERSION, 0, EGL.EGL_NONE)
        self.context = EGL.eglCreateContext(display, config, EGL.EGL_NO_CONTEXT, ctx_attribs)
        if self.context == EGL.EGL_NO_CONTEXT:
            raise EglUnavailable(f"eglCreateContext(GLES 3.0) failed: EGL error 0x{EGL.eglGetError():x}")
        if not EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, self.context):
            raise EglUnavailable(f"eglMakeCurrent (surfaceless) failed: EGL error 0x{EGL.eglGetError():x}")

        def s(v) -> str:
            if not isinstance(v, bytes):
                v = ctypes.cast(v, ctypes.c_char_p).value or b""
            return v.decode(errors="replace")

        self.renderer = s(gl.glGetString(gl.GL_RENDERER))
        self.version = s(gl.glGetString(gl.GL_VERSION))
        self.vendor = s(gl.glGetString(gl.GL_VENDOR))
        count = int(gl.glGetIntegerv(gl.GL_NUM_EXTENSIONS))
        self.extensions = {s(gl.glGetStringi(gl.GL_EXTENSIONS, i)) for i in range(count)}

    def _device_display(self):
        """EGL_EXT_platform_device: the first GPU (vendor drivers without a surfaceless platform)."""
        EGL = self._egl
        from OpenGL.EGL.EXT.device_base import eglQueryDevicesEXT  # noqa: F401  (loads the entry point)
        from OpenGL.EGL.EXT.platform_device import EGL_PLATFORM_DEVICE_EXT

        devices = (EGL.EGLDeviceEXT * 4)()
        n = EGL.EGLint()
        if not eglQueryDevicesEXT(4, devices, ctypes.pointer(n)) or n.value < 1:
            raise EglUnavailable("no EGL display: the default display failed and no EGL device was found")
        return EGL.eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[0], None)

    def make_current(self) -> None:
        if not self._egl.eglMakeCurrent(self.display, self._egl.EGL_NO_SURFACE, self._egl.EGL_NO_SURFACE, self.context):
            raise EglUnavailable(f"eglMakeCurrent failed: EGL error 0x{self._egl.eglGetError():x}")

    def release(self) -> None:
        self._egl.eglMakeCurrent(self.display, self._egl.EGL_NO_SURFACE, self._egl.EGL_NO_SURFACE,
                                 self._egl.EGL_NO_CONTEXT)

    def describe(self) -> dict[str, str]:
        """GL_RENDERER / GL_VERSION / GL_VENDOR, for benchmark records."""
        return {"renderer": self.renderer, "version": self.version, "vendor": self.vendor}


def context() -> EglContext:
    """The process's shared context (made on first use; current on the thread that made it)."""
    global _CONTEXT
    with _LOCK:
        if _CONTEXT is None:
            _CONTEXT = EglContext()
        return _CONTEXT


@contextlib.contextmanager
def current():
    """Hold the shared context, current on this thread, for a block of GL calls.

    One thread at a time (an EGL context is current in at most one thread): the server may call
    the renderer from any worker thread. Re-entrant; the outermost exit releases the context.
    """
    with _LOCK:
        ctx = context()
        depth = getattr(_DEPTH, "n", 0)
        if depth == 0:
            ctx.make_current()
        _DEPTH.n = depth + 1
        try:
            yield ctx
        finally:
            _DEPTH.n = depth
            if depth == 0:
                ctx.release()
