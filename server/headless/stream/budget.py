"""GPU bytes of one resident page and the budget in pages (``web/src/stream/budget.ts``).

A page is one tile, s = tile_size + 2 border texels a side: heights and their max chain in R32F,
4 * sum_{k=0..floor(log2 s)} max(1, floor(s / 2^k))^2 bytes, plus RGBA8 colour 4 s^2 bytes (none
without colour tiles). bytes_per_page(256) = 611,668 B: 192 MiB hold 329 pages.
"""
from __future__ import annotations

import math

MIB = 1 << 20
DEFAULT_BUDGET_MB = 192.0


def bytes_per_page(tile_size: int, *, border: int = 0, colour: bool = True) -> int:
    if not (isinstance(tile_size, int) and tile_size >= 1):
        raise ValueError(f"tile size must be a positive integer, got {tile_size!r}")
    if not (isinstance(border, int) and border >= 0):
        raise ValueError(f"page border must be an integer >= 0, got {border!r}")
    s = tile_size + 2 * border
    texels, k = 0, 0
    while s >> k >= 1:
        texels += max(1, s // (1 << k)) ** 2
        k += 1
    return 4 * texels + (4 * s * s if colour else 0)


def pages_in_budget(budget_mb: float, page_bytes: int) -> int:
    if not (math.isfinite(budget_mb) and budget_mb > 0):
        raise ValueError(f"budget must be a positive number of MiB, got {budget_mb!r}")
    return math.floor((budget_mb * MIB) / page_bytes)
