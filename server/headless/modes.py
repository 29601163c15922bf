"""The shader's settings by name and the integer codes stream.fragment.glsl gives them.

Each dict maps the name used by render(), CAMERA.json and the CLI to the value of the uniform
(``uMode``, ``uSurface``, ``uShadowMode``, ``uDebug``) and of the specialisation #define (``MODE``,
``SURFACE``, ``SHADOWS``, ``DEBUG_VIEW``). The names and codes come from the one source both hosts
read, ``web/shaders/scene.json`` (``scene_params``): the canonical names first, then the old
spellings it keeps as aliases (shadows ``off`` = ``none``, debug ``fetches`` = ``heat``), which
give the same code.
"""
from __future__ import annotations

from .scene_params import canonical, enum_codes

MODES = enum_codes("mode")
"""Traversal: fixed-step march, exact cell-by-cell DDA, DDA over the max-mip chain."""

SURFACES = enum_codes("surface")
"""Surface model: a column per sample, or a bilinear patch per cell of four samples."""

SHADOWS = enum_codes("shadows")
"""Shadow ray at the hit: none, binary, by occluders met, Quílez's soft penumbra (alias: off)."""

DEBUG = enum_codes("debug")
"""Debug view instead of the shaded colour: fetch heat map, budget-exhausted pixels, normals
(alias: fetches = heat)."""

LIGHT_KINDS = enum_codes("light")
"""``uLightKind``: a direction (sun) or a position (point), both in texels."""

__all__ = ["DEBUG", "LIGHT_KINDS", "MODES", "SHADOWS", "SURFACES", "canonical"]
