"""Heightmap images: the pixels written by independent writers (raw PNM bytes by hand, imagecodecs
PNG, tifffile TIFF, OpenImageIO EXR) come back as height = sample x height_scale on the extent."""
from __future__ import annotations

import imagecodecs
import numpy as np
import OpenImageIO as oiio
import pytest
import tifffile

from ingest import images
from ingest.errors import IngestError

RNG = np.random.default_rng(7)
H16 = RNG.integers(0, 65535, size=(37, 53), dtype=np.uint16)
H8 = RNG.integers(0, 255, size=(37, 53), dtype=np.uint8)
EXTENT = (1000.0, 2000.0, 1530.0, 2370.0)  # 53 x 37 pixels of 10 m


def write_pgm16(path, a):
    path.write_bytes(b"P5\n%d %d\n65535\n" % (a.shape[1], a.shape[0]) + a.astype(">u2").tobytes())


def write_ppm8(path, a):
    rgb = np.repeat(a[:, :, None], 3, axis=2)
    path.write_bytes(b"P6\n%d %d\n255\n" % (a.shape[1], a.shape[0]) + rgb.tobytes())


def write_pgm_ascii(path, a):
    body = "\n".join(" ".join(str(v) for v in row) for row in a)
    path.write_text(f"P2\n# comment\n{a.shape[1]} {a.shape[0]}\n65535\n{body}\n")


def test_pgm16_binary(tmp_path):
    f = tmp_path / "h.pgm"
    write_pgm16(f, H16)
    g = images.read(f, extent=EXTENT, height_scale=0.01)
    np.testing.assert_array_equal(g.elevation, (H16.astype(np.float64) * 0.01).astype(np.float32))
    assert g.geotransform == (1000.0, 10.0, 0.0, 2370.0, 0.0, -10.0)
    assert g.crs.system == "local" and g.crs.units == "metre" and not g.pixel_is_point


def test_pgm16_ascii(tmp_path):
    f = tmp_path / "h.pgm"
    write_pgm_ascii(f, H16)
    np.testing.assert_array_equal(images.read(f, extent=EXTENT, height_scale=1.0).elevation, H16.astype(np.float32))


def test_ppm8_rgb_grey(tmp_path):
    f = tmp_path / "h.ppm"
    write_ppm8(f, H8)
    np.testing.assert_array_equal(images.read(f, extent=EXTENT, height_scale=2.0).elevation,
                                  H8.astype(np.float32) * 2)


def test_png16(tmp_path):
    f = tmp_path / "h.png"
    f.write_bytes(imagecodecs.png_encode(H16))
    np.testing.assert_array_equal(images.read(f, extent=EXTENT, height_scale=0.5).elevation,
                                  H16.astype(np.float32) * 0.5)


def test_png_alpha_zero_is_void(tmp_path):
    la = np.stack([H16, np.where(H16 % 7 == 0, 0, 65535).astype(np.uint16)], axis=2)
    f = tmp_path / "la.png"
    f.write_bytes(imagecodecs.png_encode(la))
    g = images.read(f, extent=EXTENT)
    np.testing.assert_array_equal(np.isnan(g.elevation), H16 % 7 == 0)


def test_float_tiff(tmp_path):
    a = RNG.normal(100, 30, size=(20, 30)).astype(np.float32)
    f = tmp_path / "h.tif"
    tifffile.imwrite(f, a)
    np.testing.assert_array_equal(images.read(f, extent=(0, 0, 30, 20)).elevation, a)


def test_exr(tmp_path):
    a = RNG.normal(100, 30, size=(20, 30)).astype(np.float32)
    f = tmp_path / "h.exr"
    out = oiio.ImageOutput.create(str(f))
    assert out.open(str(f), oiio.ImageSpec(30, 20, 1, "float"))
    assert out.write_image(a[:, :, None])  # (rows, cols, channels): a 2-D array is misread by the binding
    out.close()
    np.testing.assert_array_equal(images.read(f, extent=(0, 0, 30, 20)).elevation, a)


def test_geographic_extent_with_epsg(tmp_path):
    f = tmp_path / "h.pgm"
    write_pgm16(f, H16)
    g = images.read(f, extent=(-123.0, 37.0, -122.0, 38.0), height_scale=1, crs=4326)
    assert g.crs.system == "geographic" and g.crs.epsg == 4326 and g.crs.units == "degree"
    assert g.geotransform[1] == pytest.approx(1 / 53) and g.geotransform[5] == pytest.approx(-1 / 37)


def test_missing_extent_is_a_clear_error(tmp_path):
    f = tmp_path / "h.pgm"
    write_pgm16(f, H16)
    with pytest.raises(images.ImageError, match="needs an extent"):
        images.read(f)
    with pytest.raises(images.ImageError, match="east > west"):
        images.read(f, extent=(10, 0, 0, 10))


def test_not_an_image(tmp_path):
    f = tmp_path / "x.png"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(IngestError):
        images.read(f, extent=EXTENT)
