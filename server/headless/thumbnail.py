"""The thumbnail of a finished tile set, as the server's ingest jobs make it: the policy only (the
view, exaggeration, light and GPU budget); ``stream.select`` and ``stream_render`` do the work.

A tile set of any size: the thumbnail is the streamed view (issue 13: the viewer's residency rule,
converged, inside ``THUMBNAIL_BUDGET_MB``), so it reads only the pages that view needs at
``THUMBNAIL_SSE`` pixels per texel, never a whole zoom (a 32,768^2 set's thumbnail reads a few
dozen tiles; memory is bounded by the budget, not by the set).
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

THUMBNAIL_EXAGGERATION = 2.0
THUMBNAIL_SUN = [-0.5, -0.4, 0.75]
"""Direction towards the sun (frame axes: from the south-west, fairly high)."""
THUMBNAIL_BUDGET_MB = 32.0
"""GPU budget of the thumbnail's pages (MiB; 54 pages of 256^2: a 320 x 200 view wants far fewer)."""
THUMBNAIL_SSE = 1.0
"""Screen-space error of the thumbnail's pages (pixels per texel), the viewer's default."""
THUMBNAIL_ELEVATION = 45.0
THUMBNAIL_FOVY = 45.0


def thumbnail_view(pyramid, height_range: tuple[float, float]):
    """The thumbnail's orbit view in the streaming frame (stream.ViewState): from the south,
    THUMBNAIL_ELEVATION down, at the window's centre (a little north) and the middle of
    ``height_range`` (frame units), 0.75 of the window's longer side away plus half the relief
    (the framing the single-texture thumbnail had)."""
    from .stream import ViewState

    W, H = pyramid.win.width, pyramid.win.height
    lo, hi = height_range
    span = float(max(W, H))
    distance = 0.75 * span + 0.5 * (hi - lo)
    return ViewState(target=(W / 2, H / 2 + 0.05 * span, (lo + hi) / 2), distance=distance, azimuth=180.0,
                     elevation=THUMBNAIL_ELEVATION, fovy=THUMBNAIL_FOVY)


def render_thumbnail(tileset_dir, size: tuple[int, int] = (320, 200), *, budget_mb: float = THUMBNAIL_BUDGET_MB,
                     summary: dict | None = None) -> bytes:
    """PNG bytes of a tile set (a folder or an ``ingest.tileset.TileSet``) seen obliquely from the
    south, sunlit with hard shadows, heights x THUMBNAIL_EXAGGERATION, drawn from the pages the
    view selects inside ``budget_mb`` MiB. size: (width, height) pixels. summary: a dict that
    receives the selection's summary (resident_bytes, pages, zooms, ...). TileSetError (an
    IngestError: the job fails in one line) for a set the selection cannot frame (bad bounds or
    zooms). A set whose metadata has no finite min/max (hand-made or older sets) is framed by its
    heights: ``_with_height_range``."""
    from ingest.tileset import TileSet, TileSetError

    from . import stream_render as SR
    from .errors import RenderError
    from .stream import frame_setup, select

    ts = tileset_dir if isinstance(tileset_dir, TileSet) else TileSet(Path(tileset_dir))
    w, h = int(size[0]), int(size[1])
    try:   # a bad TileJSON, metadata or page: one line, no traceback
        ts = _with_height_range(ts)
        pyr, hr, _ = frame_setup(ts, THUMBNAIL_EXAGGERATION)
        sel = select(ts, thumbnail_view(pyr, hr), w, h, budget_mb=budget_mb, sse=THUMBNAIL_SSE,
                     exaggeration=THUMBNAIL_EXAGGERATION)
        cut = SR.cut_from_tileset(ts, sel.drawn, "bilinear", exaggeration=THUMBNAIL_EXAGGERATION)
    except (ValueError, RenderError) as exc:
        raise TileSetError(f"{ts.folder}: no thumbnail: {exc}") from None
    cam = dict(sel.camera_json(), light={"kind": "sun", "direction": list(THUMBNAIL_SUN), "shadows": "hard"})
    r = SR.render_cut(cut, cam, size=(w, h), mode="maxmip")
    if summary is not None:
        summary.update(sel.summary(), drawn_bytes=cut.resident_bytes, hits=int(r.hit.sum()))
    return _png(r.image)


THUMBNAIL_RANGE_TILES = 16
"""At most this many minzoom tiles are read to find the height range of a set whose metadata has none."""


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _with_height_range(ts):
    """``ts`` itself when its metadata carries finite min/max (metres); else a shallow copy whose
    metadata has the set's range: the union of the minzoom tiles' subtree ranges (ranges.json), or
    the decoded minzoom tiles' extremes (at most THUMBNAIL_RANGE_TILES tiles, ValueError beyond),
    0..0 for a set with no data (its thumbnail is the sky)."""
    md = ts.metadata
    if _finite(md.get("min")) and _finite(md.get("max")):
        return ts
    z = ts.minzoom
    x0, y0, x1, y1 = ts.tile_range(z)
    keys = [(x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)]
    ranges = ts.ranges()
    if ranges is not None:
        found = [ranges[k] for k in (f"{z}/{x}/{y}" for x, y in keys) if k in ranges]
    else:
        if len(keys) > THUMBNAIL_RANGE_TILES:
            raise ValueError(f"metadata has no min/max and z{z} has {len(keys)} tiles "
                             f"(more than {THUMBNAIL_RANGE_TILES} to read for the range)")
        found = []
        for x, y in keys:
            h = ts.height_tile(z, x, y)
            if np.isfinite(h).any():
                found.append((float(np.nanmin(h)), float(np.nanmax(h))))
    lo, hi = (min(a for a, _ in found), max(b for _, b in found)) if found else (0.0, 0.0)
    out = copy.copy(ts)
    out.metadata = dict(md, min=lo, max=hi)
    return out


def _png(image) -> bytes:
    from ingest.png import encode_png

    return encode_png(image)
