"""Anti-aliasing by accumulation (issue 15 item 4): the mean of N draws whose primary rays leave the
pixel at the sub-pixel offsets ``scene_params.aa_jitter(k)``, k = 0..N-1 (R2 low-discrepancy;
sample 0 is the pixel centre). The browser's twin is web/src/gl/accumulate.ts (the same sequence,
a running mean in a float target).

Each sample is read back as RGBA8 and the mean is rounded once, so an N-sample image equals the
rounded mean of the N single jittered renders (tests/render/test_aa.py). Everything else a result
carries (hit mask, t, node, ... the dump) is sample 0's: the centre ray, as without anti-aliasing.
Pure numpy here; the draws are the caller's (stream_render.render_cut).
"""
from __future__ import annotations

import dataclasses
from typing import Callable, TypeVar

import numpy as np

from .errors import RenderError
from .scene_params import aa_jitter

MAX_SAMPLES = 256
"""The most samples one render accumulates."""

R = TypeVar("R")


def check_samples(samples: object) -> int:
    """``samples`` as an int in 1..MAX_SAMPLES, else RenderError naming the value."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= int(samples) <= MAX_SAMPLES:
        raise RenderError(f"samples must be an integer from 1 to {MAX_SAMPLES}, got {samples!r}")
    return int(samples)


def accumulate(draw: Callable[[tuple[float, float]], R], samples: int) -> R:
    """Draw sample k with ``draw(aa_jitter(k))`` for k < samples (a result with ``image``: uint8
    rows x cols x 4, and ``seconds`` / ``draw_seconds``) and return sample 0's result with ``image``
    the rounded mean of the samples' images and the times summed."""
    n = check_samples(samples)
    first = draw(aa_jitter(0))
    if n == 1:
        return first
    total = first.image.astype(np.float64)
    seconds, draw_seconds = first.seconds, first.draw_seconds
    for k in range(1, n):
        r = draw(aa_jitter(k))
        total += r.image
        seconds += r.seconds
        draw_seconds += r.draw_seconds
    image = np.rint(total / n).astype(np.uint8)
    return dataclasses.replace(first, image=image, seconds=seconds, draw_seconds=draw_seconds)
