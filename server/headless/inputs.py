"""Inputs for the headless renderer: a tile set folder or any file ingest reads, as TEXEL heights.

Heightfield texels are square: heights in texels = metres x exaggeration / ground metres per texel.
A tile set's mosaic has square pixels (Web Mercator, ``ingest.tiles.ground_resolution`` at its
centre). A source grid's posts may not be square (geographic grids): the renderer takes the mean of
their x and y ground sizes, each from ``ingest.pyramid.spacing_metres``, the one definition of a
post's ground size (ingest takes the finer of the two to choose a tile set's max zoom).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ingest.pyramid import finest_zoom_that_fits, spacing_metres
from ingest.reproject import grid_bounds_lonlat
from ingest.sources import open_grid
from ingest.tiles import ground_resolution, mercator_to_lonlat
from ingest.tileset import TileSet

from .errors import RenderError

MAX_SIDE = 4096
"""Texels a side the renderer takes (a tile set's default zoom is the finest whose mosaic fits): a
4096^2 array is 256 pages of 256^2 (array_cut), the array layers every GL ES 3 / WebGL2 device
has, 150 MiB of pages; bigger sets stream (``--view``)."""


def grid_spacing_metres(grid) -> float:
    """Ground metres per post of a Grid, the mean of its x and y posts' ground sizes.

    Each axis from ``ingest.pyramid.spacing_metres`` (its finer of (s, inf) is s), at the latitude
    of the grid's centre (geographic grids, the Web Mercator scale factor).
    """
    _, south, _, north = grid_bounds_lonlat(grid)
    lat = 0.5 * (south + north)
    sx, sy = grid.spacing
    units, system = grid.crs.units, grid.crs.system
    try:
        x = spacing_metres(units, system, (sx, math.inf), lat)
        y = spacing_metres(units, system, (math.inf, sy), lat)
    except ValueError:
        raise RenderError(f"cannot size the posts of a grid in {units!r} units") from None
    return 0.5 * (x + y)


def load_input(path: Path | str, *, zoom: int | None = None, exaggeration: float = 1.0,
               spacing: float | None = None, max_side: int = MAX_SIDE):
    """(heights in texels north-up NaN void, colour RGBA8 or None, info dict) for any INPUT.

    path: a tile set folder (at ``zoom``, default the finest whose mosaic fits ``max_side``^2
    texels), a ``.npy`` array of metres (``spacing`` metres per post, default 1) or any file
    ``ingest.sources`` opens. Inputs over ``max_side``^2 texels are refused.
    """
    path = Path(path)
    if not exaggeration > 0:
        raise RenderError(f"exaggeration must be > 0, got {exaggeration}")
    colour = None
    if path.is_dir():
        ts = TileSet(path)
        z = finest_zoom_that_fits(ts, max_side) if zoom is None else int(zoom)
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
        grid = open_grid(path)
        metres = grid.elevation.astype(np.float32)
        ground = float(spacing) if spacing else grid_spacing_metres(grid)
        info = {"kind": "grid", "source": str(path), "metres_per_texel": ground}
    else:
        raise RenderError(f"input {path} is neither a tile set folder nor a file")
    if metres.size > max_side * max_side:
        raise RenderError(f"{path}: {metres.shape[1]} x {metres.shape[0]} posts exceed {max_side * max_side} texels")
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
