"""The thumbnail of a finished tile set, as the server's ingest jobs make it: the policy only
(which zoom, exaggeration, view and light); inputs.load_input and render.render do the work."""
from __future__ import annotations

from pathlib import Path

from .inputs import default_camera, load_input
from .render import render

THUMBNAIL_MAX_SIDE = 1024
"""The thumbnail renders the finest zoom whose mosaic fits this many texels a side."""

THUMBNAIL_EXAGGERATION = 2.0
THUMBNAIL_SUN = [-0.5, -0.4, 0.75]
"""Direction towards the sun (heightfield space: from the south-west, fairly high)."""


def render_thumbnail(tileset_dir: str | Path, size: tuple[int, int] = (320, 200)) -> bytes:
    """PNG bytes of a tile set seen obliquely from the south, sunlit with hard shadows.

    size: (width, height) pixels. Uses the finest zoom whose mosaic fits THUMBNAIL_MAX_SIDE^2
    texels and a vertical exaggeration of THUMBNAIL_EXAGGERATION.
    """
    heights, colour, info = load_input(Path(tileset_dir), max_side=THUMBNAIL_MAX_SIDE,
                                       exaggeration=THUMBNAIL_EXAGGERATION)
    cam = default_camera(heights, size)
    cam["light"] = {"kind": "sun", "direction": list(THUMBNAIL_SUN), "shadows": "hard"}
    result = render(heights, colour, cam, mode="maxmip", surface="bilinear", size=size, wrap=info.get("wrap", False))
    return result.png_bytes()
