"""The shader's settings by name and the integer codes raycast.fragment.glsl gives them.

Each dict maps the name used by render(), CAMERA.json and the CLI to the value of the uniform
(``uMode``, ``uSurface``, ``uShadowMode``, ``uDebug``) and of the specialisation #define (``MODE``,
``SURFACE``, ``SHADOWS``, ``DEBUG_VIEW``); web/shaders/README.md lists the same codes.
"""
from __future__ import annotations

MODES = {"classic": 0, "dda": 1, "maxmip": 2}
"""Traversal: fixed-step march, exact cell-by-cell DDA, DDA over the max-mip chain."""

SURFACES = {"voxel": 0, "bilinear": 1}
"""Surface model: a column per sample, or a bilinear patch per cell of four samples."""

SHADOWS = {"none": 0, "hard": 1, "translucent": 2, "penumbra": 3}
"""Shadow ray at the hit: none, binary, by occluders met, Quílez's soft penumbra."""

DEBUG = {"none": 0, "heat": 1, "exhausted": 2, "normals": 3}
"""Debug view instead of the shaded colour: fetch heat map, budget-exhausted pixels, normals."""

LIGHT_KINDS = {"sun": 0, "point": 1}
"""``uLightKind``: a direction (sun) or a position (point), both in texels."""
