"""Inputs for the headless renderer: a tile set folder or any file ingest reads, as TEXEL heights.

Heightfield texels are square: heights in texels = metres x exaggeration / ground metres per texel.
A source grid with different x and y spacing (geographic grids) uses the mean of the two.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .render import RenderError

EARTH_RADIUS_M = 6_371_008.8   # mean radius, for the ground size of geographic posts
MAX_TEXELS = 4096 * 4096
_UNIT_METRES = {"metre": 1.0, "foot": 0.3048, "us_foot": 1200.0 / 3937.0}


def tileset_zoom(ts, max_side: int = 4096) -> int:
    """The finest zoom of a tile set whose mosaic fits max_side x max_side texels."""
    from ingest.tiles import TILE_SIZE

    best = ts.minzoom
    for z in range(ts.minzoom, ts.maxzoom + 1):
        x0, y0, x1, y1 = ts.tile_range(z)
        if (x1 - x0 + 1) * TILE_SIZE <= max_side and (y1 - y0 + 1) * TILE_SIZE <= max_side:
            best = z
    return best


def grid_spacing_metres(grid) -> float:
    """Ground metres per post of a Grid (mean of x and y), from its source CRS units."""
    sx, sy = grid.spacing
    units = grid.crs.units
    if units in _UNIT_METRES:
        return 0.5 * (sx + sy) * _UNIT_METRES[units]
    if units in ("arcsecond", "degree"):
        per_deg = 3600.0 if units == "arcsecond" else 1.0
        gt = grid.geotransform
        lat = (gt[3] + gt[5] * grid.shape[0] / 2) / per_deg
        m_per_deg = math.pi / 180.0 * EARTH_RADIUS_M
        return 0.5 * (sx * math.cos(math.radians(lat)) + sy) / per_deg * m_per_deg
    raise RenderError(f"cannot size the posts of a grid in {units!r} units")


def load_input(path: Path | str, *, zoom: int | None = None, exaggeration: float = 1.0,
               spacing: float | None = None, max_texels: int = MAX_TEXELS):
    """(heights in texels north-up NaN void, colour RGBA8 or None, info dict) for any INPUT.

    path: a tile set folder (at ``zoom``, default the finest that fits 4096^2 texels), a ``.npy``
    array of metres (``spacing`` metres per post, default 1) or any file ``ingest.sources`` opens.
    """
    path = Path(path)
    if not exaggeration > 0:
        raise RenderError(f"exaggeration must be > 0, got {exaggeration}")
    colour = None
    if path.is_dir():
        from ingest.tiles import ground_resolution, mercator_to_lonlat
        from ingest.tileset import TileSet

        ts = TileSet(path)
        side = int(math.isqrt(max_texels))
        z = tileset_zoom(ts, side) if zoom is None else int(zoom)
        metres, colour, (xmin, ymin, xmax, ymax) = ts.mosaic(z)
        _, lat = mercator_to_lonlat(0.5 * (xmin + xmax), 0.5 * (ymin + ymax))
        ground = ground_resolution(z, float(lat))
        rows, cols = metres.shape
        pow2 = rows & (rows - 1) == 0 and cols & (cols - 1) == 0
        info = {"kind": "tileset", "zoom": z, "metres_per_texel": ground,
                "wrap": bool(ts.tilejson.get("wrap", False)) and pow2}
    elif path.suffix.lower() == ".npy":
        metres = np.load(path).astype(np.float32)
        if metres.ndim != 2:
            raise RenderError(f"{path}: a .npy input must be 2-D (rows x cols metres), got shape {metres.shape}")
        ground = float(spacing or 1.0)
        info = {"kind": "npy", "metres_per_texel": ground}
    elif path.is_file():
        from ingest.sources import open_grid

        grid = open_grid(path)
        metres = grid.elevation.astype(np.float32)
        ground = float(spacing) if spacing else grid_spacing_metres(grid)
        info = {"kind": "grid", "source": str(path), "metres_per_texel": ground}
    else:
        raise RenderError(f"input {path} is neither a tile set folder nor a file")
    if metres.size > max_texels:
        raise RenderError(f"{path}: {metres.shape[1]} x {metres.shape[0]} posts exceed {max_texels} texels")
    if not ground > 0:
        raise RenderError(f"ground metres per texel must be > 0, got {ground}")
    heights = (metres * np.float32(exaggeration / ground)).astype(np.float32)
    info["exaggeration"] = exaggeration
    return heights, colour, info


def default_camera(heights: np.ndarray, size: tuple[int, int] = (320, 200)) -> dict:
    """An oblique perspective view from the south framing the valid samples (heightfield space)."""
    rows, cols = heights.shape
    ok = np.isfinite(heights)
    if ok.any():
        rr, cc = np.nonzero(ok.any(axis=1))[0], np.nonzero(ok.any(axis=0))[0]
        x0, x1 = float(cc[0]), float(cc[-1] + 1)
        y0, y1 = float(rows - 1 - rr[-1]), float(rows - rr[0])     # heightfield y grows north
        valid = heights[ok]
        top, mid = float(valid.max()), float(np.median(valid))
    else:
        x0, x1, y0, y1, top, mid = 0.0, float(cols), 0.0, float(rows), 1.0, 0.0
    span = max(x1 - x0, y1 - y0)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    return {"projection": "perspective", "eye": [cx, y0 - 0.45 * span, top + 0.55 * span],
            "target": [cx, cy + 0.05 * span, mid], "up": [0.0, 0.0, 1.0], "fovy_deg": 45.0}
