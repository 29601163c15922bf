"""Lossless 8-bit PNG encoding for tiles: the PNG container by hand, the deflate by ISA-L.

Why not OpenImageIO (which reads every PNG here): about 30 % of an ingest's CPU went into
libpng + zlib writing tiles, nearly all of it zlib's deflate. ISA-L's deflate (the ``isal``
package, level 1) is about 3x faster than zlib level 1 on our tiles and its output is a few per
cent *smaller*; without ``isal`` installed we fall back to the standard library's zlib (same
bytes format, slower). The container is the minimum PNG 1.2 needs: signature, IHDR, one IDAT,
IEND. Colour types: 0 grey, 4 grey + alpha, 2 RGB, 6 RGBA, all 8 bits per channel, alpha
unassociated (PNG has no other kind). Every scanline uses filter type 2 ("Up": the byte minus
the byte above; row 0 has filter 0), which on smooth terrain and ramp colours packs nearly as
well as adaptive filtering at a fraction of the cost.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

try:  # ISA-L: the fast deflate (pip install isal)
    from isal import isal_zlib as _deflate_mod

    DEFLATE = "isal"
except ImportError:  # pragma: no cover - exercised where isal is absent
    _deflate_mod = zlib
    DEFLATE = "zlib"

LEVEL = 1
"""Deflate level (ISA-L 0..3, zlib 0..9): 1 is the speed/size knee on tiles."""

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPE = {1: 0, 2: 4, 3: 2, 4: 6}  # channels -> PNG colour type


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


def filter_up(pixels: np.ndarray) -> np.ndarray:
    """uint8 (H, W, C) -> the PNG filtered stream as uint8 (H, 1 + W*C): each row's filter byte
    (0 for row 0, 2 "Up" after) and the row minus the row above, modulo 256. ``pixels`` may be
    any strided view (a tile cut from a block, RGB of RGBA): it is read once, never copied."""
    h, w, c = pixels.shape
    out = np.empty((h, 1 + w * c), np.uint8)
    out[:, 0] = 2
    out[0, 0] = 0
    body = out[:, 1:].reshape(h, w, c)  # a view: each row's bytes are contiguous
    body[0] = pixels[0]
    np.subtract(pixels[1:], pixels[:-1], out=body[1:])  # uint8 arithmetic wraps: modulo 256
    return out


def encode_png(pixels: np.ndarray, level: int = LEVEL) -> bytes:
    """uint8 (H, W) grey or (H, W, C) with C in 1..4 -> PNG file bytes (lossless)."""
    a = np.asarray(pixels)
    if a.dtype != np.uint8:
        raise ValueError(f"PNG pixels must be uint8, got {a.dtype}")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _COLOUR_TYPE or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"PNG pixels must be (H, W) or (H, W, 1..4) with H, W >= 1, got shape {a.shape}")
    h, w, c = a.shape
    ihdr = struct.pack(">IIBBBBB", w, h, 8, _COLOUR_TYPE[c], 0, 0, 0)
    idat = _deflate_mod.compress(filter_up(a).tobytes(), level)
    return _SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
