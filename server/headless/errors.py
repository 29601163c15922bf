"""The headless renderer's errors: one base, one subclass per kind of failure.

``HeadlessError`` is the base of everything ``server.headless`` raises on purpose. Bad input (a
render argument, a camera field, an INPUT file) is a ``RenderError`` whose message names the
offending value: the CLI prints it as one line and exits 2. The GL side (no EGL context, a shader
that does not compile, an incomplete framebuffer) raises the other subclasses; those are faults of
the machine or of the shaders, not of the user's input. Each keeps the builtin it always was
(``ValueError`` / ``RuntimeError``), so ``except ValueError`` elsewhere still catches what it did.

    HeadlessError
    ├── RenderError (ValueError)          bad render argument or INPUT
    │   └── CameraError                   bad CAMERA.json field
    ├── ShaderSourceError (ValueError)    an include that is missing or escapes web/shaders
    ├── ShaderCompileError (RuntimeError) compile / link failed (the driver's info log)
    ├── EglUnavailable (RuntimeError)     no EGL display / GLES 3 context
    └── FramebufferError (RuntimeError)   a render target the driver will not draw into
"""
from __future__ import annotations


class HeadlessError(Exception):
    """Base of every error the headless renderer raises on purpose."""


class RenderError(HeadlessError, ValueError):
    """Bad render arguments or INPUT; the message names the offending value."""


class CameraError(RenderError):
    """A camera description that cannot be used; the message names the field and value."""


class ShaderSourceError(HeadlessError, ValueError):
    """An include names a missing file or escapes the shader folder."""


class ShaderCompileError(HeadlessError, RuntimeError):
    """Compilation or linking failed; the message carries the driver's info log."""


class EglUnavailable(HeadlessError, RuntimeError):
    """No EGL display / GLES 3 context could be made; the message says which step failed."""


class FramebufferError(HeadlessError, RuntimeError):
    """A framebuffer is incomplete (the driver cannot render into the attachments asked for)."""
