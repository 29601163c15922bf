"""What the shader is told besides the camera: validated settings, leaf cells, the box, the
max-mip geometry and the iteration budgets (heightfield space: texels, x = column, y = row from
the south, z up).

``make_scene(heights_texels, camera, mode=..., surface=...) -> Scene``; pure numpy, no GL. The
defaults, the box rule and the budgets come from ``web/shaders/scene.json`` (``scene_params``), the
source the browser host reads too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import RenderError
from . import scene_params as P
from .modes import DEBUG, LIGHT_KINDS, MODES, SHADOWS, SURFACES, canonical

_D = P.DEFAULTS


@dataclass(frozen=True)
class Scene:
    """Everything the shader is told besides the camera (texels, heightfield space)."""

    heights: np.ndarray          # float32 rows x cols, row 0 = SOUTH (texture order), NaN void
    surface: str
    mode: str
    wrap: bool
    cells: tuple[int, int]       # leaf cells (x, y)
    box_min: np.ndarray          # float64 (3,)
    box_max: np.ndarray
    levels: int                  # top mip level index of the height texture
    chain_size: tuple[int, int]  # its level-0 size (x, y), powers of two >= the samples
    max_steps: int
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


def leaf_cells(shape: tuple[int, int], surface: str, wrap: bool) -> tuple[int, int]:
    """Leaf cells (x, y) of a rows x cols map per surface model (the shader's ``uCells``).

    voxel: one cell per sample (cols, rows); bilinear: one patch between four samples
    (cols - 1, rows - 1, at least 0); wrap (tileable): the last patch joins the last column to
    the first, so (cols, rows) for either surface.
    """
    rows, cols = shape
    if wrap or surface == "voxel":
        return cols, rows
    return max(cols - 1, 0), max(rows - 1, 0)


def _pow2(n: int) -> int:
    return 1 << max(0, math.ceil(math.log2(max(n, 1))))


def make_scene(heights_texels: np.ndarray, camera: dict, *, mode: str, surface: str,
               wrap: bool = False, wrap_periods: float | None = None, classic_steps: int | None = None,
               max_steps: int | None = None) -> Scene:
    """Validate arguments and compute the box, mip geometry and budgets (heights north-up)."""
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
    cells = leaf_cells(tex.shape, surface, wrap)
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
    box_min, box_max = P.ray_box(hmin, hmax, cells, water_level=wl if water is not None else None,
                                 wrap_size=(cols, rows) if wrap else None, wrap_periods=wrap_periods)
    chain = (_pow2(max(cols, cells[0], 1)), _pow2(max(rows, cells[1], 1)))   # level 0 holds the samples
    levels = int(math.log2(max(chain)))
    # Worst case of one traverse() over a span of sx x sy cells: every iteration advances past a
    # grid line (at most sx + sy + 2 of them), ascends at most once per level-(j+1) line crossed
    # (<= sx + sy + 2L in all) and descends at most L more times than it ascends:
    # <= 3 (sx + sy) + 5 L + 2. dda needs sx + sy + 2. (scene.json's maxSteps coefficients.)
    max_steps = int(max_steps or P.max_steps(box_min, box_max, levels))
    return Scene(
        heights=tex, surface=surface, mode=mode, wrap=wrap, cells=cells, box_min=box_min,
        box_max=box_max, levels=levels, chain_size=chain, max_steps=max_steps,
        classic_steps=int(classic_steps or _D["classicSteps"]), shadows=shadows, light_kind=kind, light=lv,
        ambient=float(light.get("ambient", _D["ambient"])),
        translucency=float(light.get("translucency", _D["translucency"])),
        penumbra_k=float(light.get("penumbra_k", _D["penumbraK"])),
        penumbra_min_t=float(light.get("penumbra_min_t", _D["penumbraMinT"])),
        water=water is not None, water_level=wl,
        water_colour=tuple(water.get("colour", _D["waterColour"])) if water else tuple(_D["waterColour"]),
        water_tint=float(water.get("tint", _D["waterTint"])) if water else float(_D["waterTint"]),
    )


def specialisation(scene: Scene, debug: str) -> dict[str, str]:
    """The #defines that fix raycast.fragment.glsl's mode, surface, wrap, shadows, water and debug
    view for ``scene`` at compile time (web/shaders/README.md, "Specialisation"); ``debug`` may be
an alias (``fetches``)."""
    return {"MODE": str(MODES[scene.mode]), "SURFACE": str(SURFACES[scene.surface]),
            "WRAP": "true" if scene.wrap else "false", "SHADOWS": str(SHADOWS[scene.shadows]),
            "WATER": "true" if scene.water else "false", "DEBUG_VIEW": str(DEBUG[debug])}


def draw_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The box drawn: the ray box padded so that no pixel along its silhouette is lost (texels)."""
    return P.draw_box(scene.box_min, scene.box_max)
