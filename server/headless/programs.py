"""Load GLSL programs from web/shaders with the one include convention, and link them.

The convention (web/shaders/README.md; the browser side is web/src/gl/shader_source.ts):
a line whose only content is ``#include "NAME"`` is replaced by the text of web/shaders/NAME,
recursively; a file already included in this expansion is replaced by nothing (include once);
line endings become ``\\n``; every included text ends with exactly one newline. Nothing else is
rewritten. ``defines`` (name -> value) are inserted as ``#define NAME VALUE`` lines right after
the ``#version`` line.

Source expansion is pure text and needs no GL (the TS/Python parity test uses it alone); only
compiling and linking load ``OpenGL``, so those functions import it where they run.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from .errors import ShaderCompileError, ShaderSourceError

SHADER_DIR = Path(__file__).resolve().parents[2] / "web" / "shaders"
INCLUDE_RE = re.compile(r'^[ \t]*#include[ \t]+"([^"]+)"[ \t]*$')

# program name -> (vertex file, fragment file)
PROGRAMS: dict[str, tuple[str, str]] = {
    "maxmip_reduce": ("fullscreen.vertex.glsl", "maxmip_reduce.fragment.glsl"),
    "stream": ("box.vertex.glsl", "stream.fragment.glsl"),   # a drawn cut of the pyramid (stream_render.py)
    "sky": ("fullscreen.vertex.glsl", "sky.fragment.glsl"),  # the viewer's sky behind the box (atmosphere on;
                                                             # headless: atmosphere.sky; compiled here as a check)
    "accumulate": ("fullscreen.vertex.glsl", "accumulate.fragment.glsl"),   # the viewer's anti-aliasing mean
                                                                          # (web/src/gl/accumulate.ts; compiled here as a check)
}


def _normalise(text: str) -> str:
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text.rstrip("\n") + "\n"


def expand_source(name: str, read=None, defines: dict[str, str] | None = None) -> str:
    """The expanded GLSL of web/shaders/``name``.

    read: ``read(name) -> str`` (defaults to reading SHADER_DIR); the TS twin takes the same
    callback, which is how the parity test feeds both the same files.
    """
    if read is None:
        def read(n: str) -> str:
            path = (SHADER_DIR / n).resolve()
            if SHADER_DIR.resolve() not in path.parents:
                raise ShaderSourceError(f"include {n!r} escapes {SHADER_DIR}")
            if not path.is_file():
                raise ShaderSourceError(f"shader file {n!r} not found in {SHADER_DIR}")
            return path.read_text(encoding="utf-8")

    seen: set[str] = set()

    def expand(n: str, chain: tuple[str, ...]) -> str:
        seen.add(n)
        out: list[str] = []
        for lineno, line in enumerate(_normalise(read(n)).split("\n")[:-1], start=1):
            m = INCLUDE_RE.match(line)
            if not m:
                out.append(line + "\n")
                continue
            inc = m.group(1)
            if inc in chain:
                raise ShaderSourceError(f"{n}:{lineno}: include cycle through {inc!r}")
            if inc not in seen:
                out.append(expand(inc, chain + (inc,)))
        return "".join(out)

    text = expand(name, (name,))
    if defines:
        lines = text.split("\n")
        if not lines[0].startswith("#version"):
            raise ShaderSourceError(f"{name}: first line must be #version, got {lines[0]!r}")
        extra = [f"#define {k} {v}" for k, v in defines.items()]
        text = "\n".join([lines[0], *extra, *lines[1:]])
    return text


def shader_files() -> list[str]:
    """Every program stage file in web/shaders (not the _-prefixed includes)."""
    return sorted(p.name for p in SHADER_DIR.glob("*.glsl") if not p.name.startswith("_"))


@dataclass
class Program:
    """A linked GL program and its uniform locations (looked up lazily)."""

    handle: int
    name: str
    _locations: dict[str, int]

    def loc(self, uniform: str) -> int:
        from OpenGL import GLES3 as gl

        if uniform not in self._locations:
            self._locations[uniform] = gl.glGetUniformLocation(self.handle, uniform)
        return self._locations[uniform]


def _compile(kind: int, source: str, label: str) -> int:
    from OpenGL import GLES3 as gl

    shader = gl.glCreateShader(kind)
    gl.glShaderSource(shader, source)
    gl.glCompileShader(shader)
    if not gl.glGetShaderiv(shader, gl.GL_COMPILE_STATUS):
        log = gl.glGetShaderInfoLog(shader)
        log = log.decode(errors="replace") if isinstance(log, bytes) else str(log)
        gl.glDeleteShader(shader)
        raise ShaderCompileError(f"{label}: compile failed:\n{log}")
    return shader


def link_program(name: str, defines: dict[str, str] | None = None) -> Program:
    """Compile and link PROGRAMS[name] in the current GL context; raises with the info log."""
    from OpenGL import GLES3 as gl

    vs_name, fs_name = PROGRAMS[name]
    vs = _compile(gl.GL_VERTEX_SHADER, expand_source(vs_name, defines=defines), vs_name)
    fs = _compile(gl.GL_FRAGMENT_SHADER, expand_source(fs_name, defines=defines), fs_name)
    prog = gl.glCreateProgram()
    gl.glAttachShader(prog, vs)
    gl.glAttachShader(prog, fs)
    gl.glLinkProgram(prog)
    gl.glDeleteShader(vs)
    gl.glDeleteShader(fs)
    if not gl.glGetProgramiv(prog, gl.GL_LINK_STATUS):
        log = gl.glGetProgramInfoLog(prog)
        log = log.decode(errors="replace") if isinstance(log, bytes) else str(log)
        raise ShaderCompileError(f"program {name} ({vs_name} + {fs_name}): link failed:\n{log}")
    return Program(prog, name, {})
