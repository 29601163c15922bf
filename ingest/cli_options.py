"""Option parsers shared by the ``heightcast`` subcommands (argparse ``type=`` callables).

Each parser takes the option's text and returns its value, or raises
``argparse.ArgumentTypeError`` with one line that names the offending text, so argparse prints
``heightcast CMD: error: argument --opt: ...`` and exits with status 2. This module imports only the
standard library: the server's and the renderer's CLIs use it without importing ``ingest``'s
readers or the server.
"""
from __future__ import annotations

import argparse
import math
from typing import Callable

MAX_IMAGE_PIXELS = 8192 * 8192
"""The largest WIDTHxHEIGHT ``image_size`` accepts (pixels)."""


def integer(minimum: int | None = None, what: str = "") -> Callable[[str], int]:
    """A parser for a whole number, at least ``minimum`` when given (``what`` names the unit in the
    message: "must be at least 3 vertices")."""
    unit = f" {what}" if what else ""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if minimum is not None and v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}{unit}, got {v}")
        return v

    return parse


def finite_float(minimum: float | None = None, *, above: bool = False) -> Callable[[str], float]:
    """A parser for a finite number: >= ``minimum`` (or > it with ``above``) when given."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if minimum is not None and (v <= minimum if above else v < minimum):
            raise argparse.ArgumentTypeError(f"must be {'>' if above else '>='} {minimum:g}, got {text!r}")
        return v

    return parse


def image_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` pixels -> (width, height), each >= 1, at most ``MAX_IMAGE_PIXELS`` in all."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT, got {text!r}") from None
    if w < 1 or h < 1 or w * h > MAX_IMAGE_PIXELS:
        raise argparse.ArgumentTypeError(f"out of range (1 to {MAX_IMAGE_PIXELS} pixels in all): {text!r}")
    return w, h


def extent(text: str) -> tuple[float, float, float, float]:
    """``W,S,E,N`` -> four numbers (west, south, east, north), in the units of the option that
    names their frame."""
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"extent must be four numbers W,S,E,N, got {text!r}") from None
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"extent must be four numbers W,S,E,N, got {text!r}")
    return tuple(parts)  # type: ignore[return-value]
