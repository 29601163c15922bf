"""Tileable fractal terrain by spectral synthesis (seeded, deterministic).

White noise is filtered in the Fourier domain by an amplitude ``1 / f**beta`` (fractional Brownian
surface; ``beta = (2H + 2) / 2`` for Hurst exponent H) and transformed back. The discrete Fourier
basis is periodic, so the result **tiles**: the last row continues into the first and the last
column into the first, with no seam (the "wrap" the renderer uses, as the original experiments
did with GL_REPEAT on a 256 x 256 fractal map).
"""
from __future__ import annotations

import numpy as np


def spectral_terrain(size: int = 256, *, seed: int = 1, beta: float = 2.1,
                     relief: float = 1200.0, base: float = 0.0,
                     min_wavenumber: int = 1) -> np.ndarray:
    """A (size, size) float32 height map in metres, periodic in both axes.

    beta: spectral exponent of the amplitude (2.0-2.4 looks like eroded hills to alps);
    relief: the max minus min height (metres) after scaling; base: the minimum height (metres);
    min_wavenumber: wavenumbers below it (in cycles per map) are removed, so no single
    feature spans the whole map.
    """
    if size < 2 or size & (size - 1):
        raise ValueError(f"size must be a power of two >= 2, got {size}")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((size, size))
    spec = np.fft.rfft2(noise)
    ky = np.fft.fftfreq(size) * size
    kx = np.fft.rfftfreq(size) * size
    k = np.hypot(ky[:, None], kx[None, :])
    amp = np.zeros_like(k)
    keep = k >= max(min_wavenumber, 1e-9)
    amp[keep] = k[keep] ** (-beta)
    h = np.fft.irfft2(spec * amp, s=(size, size))
    # A little ridging lifts mountains out of the plains: keep it periodic (pointwise only).
    h = (h - h.min()) / (h.max() - h.min())
    h = h ** 1.6
    return (base + relief * h).astype(np.float32)
