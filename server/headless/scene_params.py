"""The scene parameters the headless host sends to the shaders, from the one source both hosts read:
``web/shaders/scene.json`` (the browser's twin is ``web/src/gl/scene_params.ts``; the parity test
``tests/render/test_scene_params_parity.py`` holds the two to the same uniform values).

Pure (json + numpy, no GL). Lengths in texels, heightfield space (x = column, y = row from the
south, z up; the stream program's frame units). The rules:

- enums: name -> shader code, in the JSON's list order; the aliases (``off`` for shadows ``none``,
  ``fetches`` for debug ``heat``: the viewer's old spellings) give the same code.
- ``ray_box``: x, y from 0 to the leaf cells (wrap: ``wrapPeriods`` map sides around), z from
  ``floorPad`` below the lowest of terrain and water to ``topPad`` above the highest.
- ``draw_box``: the ray box grown by ``drawMarginFraction`` x its largest side + ``drawMargin``.
- ``heat_max``: perLevel x max(levels, minLevels) x (bilinearFactor for bilinear).
- ``near_far``: see the function.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

SCENE_JSON = Path(__file__).resolve().parents[2] / "web" / "shaders" / "scene.json"
PARAMS: dict = json.loads(SCENE_JSON.read_text(encoding="utf-8"))

ENUM_NAMES: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in PARAMS["enums"].items()}
"""Canonical names per kind (mode, surface, shadows, light, debug), in shader-code order."""
ALIASES: dict[str, dict[str, str]] = {k: dict(v) for k, v in PARAMS["aliases"].items()}
"""Old spellings still accepted, per kind: alias -> canonical name."""


def enum_codes(kind: str) -> dict[str, int]:
    """name -> shader code for ``kind``, the canonical names first, then their aliases."""
    codes = {n: i for i, n in enumerate(ENUM_NAMES[kind])}
    for alias, name in ALIASES.get(kind, {}).items():
        codes[alias] = codes[name]
    return codes


def canonical(kind: str, name: str) -> str:
    """The canonical spelling of ``name`` (an alias resolved; anything else unchanged)."""
    return ALIASES.get(kind, {}).get(name, name)


DEFAULTS: dict = PARAMS["defaults"]
BOX: dict = PARAMS["box"]
RASTER: dict = PARAMS["raster"]
NEAR_FAR: dict = PARAMS["nearFar"]
SKY_HORIZON = tuple(PARAMS["sky"]["horizon"])
SKY_ZENITH = tuple(PARAMS["sky"]["zenith"])
ATMOSPHERE: dict = PARAMS["atmosphere"]
FLOOR_PAD = float(BOX["floorPad"])
TOP_PAD = float(BOX["topPad"])


def ray_box(zmin: float, zmax: float, cells: tuple[float, float], *, water_level: float | None = None,
            wrap_size: tuple[int, int] | None = None,
            wrap_periods: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The box the rays are clipped to (texels): heights zmin..zmax (and the water plane), x, y over
    ``cells``; wrap_size (cols, rows) extends x, y by ``wrapPeriods`` x the longer side each way."""
    lo, hi = float(zmin), float(zmax)
    if water_level is not None:
        lo, hi = min(lo, float(water_level)), max(hi, float(water_level))
    box_min = np.array([0.0, 0.0, lo - FLOOR_PAD])
    box_max = np.array([float(cells[0]), float(cells[1]), hi + TOP_PAD])
    if wrap_size is not None:
        ext = float(BOX["wrapPeriods"] if wrap_periods is None else wrap_periods) * max(wrap_size)
        box_min[:2] = -ext
        box_max[:2] = np.array(wrap_size, np.float64) + ext
    return box_min, box_max


def draw_box(box_min: np.ndarray, box_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box drawn: the ray box padded so that no pixel along its silhouette is lost (texels)."""
    lo, hi = np.asarray(box_min, np.float64), np.asarray(box_max, np.float64)
    margin = float(BOX["drawMarginFraction"]) * float(np.max(hi - lo)) + float(BOX["drawMargin"])
    return lo - margin, hi + margin


def heat_max(levels: int, surface: str) -> float:
    """The fetch count the heat map draws as full heat."""
    h = PARAMS["heatMax"]
    return float(h["perLevel"] * max(levels, h["minLevels"]) * (h["bilinearFactor"] if surface == "bilinear" else 1))


def near_far(eye: np.ndarray, forward: np.ndarray, draw_min: np.ndarray, draw_max: np.ndarray,
             orthographic: bool) -> tuple[float, float]:
    """Near and far plane distances (texels along ``forward``) enclosing the drawn box.

    far = farScale x the farthest corner's depth (at least 0) + farPad; perspective near =
    nearFraction x the eye's distance to the box surface (inside: to the nearest face), clamped to
    [nearMinOfFar, nearMaxOfFar] x far; orthographic near = orthoNear.
    """
    nf = NEAR_FAR
    lo, hi = np.asarray(draw_min, float), np.asarray(draw_max, float)
    eye, f = np.asarray(eye, float), np.asarray(forward, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    back = -(f / np.linalg.norm(f))                # the view matrix's third row (look_at)
    depth = -(corners @ back - back @ eye)         # distance along the view direction
    far = float(nf["farScale"]) * max(float(depth.max()), 0.0) + float(nf["farPad"])
    if orthographic:
        return float(nf["orthoNear"]), far
    if bool(np.all(eye > lo) and np.all(eye < hi)):
        dist = float(min((eye - lo).min(), (hi - eye).min()))
    else:
        dist = float(np.linalg.norm(eye - np.clip(eye, lo, hi)))
    near = float(np.clip(float(nf["nearFraction"]) * dist, float(nf["nearMinOfFar"]) * far,
                         float(nf["nearMaxOfFar"]) * far))
    return near, far


def cull_face() -> str:
    """The faces culled (GL enum name): the box's front faces, so its back faces are drawn whether
    the eye is outside (they cover the same silhouette) or inside (they surround it)."""
    return str(RASTER["cullFace"])


# ---- the uniform values, as a dict: name -> (GL setter suffix, values) ----------------------------

def pixel_spread(cam, size: tuple[int, int]) -> float:
    """uPixelSpread (docs/imagery.md "Sampling"): perspective, 2 tan(fovy / 2) / viewport height (radians
    a pixel: the footprint at distance d is d x this); orthographic, ortho_height / viewport height
    (frame units a pixel). ``cam`` a camera.Camera, size (width, height) pixels."""
    if cam.projection == "orthographic":
        return float(cam.ortho_height) / float(size[1])
    return 2.0 * math.tan(math.radians(float(cam.fovy_deg)) / 2.0) / float(size[1])


def _view_uniforms(cam, size: tuple[int, int], vp: np.ndarray) -> dict[str, tuple[str, tuple]]:
    """The camera's uniforms (``cam`` a camera.Camera; vp row-major)."""
    return {
        "uPixelSpread": ("1f", (pixel_spread(cam, size),)),
        "uViewProj": ("m4", tuple(np.asarray(vp, float).ravel())),
        "uInvViewProj": ("m4", tuple(np.linalg.inv(vp).ravel())),
        "uViewport": ("2f", (float(size[0]), float(size[1]))),
        "uCameraTexel": ("3f", tuple(map(float, cam.eye))),
        "uOrtho": ("1i", (int(cam.projection == "orthographic"),)),
        "uViewDir": ("3f", tuple(map(float, cam.forward))),
    }


def _light_uniforms(fx, debug: str, heat: float) -> dict[str, tuple[str, tuple]]:
    """The light, water and debug uniforms (``fx`` a scene.Scene)."""
    return {
        "uShadowMode": ("1i", (enum_codes("shadows")[fx.shadows],)),
        "uLightKind": ("1i", (enum_codes("light")[fx.light_kind],)),
        "uLightTexel": ("3f", tuple(map(float, fx.light))),
        "uAmbient": ("1f", (float(fx.ambient),)),
        "uTranslucency": ("1f", (float(fx.translucency),)),
        "uPenumbraK": ("1f", (float(fx.penumbra_k),)),
        "uPenumbraMinT": ("1f", (float(fx.penumbra_min_t),)),
        "uWater": ("1i", (int(fx.water),)),
        "uWaterLevel": ("1f", (float(fx.water_level),)),
        "uWaterColour": ("3f", tuple(map(float, fx.water_colour))),
        "uWaterTint": ("1f", (float(fx.water_tint),)),
        "uDebug": ("1i", (enum_codes("debug")[debug],)),
        "uHeatMax": ("1f", (float(heat),)),
    }


def stream_box(width: float, height: float, zmin: float, zmax: float,
               water_level: float | None, wrap: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The stream program's box (frame units): the window (wrap: and wrapPeriods periods beyond
    every side) x [the ray box's floor, its top]; its floor is uZFloor."""
    return ray_box(zmin, zmax, (width, height), water_level=water_level,
                   wrap_size=(width, height) if wrap else None)


def stream_uniforms(*, width: float, height: float, zmin: float, zmax: float, tile_size: int, has_colour: bool,
                    fx, cam, size: tuple[int, int], vp: np.ndarray, mode: str, surface: str, debug: str,
                    heat: float, steps: int, classic_steps: int, wrap: bool = False,
                    jitter: tuple[float, float] = (0.0, 0.0), atmosphere: bool | None = None,
                    metres_per_unit: float = 1.0, height_scale: float = 1.0) -> dict[str, tuple[str, tuple]]:
    """Every value uniform of stream.fragment.glsl / box.vertex.glsl (frame units): the window
    width x height, the terrain's heights zmin..zmax, ``fx`` the light and water (a scene.Scene),
    ``jitter`` the primary ray's sub-pixel offset (pixels; aa_jitter(k)), ``atmosphere`` on / off
    (None: scene.json's default) with the frame's scales (``atmosphere_uniforms``)."""
    box_min, box_max = stream_box(width, height, zmin, zmax, fx.water_level if fx.water else None, wrap)
    dmin, dmax = draw_box(box_min, box_max)
    point = fx.light_kind == "point"
    return {
        "uWrap": ("1i", (int(wrap),)),                 # tileable: period copies (docs/streaming.md "Wrap")
        "uPeriod": ("2f", (float(width), float(height))),
        "uWrapMin": ("2f", (float(box_min[0]), float(box_min[1]))),
        "uWrapMax": ("2f", (float(box_max[0]), float(box_max[1]))),
        "uHasColour": ("1i", (int(has_colour),)),
        "uTileSize": ("1i", (int(tile_size),)),
        "uZFloor": ("1f", (float(box_min[2]),)),
        "uZTop": ("1f", (float(zmax),)),
        "uMaxSteps": ("1i", (int(steps),)),
        "uClassicSteps": ("1i", (int(classic_steps),)),
        "uLevels": ("1i", (int(round(math.log2(tile_size))),)),
        "uSurface": ("1i", (enum_codes("surface")[surface],)),
        "uMode": ("1i", (enum_codes("mode")[mode],)),
        "uDrawMin": ("3f", tuple(map(float, dmin))),
        "uDrawMax": ("3f", tuple(map(float, dmax))),
        **_view_uniforms(cam, size, vp),
        "uJitter": ("2f", tuple(map(float, jitter))),
        "uSun": ("3f", (0.0, 0.0, 1.0) if point else tuple(map(float, fx.light))),
        **_light_uniforms(fx, debug, heat),
        **atmosphere_uniforms(atmosphere_on(atmosphere), metres_per_unit, height_scale),
    }


PLASTIC = 1.324717957244746
"""The plastic number g (g^3 = g + 1): the R2 sequence's generator."""


def aa_jitter(k: int) -> tuple[float, float]:
    """Anti-aliasing sample k's offset from the pixel centre (pixels, in [-0.5, 0.5)^2): the R2
    low-discrepancy sequence (Roberts 2018), frac(0.5 + k (1/g, 1/g^2)) - 0.5, so sample 0 is the
    centre; the browser's aaJitter (web/src/gl/scene_params.ts) is the same formula in doubles."""
    return (0.5 + k / PLASTIC) % 1.0 - 0.5, (0.5 + k / (PLASTIC * PLASTIC)) % 1.0 - 0.5


def atmosphere_on(value=None) -> bool:
    """The atmosphere setting of a CAMERA.json (its ``atmosphere``: true / false or "on" / "off";
    absent or None: scene.json's default). ValueError naming any other value."""
    if value is None:
        return bool(ATMOSPHERE["default"])
    if isinstance(value, bool):
        return value
    if value in ("on", "off"):
        return value == "on"
    raise ValueError(f"atmosphere must be true, false, 'on' or 'off', got {value!r}")


def atmosphere_uniforms(on: bool, metres_per_unit: float, height_scale: float) -> dict[str, tuple[str, tuple]]:
    """The stream program's atmosphere uniforms (scene.json ``atmosphere``): ``metres_per_unit`` the
    ground metres of one frame unit along x, y (path lengths), ``height_scale`` the frame units of z
    per metre of height (exaggeration / metres per texel): uHaze = (extinction per frame unit at
    z = 0, the scale height in frame units); the disc's radii as cosines."""
    a = ATMOSPHERE
    r = math.radians(float(a["sunDiscRadiusDeg"]))
    return {
        "uAtmosphere": ("1i", (int(bool(on)),)),
        "uHaze": ("2f", (float(a["extinctionPerMetre"]) * float(metres_per_unit),
                         float(a["scaleHeightMetres"]) * float(height_scale))),
        "uSunDisc": ("2f", (math.cos(r), math.cos(r * (1.0 - float(a["sunDiscEdge"]))))),
        "uSunColour": ("3f", tuple(map(float, a["sunColour"]))),
        "uGlowColour": ("3f", tuple(map(float, a["glowColour"]))),
        "uGlowExponent": ("1f", (float(a["glowExponent"]),)),
    }


def set_uniforms(prog, values: dict[str, tuple[str, tuple]]) -> None:
    """Upload ``values`` (stream_uniforms) to the current program ``prog``
    (programs.Program); matrices transposed (row-major numpy). GL current."""
    from OpenGL import GLES3 as gl

    for name, (kind, v) in values.items():
        loc = prog.loc(name)
        if kind == "1i":
            gl.glUniform1i(loc, *v)
        elif kind == "2i":
            gl.glUniform2i(loc, *v)
        elif kind == "1f":
            gl.glUniform1f(loc, *v)
        elif kind == "2f":
            gl.glUniform2f(loc, *v)
        elif kind == "3f":
            gl.glUniform3f(loc, *v)
        elif kind == "m4":
            gl.glUniformMatrix4fv(loc, 1, gl.GL_TRUE, np.ascontiguousarray(np.asarray(v, np.float32).reshape(4, 4)))
        else:
            raise ValueError(f"unknown uniform kind {kind!r} for {name}")
