"""Colour tiles: hypsometric tints from a few named ramps, and hillshade.

Colour tiles are **albedo** (issue 15, "live light only"): ``heightcast ingest`` writes the ramp of
the heights (``colour_tile(h, ramp, lo, hi)``, no shading term) or the draped image, and the
renderers light them from the panel's sun. A Horn hillshade is baked in only on request
(``run_ingest(hillshade=True)`` / ``--hillshade``, a 2D look: the 3D picture is then lit twice);
such sets, and the older sets made when it was the default, say ``colour.hillshade: true`` in their
metadata.json and open as before. A 2D web map shades the Terrarium height tiles live instead
(MapLibre's ``hillshade`` layer on the ``raster-dem`` source; tests/browser/pmtiles.test.mjs draws
one), so no separate shaded layer is written.

A ramp is a list of stops ``(t, (r, g, b))`` over the **normalised** height
``t = (h - lo) / (hi - lo)`` in [0, 1], where ``lo, hi`` are the data set's min and max heights
(metres, from the whole source, so every tile of a set uses one scale). The ``terrain`` ramp is
the exception: when the data reaches sea level it is hypsometric in absolute metres: water blue
at and below 0 m (deeper is darker), land tints over 0..hi; otherwise it spans lo..hi like the
others.

Ramps (``RAMPS``):
- ``terrain``: green lowlands, tan and brown hills, grey rock, white peaks (classic hypsometric tint).
- ``grey``: black to white.
- ``viridis``: matplotlib's perceptually uniform ramp (sampled at 9 stops).
- ``earth``: dark olive to sand to snow, muted.

Hillshade follows Horn (1981), as ``gdaldem hillshade`` does: sun azimuth 315 degrees (from the
north, clockwise), altitude 45 degrees, gradients over 3 x 3 neighbourhoods in ground metres.
"""
from __future__ import annotations

import functools

import numpy as np

from . import _geo
from .errors import IngestError

RAMPS: dict[str, list[tuple[float, tuple[int, int, int]]]] = {
    "terrain": [
        (0.00, (46, 110, 62)),
        (0.15, (92, 150, 76)),
        (0.35, (192, 186, 112)),
        (0.55, (166, 124, 76)),
        (0.75, (130, 112, 104)),
        (0.90, (200, 196, 192)),
        (1.00, (255, 255, 255)),
    ],
    "grey": [(0.0, (0, 0, 0)), (1.0, (255, 255, 255))],
    "viridis": [
        (0.000, (68, 1, 84)),
        (0.125, (71, 45, 123)),
        (0.250, (59, 82, 139)),
        (0.375, (44, 114, 142)),
        (0.500, (33, 145, 140)),
        (0.625, (40, 174, 128)),
        (0.750, (94, 201, 98)),
        (0.875, (173, 220, 48)),
        (1.000, (253, 231, 37)),
    ],
    "earth": [
        (0.0, (60, 72, 40)),
        (0.3, (120, 128, 74)),
        (0.6, (196, 172, 124)),
        (0.85, (230, 220, 200)),
        (1.0, (250, 250, 250)),
    ],
}
# At and below sea level in the ``terrain`` ramp: deep to shallow blue over [lo, 0] metres.
SEA = [(0.0, (16, 48, 112)), (1.0, (96, 160, 208))]


class ColourError(IngestError):
    """An unknown ramp name or a bad colour image."""


def check_ramp(name: str) -> str:
    """Return ``name`` if it is a known ramp, else raise ColourError naming the choices."""
    if name not in RAMPS:
        raise ColourError(f"unknown colour ramp {name!r}; choose one of {', '.join(sorted(RAMPS))}")
    return name


LUT_SIZE = 4096  # table entries over [lo, hi]: steps of (hi - lo) / 4095, below a colour step


def _interp(stops, t: np.ndarray) -> np.ndarray:
    ts = np.array([s[0] for s in stops])
    cs = np.array([s[1] for s in stops], dtype=np.float64)
    return np.stack([np.interp(t, ts, cs[:, k]) for k in range(3)], axis=-1)


def ramp_exact(h: np.ndarray, name: str, lo: float, hi: float) -> np.ndarray:
    """The ramp's definition: float64 (..., 3) RGB 0..255 for finite heights ``h`` (metres)."""
    stops = RAMPS[check_ramp(name)]
    h = np.asarray(h, dtype=np.float64)
    span = hi - lo if hi > lo else 1.0
    if name == "terrain" and lo <= 0.0:
        land = np.clip(h / hi, 0.0, 1.0) if hi > 0 else np.zeros_like(h)
        depth = np.clip((h - lo) / (0.0 - lo), 0.0, 1.0) if lo < 0.0 else np.ones_like(h)
        return np.where((h <= 0.0)[..., None], _interp(SEA, depth), _interp(stops, land))
    return _interp(stops, np.clip((h - lo) / span, 0.0, 1.0))


@functools.lru_cache(maxsize=64)
def _table(name: str, lo: float, hi: float) -> np.ndarray:
    return ramp_exact(np.linspace(lo, hi, LUT_SIZE), name, lo, hi).astype(np.float32)


def _index(h: np.ndarray, lo: float, hi: float) -> np.ndarray:
    span = hi - lo if hi > lo else 1.0
    t = (np.asarray(h, dtype=np.float32) - np.float32(lo)) * np.float32((LUT_SIZE - 1) / span) + np.float32(0.5)
    np.nan_to_num(t, copy=False, nan=0.0)
    np.clip(t, 0, LUT_SIZE - 1, out=t)
    return t.astype(np.int32)


def apply_ramp(h: np.ndarray, name: str, lo: float, hi: float) -> np.ndarray:
    """Heights (metres, NaN void) -> float32 (H, W, 3) RGB in 0..255 (voids black).

    Looked up in a 4096-entry table of ``ramp_exact`` over [lo, hi] (nearest entry).
    """
    rgb = np.take(_table(check_ramp(name), float(lo), float(hi)), _index(h, lo, hi), axis=0)
    rgb[~np.isfinite(h)] = 0.0
    return rgb


def hillshade(h: np.ndarray, dx: float | np.ndarray, dy: float, *, azimuth: float = 315.0,
              altitude: float = 45.0, wrap: bool = False) -> np.ndarray:
    """Horn hillshade in [0, 1] of a north-up height array (metres).

    dx: ground metres per pixel east-west (a scalar, or one value per row: Web Mercator pixels
        shrink with latitude); dy: ground metres per pixel north-south (scalar).
    Edges replicate the nearest value (``edge`` padding), or continue from the opposite edge
    with ``wrap`` (a tileable map); voids take the mean height.
    """
    h = np.asarray(h, dtype=np.float32)
    valid = np.isfinite(h)
    if not valid.any():
        return np.ones(h.shape, np.float32)
    rows, cols = h.shape
    p = np.empty((rows + 2, cols + 2), np.float32)  # edge padding, by hand (np.pad is slower)
    p[1:-1, 1:-1] = h
    if not valid.all():
        inner = p[1:-1, 1:-1]
        inner[~valid] = h[valid].mean()
    if wrap:
        p[0, 1:-1], p[-1, 1:-1] = p[-2, 1:-1], p[1, 1:-1]
        p[:, 0], p[:, -1] = p[:, -2], p[:, 1]
    else:
        p[0, 1:-1], p[-1, 1:-1] = p[1, 1:-1], p[-2, 1:-1]
        p[:, 0], p[:, -1] = p[:, 1], p[:, -2]
    # Horn's 3x3 weights, separably: [1 2 1] smoothing across, central difference along.
    # Rows go south, so dz/dy (north) is the upper row minus the lower one.
    v = p[:-2] + p[2:]
    v += 2 * p[1:-1]
    dzdx = v[:, 2:] - v[:, :-2]
    w = p[:, :-2] + p[:, 2:]
    w += 2 * p[:, 1:-1]
    dzdy = w[:-2] - w[2:]
    dx_a = np.asarray(dx, dtype=np.float32)
    dzdx *= (np.float32(0.125) / dx_a)[:, None] if dx_a.ndim == 1 else np.float32(0.125 / float(dx_a))
    dzdy *= np.float32(0.125 / dy)
    az = np.radians(azimuth)
    alt = np.radians(altitude)
    # Unit normal (-dz/dx, -dz/dy, 1)/|.| dotted with the sun vector (east, north, up).
    sun = [np.float32(v) for v in (np.sin(az) * np.cos(alt), np.cos(az) * np.cos(alt), np.sin(alt))]
    shade = dzdx * -sun[0]
    shade -= dzdy * sun[1]
    shade += sun[2]
    dzdx *= dzdx
    dzdy *= dzdy
    dzdx += dzdy
    dzdx += np.float32(1.0)
    np.sqrt(dzdx, out=dzdx)
    shade /= dzdx
    return np.clip(shade, 0.0, 1.0, out=shade)


def colour_tile(h: np.ndarray, name: str, lo: float, hi: float, *, shade: np.ndarray | None = None,
                strength: float = 0.6) -> np.ndarray:
    """Heights -> uint8 (H, W, 4) RGBA colour tile: the ramp, optionally multiplied by a
    hillshade (``(1 - strength) + strength * shade``); alpha 0 and RGB 0 at voids."""
    out = np.take(_table8(check_ramp(name), float(lo), float(hi)), _index(h, lo, hi), axis=0)
    if shade is not None:
        # 8.8 fixed point, one channel at a time (contiguous temporaries are several times
        # faster than a broadcast over (H, W, 3)): colour x factor (<= 256) fits uint16.
        f = (np.float32(256.0 * (1.0 - strength) + 0.5) + np.float32(256.0 * strength) * shade).astype(np.uint16)
        for c in range(3):
            ch = out[..., c].astype(np.uint16)
            ch *= f
            ch += 128
            ch >>= 8
            out[..., c] = ch
    valid = np.isfinite(h)
    if not valid.all():
        out[~valid] = 0
    return out


def shaded_colour_tile(h: np.ndarray, name: str, lo: float, hi: float, dx: np.ndarray, dy: float, *,
                       strength: float = 0.6, shade: bool = True, azimuth: float = 315.0,
                       altitude: float = 45.0, wrap: bool = False) -> np.ndarray:
    """``colour_tile(h, name, lo, hi, shade=hillshade(h, dx, dy, ...), strength=strength)`` in one
    C++ pass (``ingest._geo.shaded_colour``; the same float32 arithmetic, equal to within one
    colour step where a rounding falls the other way). dx: ground metres per pixel east-west, one
    per row (or a scalar); dy: north-south metres per pixel. shade=False: the ramp alone."""
    h = np.ascontiguousarray(h, dtype=np.float32)
    dx_rows = np.ascontiguousarray(np.broadcast_to(np.asarray(dx, np.float32), (h.shape[0],)))
    az, alt = np.radians(azimuth), np.radians(altitude)
    sun = [float(np.float32(v)) for v in (np.sin(az) * np.cos(alt), np.cos(az) * np.cos(alt), np.sin(alt))]
    return _geo.shaded_colour(h, dx_rows, float(dy), _table8(check_ramp(name), float(lo), float(hi)),
                              float(lo), float(hi), float(strength), *sun, shade=shade, wrap=wrap)


@functools.lru_cache(maxsize=64)
def _table8(name: str, lo: float, hi: float) -> np.ndarray:
    """(LUT_SIZE, 4) uint8 RGBA (alpha 255) of ``_table``."""
    rgb = np.clip(np.rint(_table(name, lo, hi)), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.concatenate([rgb, np.full((LUT_SIZE, 1), 255, np.uint8)], axis=1))
