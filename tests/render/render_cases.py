"""Maps and cameras shared by the render tests, the goldens and their regeneration command.

Maps are returned NORTH-UP in texels (what ``render()`` takes); heightfield y = rows counted from
the south. Cameras are CAMERA.json dicts in heightfield space.
"""
from __future__ import annotations

import numpy as np

from tests.helpers import REPO, TEST_DATA, require

SF_NPY = TEST_DATA / "reference" / "San_Fran_North.dem.npy"


def smooth_with_holes(cols: int = 72, rows: int = 56) -> np.ndarray:
    """Rolling hills (0..14 texels) with a rectangular void."""
    y, x = np.mgrid[0:rows, 0:cols]
    h = (7 + 6 * np.sin(x / 6.0) * np.cos(y / 8.0) + 0.8 * np.sin(x * 0.9 + y * 0.4)).astype(np.float32)
    h[20:26, 30:37] = np.nan
    return h


def spikes(n: int = 64) -> np.ndarray:
    """A flat plain at 1 texel with single-texel spikes of 10..30 texels on a sparse lattice."""
    h = np.ones((n, n), np.float32)
    rng = np.random.default_rng(7)
    idx = rng.choice(n * n, size=n // 2, replace=False)
    h.flat[idx] = rng.uniform(10, 30, size=idx.size).astype(np.float32)
    return h


def walls(n: int = 64) -> np.ndarray:
    """One-texel-thick walls (12 texels high) in both directions and a diagonal staircase of them."""
    h = np.full((n, n), 0.5, np.float32)
    h[:, 17] = 12.0
    h[29, :] = 12.0
    for k in range(0, n, 1):
        if 40 <= k < 60:
            h[k, k] = 9.0
    h[29, 40:44] = 0.5          # a doorway
    return h


def plateaus(n: int = 64) -> np.ndarray:
    """Plateaus whose height is exactly a mip node's max: node-aligned 8x8 and 16x16 blocks at the
    global max, a block at a level-2 max straddling node borders, and a ramp."""
    y, x = np.mgrid[0:n, 0:n]
    h = (0.05 * x + 0.03 * y).astype(np.float32)
    h[8:16, 8:16] = 8.0
    h[32:48, 16:32] = 8.0        # exactly the global max, node aligned (level 4)
    h[20:28, 42:50] = 6.0        # straddles level-3 node borders
    h[50:54, 50:54] = 8.0
    return h


def strip(n: int = 97) -> np.ndarray:
    """A map of 1 x N (one row): a ridge profile."""
    x = np.arange(n)
    return (4 + 3 * np.sin(x / 5.0)).astype(np.float32)[None, :]


def fractal(n: int = 64, relief: float = 16.0, seed: int = 3) -> np.ndarray:
    """A tileable fractal map (spectral synthesis; periodic in both axes), texels."""
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft2(rng.standard_normal((n, n)))
    k = np.hypot(np.fft.fftfreq(n)[:, None] * n, np.fft.rfftfreq(n)[None, :] * n)
    amp = np.where(k > 0, np.maximum(k, 1e-9) ** -2.1, 0.0)
    h = np.fft.irfft2(spec * amp, s=(n, n))
    h = (h - h.min()) / (h.max() - h.min())
    return (relief * h).astype(np.float32)


def san_francisco(crop: tuple[slice, slice] | None = (slice(180, 300), slice(0, 128))) -> np.ndarray | None:
    """The San Francisco North quad (GDAL's reading, metres, 30 m posts) in texels, or None."""
    if not SF_NPY.is_file():
        return None
    a = np.load(SF_NPY).astype(np.float32)
    if crop is not None:
        a = a[crop]
    return a / np.float32(30.0)


def cameras_for(h: np.ndarray) -> dict[str, dict]:
    """Fixed views of a map (north-up texels): oblique perspective, ortho, grazing, inside."""
    rows, cols = h.shape
    top = float(np.nanmax(h))
    low = float(np.nanmin(h))
    c = np.array([cols / 2, rows / 2, (top + low) / 2])
    span = float(max(cols, rows))
    hf = h[::-1]                                   # texture order: row = heightfield y
    # the eye inside the box: above the lowest of a few candidate spots, below the global max
    best = None
    for fx in (0.3, 0.2, 0.4):
        for fy in (0.25, 0.15, 0.35):
            ex, ey = int(cols * fx), int(rows * fy)
            local = float(np.nanmax(np.nan_to_num(hf[max(ey - 1, 0):ey + 2, max(ex - 1, 0):ex + 2], nan=low)))
            if best is None or local < best[2]:
                best = (ex, ey, local)
    ex, ey, local = best
    inside_z = local + 0.5 * (top - local) if top - local > 0.2 else top + 0.005
    return {
        "perspective": {"projection": "perspective", "eye": [cols * 1.1, -0.6 * span, top + 0.7 * span],
                        "target": c.tolist(), "up": [0, 0, 1], "fovy_deg": 50},
        "ortho": {"projection": "orthographic", "eye": [-0.3 * span, -0.4 * span, top + 0.8 * span],
                  "target": c.tolist(), "up": [0, 0, 1], "ortho_height": 1.1 * span},
        "grazing": {"projection": "perspective", "eye": [-4.0, rows * 0.3, top + 0.35],
                    "target": [cols, rows * 0.7, top - 0.02 * span], "up": [0, 0, 1], "fovy_deg": 40},
        "inside": {"projection": "perspective", "eye": [ex + 0.5, ey + 0.5, inside_z],
                   "target": [cols * 0.8, rows * 0.9, low], "up": [0, 0, 1], "fovy_deg": 70},
    }


def gl_context_or_skip():
    """The process's EGL GLES 3 context; a missing EGL fails under CI=true (never skips silently)."""
    try:
        from server.headless import egl

        ctx = egl.context()
    except Exception as exc:  # noqa: BLE001  (any failure to make a context means no GL here)
        require(False, f"no headless EGL OpenGL ES 3 context: {exc}")
    require("GL_EXT_color_buffer_float" in ctx.extensions,
            f"{ctx.renderer} lacks GL_EXT_color_buffer_float (R32F / RGBA32F render targets)")
    return ctx


def _ramp_colour(h: np.ndarray) -> np.ndarray:
    """A deterministic RGBA8 colour map for a height map (north-up), green to white."""
    lo, hi = np.nanmin(h), np.nanmax(h)
    s = np.nan_to_num((h - lo) / max(hi - lo, 1e-6))
    rgb = (1 - s)[..., None] * np.array([60, 120, 50]) + s[..., None] * np.array([235, 230, 220])
    out = np.empty(h.shape + (4,), np.uint8)
    out[..., :3] = np.clip(rgb, 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out


def golden_views() -> dict[str, tuple[np.ndarray, np.ndarray | None, dict, dict]]:
    """Fixed views for the screenshot tests: name -> (heights, colour, camera, render kwargs)."""
    holes = smooth_with_holes()
    frac = fractal(64)
    sp = spikes()
    wl = walls()
    level = float(np.nanpercentile(holes, 40))
    return {
        "hills_sun_water_maxmip_bilinear": (
            holes, _ramp_colour(holes),
            dict(cameras_for(holes)["perspective"], light={"kind": "sun", "direction": [0.55, 0.25, 0.35], "shadows": "hard"},
                 water={"level": level, "tint": 0.1}),
            {"mode": "maxmip", "surface": "bilinear"}),
        "fractal_wrap_penumbra_maxmip_bilinear": (
            frac, None,
            {"projection": "perspective", "eye": [-20.0, -30.0, 30.0], "target": [40.0, 50.0, 2.0], "fovy_deg": 60,
             "light": {"kind": "sun", "direction": [-0.6, 0.3, 0.3], "shadows": "penumbra"}},
            {"mode": "maxmip", "surface": "bilinear", "wrap": True}),
        "walls_point_translucent_dda_voxel": (
            wl, None,
            dict(cameras_for(wl)["perspective"], light={"kind": "point", "position": [30.0, 40.0, 20.0], "shadows": "translucent"}),
            {"mode": "dda", "surface": "voxel"}),
        "spikes_heat_maxmip_voxel": (
            sp, None, cameras_for(sp)["grazing"], {"mode": "maxmip", "surface": "voxel", "debug": "heat"}),
        "spikes_classic_voxel": (
            sp, None, cameras_for(sp)["perspective"], {"mode": "classic", "surface": "voxel"}),
        "holes_normals_ortho_bilinear": (
            holes, None, cameras_for(holes)["ortho"], {"mode": "dda", "surface": "bilinear", "debug": "normals"}),
    }


GOLDEN_DIR = REPO / "tests" / "golden"
GOLDEN_SIZE = (160, 120)
