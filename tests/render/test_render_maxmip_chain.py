"""The GPU reduction pass builds every page's max chain of an array's one-level cut (render.render's
pages, array_cut): level k of a page the max of its 2^k x 2^k leaf cells (voxel: the samples;
bilinear: each cell's four samples, the east / north ones from the neighbouring page, or the
page's own clamped edge), computed here from the array alone in numpy."""
from __future__ import annotations

import numpy as np
import pytest

from tests.render.render_cases import fractal, gl_context_or_skip, plateaus, smooth_with_holes, strip
from server.headless import stream_render as S
from server.headless.array_cut import array_cut

pytestmark = pytest.mark.gl   # every test here draws through EGL

VOID = np.float32(S.VOID)


def numpy_chains(h: np.ndarray, surface: str, T: int = 256, wrap: bool = False) -> dict[tuple[int, int], list[np.ndarray]]:
    """(tile x, tile y) -> levels 1..log2 T of its page, from the north-up array ``h`` alone: the
    pages' mosaic is the array edge-padded to whole pages (row 0 = south here), one clamped
    sample more east and north for the bilinear cells of the last page column / row (wrap: the
    samples of the opposite edge)."""
    rows, cols = h.shape
    nx, ny = -(-cols // T), -(-rows // T)
    m = np.pad(h, ((0, ny * T - rows), (0, nx * T - cols)), mode="edge")[::-1]   # row 0 = south
    m = np.where(np.isfinite(m), m, VOID).astype(np.float32)
    if surface == "bilinear":
        e = np.pad(m, ((0, 1), (0, 1)), mode="wrap" if wrap else "edge")
        leaf = np.maximum(np.maximum(e[:-1, :-1], e[1:, :-1]), np.maximum(e[:-1, 1:], e[1:, 1:]))
    else:
        leaf = m
    out = {}
    for ty in range(ny):
        for tx in range(nx):
            # tile y counts from the north; the mosaic's rows from the south
            r0 = (ny - 1 - ty) * T
            a = leaf[r0:r0 + T, tx * T:(tx + 1) * T]
            lv = []
            while a.shape[0] > 1:
                a = a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2).max(axis=(1, 3))
                lv.append(a)
            out[(tx, ty)] = lv
    return out


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("name,h", [("holes", smooth_with_holes(37, 23)), ("plateaus", plateaus(64)), ("strip", strip(97)),
                                    ("two_pages", smooth_with_holes(300, 40)),       # a page border inside the array
                                    ("four_pages", smooth_with_holes(257, 260))])    # one sample past a page, both axes
def test_gpu_page_chains_match_numpy(surface, name, h):
    gl_context_or_skip()
    cut = array_cut(h, None, surface)
    probe: list = []
    S.render_cut(cut, {"eye": [0, 0, 50], "target": [1, 1, 0]}, size=(8, 8), chain_probe=probe)
    want = numpy_chains(h, surface)
    assert len(probe) == len(cut.drawn) == len(want)
    for (z, x, y), got in zip(cut.drawn, probe):
        w = want[(x, y)]
        assert len(got) == len(w) == 8
        for k, (g, e) in enumerate(zip(got, w), start=1):
            np.testing.assert_array_equal(g, e, err_msg=f"{name} {surface} page {x},{y} level {k}")
    tops = max(float(g[-1][0, 0]) for g in probe)
    assert tops == np.float32(np.nanmax(h))


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
@pytest.mark.parametrize("name,h", [("corner", np.where(np.arange(64).reshape(8, 8) == 0, 5.0, 0.0).astype(np.float32)),
                                    ("fractal", fractal(64)), ("two_pages", fractal(128)[:64])])
def test_wrapped_chains_use_the_opposite_edge(surface, name, h):
    """A tileable map's pages are min(256, rows, cols) a side and fill the window; a bilinear cell of
    the east / north edge joins the samples of the west / south edge (the page at the opposite edge)."""
    gl_context_or_skip()
    cut = array_cut(h, None, surface, wrap=True)
    T = cut.pyramid.tile_size
    assert T == min(h.shape)
    probe: list = []
    S.render_cut(cut, {"eye": [0, 0, 50], "target": [1, 1, 0]}, size=(8, 8), chain_probe=probe)
    want = numpy_chains(h, surface, T, wrap=True)
    for (z, x, y), got in zip(cut.drawn, probe):
        for k, (g, e) in enumerate(zip(got, want[(x, y)]), start=1):
            np.testing.assert_array_equal(g, e, err_msg=f"{name} {surface} page {x},{y} level {k}")
    if name == "corner" and surface == "bilinear":
        # sample (x, y) = (0, 7) (the north-west corner) is in cells (0, 7), (7, 7), (0, 6), (7, 6):
        # level 1 nodes [row 3, col 0] and [row 3, col 3]
        assert probe[0][0][3, 0] == 5.0 and probe[0][0][3, 3] == 5.0 and probe[0][0][0, 0] == 0.0
