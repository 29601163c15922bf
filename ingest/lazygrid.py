"""Lazy grids: a raster's header and georeference now, its samples by window, on demand.

A ``LazyGrid`` is what a ``Grid`` is without the elevation array: ``shape`` (rows, cols),
``geotransform`` (GDAL's six numbers, pixel corners, source ground units), ``crs``,
``pixel_is_point``, ``nodata`` (the file's raw nodata value, or None), ``source``, ``header`` and
``block_shape`` (the file's native read unit: a tile or a strip, rows x cols). ``read_window(rows,
cols)`` returns float32 **metres**, north-up, NaN void -- exactly the same values as the eager
reader's ``Grid.elevation[rows, cols]`` -- reading and decoding only the file blocks that meet the
window. ``window_grid`` wraps a window as a ``Grid`` with its own geotransform; ``read()`` is the
whole raster as a ``Grid``.

A lazy grid pickles as its path (a dask worker re-opens the file and reads its own window) and is
safe to share between threads (positional reads). The readers: ``geotiff.GeoTiffLazyGrid``,
``usgsdem.UsgsDemLazyGrid``, ``images.ImageLazyGrid``; ``ingest.lazysources.open_lazy(path)``
picks one by content. This module imports none of them (they import it).
"""
from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from .crs import SourceCRS
from .errors import IngestError
from .grid import Grid


def span(v, n: int, what: str, *, boundless: bool = False) -> tuple[int, int]:
    """(start, stop) of a window side given as a slice (step 1) or a (start, stop) pair, inside
    0..n (or anywhere with ``boundless``). Raises IngestError naming the value."""
    if isinstance(v, slice):
        if v.step not in (None, 1):
            raise IngestError(f"{what} window {v} must have step 1")
        a = 0 if v.start is None else v.start
        b = n if v.stop is None else v.stop
    else:
        try:
            a, b = v
        except (TypeError, ValueError):
            raise IngestError(f"{what} window must be a slice or (start, stop), got {v!r}") from None
    try:
        a, b = int(a), int(b)
    except (TypeError, ValueError):
        raise IngestError(f"{what} window must be integers, got {v!r}") from None
    if b <= a:
        raise IngestError(f"{what} window {a}:{b} is empty")
    if not boundless and (a < 0 or b > n):
        raise IngestError(f"{what} window {a}:{b} outside the raster's 0:{n}")
    return a, b


class LazyGrid:
    """Base of the windowed readers (see the module doc). Subclasses set the attributes and
    implement ``_read_raw(r0, r1, c0, c1)`` (native samples, inside the raster) and
    ``_to_metres(raw)``."""

    shape: tuple[int, int]
    geotransform: tuple[float, float, float, float, float, float]
    crs: SourceCRS
    pixel_is_point: bool
    nodata: Any
    source: str
    header: dict
    block_shape: tuple[int, int]

    @property
    def spacing(self) -> tuple[float, float]:
        """(x, y) ground units per pixel, both positive, for a north-up grid (as ``Grid.spacing``)."""
        return abs(self.geotransform[1]), abs(self.geotransform[5])

    # -- windows
    def read_window(self, rows, cols, *, boundless: bool = False) -> np.ndarray:
        """float32 metres (r1 - r0, c1 - c0), NaN void, for rows r0:r1 and cols c0:c1 (slices or
        (start, stop) pairs). boundless: the window may reach outside the raster (NaN there)."""
        nr, nc = self.shape
        r0, r1 = span(rows, nr, "row", boundless=boundless)
        c0, c1 = span(cols, nc, "column", boundless=boundless)
        ir0, ir1, ic0, ic1 = max(r0, 0), min(r1, nr), max(c0, 0), min(c1, nc)
        if (ir0, ir1, ic0, ic1) == (r0, r1, c0, c1):
            return self._to_metres(self._read_raw(r0, r1, c0, c1))
        out = np.full((r1 - r0, c1 - c0), np.nan, np.float32)
        if ir0 < ir1 and ic0 < ic1:
            out[ir0 - r0:ir1 - r0, ic0 - c0:ic1 - c0] = self._to_metres(self._read_raw(ir0, ir1, ic0, ic1))
        return out

    def window_geotransform(self, r0: int, c0: int) -> tuple[float, ...]:
        """The geotransform of a window whose top-left pixel is (r0, c0)."""
        g = self.geotransform
        return (g[0] + c0 * g[1] + r0 * g[2], g[1], g[2], g[3] + c0 * g[4] + r0 * g[5], g[4], g[5])

    def window_grid(self, rows, cols, *, boundless: bool = False) -> Grid:
        """The window as a ``Grid`` (its geotransform moved to the window's corner)."""
        r0, _ = span(rows, self.shape[0], "row", boundless=boundless)
        c0, _ = span(cols, self.shape[1], "column", boundless=boundless)
        elev = self.read_window(rows, cols, boundless=boundless)
        return Grid(elev, self.window_geotransform(r0, c0), self.crs, pixel_is_point=self.pixel_is_point,
                    source=self.source, header=self.header)

    def read(self) -> Grid:
        """The whole raster as a ``Grid`` (the eager readers' result)."""
        return self.window_grid(slice(None), slice(None))

    def blocks(self) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """((r0, r1), (c0, c1)) of every native block, row-major: windows that read each block once."""
        (nr, nc), (br, bc) = self.shape, self.block_shape
        return [((r, min(r + br, nr)), (c, min(c + bc, nc))) for r in range(0, nr, br) for c in range(0, nc, bc)]

    # -- lifetime
    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_raw(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _to_metres(self, raw: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class PositionalFile:
    """A read-only file descriptor for ``os.pread`` (thread-safe: no shared seek position);
    closed by ``close()`` or when collected."""

    def __init__(self, path: str):
        self.path = path
        self._lock = threading.Lock()
        self.fd = os.open(path, os.O_RDONLY)

    def pread(self, offset: int, length: int) -> bytes:
        b = os.pread(self.fd, length, offset)
        if len(b) != length:
            raise IngestError(f"{self.path}: truncated: {length} bytes wanted at {offset}, {len(b)} there")
        return b

    def close(self) -> None:
        with self._lock:
            if self.fd >= 0:
                os.close(self.fd)
                self.fd = -1

    def __del__(self):  # a grid that was never closed does not keep its descriptor
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass
