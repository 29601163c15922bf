"""CAMERA.json validation and INPUT loading (texel heights from metres and ground spacing)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Geod, Transformer

from server.headless.camera import CameraError, parse_camera
from server.headless.errors import RenderError
from server.headless.inputs import grid_spacing_metres, load_input
from ingest.crs import SourceCRS
from ingest.grid import Grid
from ingest.sources import open_grid
from server.headless.scene import make_scene
from ingest.samples import write_samples


@pytest.mark.parametrize("spec,field", [
    ({"projection": "fisheye", "eye": [0, 0, 1], "target": [1, 0, 0]}, "fisheye"),
    ({"eye": [0, 0, 1]}, "camera.target"),
    ({"eye": [0, 0, 1], "target": [0, 0, 1]}, "equals"),
    ({"eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 0, 1]}, "parallel"),
    ({"eye": [0, 0, "x"], "target": [1, 0, 0]}, "camera.eye"),
    ({"eye": [0, 0, 1], "target": [1, 0, 0], "fovy_deg": 190}, "190"),
    ({"projection": "orthographic", "eye": [0, 0, 1], "target": [1, 0, 0], "ortho_height": -2}, "-2"),
])
def test_bad_camera_names_the_field_and_value(spec, field):
    with pytest.raises((CameraError, ValueError), match=field):
        parse_camera(spec)


def test_bad_scene_arguments_name_the_value():
    h = np.zeros((4, 4), np.float32)
    cam = {"eye": [0, 0, 5], "target": [1, 1, 0]}
    with pytest.raises(RenderError, match="'raymarch'"):
        make_scene(h, cam, mode="raymarch", surface="voxel")
    with pytest.raises(RenderError, match="6 x 4"):
        make_scene(np.zeros((4, 6), np.float32), cam, mode="dda", surface="voxel", wrap=True)
    with pytest.raises(RenderError, match="'moon'"):
        make_scene(h, dict(cam, light={"kind": "moon"}), mode="dda", surface="voxel")


def test_npy_input_is_scaled_by_exaggeration_over_spacing(tmp_path):
    m = np.arange(12, dtype=np.float32).reshape(3, 4) * 10
    np.save(tmp_path / "m.npy", m)
    h, colour, info = load_input(tmp_path / "m.npy", spacing=5.0, exaggeration=3.0)
    np.testing.assert_allclose(h, m * 3.0 / 5.0)
    assert colour is None and info["metres_per_texel"] == 5.0


def test_geographic_dem_posts_are_sized_in_metres(usgsdem_dir):
    h, _, info = load_input(usgsdem_dir / "jacksboro_geo.dem")
    # 3 arc-seconds at 36.6 N: 92.7 m north-south, 74.4 m east-west; the renderer uses the mean
    want = 0.5 * (3 / 3600 * math.pi / 180 * 6371008.8) * (1 + math.cos(math.radians(36.59)))
    assert abs(info["metres_per_texel"] - want) < 0.5
    gdal = np.load(usgsdem_dir / "reference" / "jacksboro_geo.dem.npy")
    np.testing.assert_allclose(h, gdal / info["metres_per_texel"], rtol=1e-5)


def _geodesic_post_metres(crs_epsg: int, x: float, y: float, sx: float, sy: float) -> tuple[float, float]:
    """(east-west, north-south) WGS84 geodesic metres of one post centred on (x, y) in EPSG:crs_epsg."""

    to_ll = Transformer.from_crs(crs_epsg, 4326, always_xy=True)
    geod = Geod(ellps="WGS84")
    (w, e), (ly, _) = to_ll.transform([x - sx / 2, x + sx / 2], [y, y])
    (lx, _), (s_, n) = to_ll.transform([x, x], [y - sy / 2, y + sy / 2])
    return geod.inv(w, ly, e, ly)[2], geod.inv(lx, s_, lx, n)[2]


def test_a_grids_post_size_is_the_mean_of_its_geodesic_sides(usgsdem_dir):
    """Ground metres per post (ingest.pyramid.spacing_metres per axis, then the mean) against
    pyproj's WGS84 geodesic lengths of one post: a geographic DEM and a Web Mercator grid at 60 N,
    whose 100 m posts are 50 m on the ground (the Mercator scale factor)."""

    geo = open_grid(usgsdem_dir / "jacksboro_geo.dem")
    gt, (rows, cols) = geo.geotransform, geo.shape
    ew, ns = _geodesic_post_metres(4326, gt[0] + gt[1] * cols / 2, gt[3] + gt[5] * rows / 2, *geo.spacing)
    assert ew < ns   # 3 arc-seconds at 36.6 N: the east-west side is the shorter
    assert grid_spacing_metres(geo) == pytest.approx(0.5 * (ew + ns), rel=2e-3)

    y60 = 6378137.0 * math.log(math.tan(math.pi / 4 + math.radians(60.0) / 2))
    merc = Grid(np.zeros((10, 10), np.float32), (1.0e6, 100.0, 0.0, y60 + 500.0, 0.0, -100.0),
                SourceCRS(system="webmercator", units="metre", epsg=3857))
    ew, ns = _geodesic_post_metres(3857, 1.0e6 + 500.0, y60, 100.0, 100.0)
    assert ew == pytest.approx(50.0, rel=5e-3)
    assert grid_spacing_metres(merc) == pytest.approx(0.5 * (ew + ns), rel=5e-3)


def test_missing_input_is_an_error(tmp_path):
    with pytest.raises(RenderError, match="neither"):
        load_input(tmp_path / "nothing_here")


@pytest.mark.slow
def test_tileable_sample_tile_set_is_rendered_wrapped(tmp_path):
    sets = write_samples(tmp_path)
    h, colour, info = load_input(sets["fractal"])
    assert info["kind"] == "tileset" and info["wrap"] is True
    assert colour is not None and colour.shape[:2] == h.shape
    _, _, info_j = load_input(sets["jacksboro"])
    assert info_j["wrap"] is False
