"""Headless renderer: the web/shaders programs run through EGL (OpenGL ES 3) off screen.

``egl`` makes the context, ``programs`` loads and links web/shaders (the include convention),
``render`` draws a frame and reads back the dump, ``reference`` is the CPU ray caster the tests
compare against, ``cli`` is ``heightcast render``.
"""
