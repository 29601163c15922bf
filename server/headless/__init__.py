"""Headless renderer: the web/shaders programs run through EGL (OpenGL ES 3) off screen.

Importing the package picks PyOpenGL's EGL platform (PYOPENGL_PLATFORM=egl, and EGL_PLATFORM=
surfaceless for Mesa) unless the environment already chose, so that every module here may import
``OpenGL`` at its top.

The layout, one job per module (-> the package modules it imports, errors left out):

    errors     the error hierarchy: HeadlessError; RenderError for bad input
    scene_params  web/shaders/scene.json (the scene parameters both hosts send): rules, uniforms
    modes      the shader's settings by name and their integer codes              -> scene_params
    camera     CAMERA.json -> Camera, view/projection matrices, pixel rays (numpy) -> scene_params
    scene      Scene: validation, the box, budgets, the camera's light and water   -> modes, scene_params
    egl        the process's shared EGL context
    programs   web/shaders sources (the include convention), compile and link
    gpu        GL objects made once per process (reduction, vertex array), helpers -> egl, programs
    atmosphere  the sky with the sun and the haze (_stream_sky.glsl's CPU twin)   -> scene_params
    frame      RenderResult (an array's frame), the sky, PNG (ingest.png)         -> atmosphere, scene, scene_params
    array_cut  a heights array as a one-level cut of 256^2 pages (pure numpy)     -> stream_render
    render     render(): an array through the stream program (array_cut)          -> array_cut, frame, modes,
                                                                                     scene, scene_params,
                                                                                     stream_render
    inputs     INPUT (tile set, .npy, any file ingest reads) -> texel heights; the default camera
    thumbnail  the ingest jobs' thumbnail policy (view, budget, light): streamed   -> stream_render
    sun        the sun from the clock (NOAA / Meeus solar position; web/src/sun.ts's twin), --sun-time
    accumulate  anti-aliasing: the sample count, edge measures (the draws: stream_render)
    cli        ``heightcast render``: an array's cut, or streamed with --view     -> accumulate, frame, inputs, modes,
                                                                                     render, stream_render, sun
    stream_render  a drawn cut of the tile pyramid: node table, pages, chains, draw -> accumulate, atmosphere,
                                                                                     camera, egl,
                                                                                     frame, gpu, modes,
                                                                                     programs, scene,
                                                                                     scene_params
    stream/    (a subpackage, pure Python, no OpenGL) the viewer's residency: which quadtree pages a
               view needs inside a budget (quadtree, budget, view, residency, hashview; its own
               docstring); cli and stream_render import it

cli imports render and stream_render only when a frame is drawn.

No circles (tests/render/test_headless_imports.py); errors, scene_params, atmosphere, modes, camera, scene,
programs, frame, inputs, sun, cli, array_cut and render load no OpenGL when imported (render's GL is stream_render's, loaded
when a frame is drawn). The CPU reference ray caster the tests compare
against lives in tests/render/reference.py.
"""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")
