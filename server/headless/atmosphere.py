"""The CPU twin of web/shaders/_stream_sky.glsl: the sky with the sun and the aerial perspective
(scene.json ``atmosphere``; web/shaders/README.md "Atmosphere"). Pure numpy, float64, linear RGB
in 0..1 before the 8-bit write (which clamps). Frame units: x, y ground, z height; ``d`` unit
directions (... x 3), ``sun`` the unit direction towards the sun (None: a point light, which has no
disc and no glow).

- ``sky_gradient(d)``: the raw sky (scene.json ``sky``: horizon at d.z <= 0, zenith at d.z = 1).
- ``sky(d, sun)``: the gradient plus the sun's glow and disc.
- ``haze_fraction(o, d, t, metres_per_unit, height_scale)``: Beer-Lambert through the density
  exp(-z / H): 1 - exp(-sigma x the path's optical length), sigma = extinctionPerMetre x
  metres_per_unit (per frame unit), H = scaleHeightMetres x height_scale (frame units).
- ``haze_colour(d, sun)``: the in-scattered light (horizon + glow).
"""
from __future__ import annotations

import math

import numpy as np

from .scene_params import ATMOSPHERE, SKY_HORIZON, SKY_ZENITH


def sky_gradient(d: np.ndarray) -> np.ndarray:
    """The raw sky for unit directions ``d`` (... x 3): linear RGB (... x 3)."""
    s = np.clip(np.asarray(d, np.float64)[..., 2:3], 0.0, 1.0)
    return (1 - s) * np.array(SKY_HORIZON) + s * np.array(SKY_ZENITH)


def sun_glow(d: np.ndarray, sun) -> np.ndarray:
    """glowColour x max(cos, 0)^glowExponent of the angle between ``d`` and ``sun`` (0 without a sun)."""
    d = np.asarray(d, np.float64)
    if sun is None:
        return np.zeros(d.shape[:-1] + (3,))
    c = np.maximum(d @ np.asarray(sun, np.float64), 0.0)[..., None]
    return np.array(ATMOSPHERE["glowColour"]) * c ** float(ATMOSPHERE["glowExponent"])


def sun_disc_cosines() -> tuple[float, float]:
    """cos of the disc's outer and inner (fully covered) angular radius (uSunDisc)."""
    r = math.radians(float(ATMOSPHERE["sunDiscRadiusDeg"]))
    return math.cos(r), math.cos(r * (1.0 - float(ATMOSPHERE["sunDiscEdge"])))


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    u = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def sky(d: np.ndarray, sun) -> np.ndarray:
    """The sky with the atmosphere on: the gradient, the glow and the sun's disc (linear RGB)."""
    c = sky_gradient(d) + sun_glow(d, sun)
    if sun is None:
        return c
    outer, inner = sun_disc_cosines()
    cover = _smoothstep(outer, inner, np.asarray(d, np.float64) @ np.asarray(sun, np.float64))[..., None]
    return c * (1 - cover) + np.array(ATMOSPHERE["sunColour"]) * cover


def haze_fraction(o: np.ndarray, d: np.ndarray, t: np.ndarray, metres_per_unit: float,
                  height_scale: float) -> np.ndarray:
    """Fraction (0..1) of the light from o + d t replaced by in-scattered light on its way to o:
    1 - exp(-sigma integral_0^t exp(-(o.z + d.z s) / H) ds), exact in closed form (float64)."""
    o, d, t = (np.asarray(a, np.float64) for a in (o, d, t))
    sigma = float(ATMOSPHERE["extinctionPerMetre"]) * float(metres_per_unit)
    H = float(ATMOSPHERE["scaleHeightMetres"]) * float(height_scale)
    dz = d[..., 2] * t
    e0 = np.exp(-o[..., 2] / H)
    x = dz / H
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(np.abs(x) > 1e-9, -np.expm1(-x) / x, 1.0 - 0.5 * x)   # (1 - e^-x) / x
    return -np.expm1(-sigma * t * e0 * mean)


def haze_colour(d: np.ndarray, sun) -> np.ndarray:
    """The in-scattered light seen in direction ``d``: the sky's horizon plus the sun's glow."""
    return np.array(SKY_HORIZON) + sun_glow(d, sun)


def apply_haze(colour: np.ndarray, o: np.ndarray, d: np.ndarray, t: np.ndarray, sun, metres_per_unit: float,
               height_scale: float) -> np.ndarray:
    """``colour`` (linear RGB, ... x 3) seen at o + d t as it reaches o (the shader's haze())."""
    f = haze_fraction(o, d, t, metres_per_unit, height_scale)[..., None]
    return np.asarray(colour, np.float64) * (1 - f) + haze_colour(d, sun) * f
