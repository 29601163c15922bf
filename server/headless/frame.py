"""One rendered frame of a heights array: ``RenderResult`` (render.render's answer), sky, PNG.

The arrays come from the stream program's four render targets as ``stream_render.render_cut``
decodes them (image row 0 = top; frame: texels, x east, y north from the array's south edge, z up;
render.py). Pixels the box does not cover get their rays from numpy (camera.pixel_rays) and the
clear colour (the sky's horizon colour, the browser's clear colour), or with the atmosphere on (no
debug view) the sky with the sun (atmosphere.sky, the viewer's sky.fragment.glsl). PNG output goes through
``ingest.png``, the project's one PNG encoder.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ingest.png import encode_png

from .scene import Scene
from .scene_params import SKY_HORIZON, SKY_ZENITH


@dataclass
class RenderResult:
    """One rendered frame and its per-pixel dump (image row 0 = top; texels)."""

    image: np.ndarray       # uint8 H x W x 4
    origin: np.ndarray      # float32 H x W x 3, ray origin (texels)
    direction: np.ndarray   # float32 H x W x 3, unit
    hit: np.ndarray         # bool H x W: the view ray met the terrain (water ignored)
    t: np.ndarray           # float32 H x W: ray parameter of the hit (texels along direction), NaN on a miss
    position: np.ndarray    # float32 H x W x 3: origin + t * direction, NaN on a miss
    fetches: np.ndarray     # int32 H x W: node-table and page texel fetches (view + shadow + reflection rays)
    exhausted: np.ndarray   # bool H x W: a descent ran out of its iteration budget
    water: np.ndarray       # bool H x W: the view ray met the water plane before the terrain
    light: np.ndarray       # float32 H x W: light visibility at the hit (1 lit, 0 shadowed; 1 on a miss)
    drawn: np.ndarray       # bool H x W: the box covered the pixel (else origin/direction from numpy)
    zoom: np.ndarray        # int32 H x W: the page zoom of the hit (-1 on a miss; one zoom for an array)
    scene: Scene            # the validated settings, the box (texels) and the heights as drawn
    gl_renderer: str
    seconds: float          # wall time of upload + max-chain build + draw + readback
    draw_seconds: float = float("nan")   # wall time of the draw alone (glFinish before and after)
    heat_max: float = float("nan")       # fetch count the heat map shows as full heat (uHeatMax)

    @property
    def heights(self) -> np.ndarray:
        """The heights as drawn: texels, row 0 = south (row i spans y in [i, i+1]), NaN void."""
        return self.scene.heights

    def dump(self) -> dict[str, np.ndarray]:
        """The --dump arrays (npz-ready)."""
        s = self.scene
        return {
            "origin": self.origin, "direction": self.direction, "hit": self.hit, "t": self.t,
            "position": self.position, "fetches": self.fetches, "exhausted": self.exhausted,
            "water": self.water, "light": self.light, "zoom": self.zoom, "heights": s.heights,
            "surface": np.array(s.surface), "mode": np.array(s.mode), "wrap": np.array(s.wrap),
            "box_min": s.box_min, "box_max": s.box_max, "gl_renderer": np.array(self.gl_renderer),
            "heat_max": np.array(self.heat_max),
        }

    def save_dump(self, path: str | Path) -> None:
        np.savez_compressed(path, **self.dump())

    def png_bytes(self) -> bytes:
        return encode_png(self.image)


def write_png(image: np.ndarray, path: str | Path) -> None:
    """Write an H x W x C (C in 1..4) uint8 image, row 0 = top, as a PNG file (``ingest.png``)."""
    Path(path).write_bytes(encode_png(image))


def sky(d: np.ndarray, atmosphere: bool = False, sun=None) -> np.ndarray:
    """The shaders' sky for unit directions ``d`` (... x 3): uint8 RGBA. Plain (atmosphere off, and
    the debug views): a blend of scene.json's ``sky`` horizon and zenith colours by the direction's
    z (clamped to 0..1); atmosphere on: with the glow and disc of the sun in direction ``sun``
    (None: a point light, none), _stream_sky.glsl's sky() by its twin atmosphere.sky."""
    if atmosphere:
        from .atmosphere import sky as sky_with_sun
        rgb = sky_with_sun(d, sun)
    else:
        s = np.clip(d[..., 2:3], 0.0, 1.0)
        rgb = (1 - s) * np.array(SKY_HORIZON) + s * np.array(SKY_ZENITH)
    out = np.empty(d.shape[:-1] + (4,), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out
