"""The sample data sets: made through run_ingest, idempotent, the fractal tileable and laid on the
tile grid, Jacksboro georeferenced like GDAL's USGS DEM of the same grid."""
from __future__ import annotations

import numpy as np
import pytest

from ingest.fractal import spectral_terrain
from ingest.pipeline import run_ingest
from ingest.samples import fractal_grid, jacksboro_grid, write_samples
from ingest.tileset import TileSet
from ingest.usgsdem import read


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    return root, write_samples(root)


def test_write_samples_makes_both_and_is_idempotent(samples):
    root, made = samples
    assert sorted(made) == ["fractal", "jacksboro"]
    stamps = {n: (p / "metadata.json").stat().st_mtime_ns for n, p in made.items()}
    again = write_samples(root)
    assert again == made
    assert {n: (p / "metadata.json").stat().st_mtime_ns for n, p in again.items()} == stamps
    for p in made.values():
        ts = TileSet(p)
        assert ts.metadata["sample"] is True and ts.tilejson["encoding"] == "terrarium"


def test_fractal_is_periodic():
    h = spectral_terrain(256, seed=3).astype(np.float64)
    inner = np.abs(np.diff(h, axis=1)).mean()
    seam = np.abs(h[:, 0] - h[:, -1]).mean()
    assert seam < 2 * inner  # the wrap seam is an ordinary step
    shifted = np.roll(h, 128, axis=1)  # a non-periodic field would show its seam in the middle
    assert np.abs(np.diff(shifted, axis=1)).max() <= np.abs(np.diff(h, axis=1)).max() * 1.01 + 1e-9
    assert np.array_equal(spectral_terrain(64, seed=9), spectral_terrain(64, seed=9))


def test_fractal_set_is_the_fractal_on_the_tile_grid_and_wraps(samples):
    ts = TileSet(samples[1]["fractal"])
    assert ts.tilejson["wrap"] is True and ts.metadata["wrap"] is True
    assert (ts.minzoom, ts.maxzoom) == (10, 12)
    assert ts.tile_range(12) == (2048, 2044, 2051, 2047)  # exactly 4 x 4 tiles, no neighbours
    h, _, _ = ts.mosaic(12)
    g = fractal_grid()
    assert np.abs(h - g.elevation).max() <= 1 / 512 + 1e-4  # Terrarium rounding only


def test_jacksboro_sample_matches_the_gdal_written_dem(samples, usgsdem_dir, tmp_path):
    ours = TileSet(samples[1]["jacksboro"])
    gdal = TileSet(run_ingest([read(usgsdem_dir / "jacksboro_geo.dem").to_grid()], tmp_path / "g",
                              executor="threads:2"))
    assert ours.tilejson["bounds"] == pytest.approx(gdal.tilejson["bounds"], abs=1e-9)
    assert (ours.minzoom, ours.maxzoom) == (gdal.minzoom, gdal.maxzoom)
    a, _, _ = ours.mosaic(ours.maxzoom)
    b, _, _ = gdal.mosaic(gdal.maxzoom)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b)) == 0.0
    assert jacksboro_grid().elevation.shape == (344, 403)


def test_fractal_colour_tiles_wrap(samples):
    """The colour mosaic's opposite edges continue as its interior does (wrapped hillshade)."""
    _, c, _ = TileSet(samples[1]["fractal"]).mosaic(12)
    rgb = c[..., :3].astype(float)
    inner = np.abs(np.diff(rgb, axis=1)).mean()
    seam = np.abs(rgb[:, 0] - rgb[:, -1]).mean()
    assert seam < 2 * inner
