"""The budget-exhausted counter and the debug views read the same numbers as the dump."""
from __future__ import annotations

import numpy as np
import pytest

from tests.render import render_cases as rc
from server.headless import render as R
from server.headless.camera import parse_camera, pixel_rays, view_projection
from server.headless.scene_params import draw_box

pytestmark = pytest.mark.gl   # every test here draws through EGL

SIZE = (96, 72)


@pytest.mark.parametrize("mode", ["dda", "maxmip"])
def test_a_tiny_budget_is_counted_and_shown_red(mode):
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["grazing"]
    full = R.render(h, None, cam, mode=mode, surface="bilinear", size=SIZE)
    assert full.exhausted.sum() == 0
    short = R.render(h, None, cam, mode=mode, surface="bilinear", size=SIZE, max_steps=6, debug="exhausted")
    ex = short.exhausted
    assert 0 < ex.sum() < ex.size
    red = (short.image[..., 0] == 255) & (short.image[..., 1] == 0) & (short.image[..., 2] == 0)
    assert np.array_equal(red, ex)
    # a ray that ran out did a prefix of the full descent: never more fetches, and fewer where it stopped
    assert np.all(short.fetches <= full.fetches)
    assert np.all(short.fetches[ex] < full.fetches[ex])
    # and it never claims a hit the full descent does not make at the same place
    both = short.hit & full.hit
    assert not (short.hit & ~full.hit).any()
    np.testing.assert_array_equal(short.t[both], full.t[both])


def test_classic_fixed_iteration_count_runs_out_on_long_rays():
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    cam = rc.cameras_for(h)["grazing"]
    r = R.render(h, None, cam, mode="classic", surface="voxel", size=SIZE, classic_steps=8)
    full = R.render(h, None, cam, mode="classic", surface="voxel", size=SIZE)
    assert r.exhausted.any() and not full.exhausted.any()
    # 8 samples are a prefix of the full march: fewer fetches where it ran out, never more elsewhere
    assert np.all(r.fetches <= full.fetches)
    assert np.all(r.fetches[r.exhausted] < full.fetches[r.exhausted])


def test_heat_map_grows_with_fetches_and_normals_view_shows_normals():
    rc.gl_context_or_skip()
    h = rc.spikes()
    cam = rc.cameras_for(h)["grazing"]
    r = R.render(h, None, cam, mode="dda", surface="voxel", size=SIZE, debug="heat", heat_max=200.0)
    drawn = r.drawn
    red = r.image[..., 0][drawn].astype(float)
    f = r.fetches[drawn].astype(float)
    assert np.corrcoef(red, np.minimum(f, 200 / 1.5))[0, 1] > 0.95
    n = R.render(rc.plateaus(), None, rc.cameras_for(rc.plateaus())["ortho"], mode="maxmip", surface="voxel",
                 size=SIZE, debug="normals")
    top = n.hit & (np.abs(n.position[..., 2] - np.round(n.position[..., 2])) < 1e-9)
    # flat plateau tops at whole heights: normal (0, 0, 1) -> colour (128, 128, 255)
    px = n.image[top][:, :3].astype(int)
    assert px.size and np.all(np.abs(px - [128, 128, 255]) <= 1)


def test_numpy_rays_for_uncovered_pixels_equal_the_shader_rays():
    rc.gl_context_or_skip()
    h = rc.walls()
    for name, cam in rc.cameras_for(h).items():
        r = R.render(h, None, cam, mode="maxmip", surface="voxel", size=SIZE)
        c = parse_camera(cam)
        vp = view_projection(c, SIZE, *draw_box(r.scene.box_min, r.scene.box_max))
        o, d = pixel_rays(c, np.linalg.inv(vp), SIZE)
        assert r.drawn.any()
        np.testing.assert_allclose(d[r.drawn], r.direction[r.drawn], atol=1e-5, err_msg=name)
        np.testing.assert_allclose(o[r.drawn], r.origin[r.drawn], atol=1e-3, err_msg=name)


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_north_up_input_row_0_is_the_northern_edge(surface):
    """Heightfield y grows north: the input's first row (north) sits at the box's largest y."""
    rc.gl_context_or_skip()
    h = np.zeros((16, 16), np.float32)
    h[0:2, 0:2] = 9.0                     # north-west corner of a north-up grid
    cam = {"projection": "orthographic", "eye": [8.0, 8.0, 50.0], "target": [8.0, 8.0001, 0.0],
           "up": [0, 1, 0], "ortho_height": 20.0}
    r = R.render(h, None, cam, mode="maxmip", surface=surface, size=(64, 64))
    tall = r.hit & (r.position[..., 2] > 8.5)
    assert tall.any()
    xy = r.position[tall][:, :2]
    assert xy[:, 0].max() <= 2.0 + 1e-4 and xy[:, 1].min() >= 16 - 2 - 1 - 1e-4, xy
    # and it is drawn at the top-left of an image whose up is +y (north)
    rows, cols = np.nonzero(tall)
    assert rows.mean() < 32 and cols.mean() < 32


@pytest.mark.parametrize("surface", ["voxel", "bilinear"])
def test_colour_texture_is_read_at_the_hit(surface):
    rc.gl_context_or_skip()
    h = np.full((16, 16), 2.0, np.float32)
    colour = np.zeros((16, 16, 4), np.uint8)
    colour[..., 3] = 255
    colour[:, :8, 0] = 255          # west half red
    colour[:, 8:, 2] = 255          # east half blue
    cam = {"projection": "orthographic", "eye": [8.0, 8.0, 40.0], "target": [8.0, 8.0001, 0.0],
           "up": [0, 1, 0], "ortho_height": 18.0, "light": {"kind": "sun", "direction": [0, 0, 1], "ambient": 1.0}}
    r = R.render(h, colour, cam, mode="maxmip", surface=surface, size=(48, 48))
    x = r.position[..., 0]
    west = r.hit & (x < 6.5)
    east = r.hit & (x > 9.5)
    assert west.sum() > 50 and east.sum() > 50
    assert np.all(r.image[west][:, 0] > 200) and np.all(r.image[west][:, 2] < 30)
    assert np.all(r.image[east][:, 2] > 200) and np.all(r.image[east][:, 0] < 30)


def test_frag_depth_is_the_depth_of_the_hit():
    """Draw over a depth buffer cleared to D with GL_LESS: exactly the pixels whose hit (or water
    surface) projects nearer than D survive, as computed in numpy from the dumped positions."""
    rc.gl_context_or_skip()
    h = rc.smooth_with_holes()
    level = float(np.nanpercentile(h, 30))
    cam = dict(rc.cameras_for(h)["perspective"], water={"level": level})
    full = R.render(h, None, cam, mode="maxmip", surface="bilinear", size=SIZE)
    c = parse_camera(cam)
    vp = view_projection(c, SIZE, *draw_box(full.scene.box_min, full.scene.box_max))
    t_w = (level - full.origin[..., 2]) / full.direction[..., 2]
    p = np.where(full.water[..., None], full.origin + full.direction * t_w[..., None], full.position)
    clip = np.concatenate([p, np.ones(p.shape[:2] + (1,))], axis=-1) @ vp.T
    depth = np.where(full.hit | full.water, clip[..., 2] / clip[..., 3] * 0.5 + 0.5, 1.0)
    d = float(np.median(depth[full.hit]))
    probe = R.render(h, None, cam, mode="maxmip", surface="bilinear", size=SIZE, depth_probe=d)
    expect = full.drawn & (depth < d)
    margin = np.abs(depth - d) > 1e-6          # 24-bit depth: skip pixels within its resolution
    assert 0.2 < expect.sum() / (full.hit | full.water).sum() < 0.8
    assert np.array_equal(probe.drawn[margin], expect[margin])
