"""Headless renderer: the web/shaders programs run through EGL (OpenGL ES 3) off screen.

Importing the package picks PyOpenGL's EGL platform (PYOPENGL_PLATFORM=egl, and EGL_PLATFORM=
surfaceless for Mesa) unless the environment already chose, so that every module here may import
``OpenGL`` at its top. The layout, one job per module (arrows: "imports"):

    errors     the error hierarchy (HeadlessError; RenderError for bad input)      <- every module
    modes      the shader's settings by name and their integer codes
    camera     CAMERA.json -> Camera, view/projection matrices, pixel rays (numpy)  -> errors
    scene      Scene: validation, leaf cells, box, max-mip geometry, budgets      -> errors, modes
    egl        the process's shared EGL context                                   -> errors
    programs   web/shaders sources (the include convention), compile and link     -> errors
    gpu        the GL objects made once per process: programs, vertex array       -> egl, programs
    maxmip     the height texture and its max mips (upload, reduction, read-back) -> gpu, scene
    frame      RenderResult: decoding the read-back targets, sky, PNG and dump    -> scene
    render     render(): colour upload, uniforms, targets, draw, read-back        -> all above
    inputs     INPUT (tile set, .npy, any ingest file) -> texel heights; default camera
    thumbnail  the thumbnail policy (zoom, exaggeration, light) for ingest jobs   -> inputs, render
    cli        ``heightcast render``                                              -> inputs, render

The CPU reference ray caster the tests compare against lives in tests/render/reference.py.
"""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")
