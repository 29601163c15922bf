"""GPU bytes of one resident page and the budget in pages (``web/src/stream/budget.ts``;
docs/imagery.md "Budget").

A page is one tile, s = tile_size + 2 border texels a side: heights and their max chain in R32F,
4 * sum_{k=0..floor(log2 s)} max(1, floor(s / 2^k))^2 bytes, plus the RGBA8 colour layer with all
its mip levels, the same sum again (``colour_layer_bytes``; none without colour tiles).
bytes_per_page(256) = 349,524 + 349,524 = 699,048 B: 192 MiB hold 288 pages.

A set whose colour is finer than its heights (Zc > Zh) also holds E = L refinement colour layers
(``layers_for``): L = floor(budget / (bytes_per_page + colour_layer_bytes)) = 192 for 192 MiB at
T = 256, capped so that L + E <= the device's array layers.
"""
from __future__ import annotations

import math

MIB = 1 << 20
DEFAULT_BUDGET_MB = 192.0


def _chain_texels(s: int) -> int:
    texels, k = 0, 0
    while s >> k >= 1:
        texels += max(1, s // (1 << k)) ** 2
        k += 1
    return texels


def _check_tile(tile_size: int) -> None:
    if not (isinstance(tile_size, int) and not isinstance(tile_size, bool) and tile_size >= 1):
        raise ValueError(f"tile size must be a positive integer, got {tile_size!r}")


def colour_layer_bytes(tile_size: int) -> int:
    """RGBA8 bytes of one colour layer with its mip levels 0..log2 T: 4 * sum_k (T >> k)^2
    (349,524 B for T = 256)."""
    _check_tile(tile_size)
    return 4 * _chain_texels(tile_size)


def bytes_per_page(tile_size: int, *, border: int = 0, colour: bool = True) -> int:
    """Bytes of one height page (heights + max chain, R32F) and, with ``colour``, its colour
    layer with mips (699,048 B for T = 256 with colour, 349,524 B without)."""
    _check_tile(tile_size)
    if not (isinstance(border, int) and border >= 0):
        raise ValueError(f"page border must be an integer >= 0, got {border!r}")
    s = tile_size + 2 * border
    return 4 * _chain_texels(s) + (4 * _chain_texels(s) if colour else 0)


def pages_in_budget(budget_mb: float, page_bytes: int) -> int:
    if not (math.isfinite(budget_mb) and budget_mb > 0):
        raise ValueError(f"budget must be a positive number of MiB, got {budget_mb!r}")
    return math.floor((budget_mb * MIB) / page_bytes)


def layers_for(budget_mb: float, tile_size: int, colour: bool = True, fine: bool = False,
               max_layers: float = math.inf) -> tuple[int, int]:
    """(L, E): height page layers and refinement colour layers inside ``budget_mb`` MiB.

    fine: the set's colour is finer than its heights (Zc > Zh, needs ``colour``): each height
    page pays for one refinement colour layer too, L = floor(budget / (bytes_per_page +
    colour_layer_bytes)), E = L; else L = floor(budget / bytes_per_page), E = 0. max_layers: the
    device's MAX_ARRAY_TEXTURE_LAYERS (L + E at most that: L = E = floor(max / 2) when fine).
    """
    if fine and not colour:
        raise ValueError("a set without colour tiles has no refinement colour layers (fine needs colour)")
    page = bytes_per_page(tile_size, colour=colour)
    if not fine:
        return min(pages_in_budget(budget_mb, page), max_layers), 0
    n = pages_in_budget(budget_mb, page + colour_layer_bytes(tile_size))
    n = int(min(n, max_layers // 2))
    return n, n
