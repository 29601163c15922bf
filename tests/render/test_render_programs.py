"""The headless GL harness: every program in web/shaders compiles and links; errors carry the log."""
from __future__ import annotations

import pytest

from tests.render.render_cases import gl_context_or_skip
from server.headless import egl, programs


@pytest.fixture(scope="module")
def ctx():
    return gl_context_or_skip()


def test_every_stage_file_belongs_to_a_program():
    used = {f for pair in programs.PROGRAMS.values() for f in pair}
    assert set(programs.shader_files()) == used


@pytest.mark.gl
@pytest.mark.parametrize("name", sorted(programs.PROGRAMS))
def test_program_compiles_and_links(ctx, name):
    with egl.current():
        prog = programs.link_program(name)
    assert prog.handle > 0


@pytest.mark.gl
def test_compile_error_carries_the_driver_log(ctx):
    from OpenGL import GLES3 as gl

    bad = "#version 300 es\nprecision highp float;\nout vec4 o;\nvoid main() { o = vec4(undeclared_thing); }\n"
    with egl.current(), pytest.raises(programs.ShaderCompileError, match="undeclared_thing"):
        programs._compile(gl.GL_FRAGMENT_SHADER, bad, "bad.fragment.glsl")


@pytest.mark.gl
def test_context_is_gles3_with_float_targets(ctx):
    assert "OpenGL ES 3" in ctx.version
    assert "GL_EXT_color_buffer_float" in ctx.extensions


def test_include_expands_once_and_rejects_cycles():
    files = {"a.glsl": '#version 300 es\n#include "p.glsl"\n#include "p.glsl"\nmain\n', "p.glsl": "P\r\n\n\n",
             "c1.glsl": '#include "c2.glsl"\n', "c2.glsl": 'x\n#include "c1.glsl"\n'}
    assert programs.expand_source("a.glsl", files.__getitem__) == "#version 300 es\nP\nmain\n"
    with pytest.raises(programs.ShaderSourceError, match="c2.glsl:2"):
        programs.expand_source("c1.glsl", files.__getitem__)


def test_missing_include_names_the_file():
    with pytest.raises(programs.ShaderSourceError, match="no_such_file.glsl"):
        programs.expand_source("no_such_file.glsl")


@pytest.mark.gl
def test_renderer_runs_from_another_thread(ctx):
    """The server may render thumbnails from a worker thread: the context moves with the call."""
    import threading

    import numpy as np

    from server.headless import render as R

    out = {}

    def work():
        try:
            out["r"] = R.render(np.ones((8, 8), np.float32), None, {"eye": [4, -6, 9], "target": [4, 4, 1]},
                                size=(16, 12))
        except Exception as exc:  # noqa: BLE001
            out["e"] = exc

    R.render(np.ones((8, 8), np.float32), None, {"eye": [4, -6, 9], "target": [4, 4, 1]}, size=(16, 12))
    th = threading.Thread(target=work)
    th.start()
    th.join(60)
    assert "e" not in out, out.get("e")
    assert out["r"].hit.any()
