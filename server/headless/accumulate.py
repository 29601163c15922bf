"""Anti-aliasing by accumulation (issue 15 item 4): the mean of N draws whose primary rays leave the
pixel at the sub-pixel offsets ``scene_params.aa_jitter(k)``, k = 0..N-1 (R2 low-discrepancy;
sample 0 is the pixel centre). The browser's twin is web/src/gl/accumulate.ts (the same sequence,
a running mean in a float target).

Each sample is read back as RGBA8 and the mean is rounded once, so an N-sample image equals the
rounded mean of the N single jittered renders (tests/render/test_aa.py). Everything else a result
carries (hit mask, t, node, ... the dump) is sample 0's: the centre ray, as without anti-aliasing.
Pure numpy here; stream_render._render uploads the cut once and draws it once per offset.
``edge_pixels`` and ``edge_error`` measure the effect (bench/bench_aa.py, tests/render/test_aa.py).
"""
from __future__ import annotations

import numpy as np

from .errors import RenderError

MAX_SAMPLES = 256
"""The most samples one render accumulates."""


def check_samples(samples: object) -> int:
    """``samples`` as an int in 1..MAX_SAMPLES, else RenderError naming the value."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= int(samples) <= MAX_SAMPLES:
        raise RenderError(f"samples must be an integer from 1 to {MAX_SAMPLES}, got {samples!r}")
    return int(samples)


def edge_pixels(hit: np.ndarray, t: np.ndarray, jump: float = 0.05) -> np.ndarray:
    """Silhouettes and ridges of a centre-sample dump, grown by one pixel: pixels whose hit differs
    from a 4-neighbour's, or whose t differs from a hit neighbour's by more than ``jump`` of the
    larger (a depth discontinuity: terrain in front of farther terrain)."""
    e = np.zeros(hit.shape, bool)
    tt = np.where(hit, t, np.inf)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        a, b = tuple(a), tuple(b)
        with np.errstate(invalid="ignore"):
            d = (hit[a] != hit[b]) | (hit[a] & hit[b] & (np.abs(tt[a] - tt[b]) > jump * np.maximum(tt[a], tt[b])))
        e[a] |= d
        e[b] |= d
    grown = e.copy()
    grown[1:] |= e[:-1]
    grown[:-1] |= e[1:]
    grown[:, 1:] |= e[:, :-1]
    grown[:, :-1] |= e[:, 1:]
    return grown


def edge_error(image: np.ndarray, reference: np.ndarray, edges: np.ndarray) -> float:
    """Mean absolute difference (RGB, 0..255) over the edge pixels."""
    d = np.abs(image[..., :3].astype(np.float64) - reference[..., :3].astype(np.float64))
    return float(d[edges].mean())
