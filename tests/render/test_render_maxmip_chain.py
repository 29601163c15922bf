"""The GPU reduction pass builds the height texture's max mips: level 0 the samples, each texel
above the max of its 2x2 children (at level 1 leaf cells, whose max the surface model gives)."""
from __future__ import annotations

import numpy as np
import pytest

from tests.render.render_cases import gl_context_or_skip, plateaus, smooth_with_holes, strip
from server.headless import egl
from server.headless import maxmip as M
from server.headless.gpu import renderer
from server.headless.scene import make_scene

pytestmark = pytest.mark.gl   # every test here draws through EGL

VOID = float(M.VOID_HEIGHT)


def cpu_chain(tex: np.ndarray, surface: str, cells, chain_size, levels, wrap=False) -> list[np.ndarray]:
    """The height texture's levels in numpy (texture order, VOID for holes and padding)."""
    h = np.where(np.isfinite(tex), tex, np.nan).astype(np.float64)
    rows, cols = h.shape
    cx, cy = cells
    if surface == "voxel":
        leaf = h[:cy, :cx]
    else:
        yy, xx = np.mgrid[0:cy, 0:cx]
        def at(dx, dy):
            x, y = xx + dx, yy + dy
            if wrap:
                x, y = x % cols, y % rows
            return h[y, x]
        c = np.stack([at(0, 0), at(1, 0), at(0, 1), at(1, 1)])
        leaf = np.where(np.isnan(c).any(axis=0), np.nan, np.nanmax(np.where(np.isnan(c), -np.inf, c), axis=0))
    px, py = chain_size
    samples = np.full((py, px), -np.inf)
    samples[:rows, :cols] = np.where(np.isnan(h), -np.inf, h)
    level = np.full((py, px), -np.inf)             # one max per leaf cell: what level 1 reduces
    level[:cy, :cx] = np.where(np.isnan(leaf), -np.inf, leaf)
    out = [level]
    for _ in range(levels):
        a = out[-1]
        if a.shape[0] > 1:
            a = np.maximum(a[0::2], a[1::2])
        if a.shape[1] > 1:
            a = np.maximum(a[:, 0::2], a[:, 1::2])
        out.append(a)
    out[0] = samples
    return [np.where(np.isinf(a), VOID, a).astype(np.float32) for a in out]


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("name,h", [("holes", smooth_with_holes(37, 23)), ("plateaus", plateaus(64)), ("strip", strip(97)),
                                    ("pow2_plus_1", smooth_with_holes(65, 33))])   # 64 + 1 samples: a 128 x 64 texture
def test_gpu_max_chain_matches_numpy(surface, name, h):
    gl_context_or_skip()
    cam = {"eye": [0, 0, 50], "target": [1, 1, 0]}
    scene = make_scene(h, cam, mode="maxmip", surface=surface)
    with egl.current():
        renderer()
        htex = M.upload_heights(scene)
        chain = M.build_maxmip(scene, htex)
        got = M.read_chain(scene, chain)
    want = cpu_chain(scene.heights, surface, scene.cells, scene.chain_size, scene.levels)
    assert len(got) == len(want) == scene.levels + 1
    for k, (g, w) in enumerate(zip(got, want)):
        assert g.shape == w.shape, (name, k)
        np.testing.assert_array_equal(g, w, err_msg=f"{name} {surface} level {k}")
    top = np.float32(np.nanmax(h)) if min(scene.cells) > 0 else np.float32(VOID)  # 1 x N bilinear: no cells
    assert got[-1].shape == (1, 1) and got[-1][0, 0] == top


def test_wrapped_bilinear_chain_uses_the_opposite_edge():
    gl_context_or_skip()
    h = np.zeros((8, 8), np.float32)
    h[0, 0] = 5.0          # north-west corner sample: texture row 7, column 0
    scene = make_scene(h, {"eye": [0, 0, 50], "target": [1, 1, 0]}, mode="maxmip", surface="bilinear", wrap=True)
    with egl.current():
        renderer()
        htex = M.upload_heights(scene)
        got = M.read_chain(scene, M.build_maxmip(scene, htex))
    want = cpu_chain(scene.heights, "bilinear", scene.cells, scene.chain_size, scene.levels, wrap=True)
    np.testing.assert_array_equal(got[1], want[1])
    # the cells touching sample (x, y) = (0, 7) are (0, 7), (7, 7), (0, 6) and (7, 6) (x wraps to 7):
    # level 1 nodes (x, y) = (0, 3) and (3, 3), i.e. [row 3, col 0] and [row 3, col 3]
    assert got[1][3, 0] == 5.0 and got[1][3, 3] == 5.0 and got[1][0, 0] == 0.0
