"""What the shader is told besides the camera and the pages: validated settings, the box and the
iteration budgets (texels, the stream frame of an array: x east from its west edge, y north from
its south edge, z up; render.py).

``make_scene(heights_texels, camera, mode=..., surface=...) -> Scene``; pure numpy, no GL. The
defaults and the box rule come from ``web/shaders/scene.json`` (``scene_params``), the source the
browser host reads too. ``stream_render.effects`` reads a camera's light and water through it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import RenderError
from . import scene_params as P
from .modes import LIGHT_KINDS, MODES, SHADOWS, SURFACES, canonical

_D = P.DEFAULTS


@dataclass(frozen=True)
class Scene:
    """Everything the shader is told besides the camera (texels, heightfield space)."""

    heights: np.ndarray          # float32 rows x cols, row 0 = SOUTH (texture order), NaN void
    surface: str
    mode: str
    wrap: bool
    box_min: np.ndarray          # float64 (3,): the ray box, the array's window x the heights (stream_box)
    box_max: np.ndarray
    max_steps: int               # one descent's iteration budget (nodes and cells together)
    classic_steps: int
    shadows: str = "none"
    light_kind: str = "sun"
    light: np.ndarray = field(default_factory=lambda: np.array(_D["sunDirection"]))
    ambient: float = _D["ambient"]
    translucency: float = _D["translucency"]
    penumbra_k: float = _D["penumbraK"]
    penumbra_min_t: float = _D["penumbraMinT"]
    water: bool = False
    water_level: float = _D["waterLevel"]
    water_colour: tuple[float, float, float] = tuple(_D["waterColour"])
    water_tint: float = _D["waterTint"]


def make_scene(heights_texels: np.ndarray, camera: dict, *, mode: str, surface: str,
               wrap: bool = False, wrap_periods: float | None = None, classic_steps: int | None = None,
               max_steps: int | None = None) -> Scene:
    """Validate arguments and compute the box and budgets (heights north-up, texels)."""
    if mode not in MODES:
        raise RenderError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    if surface not in SURFACES:
        raise RenderError(f"surface must be one of {sorted(SURFACES)}, got {surface!r}")
    h = np.asarray(heights_texels, dtype=np.float32)
    if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
        raise RenderError(f"heights must be a 2-D array, got shape {h.shape}")
    tex = np.ascontiguousarray(h[::-1])          # row 0 = south
    rows, cols = tex.shape
    if wrap and (cols & (cols - 1) or rows & (rows - 1)):
        raise RenderError(f"wrap needs power-of-two map sizes, got {cols} x {rows}")
    valid = tex[np.isfinite(tex)]
    hmin, hmax = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)

    light = camera.get("light") or {}
    water = camera.get("water") or None
    shadows = canonical("shadows", light.get("shadows", "none"))
    if shadows not in SHADOWS:
        raise RenderError(f"light.shadows must be one of {sorted(SHADOWS)}, got {shadows!r}")
    kind = light.get("kind", "sun")
    if kind not in LIGHT_KINDS:
        raise RenderError(f"light.kind must be 'sun' or 'point', got {kind!r}")
    if kind == "sun":
        lv = np.asarray(light.get("direction", _D["sunDirection"]), dtype=np.float64)
        if lv.shape != (3,) or not np.linalg.norm(lv) > 0:
            raise RenderError(f"light.direction must be 3 numbers, not all zero, got {light.get('direction')!r}")
        lv = lv / np.linalg.norm(lv)
    else:
        lv = np.asarray(light.get("position"), dtype=np.float64)
        if lv.shape != (3,):
            raise RenderError(f"light.position must be 3 numbers (texels), got {light.get('position')!r}")
    wl = float(_D["waterLevel"])
    if water is not None:
        wl = float(water.get("level", wl))
    box_min, box_max = P.ray_box(hmin, hmax, (cols, rows), water_level=wl if water is not None else None,
                                 wrap_size=(cols, rows) if wrap else None, wrap_periods=wrap_periods)
    max_steps = int(max_steps or _D["streamMaxSteps"])
    return Scene(
        heights=tex, surface=surface, mode=mode, wrap=wrap, box_min=box_min, box_max=box_max,
        max_steps=max_steps,
        classic_steps=int(classic_steps or _D["classicSteps"]), shadows=shadows, light_kind=kind, light=lv,
        ambient=float(light.get("ambient", _D["ambient"])),
        translucency=float(light.get("translucency", _D["translucency"])),
        penumbra_k=float(light.get("penumbra_k", _D["penumbraK"])),
        penumbra_min_t=float(light.get("penumbra_min_t", _D["penumbraMinT"])),
        water=water is not None, water_level=wl,
        water_colour=tuple(water.get("colour", _D["waterColour"])) if water else tuple(_D["waterColour"]),
        water_tint=float(water.get("tint", _D["waterTint"])) if water else float(_D["waterTint"]),
    )
