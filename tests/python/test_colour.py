"""Colour ramps and hillshade: documented stops, voids transparent, Horn hillshade vs gdaldem."""
from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from ingest.fractal import spectral_terrain
from ingest.reproject import warp_tile
from ingest.tiles import tile_for_lonlat
from ingest.usgsdem import read
from tests.helpers import require
from ingest import colour as C


def test_ramp_ends_are_its_first_and_last_stops():
    h = np.array([[10.0, 110.0]], np.float32)
    for name, stops in C.RAMPS.items():
        rgb = C.apply_ramp(h, name, 10.0, 110.0)
        np.testing.assert_allclose(rgb[0, 0], stops[0][1])
        np.testing.assert_allclose(rgb[0, 1], stops[-1][1])


def test_terrain_ramp_is_blue_below_sea_level():
    rgb = C.apply_ramp(np.array([[-50.0, 10.0]]), "terrain", -100.0, 500.0)
    r, g, b = rgb[0, 0]
    assert b > r and b > g
    r, g, b = rgb[0, 1]
    assert g >= b


def test_unknown_ramp_names_the_choices():
    with pytest.raises(C.ColourError, match="'nope'.*terrain"):
        C.check_ramp("nope")


def test_colour_tile_voids_are_transparent():
    h = np.array([[np.nan, 5.0]], np.float32)
    c = C.colour_tile(h, "grey", 0.0, 10.0)
    assert c.dtype == np.uint8 and c.shape == (1, 2, 4)
    assert c[0, 0, 3] == 0 and c[0, 1, 3] == 255
    assert tuple(c[0, 1, :3]) == (128, 128, 128)


def test_hillshade_flat_is_sin_altitude_and_faces_the_sun():
    flat = np.zeros((8, 8))
    np.testing.assert_allclose(C.hillshade(flat, 10.0, 10.0), np.sin(np.radians(45)))
    y, x = np.mgrid[0:16, 0:16].astype(float)
    # Rising to the south-east: the slope faces north-west, towards the 315-degree sun.
    facing = C.hillshade(x * 5 + y * 5, 10.0, 10.0)
    away = C.hillshade(-(x * 5 + y * 5), 10.0, 10.0)
    assert facing[8, 8] > np.sin(np.radians(45)) > away[8, 8]


@pytest.mark.gdal
def test_hillshade_matches_gdaldem(tmp_path):
    require(shutil.which("gdaldem") is not None and shutil.which("gdal_translate") is not None,
            "gdaldem (Debian gdal-bin) not installed")
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:64, 0:64].astype(float)
    h = (200 * np.sin(xx / 9) * np.cos(yy / 7) + rng.normal(0, 3, xx.shape)).astype(np.float32)
    src = tmp_path / "h.bin"
    h.tofile(src)
    (tmp_path / "h.hdr").write_text("ENVI\nsamples = 64\nlines = 64\nbands = 1\nheader offset = 0\n"
                                    "data type = 4\ninterleave = bsq\nbyte order = 0\n"
                                    "map info = {UTM, 1, 1, 500000, 4000000, 30, 30, 10, North, WGS-84}\n")
    subprocess.run(["gdaldem", "hillshade", "-q", "-compute_edges", "-of", "ENVI", "-z", "1",
                    str(src), str(tmp_path / "hs.bin")], check=True)
    # gdaldem writes Byte 1..255: 1 + 254 * shade.
    gd = np.fromfile(tmp_path / "hs.bin", dtype=np.uint8).reshape(64, 64).astype(float)
    ours = 1 + 254 * C.hillshade(h, 30.0, 30.0)
    inner = (slice(1, -1), slice(1, -1))
    assert np.abs(gd[inner] - ours[inner]).max() <= 1.0


def test_terrain_ramp_paints_sea_level_water_when_the_data_reaches_it():
    rgb = C.apply_ramp(np.array([[0.0, 0.5, 300.0]], np.float32), "terrain", 0.0, 300.0)
    assert tuple(rgb[0, 0]) == C.SEA[-1][1]  # 0 m: shallow water
    assert rgb[0, 1, 1] > rgb[0, 1, 2]  # just above: land green
    above = C.apply_ramp(np.array([[10.0]], np.float32), "terrain", 10.0, 300.0)
    np.testing.assert_allclose(above[0, 0], C.RAMPS["terrain"][0][1])  # no sea in the data


def test_wrapped_hillshade_is_periodic():
    h = spectral_terrain(64, seed=2)
    a = C.hillshade(h, 30.0, 30.0, wrap=True)
    b = C.hillshade(np.roll(h, (17, 29), axis=(0, 1)), 30.0, 30.0, wrap=True)
    np.testing.assert_allclose(np.roll(a, (17, 29), axis=(0, 1)), b, atol=1e-6)
    assert not np.allclose(C.hillshade(h, 30.0, 30.0)[0], a[0])  # edges differ without wrap


@pytest.mark.parametrize("wrap,shade", [(False, True), (True, True), (False, False)])
def test_fused_shaded_colour_equals_the_numpy_ramp_and_hillshade(usgsdem_dir, wrap, shade):
    """The C++ one-pass colour (what ingest writes) against the numpy reference (which is held to
    gdaldem above): a warped block of San Francisco North with its void collar, per-row dx."""
    g = read(usgsdem_dir / "San_Fran_North.dem").to_grid()
    t = tile_for_lonlat(-122.52, 37.875, 13)  # the north-west corner: collar voids and sea
    h = np.block([[warp_tile([g], 13, t.x + i, t.y + j) for i in (0, 1)] for j in (0, 1)])
    assert np.isnan(h).any() and np.isfinite(h).sum() > 10_000
    dx = np.linspace(13.1, 12.9, h.shape[0]).astype(np.float32)
    lo, hi = float(np.nanmin(h)), float(np.nanmax(h))
    ref = C.colour_tile(h, "terrain", lo, hi, shade=C.hillshade(h, dx, 13.0, wrap=wrap) if shade else None,
                        strength=0.6)
    got = C.shaded_colour_tile(h, "terrain", lo, hi, dx, 13.0, strength=0.6, shade=shade, wrap=wrap)
    assert got.shape == ref.shape and got.dtype == np.uint8
    np.testing.assert_array_equal(got[..., 3], ref[..., 3])
    diff = np.abs(got.astype(int) - ref.astype(int))
    assert diff.max() <= 1 and (diff == 0).mean() > 0.999, (diff.max(), (diff == 0).mean())
    if not shade:
        np.testing.assert_array_equal(got, ref)
