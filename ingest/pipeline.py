"""``run_ingest``: elevation files -> a complete tile set folder.

Steps (each reported through ``progress(fraction, "step: detail")``):

1. ``read``: every input file is opened lazily (``ingest.lazysources.open_lazy``: its header,
   georeference and nodata; no samples), or a ready ``Grid`` / ``LazyGrid`` is taken as it is.
2. ``plan``: WGS84 bounds (``ingest.reproject.grid_bounds_lonlat``, datum shift included, from the
   header), source spacing in ground metres, the zooms (``ingest.pyramid``); min/max and void
   count of the sources from statistics tasks (``_stats``) over bands of the files' native blocks
   (16 MB each), run on the executor like the tiles.
3. ``tiles``: the max-zoom tile range is cut into aligned blocks of 2^k x 2^k tiles (k <= 2). One
   task per block: warp each tile (``ingest.reproject.warp_tile(..., approx=True)``: the exact
   transform on a lattice, interpolated between, GDAL's bilinear kernel; exact per pixel where the
   lattice is not accurate enough), colour it, write its PNGs, and
   build the k zooms below it inside the block (NaN-aware averages). A task carries, for each
   source its block meets, a ``SourceWindow``: the file (a lazy grid pickles as its path) and the
   rows / columns of the block's footprint inverse-projected to source pixels plus a margin that
   covers the bilinear kernel (``_window_span``); the task opens the file (once per worker
   process) and reads only that window. Tasks are small (a few hundred bytes pickled) and
   independent and run on any ``concurrent.futures`` executor (``ingest.executor``: local
   processes, threads, dask). At most ``2 x workers`` tasks are in flight. The message during this
   step is ``"tiles: DONE/TOTAL"`` (counts of tiles written). Each block saves its lowest-level
   tile (zoom z - k, float32 heights and RGBA colour) to a scratch folder in the work folder, and
   the caller appends the finished block (its tile count and tile ranges) to the work folder's
   journal (``ingest.journal``); a run with ``resume`` skips the blocks journaled by a killed one.
4. ``pyramid``: zooms below the blocks' lowest level, from the saved block tiles, depth first
   in the caller (``ingest.pyramid.lower_zooms_from``: at most four tiles per zoom in memory).
5. ``write``: tilejson.json, metadata.json and ranges.json (``ingest.tileset``; every tile's
   subtree height range, from the decoded range of each tile written, ``ingest.pyramid
   .terrarium_range``, folded up by ``subtree_ranges``); the scratch folder and the journal are
   removed and the work folder ``.NAME.staging`` is renamed into place.

Memory (file inputs): nothing holds a whole source or a whole zoom. The caller holds the headers,
the pending tasks' descriptions, the pyramid's stack of at most 4 tiles per zoom and the ranges of
the tiles written (about 150 bytes a tile: the one term that grows with the set, about 0.1 %
of its samples). Each worker holds one task: a block's source windows (about the block's 1024^2
pixels in source posts plus the margin, a few MB per source it meets), its 1024^2 heights and
colours (8 MB) and temporaries, or one 16 MB statistics band; at most ``2 x workers`` task
descriptions wait. So the peak is about ``driver + workers x (interpreter + one task)``: linear
in the worker count, constant in the input size. Measured for ``heightcast ingest`` (the process
and its workers together, RSS summed over the tree every 20 ms, so pages a forked worker shares
are counted in each; tests/python/test_ingest_memory.py, bench/bench_ingest.py --scale): with the
default 2 local workers about 270-290 MB for a 4,000^2 float32 GeoTIFF (64 MB of samples), 280-295
MB for 8,000^2, 280 MB for 10,012^2 (400 MB), 303 MB for 16,000^2 (1 GB); it was 480 MB and 1,080
MB at 4,000^2 and 8,000^2 when the sources were read whole. By worker count at 4,000^2: 1 worker
192 MB, 2: 290 MB, 4: 475 MB, 8: 782 MB -- about 100 MB plus 85-95 MB a worker.
``Grid`` inputs are already in memory: their tasks get windows of the array, as before.

A ``--color`` image is read by window too: ``ingest.colour_image`` gives one lazy grid per channel
(headers only), and each block task reads, for each of its tiles, the colour window that tile
needs (one read for all channels): memory goes with a tile's footprint in image pixels, whatever
the image's size or its resolution against the tiles'.

An image finer than the heights (docs/imagery.md) is tiled to its own max zoom Zc
(``colour_max_zoom``, up to Zh + 6; ``--image-maxzoom``): in the block task, each max-zoom tile's
colour is built depth first (``_colour_subtree``): warped at Zc tile by tile (each tile's window
of the image), each zoom above the 2 x 2 box mean (``pyramid.downsample_colour``) of the one
below, the colour tiles of zooms Zh+1..Zc written on the way (colour only: heights stop at Zh).
At most four child tiles per zoom are held, so a task's memory grows with Zc - Zh, not with its
4^(Zc - Zh) tiles (tests/python/test_imagery_ingest.py measures it); the tiles step counts them
("tiles: DONE/TOTAL" includes the colour-only tiles), and a resumed run checks them.
"""
from __future__ import annotations

import math
import os
import shutil
import signal
import threading
import time
from collections import OrderedDict
from concurrent.futures import FIRST_COMPLETED, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from . import colour as _colour
from . import pyramid as _pyr
from .colour_image import colour_grids
from .errors import IngestError
from .executor import max_in_flight, open_executor
from .grid import Grid
from .journal import Journal, WorkLock, fingerprint, prepare, remove_bookkeeping, work_folder
from .lazygrid import LazyGrid
from .lazysources import open_lazy
from .reproject import grid_bounds_lonlat, lonlat_to_source, warp_tile
from .tiles import (TILE_SIZE, encode_terrarium, mercator_to_lonlat, tile_bounds,
                    tile_range, tile_resolution)
from .tileset import (COLOR_DIR, HEIGHT_DIR, make_metadata, make_tilejson, publish, source_name, tile_path,
                      write_json, write_ranges, write_tile)

Progress = Callable[[float, str], None]
BLOCK_LEVELS = 2  # a task covers up to 4 x 4 max-zoom tiles and writes 4 x 4 + 2 x 2 + 1 tiles
WINDOW_MARGIN = 2  # source pixels kept around a block's footprint (bilinear needs 1)
HILLSHADE_STRENGTH = 0.6


# ---------------------------------------------------------------------------------------------
# Task description (pickled to workers)

@dataclass
class BlockTask:
    """One independent unit of work: the tiles of block (bz, bx, by) at zoom ``z``.

    z: the max zoom; k: levels built inside the block (the block is tile (z - k, bx, by));
    rng: the inclusive max-zoom tile range of the whole set (tiles outside it are not written);
    grids: source windows: a ``SourceWindow`` (a lazy source and the rows/cols to read: pickles as
    the file's path and four integers, the task reads the samples itself) or, for a ``Grid`` given
    in memory, the window's ``Grid``; colour_grids: one per colour channel (0..255; a
    ``SourceWindow`` of an ``ingest.colour_image.ColourChannelGrid``, read tile by tile by
    ``_warp_colour``, or a ``Grid``) or empty for a ramp; lo/hi: the ramp's height scale (metres).
    czoom: the colour's own max zoom Zc (>= z; -1 is z): for Zc > z each max-zoom tile's colour
    is the box-filtered pyramid of its Zc descendants, and the colour tiles of zooms z+1..Zc
    inside ``tile_range(bounds, zoom)`` are written too (``_colour_subtree``).
    """

    z: int
    k: int
    bx: int
    by: int
    rng: tuple[int, int, int, int]
    root: str
    grids: list["SourceWindow | Grid"]
    colour_grids: list["SourceWindow | Grid"] = field(default_factory=list)
    ramp: str = "terrain"
    lo: float = 0.0
    hi: float = 1.0
    hillshade: bool = True
    wrap: bool = False  # the set is tileable and this block is all of it at max zoom
    scratch: str = ""  # folder for the block's lowest-level tile (``_save_lowest``); "" returns it instead
    czoom: int = -1  # the colour's max zoom Zc (-1: = z); above z the colour tiles are refined (``_colour_subtree``)
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # the set's (w, s, e, n) degrees (for czoom > z)


@dataclass
class SourceWindow:
    """Rows r0:r1 and columns c0:c1 of a lazy source (``ingest.lazygrid``): what a block task
    reads. Pickled it is the source's path (and placement) and the four integers."""

    src: LazyGrid
    r0: int
    r1: int
    c0: int
    c1: int

    def grid(self) -> Grid:
        return self.src.window_grid((self.r0, self.r1), (self.c0, self.c1))

    def __reduce__(self):
        return _source_window, (type(self.src), self.src.__getstate__(), self.r0, self.r1, self.c0, self.c1)


_OPENED: "OrderedDict[tuple, LazyGrid]" = OrderedDict()
_OPENED_LOCK = threading.Lock()
OPENED_MAX = 16
"""Lazy sources a worker process keeps open between tasks (headers parsed once per file)."""


def _source_window(cls, state: dict, r0: int, r1: int, c0: int, c1: int) -> SourceWindow:
    """Unpickle a ``SourceWindow`` in a worker: the source is opened once per process and file
    version (path, size, mtime) and reused by the next tasks, as a reader's own unpickling would
    re-parse the header (and index a USGS DEM's profiles) for every task."""
    path = state.get("path", "")
    try:
        st = os.stat(path)
        version: tuple = (st.st_size, st.st_mtime_ns)
    except OSError:
        version = ()
    key = (cls.__module__, cls.__qualname__, repr(sorted(state.items())), version)
    with _OPENED_LOCK:
        src = _OPENED.get(key)
        if src is not None:
            _OPENED.move_to_end(key)
    if src is None:
        src = cls.__new__(cls)
        src.__setstate__(state)
        with _OPENED_LOCK:
            _OPENED[key] = src
            while len(_OPENED) > OPENED_MAX:
                _OPENED.popitem(last=False)  # closed when the last task using it lets go
    return SourceWindow(src, r0, r1, c0, c1)


@dataclass
class BlockResult:
    """What a block task hands back: its lowest level tile (zoom z - k) and counts."""

    bx: int
    by: int
    heights: np.ndarray | None  # float32 (256, 256) metres, NaN void (None: saved to the task's scratch)
    colour: np.ndarray | None  # uint8 (256, 256, 4) when the colour comes from an image
    tiles_written: int
    ranges: dict = field(default_factory=dict)  # (z, x, y) -> decoded (min, max) metres of each tile with data


def _warp(grids: list[Grid], z: int, x: int, y: int) -> np.ndarray:
    if not grids:
        return np.full((TILE_SIZE, TILE_SIZE), np.nan, np.float32)
    return warp_tile(grids, z, x, y, approx=True)


def _warp_colour(src: "SourceWindow | Grid", z: int, x: int, y: int) -> np.ndarray:
    """One colour channel warped to tile (z, x, y): a lazy channel (``SourceWindow``) is read by
    the window of this tile alone -- a colour image finer than the tiles (an orthophoto) would
    make a block's window many times the block's pixels -- a ``Grid`` is warped as it is."""
    if not isinstance(src, SourceWindow):
        return _warp([src], z, x, y)
    b = tile_bounds(z, x, y)
    span_ = _window_span(src.src, (b.xmin, b.ymin, b.xmax, b.ymax))
    if span_ is None:
        return np.full((TILE_SIZE, TILE_SIZE), np.nan, np.float32)
    r0, r1, c0, c1 = span_
    return _warp([src.src.window_grid((r0, r1), (c0, c1))], z, x, y)


def _ground_dx(z: int, ty0: int, rows: int) -> np.ndarray:
    """Ground metres per pixel for each row of a block whose top tile row is ``ty0`` at ``z``."""
    res = tile_resolution(z)
    top = tile_bounds(z, 0, ty0).ymax
    my = top - (np.arange(rows) + 0.5) * res
    _, lat = mercator_to_lonlat(np.zeros_like(my), my)
    return res * np.cos(np.radians(lat))


def colourise(h: np.ndarray, z: int, ty0: int, ramp: str, lo: float, hi: float,
              hillshade: bool, wrap: bool = False) -> np.ndarray:
    """Ramp (+ hillshade) colour of a north-up height array whose top row is tile row ``ty0``
    (``ingest.colour.shaded_colour_tile``: the ramp and the Horn hillshade fused in C++).

    wrap: ``h`` is a whole tileable data set; the hillshade wraps around its edges so the colour
    tiles as well as the heights.
    """
    dx = _ground_dx(z, ty0, h.shape[0])
    return _colour.shaded_colour_tile(h, ramp, lo, hi, dx, float(dx.mean()), strength=HILLSHADE_STRENGTH,
                                      shade=hillshade, wrap=wrap)


def write_tiles(root: Path, z: int, x: int, y: int, heights: np.ndarray, colour: np.ndarray) -> None:
    """The height and colour PNGs of one tile. A tile without voids is written as RGB (12 % smaller,
    a little faster); one with voids as RGBA with alpha 0 there (see ``ingest.tiles``)."""
    full = bool(np.isfinite(heights).all())
    write_tile(root, HEIGHT_DIR, z, x, y, encode_terrarium(heights, alpha=not full))
    opaque = full and bool((colour[..., 3] == 255).all())
    write_tile(root, COLOR_DIR, z, x, y, colour[..., :3] if opaque else colour)


def _in_range(x: int, y: int, rng: tuple[int, int, int, int]) -> bool:
    return rng[0] <= x <= rng[2] and rng[1] <= y <= rng[3]


def run_block(task: BlockTask) -> BlockResult:
    """Warp, colour and write every tile of one block, and the k zooms below it in the block."""
    root = Path(task.root)
    grids = [w.grid() if isinstance(w, SourceWindow) else w for w in task.grids]
    n = 1 << task.k
    size = n * TILE_SIZE
    heights = np.full((size, size), np.nan, np.float32)
    ortho = np.zeros((size, size, 4), np.uint8) if task.colour_grids else None
    x_first, y_first = task.bx * n, task.by * n
    fine_ranges = {z: tile_range(task.bounds, z) for z in range(task.z + 1, task.czoom + 1)}
    fine_written = 0
    for j in range(n):
        for i in range(n):
            tx, ty = x_first + i, y_first + j
            if not _in_range(tx, ty, task.rng):
                continue
            sl = (slice(j * TILE_SIZE, (j + 1) * TILE_SIZE), slice(i * TILE_SIZE, (i + 1) * TILE_SIZE))
            heights[sl] = _warp(grids, task.z, tx, ty)
            if ortho is not None and task.czoom > task.z:
                ortho[sl], n_fine = _colour_subtree(task, root, task.z, tx, ty, np.isfinite(heights[sl]), fine_ranges)
                fine_written += n_fine
            elif ortho is not None:
                chans = [_warp_colour(c, task.z, tx, ty) for c in task.colour_grids]
                ortho[sl] = _ortho_rgba(chans, heights[sl])
    written = fine_written
    own: dict[tuple[int, int, int], tuple[float, float]] = {}
    level_h, level_c = heights, ortho
    for lvl in range(task.k + 1):
        z = task.z - lvl
        m = n >> lvl  # tiles per block side at this zoom
        rng = tuple(v >> lvl for v in task.rng)
        colour = level_c if level_c is not None else colourise(
            level_h, z, task.by * m, task.ramp, task.lo, task.hi, task.hillshade, task.wrap)
        for j in range(m):
            for i in range(m):
                tx, ty = task.bx * m + i, task.by * m + j
                if not _in_range(tx, ty, rng):  # type: ignore[arg-type]
                    continue
                sl = (slice(j * TILE_SIZE, (j + 1) * TILE_SIZE), slice(i * TILE_SIZE, (i + 1) * TILE_SIZE))
                write_tiles(root, z, tx, ty, level_h[sl], colour[sl])
                written += 1
                r = _pyr.terrarium_range(level_h[sl])
                if r is not None:
                    own[(z, tx, ty)] = r
        if lvl < task.k:
            level_h = _pyr.downsample_heights(level_h)
            if level_c is not None:
                level_c = _pyr.downsample_colour(level_c)
    del grids, heights, ortho
    if task.scratch:
        _save_lowest(Path(task.scratch), task.bx, task.by, level_h, level_c)
        return BlockResult(task.bx, task.by, None, None, written, own)
    return BlockResult(task.bx, task.by, level_h, level_c, written, own)


def _colour_subtree(task: BlockTask, root: Path, z: int, x: int, y: int, valid: np.ndarray,
                    ranges: dict[int, tuple[int, int, int, int]]) -> tuple[np.ndarray, int]:
    """The RGBA colour (uint8 (256, 256, 4)) of tile (z, x, y) when the image's max zoom
    ``task.czoom`` is finer than z, and the count of colour tiles written below it.

    At z == czoom the image is warped to the tile (``_warp_colour``: only the tile's window of the
    image is read) and rounded to uint8 (``_ortho_rgba``); above, the tile is the 2 x 2 box mean of
    its four children (``ingest.pyramid.downsample_colour``: alpha-weighted colour, rounded to
    nearest; a child not built counts as transparent). Every tile of a zoom > task.z inside that
    zoom's ``ranges`` is written to the colour layer only (heights stop at task.z); the tile at
    task.z is returned, not written (``run_block`` writes it with its heights).

    valid: bool (256, 256), the tile's pixels whose max-zoom height is valid: the task.z tile's
    height mask, each max-zoom pixel repeated 2^(z - task.z) times on each side. Colour is alpha 0
    outside it (as at task.z today), so every tile is exactly the mean of its children and the
    task.z tile is 0 where heights are void. A child whose mask is all void is not warped (it is
    transparent, and written as such when in range).

    Memory: depth first, at most four child tiles and one 512^2 mosaic per zoom between task.z
    and czoom: O(czoom - task.z) tiles, whatever the zoom difference's 4^d tile count.
    """
    if z == task.czoom:
        chans = [_warp_colour(c, z, x, y) for c in task.colour_grids]
        rgba = _ortho_rgba_mask(chans, valid)
        kids_written = 0
    else:
        kids: dict[tuple[int, int], np.ndarray] = {}
        kids_written = 0
        half = TILE_SIZE // 2
        r = ranges[z + 1]
        for dy in (0, 1):
            for dx in (0, 1):
                cx, cy = 2 * x + dx, 2 * y + dy
                cvalid = valid[dy * half:(dy + 1) * half, dx * half:(dx + 1) * half].repeat(2, 0).repeat(2, 1)
                inside = _in_range(cx, cy, r)
                if cvalid.any():
                    kids[(dx, dy)], n = _colour_subtree(task, root, z + 1, cx, cy, cvalid, ranges)
                    kids_written += n
                elif inside:  # void under the whole child: transparent tiles, nothing to warp
                    kids_written += _write_void_colour(root, z + 1, cx, cy, task.czoom, ranges)
        if kids:
            rgba = _pyr.downsample_colour(_pyr.assemble(kids, TILE_SIZE, 0))
        else:
            rgba = np.zeros((TILE_SIZE, TILE_SIZE, 4), np.uint8)
        del kids
    if z > task.z and _in_range(x, y, ranges[z]):
        opaque = bool((rgba[..., 3] == 255).all())
        write_tile(root, COLOR_DIR, z, x, y, rgba[..., :3] if opaque else rgba)
        kids_written += 1
    return rgba, kids_written


_VOID_RGBA = np.zeros((TILE_SIZE, TILE_SIZE, 4), np.uint8)


def _write_void_colour(root: Path, z: int, x: int, y: int, czoom: int,
                       ranges: dict[int, tuple[int, int, int, int]]) -> int:
    """Write tile (z, x, y) and its descendants down to ``czoom`` that lie in ``ranges`` as
    transparent colour tiles (a subtree with no valid height); returns the count written."""
    n = 0
    x0, y0, x1, y1 = x, y, x, y
    for zz in range(z, czoom + 1):
        r = ranges[zz]
        for ty in range(max(y0, r[1]), min(y1, r[3]) + 1):
            for tx in range(max(x0, r[0]), min(x1, r[2]) + 1):
                write_tile(root, COLOR_DIR, zz, tx, ty, _VOID_RGBA)
                n += 1
        x0, y0, x1, y1 = 2 * x0, 2 * y0, 2 * x1 + 1, 2 * y1 + 1
    return n


def _save_lowest(folder: Path, bx: int, by: int, h: np.ndarray, c: np.ndarray | None) -> None:
    """A block's lowest-level tile as .npy files (exact float32 / uint8) for ``lower_zooms_from``."""
    np.save(folder / f"{bx}_{by}.h.npy", h)
    if c is not None:
        np.save(folder / f"{bx}_{by}.c.npy", c)


def _load_lowest(folder: Path, colour: bool):
    """``load(x, y)`` for ``pyramid.lower_zooms_from``: a saved lowest-level tile or None. The
    files stay until the scratch folder goes with the pyramid done (a run killed during the
    pyramid resumes from them)."""
    def load(x: int, y: int):
        hp = folder / f"{x}_{y}.h.npy"
        if not hp.exists():
            return None
        h = np.load(hp)
        c = np.load(folder / f"{x}_{y}.c.npy") if colour else None
        return h, c
    return load


def _block_files(root: Path, scratch: Path, z: int, k: int, bx: int, by: int,
                 rng: tuple[int, int, int, int], colour: bool, czoom: int = -1,
                 bounds: tuple[float, float, float, float] | None = None) -> list[Path]:
    """Every file block task (bx, by) writes: its tiles' PNGs at zooms z..z-k (inside ``rng``),
    its colour PNGs at zooms z+1..czoom (inside ``tile_range(bounds, zoom)``) and its saved
    lowest-level tile (what resume checks before trusting a journaled block)."""
    n = 1 << k
    files: list[Path] = []
    for zz in range(z + 1, czoom + 1):
        d = zz - z
        r = tile_range(bounds, zz)  # type: ignore[arg-type]
        for ty in range(max(by * n << d, r[1]), min((by + 1) * n << d, r[3] + 1)):
            for tx in range(max(bx * n << d, r[0]), min((bx + 1) * n << d, r[2] + 1)):
                files.append(tile_path(root, COLOR_DIR, zz, tx, ty))
    files += [scratch / f"{bx}_{by}.h.npy"] + ([scratch / f"{bx}_{by}.c.npy"] if colour else [])
    for lvl in range(k + 1):
        m = n >> lvl
        r = tuple(v >> lvl for v in rng)
        for ty in range(by * m, by * m + m):
            for tx in range(bx * m, bx * m + m):
                if _in_range(tx, ty, r):  # type: ignore[arg-type]
                    files += [tile_path(root, HEIGHT_DIR, z - lvl, tx, ty), tile_path(root, COLOR_DIR, z - lvl, tx, ty)]
    return files


def _stats(src: LazyGrid, r0: int, r1: int, c0: int, c1: int) -> tuple[int, float, float]:
    """(valid count, min, max) metres of one window of a lazy source (a statistics task)."""
    a = src.read_window((r0, r1), (c0, c1))
    n = int(np.isfinite(a).sum())
    if not n:
        return 0, math.inf, -math.inf
    return n, float(np.nanmin(a)), float(np.nanmax(a))


STATS_WINDOW_POSTS = 1 << 22
"""Samples per statistics task (4 Mi posts = 16 MB of float32), rounded to whole native blocks."""


def _stats_windows(src: LazyGrid) -> list[tuple[int, int, int, int]]:
    """Windows (r0, r1, c0, c1) covering a source in bands of whole native blocks: bands of rows,
    or of columns for a source whose blocks are whole columns (a USGS DEM's profiles)."""
    (nr, nc), (br, bc) = src.shape, src.block_shape
    if br >= nr and bc < nc:  # column blocks: bands of columns
        step = max(bc, (STATS_WINDOW_POSTS // max(nr, 1)) // bc * bc)
        return [(0, nr, c, min(c + step, nc)) for c in range(0, nc, step)]
    step = max(br, (STATS_WINDOW_POSTS // max(nc, 1)) // br * br)
    return [(r, min(r + step, nr), 0, nc) for r in range(0, nr, step)]


def _ortho_rgba(chans: list[np.ndarray], heights: np.ndarray) -> np.ndarray:
    """Warped colour channels (0..255 float, NaN outside the image) -> RGBA uint8; alpha 0 where
    the colour or the height is void. One channel is grey."""
    return _ortho_rgba_mask(chans, np.isfinite(heights))


def _ortho_rgba_mask(chans: list[np.ndarray], heights_valid: np.ndarray) -> np.ndarray:
    """``_ortho_rgba`` with the heights' validity given as a bool mask."""
    if len(chans) == 1:
        chans = chans * 3
    rgb = np.stack(chans[:3], axis=-1)
    valid = np.isfinite(rgb).all(axis=-1) & heights_valid
    out = np.zeros(valid.shape + (4,), np.uint8)
    out[..., :3] = np.clip(np.rint(np.nan_to_num(rgb)), 0, 255).astype(np.uint8)
    out[..., 3] = np.where(valid, 255, 0)
    out[~valid, :3] = 0
    return out


# ---------------------------------------------------------------------------------------------
# Planning

def _window_span(src: Grid | LazyGrid, merc: tuple[float, float, float, float]
                 ) -> tuple[int, int, int, int] | None:
    """(r0, r1, c0, c1): the rows and columns of a source (plus ``WINDOW_MARGIN`` posts) whose
    posts a block with mercator bounds (xmin, ymin, xmax, ymax) metres needs, or None when the
    block misses the source. From the header only: the block's outline (17 points an edge)
    inverse-projected to source pixels; the margin covers the bilinear kernel (which reads the
    post before and after the sample point) and the outline's curvature between its points."""
    xmin, ymin, xmax, ymax = merc
    t = np.linspace(0.0, 1.0, 17)
    ex = np.concatenate([xmin + t * (xmax - xmin), np.full(17, xmax), xmax - t * (xmax - xmin), np.full(17, xmin)])
    ey = np.concatenate([np.full(17, ymax), ymax - t * (ymax - ymin), np.full(17, ymin), ymin + t * (ymax - ymin)])
    lon, lat = mercator_to_lonlat(ex, ey)
    with np.errstate(all="ignore"):
        sx, sy = lonlat_to_source(src.crs, lon, lat)
        sx, sy = np.asarray(sx, np.float64), np.asarray(sy, np.float64)
    ok = np.isfinite(sx) & np.isfinite(sy)
    if not ok.any():
        return None
    gt = src.geotransform
    nrows, ncols = src.shape
    if gt[2] != 0 or gt[4] != 0:
        return 0, nrows, 0, ncols  # rotated grids: hand over the whole grid (rare; correctness first)
    cols = (sx[ok] - gt[0]) / gt[1]
    rows = (sy[ok] - gt[3]) / gt[5]
    c0 = max(int(math.floor(cols.min())) - WINDOW_MARGIN, 0)
    c1 = min(int(math.ceil(cols.max())) + WINDOW_MARGIN, ncols)
    r0 = max(int(math.floor(rows.min())) - WINDOW_MARGIN, 0)
    r1 = min(int(math.ceil(rows.max())) + WINDOW_MARGIN, nrows)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1


def _window(src: Grid | LazyGrid, merc: tuple[float, float, float, float]) -> "Grid | SourceWindow | None":
    """What a block with mercator bounds needs of a source: for a lazy source a ``SourceWindow``
    (nothing read here), for a ``Grid`` in memory the window's ``Grid``; None when the block
    misses the source."""
    span_ = _window_span(src, merc)
    if span_ is None:
        return None
    r0, r1, c0, c1 = span_
    if isinstance(src, LazyGrid):
        return SourceWindow(src, r0, r1, c0, c1)
    grid = src
    gt = grid.geotransform
    if gt[2] != 0 or gt[4] != 0:
        return grid
    nrows, ncols = grid.shape
    if (r0, c0, r1, c1) == (0, 0, nrows, ncols):
        sub = grid.elevation
    else:
        sub = np.ascontiguousarray(grid.elevation[r0:r1, c0:c1])
    new_gt = (gt[0] + c0 * gt[1], gt[1], 0.0, gt[3] + r0 * gt[5], 0.0, gt[5])
    return Grid(sub, new_gt, grid.crs, grid.pixel_is_point, grid.source, {})


def _union(bounds: list[tuple[float, float, float, float]]) -> tuple[float, float, float, float]:
    return (min(b[0] for b in bounds), min(b[1] for b in bounds),
            max(b[2] for b in bounds), max(b[3] for b in bounds))


def _open_inputs(inputs: Sequence[Path | str | Grid | LazyGrid], extent, height_scale, crs=None
                 ) -> list[Grid | LazyGrid]:
    """Files become lazy grids (``ingest.lazysources.open_lazy``: headers only, nothing read);
    ``Grid`` and ``LazyGrid`` objects pass through."""
    if not inputs:
        raise IngestError("no input files given")
    grids = []
    for item in inputs:
        if isinstance(item, (Grid, LazyGrid)):
            grids.append(item)
            continue
        p = Path(item)
        if not p.is_file():
            raise IngestError(f"input file not found: {p}")
        kwargs: dict[str, Any] = {}
        if extent is not None:
            kwargs["extent"] = extent
        if height_scale is not None:
            kwargs["height_scale"] = height_scale
        if crs is not None:
            kwargs["crs"] = crs
        grids.append(open_lazy(p, **kwargs))
    return grids


# ---------------------------------------------------------------------------------------------

def run_ingest(inputs: Sequence[Path | str | Grid | LazyGrid], out: Path | str, *, name: str | None = None,
               ramp: str = "terrain", color: Path | str | None = None, executor=None,
               progress: Progress | None = None, extent=None, height_scale: float | None = None,
               hillshade: bool = False, wrap: bool = False, crs=None,
               extra_metadata: dict | None = None, resume: bool = False,
               image_maxzoom: int | None = None) -> Path:
    """Ingest elevation files (or ready ``Grid`` / ``LazyGrid`` objects) into a tile set folder at ``out``.

    inputs: files of one area (adjacent quads mosaic into one set; where they overlap the first
        valid value wins as ``warp_tile`` decides), opened lazily and read by window in the tasks
        (see the module doc: memory does not follow the input size); extent / height_scale pass to
        ``open_lazy`` for plain images (crs: the frame of that extent, an EPSG code or a
        SourceCRS; None is the image reader's local metric frame). ramp: a name in
        ``ingest.colour.RAMPS``; color: a colour image used instead of the ramp: a GeoTIFF with
        its own georeference, or any image with exactly the (first) input's extent (``heightcast
        ingest --image``). Its colour tiles go to the image's own max zoom Zc (``colour_max_zoom``:
        the first zoom whose ground pixel at the set's centre latitude is <= the image's, between
        the heights' max zoom Zh and Zh + ``MAX_EXTRA_COLOUR_ZOOMS``); image_maxzoom overrides it
        (Zh <= image_maxzoom <= Zh + 6, else IngestError). Colour tiles of zooms Zh+1..Zc have no
        height tiles; each colour tile at z < Zc is the 2 x 2 mean of its children. executor: see
        ``ingest.executor.open_executor``; with dask every worker must see the input paths and
        ``out``'s folder (tiles and the scratch tiles are written beside ``out``). wrap: mark the set tileable (the fractal sample).
        hillshade: bake a Horn hillshade (sun 315 deg, 45 deg up) into ramp colour tiles; off by
        default: colour tiles hold albedo only and the renderers light them live (issue 15).
        resume: continue the work folder a killed run into ``out`` left (``ingest.journal``):
        blocks it journaled are not redone; refused (IngestError naming the difference) when the
        inputs or the options the tiles depend on changed; with nothing to resume, a fresh run.
    Everything is written into the work folder ``.NAME.staging`` beside ``out`` and renamed to
    ``out`` when complete. Returns ``out``. Raises ``IngestError`` on bad input; on any failure
    ``out`` is untouched (the work folder is removed, except on KeyboardInterrupt or a kill, where
    it stays for ``resume``).
    """
    t_start = time.perf_counter()
    out = Path(out)
    report = progress or (lambda f, m: None)
    _colour.check_ramp(ramp)
    if out.exists() and not out.is_dir():
        raise IngestError(f"output {out} exists and is not a folder")

    report(0.0, f"read: {len(inputs)} input(s)")
    grids = _open_inputs(inputs, extent, height_scale, crs)
    colours = colour_grids(color, grids[0]) if color is not None else []
    if color is not None and len(grids) > 1 and not colours[0].header["georeferenced"]:
        raise IngestError(f"--color with {len(grids)} elevation inputs needs a GeoTIFF image (its own "
                          f"georeference); {color} would take the first input's extent")

    if image_maxzoom is not None and color is None:
        raise IngestError(f"--image-maxzoom {image_maxzoom} needs --image (a colour image)")

    report(0.02, "plan: bounds and zooms")
    bounds = _union([tuple(grid_bounds_lonlat(g)) for g in grids])
    _, maxzoom = _height_zooms(grids, bounds)
    czoom = colour_max_zoom(colours, bounds, maxzoom, image_maxzoom)
    fp = fingerprint(inputs, ramp=ramp, color=color, hillshade=hillshade, wrap=wrap, extent=extent,
                     height_scale=height_scale, crs=crs, image_maxzoom=image_maxzoom)
    with _work(out, fp, resume, report) as (stage, journal):
        # fork_ok: the colour image's header was read here, never its pixels, so OpenImageIO has
        # started no thread pool a forked worker would inherit broken.
        with open_executor(executor, fork_ok=True) as ex:
            summary = _ingest(grids, colours, bounds, ex, stage, journal, out, name=name, ramp=ramp, color=color,
                              report=report, hillshade=hillshade, wrap=wrap, extra_metadata=extra_metadata,
                              t_start=t_start, czoom=czoom)
    report(1.0, f"done: {summary}, {time.perf_counter() - t_start:.1f} s")
    return out


@contextmanager
def _interrupt_latch():
    """Yield an Event set by SIGINT while the block loop runs (main thread only; elsewhere never
    set). The handler still raises KeyboardInterrupt as Python's does, but CPython runs it between
    bytecodes of whatever the main thread executes, and a raise inside a finaliser (``__del__``,
    a weakref callback) is printed and dropped: a Ctrl-C could then be lost and the ingest run to
    the end and publish. The loop checks the Event after every wait, so the interrupt always stops it."""
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield event  # not ours to handle (a server worker, a caller's own handler)
        return

    def on_sigint(signum, frame):
        event.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield event
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def _work(out: Path, fp: dict, resume: bool, report: Progress):
    """Yield (work folder, journal) for an ingest into ``out`` (``ingest.journal.prepare``,
    under ``WorkLock``); publish the folder as ``out`` when the body returns. On an exception the
    folder is removed, except on KeyboardInterrupt (kept for resume, as after a kill)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    work = work_folder(out)
    lock = WorkLock(out.parent / f"{work.name}.lock", str(out))
    try:
        journal = prepare(work, fp, resume=resume, what=out, report=report)
        try:
            yield work, journal
        except KeyboardInterrupt:
            journal.close()
            report(0.0, f"interrupted: the work folder {work.name} is kept; run the same command with "
                        f"--resume to continue it")
            raise
        except BaseException:
            journal.close()
            shutil.rmtree(work, ignore_errors=True)
            raise
        journal.close()
        remove_bookkeeping(work)
        publish(work, out)
    finally:
        lock.release()


MAX_EXTRA_COLOUR_ZOOMS = 6
"""How many zooms a colour image may add above the heights' max zoom (docs/imagery.md)."""


def _height_zooms(grids, bounds) -> tuple[float, int]:
    """(source spacing in ground metres, the heights' max zoom Zh) from the headers."""
    centre_lat = (bounds[1] + bounds[3]) / 2.0
    spacing_m = min(_pyr.spacing_metres(g.crs.units, g.crs.system, g.spacing, centre_lat) for g in grids)
    return spacing_m, _pyr.choose_max_zoom(spacing_m, centre_lat)


def image_pixel_metres(colours, bounds) -> float:
    """Ground metres per pixel of a colour image (its channel grids, ``ingest.colour_image``) at
    the set's central latitude: a GeoTIFF's geotransform in its CRS units, a plain image's
    (the first input's extent / its pixels), the finer of x and y (``pyramid.spacing_metres``)."""
    centre_lat = (bounds[1] + bounds[3]) / 2.0
    c = colours[0]
    return _pyr.spacing_metres(c.crs.units, c.crs.system, c.spacing, centre_lat)


def colour_max_zoom(colours, bounds, maxzoom: int, override: int | None = None) -> int:
    """The colour tiles' max zoom Zc for a set whose heights stop at ``maxzoom`` (Zh): without an
    image, Zh; else the first zoom whose Web Mercator ground pixel at the set's central latitude
    (``bounds`` (w, s, e, n) degrees) is <= the image's ground pixel (``image_pixel_metres``),
    clamped to Zh..Zh + ``MAX_EXTRA_COLOUR_ZOOMS`` (an image coarser than the heights: Zh).
    ``override`` (``--image-maxzoom``) replaces it; IngestError (one line, exit 2) outside that range."""
    top = maxzoom + MAX_EXTRA_COLOUR_ZOOMS
    if override is not None:
        if not isinstance(override, (int, np.integer)) or isinstance(override, bool):
            raise IngestError(f"--image-maxzoom must be a whole zoom, got {override!r}")
        if not maxzoom <= override <= top:
            raise IngestError(f"--image-maxzoom {override!r} is outside {maxzoom}..{top} (the heights' max "
                              f"zoom is {maxzoom}; an image adds at most {MAX_EXTRA_COLOUR_ZOOMS} zooms)")
        return int(override)
    if not colours:
        return maxzoom
    centre_lat = (bounds[1] + bounds[3]) / 2.0
    return min(max(_pyr.choose_max_zoom(image_pixel_metres(colours, bounds), centre_lat), maxzoom), top)


def _ingest(grids, colours, bounds, ex, stage: Path, journal: Journal, out: Path, *, name, ramp, color, report,
            hillshade, wrap, extra_metadata, t_start, czoom=None) -> str:
    """run_ingest from the statistics on, on an open executor ``ex``, into the work folder
    ``stage`` (its ``journal`` says what a previous run finished). Returns the summary line."""
    if journal.stats is not None:  # a resumed run: the statistics pass is not redone
        valid, lo, hi = journal.stats
    else:
        valid, lo, hi = _statistics(grids, ex)
        if valid == 0:
            raise IngestError(f"no valid elevations in {', '.join(g.source or '<grid>' for g in grids)}")
        journal.record_stats(valid, lo, hi)
    voids = int(sum(g.shape[0] * g.shape[1] for g in grids) - valid)
    spacing_m, maxzoom = _height_zooms(grids, bounds)
    czoom = maxzoom if czoom is None or not colours else czoom
    minzoom = _pyr.choose_min_zoom(bounds, maxzoom)
    # A block task builds its tiles' colour subtrees too: with each zoom the image adds, one
    # level fewer below the max zoom (k + (czoom - maxzoom) <= BLOCK_LEVELS), so a task still
    # writes about 21 tiles for czoom <= maxzoom + 2 and a small set still makes several tasks.
    k = min(BLOCK_LEVELS, maxzoom - minzoom, max(0, BLOCK_LEVELS - (czoom - maxzoom)))
    rng = tile_range(bounds, maxzoom)
    # tiles written: heights and colour at minzoom..maxzoom, colour only at maxzoom+1..czoom
    counts = {z: _count(tile_range(bounds, z)) for z in range(minzoom, czoom + 1)}
    total = sum(counts.values())

    scratch = stage / ".lowest"  # each block's lowest-level tile until the pyramid is built
    scratch.mkdir(exist_ok=True)
    done = 0
    n = 1 << k
    blocks = [(bx, by) for by in range(rng[1] // n, rng[3] // n + 1)
              for bx in range(rng[0] // n, rng[2] // n + 1)]
    own: dict[tuple[int, int, int], tuple[float, float]] = {}  # each tile's decoded range
    resumed = _resumed_blocks(journal, blocks, stage, scratch, maxzoom, k, rng, bool(colours), report,
                              czoom, bounds)
    for b in resumed:
        tiles, ranges = journal.blocks.pop(b)
        done += tiles
        own.update(ranges)
    journal.blocks.clear()
    report(0.05 + 0.9 * done / total, f"tiles: {done}/{total}")
    limit = max_in_flight(ex)
    pending = set()
    it = iter([b for b in blocks if b not in resumed])

    def submit_next() -> bool:
        try:
            bx, by = next(it)
        except StopIteration:
            return False
        merc = _block_mercator(maxzoom, k, bx, by)
        wins = [w for w in (_window(g, merc) for g in grids) if w is not None]
        cwins = [_window(g, merc) or _empty_like(g) for g in colours]
        # Wrap the hillshade only where the block is the whole tileable set.
        whole = wrap and rng == (bx * n, by * n, bx * n + n - 1, by * n + n - 1)
        task = BlockTask(maxzoom, k, bx, by, rng, str(stage), wins, cwins, ramp, lo, hi, hillshade, whole,
                         str(scratch), czoom, tuple(bounds))
        pending.add(ex.submit(run_block, task))
        return True

    with _interrupt_latch() as interrupted:
        try:
            while len(pending) < limit and submit_next():
                pass
            while pending:
                finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                if interrupted.is_set():
                    raise KeyboardInterrupt  # a Ctrl-C whose first raise was swallowed (see _interrupt_latch)
                for f in finished:
                    pending.discard(f)
                    res: BlockResult = f.result()
                    own.update(res.ranges)
                    done += res.tiles_written
                    journal.record_block(res.bx, res.by, res.tiles_written, res.ranges)
                    report(0.05 + 0.9 * done / total, f"tiles: {done}/{total}")
                while len(pending) < limit and submit_next():
                    pass
        except BaseException:
            # Let running tasks finish before the work folder goes: a task still writing
            # would otherwise re-create parts of it.
            for f in pending:
                f.cancel()
            wait(pending)
            raise

    # Zooms below the blocks' lowest level (ingest.pyramid), coloured and written here.
    # Depth first from the saved block tiles: a few tiles in memory, never a whole zoom.
    if maxzoom - k - 1 >= minzoom:
        report(0.05 + 0.9 * done / total, f"pyramid: z{maxzoom - k - 1}-z{minzoom}")
    load = _load_lowest(scratch, bool(colours))
    for z, tx, ty, h, c in _pyr.lower_zooms_from(load, bounds, maxzoom - k - 1, minzoom, colour=bool(colours)):
        whole = wrap and _count(tile_range(bounds, z)) == 1
        shown = c if c is not None else colourise(h, z, ty, ramp, lo, hi, hillshade, whole)
        write_tiles(stage, z, tx, ty, h, shown)
        done += 1
        r = _pyr.terrarium_range(h)
        if r is not None:
            own[(z, tx, ty)] = r
    shutil.rmtree(scratch)
    report(0.96, f"write: {out.name}")

    set_name = name or (Path(grids[0].source).stem if grids[0].source else out.name)
    tj = make_tilejson(set_name, bounds, minzoom, maxzoom, wrap=wrap, color_maxzoom=czoom,
                       description=f"heightcast tile set of {', '.join(source_name(g) for g in grids)}")
    write_json(stage / "tilejson.json", tj)
    metadata = make_metadata(set_name, grids, spacing_m=spacing_m, lo=lo, hi=hi, voids=voids,
                             bounds=bounds, minzoom=minzoom, maxzoom=maxzoom, tile_count=done,
                             ramp=ramp, color=color, hillshade=hillshade, wrap=wrap,
                             time_s=time.perf_counter() - t_start, color_maxzoom=czoom)
    if extra_metadata:
        metadata.update(extra_metadata)
    write_json(stage / "metadata.json", metadata)
    write_ranges(stage, _pyr.subtree_ranges(own, minzoom))
    summary = f"{total} tiles, z{minzoom}-{maxzoom}" + (f", colour to z{czoom}" if czoom > maxzoom else "")
    if resumed:
        summary += f", {len(resumed)} of {len(blocks)} blocks resumed, {len(blocks) - len(resumed)} run"
    return summary


def _resumed_blocks(journal: Journal, blocks: list[tuple[int, int]], stage: Path, scratch: Path, z: int, k: int,
                    rng: tuple[int, int, int, int], colour: bool, report: Progress, czoom: int = -1,
                    bounds=None) -> set[tuple[int, int]]:
    """The blocks a previous run journaled whose files are all still there (one ``stat`` each)."""
    if not journal.blocks:
        return set()
    wanted = set(blocks)
    missing = journal.forget(lambda bx, by: (bx, by) in wanted and all(
        p.is_file() for p in _block_files(stage, scratch, z, k, bx, by, rng, colour, czoom, bounds)))
    kept = set(journal.blocks)
    tiles = sum(journal.blocks[b][0] for b in kept)
    note = f"; {missing} journaled block(s) lost files and run again" if missing else ""
    report(0.05, f"resume: {len(kept)}/{len(blocks)} blocks ({tiles} tiles) already written, "
                 f"{len(blocks) - len(kept)} to run{note}")
    return kept


def _statistics(grids: list[Grid | LazyGrid], ex) -> tuple[int, float, float]:
    """(valid posts, min, max metres) over all sources. A ``Grid`` is counted in place; a lazy
    source by statistics tasks (``_stats``) over bands of its native blocks, run on the executor
    with at most ``max_in_flight`` pending, so neither the caller nor a worker holds more than a
    band. min/max are +-inf when there is no valid post."""
    valid, lo, hi = 0, math.inf, -math.inf
    windows: list[tuple[LazyGrid, tuple[int, int, int, int]]] = []
    for g in grids:
        if isinstance(g, LazyGrid):
            windows += [(g, w) for w in _stats_windows(g)]
            continue
        n = int(np.isfinite(g.elevation).sum())
        if n:
            valid += n
            lo, hi = min(lo, float(np.nanmin(g.elevation))), max(hi, float(np.nanmax(g.elevation)))
    if not windows:
        return valid, lo, hi
    if len(windows) == 1:  # one band: not worth starting workers
        results = [_stats(windows[0][0], *windows[0][1])]
    else:
        results = []
        limit = max_in_flight(ex)
        pending: set = set()
        try:
            for src, w in windows:
                pending.add(ex.submit(_stats, src, *w))
                if len(pending) >= limit:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    results += [f.result() for f in finished]
            results += [f.result() for f in wait(pending)[0]]
        except BaseException:
            for f in pending:
                f.cancel()
            raise
    for n, a, b in results:
        if n:
            valid += n
            lo, hi = min(lo, a), max(hi, b)
    return valid, lo, hi


def _count(rng: tuple[int, int, int, int]) -> int:
    return (rng[2] - rng[0] + 1) * (rng[3] - rng[1] + 1)


def _block_mercator(z: int, k: int, bx: int, by: int) -> tuple[float, float, float, float]:
    b = tile_bounds(z - k, bx, by)
    return (b.xmin, b.ymin, b.xmax, b.ymax)


def _empty_like(g: Grid) -> Grid:
    """A 2 x 2 all-void stand-in for a colour channel that a block does not touch."""
    return Grid(np.full((2, 2), np.nan, np.float32), g.geotransform, g.crs, False, g.source, {})
