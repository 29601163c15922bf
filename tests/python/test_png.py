"""ingest.png: our PNG writer, read back by two independent decoders (OpenImageIO, Pillow)."""
from __future__ import annotations

import io

import numpy as np
import OpenImageIO as oiio
import pytest
from PIL import Image

from ingest import png
from ingest.tileset import TileSetError, read_png, write_png


def _oiio_read(path):
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    try:
        return inp.spec().nchannels, inp.read_image("uint8")
    finally:
        inp.close()


@pytest.mark.parametrize("shape", [(256, 256, 3), (256, 256, 4), (7, 5, 1), (3, 9, 2), (1, 1, 4), (40, 33)])
def test_png_round_trips_losslessly_through_oiio_and_pillow(tmp_path, shape):
    rng = np.random.default_rng(sum(shape))
    px = rng.integers(0, 256, size=shape, dtype=np.uint8)
    px[0, 0] = 0  # alpha 0 under colour would be lost by a premultiplying writer
    path = tmp_path / "t.png"
    write_png(path, px)
    want = px if px.ndim == 3 else px[..., None]
    nch, got = _oiio_read(path)
    assert nch == want.shape[2]
    np.testing.assert_array_equal(got.reshape(want.shape), want)
    np.testing.assert_array_equal(read_png(path), want)
    with Image.open(io.BytesIO(path.read_bytes())) as im:
        im.load()  # Pillow checks the CRCs and the zlib stream
        assert im.mode == {1: "L", 2: "LA", 3: "RGB", 4: "RGBA"}[want.shape[2]]
        np.testing.assert_array_equal(np.asarray(im).reshape(want.shape), want)


def test_up_filter_is_the_difference_to_the_row_above_modulo_256():
    px = np.array([[[10], [250]], [[5], [4]]], np.uint8)
    f = png.filter_up(px)
    np.testing.assert_array_equal(f, [[0, 10, 250], [2, 251, 10]])


def test_smooth_tiles_compress_and_isal_is_the_deflate():
    assert png.DEFLATE == "isal"  # the speed comes from it; pyproject lists it
    h = np.add.outer(np.arange(256), np.arange(256)).astype(np.uint8)
    data = png.encode_png(np.stack([h, h, h], -1))
    assert len(data) < 0.05 * 256 * 256 * 3


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 5), np.uint8), np.zeros((0, 4, 3), np.uint8)])
def test_bad_pixels_are_refused_with_the_offending_shape(tmp_path, bad):
    with pytest.raises(TileSetError, match=r"cannot write .*t\.png: PNG pixels must be .* got shape"):
        write_png(tmp_path / "t.png", bad)
    with pytest.raises(ValueError, match="float32"):
        png.encode_png(bad.astype(np.float32))


def test_strided_views_encode_like_their_contiguous_copies(tmp_path):
    """Tiles are cut from blocks and RGB from RGBA without copying: the bytes must not change."""
    block = np.random.default_rng(3).integers(0, 256, size=(64, 80, 4), dtype=np.uint8)
    view = block[16:48, 8:72, :3]
    assert not view.flags.c_contiguous
    assert png.encode_png(view) == png.encode_png(np.ascontiguousarray(view))
    write_png(tmp_path / "v.png", view)
    np.testing.assert_array_equal(read_png(tmp_path / "v.png"), view)
