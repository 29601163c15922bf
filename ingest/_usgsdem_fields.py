"""Fixed-width Fortran field parsing for the USGS DEM reader (``ingest.usgsdem``).

Two levels:

- scalar helpers for the A record and the B record headers (``int_field``, ``float_field``):
  Fortran I and D/E fields, blanks ignored as Fortran's default ``BN`` edit mode does
  (``"  12  "`` reads 12), ``D``/``d``/``e`` exponents, ``D+000`` three-digit exponents;
- a vectorised parser of the 6-byte elevation slots of many 1024-byte blocks at once
  (``parse_slots_numpy``), and the same through the C++ extension when it is built
  (``ingest._geo.usgsdem_fill``), which also places the values into the output grid.

A block is 1024 bytes holding 170 six-byte slots (1020 bytes) and 4 blanks. The first block of
a B record has its 144-byte header in slots 0..23 and elevations in slots 24..169 (146 of them);
each following block holds 170 elevations. So the elevations of a profile whose first block is
``k`` are the flat slots ``k*170 + 24 ...`` — contiguous when the profile's blocks are.
"""
from __future__ import annotations

import re

import numpy as np

SLOTS_PER_BLOCK = 170
BLOCK = 1024
HEADER_SLOTS = 24  # 144 bytes of B-record header = 4 I6 + 5 D24
FIRST_BLOCK_ELEVATIONS = SLOTS_PER_BLOCK - HEADER_SLOTS  # 146

# Sentinels in parsed slot arrays (no 6-byte integer field can reach them).
INVALID = np.iinfo(np.int32).min  # a character that is not blank, digit or a leading sign
BLANK = INVALID + 1  # no digit at all

_INT_RE = re.compile(rb"^[+-]?\d+$")
_FLOAT_RE = re.compile(rb"^[+-]?(\d+\.?\d*|\.\d+)([eEdD][+-]?\d+)?$")


def int_field(raw: bytes) -> int | None:
    """A Fortran I field: blanks ignored (BN), ``None`` when blank; ValueError when not a number."""
    s = raw.replace(b" ", b"")
    if not s:
        return None
    if not _INT_RE.match(s):
        raise ValueError(raw)
    return int(s)


def float_field(raw: bytes) -> float | None:
    """A Fortran D/E/F field (``0.5D+003``, ``3.0e+01``, ``-2.412000e+05``), ``None`` when blank."""
    s = raw.strip()
    if not s:
        return None
    if b" " in s:
        # Fortran BN would squeeze interior blanks; a real writer never produces them, and
        # squeezing "1.0 2.0" into one number would hide a layout error.
        raise ValueError(raw)
    if not _FLOAT_RE.match(s):
        raise ValueError(raw)
    return float(s.replace(b"D", b"E").replace(b"d", b"e"))


def parse_slots_numpy(blocks: np.ndarray) -> np.ndarray:
    """All 170 six-byte slots of every block as int32: shape (nblocks, 170).

    blocks: uint8 (nblocks, 1024). Blanks are ignored anywhere in a slot (Fortran BN); a sign
    may only precede the digits. ``BLANK`` marks a slot with no digit, ``INVALID`` one with any
    other character or a misplaced sign.
    """
    n = blocks.shape[0]
    f = blocks[:, : SLOTS_PER_BLOCK * 6].reshape(n, SLOTS_PER_BLOCK, 6)
    acc = np.zeros((n, SLOTS_PER_BLOCK), dtype=np.int32)
    seen_digit = np.zeros((n, SLOTS_PER_BLOCK), dtype=bool)
    neg = np.zeros((n, SLOTS_PER_BLOCK), dtype=bool)
    signed = np.zeros((n, SLOTS_PER_BLOCK), dtype=bool)
    bad = np.zeros((n, SLOTS_PER_BLOCK), dtype=bool)
    for j in range(6):
        c = f[:, :, j]
        d = c - np.uint8(48)  # wraps for bytes below '0'
        is_digit = d < 10
        acc = np.where(is_digit, acc * 10 + d, acc)
        is_sign = (c == 45) | (c == 43)
        # a sign after a digit, or a second sign, is invalid
        bad |= is_sign & (seen_digit | signed)
        signed |= is_sign
        neg |= c == 45
        bad |= ~(is_digit | is_sign | (c == 32))
        seen_digit |= is_digit
    acc = np.where(neg, -acc, acc)
    acc[~seen_digit] = BLANK
    acc[bad] = INVALID
    return acc


def parse_fields_numpy(fields: np.ndarray) -> np.ndarray:
    """Parse (n, 6) uint8 I6 fields to int32 with the same rules as ``parse_slots_numpy``.

    Fast path for the usual right-justified fields (blanks, an optional sign right before the
    digits, then only digits), one column at a time (numpy is slow along a 6-long axis); the rest
    (embedded blanks, junk) goes through the general parser.
    """
    n = fields.shape[0]
    v = np.zeros(n, dtype=np.int32)
    seen = np.zeros(n, dtype=bool)
    ok = np.ones(n, dtype=bool)
    neg = np.zeros(n, dtype=bool)
    prev_sign = np.zeros(n, dtype=bool)
    for j in range(6):
        c = fields[:, j]
        d = c - np.uint8(48)
        dig = d < 10
        minus = c == 45
        sign = minus | (c == 43)
        # before the digits: blanks, or one sign directly before the first digit
        ok &= dig | (~seen & ((c == 32) | sign))
        ok &= ~(prev_sign & ~dig)
        neg |= minus
        v *= 10
        v += np.where(dig, d, np.uint8(0))
        seen |= dig
        prev_sign = sign
    ok &= seen
    np.negative(v, out=v, where=neg)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        rows = np.zeros((len(bad), 1024), dtype=np.uint8)
        rows[:, :6] = fields[bad]
        v[bad] = parse_slots_numpy(rows)[:, 0]
    return v


def _native():
    """The C++ kernel ``usgsdem_fill`` when the extension exports it, else None."""
    try:
        from . import _geo  # type: ignore[attr-defined]  # here: an unbuilt checkout falls back to numpy
    except ImportError:
        return None
    return getattr(_geo, "usgsdem_fill", None)


native_fill = _native()
