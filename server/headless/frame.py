"""One rendered frame: ``RenderResult``, decoded from the raycast pass's four render targets.

The targets as the shader writes them (raycast.fragment.glsl; image row 0 = top once read back):
0 the colour (RGBA8); 1 (origin.xyz, t) with t = -2 where the box was not drawn; 2 (direction.xyz,
texel fetches); 3 (position.xyz, flags), flags = hit | exhausted << 1 | water << 2 | light << 3
with light the visibility at the hit in 1e-3 steps (0..1000). Pixels the box does not cover get
their rays from numpy (camera.pixel_rays) and the shader's sky colour. PNG output goes through
``ingest.png``, the project's one PNG encoder.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ingest.png import encode_png

from .scene import Scene
from .scene_params import SKY_HORIZON, SKY_ZENITH

NOT_DRAWN_T = -2.0
"""Target 1's clear value of t: a pixel the box did not cover (the shader writes t >= -1)."""


@dataclass
class RenderResult:
    """One rendered frame and its per-pixel dump (image row 0 = top; heightfield space)."""

    image: np.ndarray       # uint8 H x W x 4
    origin: np.ndarray      # float32 H x W x 3, ray origin (texels)
    direction: np.ndarray   # float32 H x W x 3, unit
    hit: np.ndarray         # bool H x W: the view ray met the terrain (water ignored)
    t: np.ndarray           # float32 H x W: ray parameter of the hit (texels along direction), NaN on a miss
    position: np.ndarray    # float32 H x W x 3: origin + t * direction as the shader computed it
    fetches: np.ndarray     # int32 H x W: texel fetches made by traverse() (view+shadow+reflection)
    exhausted: np.ndarray   # bool H x W: a traversal ran out of its iteration budget
    water: np.ndarray       # bool H x W: the view ray met the water plane before the terrain
    light: np.ndarray       # float32 H x W: light visibility at the hit (1 lit, 0 shadowed), 1e-3 steps
    drawn: np.ndarray       # bool H x W: the box covered the pixel (else origin/direction from numpy)
    scene: Scene
    gl_renderer: str
    seconds: float          # wall time of upload + max-mip build + draw + readback
    draw_seconds: float = float("nan")   # wall time of the raycast draw alone (glFinish before and after)
    heat_max: float = float("nan")       # fetch count the heat map shows as full heat (uHeatMax)

    @property
    def heights(self) -> np.ndarray:
        """The heights as the shader saw them: texels, row 0 = south (y = row), NaN void."""
        return self.scene.heights

    def dump(self) -> dict[str, np.ndarray]:
        """The --dump arrays (npz-ready)."""
        s = self.scene
        return {
            "origin": self.origin, "direction": self.direction, "hit": self.hit, "t": self.t,
            "position": self.position, "fetches": self.fetches, "exhausted": self.exhausted,
            "water": self.water, "light": self.light, "heights": s.heights,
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


def sky(d: np.ndarray) -> np.ndarray:
    """sky() of raycast.fragment.glsl for unit directions ``d`` (... x 3): uint8 RGBA (its two
    colours are scene.json's ``sky``, the browser's clear colour the horizon's)."""
    s = np.clip(d[..., 2:3], 0.0, 1.0)
    rgb = (1 - s) * np.array(SKY_HORIZON) + s * np.array(SKY_ZENITH)
    out = np.empty(d.shape[:2] + (4,), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out


def decode(image: np.ndarray, ot: np.ndarray, df: np.ndarray, pf: np.ndarray,
           rays: tuple[np.ndarray, np.ndarray], scene: Scene, **timing) -> RenderResult:
    """The RenderResult of the four targets as read back (H x W x 4 each, row 0 = top).

    rays: (origin, direction) per pixel from numpy, for the pixels the box did not cover.
    timing: gl_renderer, seconds, draw_seconds, heat_max, passed through. ``image`` is modified
    in place (the sky where the box was not drawn).
    """
    drawn = ot[..., 3] > -1.5   # cleared to NOT_DRAWN_T; the shader writes -1 (a miss) or t >= 0
    origin = np.where(drawn[..., None], ot[..., :3], rays[0])
    direction = np.where(drawn[..., None], df[..., :3], rays[1])
    flags = np.rint(pf[..., 3]).astype(np.int64)
    hit = drawn & (flags & 1).astype(bool)
    image[~drawn] = sky(direction)[~drawn]
    return RenderResult(
        image=image, origin=origin, direction=direction, hit=hit,
        t=np.where(hit, ot[..., 3], np.nan).astype(np.float32),
        position=np.where(hit[..., None], pf[..., :3], np.nan).astype(np.float32),
        fetches=np.where(drawn, df[..., 3], 0).astype(np.int32),
        exhausted=drawn & ((flags >> 1) & 1).astype(bool),
        water=drawn & ((flags >> 2) & 1).astype(bool),
        light=np.where(drawn, (flags >> 3) / 1000.0, 1.0).astype(np.float32),
        drawn=drawn, scene=scene, **timing,
    )
