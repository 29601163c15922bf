"""Dispatch by content: sniff() on the first bytes and open_grid() on any supported file."""
from __future__ import annotations

import subprocess
import shutil
import zipfile

import imagecodecs
import numpy as np
import pytest
import tifffile

from tests.helpers import require
from ingest import sources, usgsdem
from ingest.errors import UnsupportedInputError
from ingest.usgsdem import DemFormatError


def head(path, n=4096) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


DEMS = ["022gdeme_truncated", "114p01_0100_deme_truncated.dem", "39079G6_truncated.dem", "4619old_truncated.dem",
        "San_Fran_North.dem", "San_Fran_North_unblocked.dem", "fema06-140cm_2995441b_truncated.dem",
        "jacksboro_geo.dem", "record_1025_crlf.dem", "record_1025_ending_with_linefeed.dem",
        "usgsdem_with_spaces_after_byte_864.dem"]


@pytest.mark.parametrize("name", DEMS)
def test_every_real_dem_sniffs_as_usgsdem(usgsdem_dir, name):
    assert sources.sniff(head(usgsdem_dir / name)) == "usgsdem"


def test_png_renamed_dem_is_an_image(tmp_path):
    f = tmp_path / "fake.dem"
    a = np.arange(12, dtype=np.uint16).reshape(3, 4)
    f.write_bytes(imagecodecs.png_encode(a))
    assert sources.sniff(head(f)) == "image"
    g = sources.open_grid(f, extent=(0, 0, 4, 3))
    np.testing.assert_array_equal(g.elevation, a.astype(np.float32))


def test_random_bytes_and_zips_are_none(tmp_path):
    rng = np.random.default_rng(1)
    for _ in range(20):
        assert sources.sniff(rng.bytes(4096)) is None
    z = tmp_path / "a.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("San_Fran_North.dem", b" " * 2000)
    assert sources.sniff(head(z)) is None
    with pytest.raises(UnsupportedInputError):
        sources.open_grid(z)
    assert sources.sniff(b"") is None


def test_text_that_is_not_a_dem_is_none():
    assert sources.sniff(b"hello world\n" * 300) is None


def test_open_grid_dispatches_dem_by_content(usgsdem_dir, tmp_path):
    f = tmp_path / "quad.png"  # a DEM with a misleading name
    shutil.copy(usgsdem_dir / "San_Fran_North.dem", f)
    g = sources.open_grid(f)
    ref = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    np.testing.assert_array_equal(g.elevation, ref.elevation)
    assert g.crs.epsg == 26710 and g.geotransform == ref.geotransform


@pytest.mark.gdal
def test_open_grid_geotiff_and_plain_tiff(usgsdem_dir, tmp_path):
    require(shutil.which("gdal_translate") is not None, "gdal-bin")
    tif = tmp_path / "sf.bin"
    subprocess.run(["gdal_translate", "-q", "-of", "GTiff", str(usgsdem_dir / "San_Fran_North.dem"), str(tif)], check=True)
    assert sources.sniff(head(tif)) == "geotiff"
    assert sources.open_grid(tif).crs.epsg == 26710
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, np.ones((3, 4), dtype=np.uint16))
    assert sources.sniff(head(plain)) == "image"
    assert sources.open_grid(plain, extent=(0, 0, 4, 3), height_scale=2).elevation.max() == 2.0


def test_large_geotiff_whose_geokeys_lie_past_the_head_is_still_a_geotiff(tmp_path):
    """3DEP-sized files keep their tag values (strip offsets, GeoKeys) beyond the sniffed head."""
    require(shutil.which("gdal_create") is not None, "gdal-bin")
    tif, plain = tmp_path / "big.tif", tmp_path / "big_plain.tif"
    subprocess.run(["gdal_create", "-q", "-outsize", "3612", "3612", "-ot", "Float32", "-burn", "100",
                    "-co", "COMPRESS=LZW", "-a_srs", "EPSG:4269", "-a_ullr", "-123", "38", "-122", "37", str(tif)],
                   check=True)
    with tifffile.TiffFile(tif) as tf:  # the premise: the GeoKey directory's values are past 4096 bytes
        assert tf.pages[0].tags[34735].valueoffset > 4096
    assert sources.sniff(head(tif)) == "geotiff"
    g = sources.open_grid(tif)
    assert g.crs.epsg == 4269 and g.shape == (3612, 3612)
    # the same size without GeoTIFF keys: not decidable from the head, a heightmap image on the whole file
    tifffile.imwrite(plain, np.zeros((3612, 3612), dtype=np.uint16), rowsperstrip=1)
    with pytest.raises(sources.IngestError, match="needs an extent"):
        sources.open_grid(plain)


def test_open_grid_refuses_oversized_dem_by_the_sources_limit(usgsdem_dir, monkeypatch):
    monkeypatch.setattr(sources, "max_posts", 100)
    with pytest.raises(DemFormatError, match="exceeds the limit of 100"):
        sources.open_grid(usgsdem_dir / "San_Fran_North.dem")


def test_default_limit_is_the_contract_value():
    assert sources.max_posts == 400_000_000 and usgsdem.max_posts == 400_000_000


def test_dem_with_latin1_name_still_sniffs(usgsdem_dir):
    data = bytearray(head(usgsdem_dir / "San_Fran_North.dem"))
    data[0:8] = "MONTRÉAL".encode("latin-1")
    assert sources.sniff(bytes(data)) == "usgsdem"
    data[20] = 0  # a NUL byte is not text
    assert sources.sniff(bytes(data)) is None
