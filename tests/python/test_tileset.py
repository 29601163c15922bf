"""Tile set folder: PNG round trips through OpenImageIO with unassociated alpha, TileJSON 3.0.0,
staging + rename, mosaic()."""
from __future__ import annotations

import json

import numpy as np
import OpenImageIO as oiio
import pytest

from ingest import tileset as TS
from ingest.tiles import decode_terrarium, encode_terrarium, tile_bounds, tile_bounds_lonlat


def test_rgba_png_keeps_colour_under_zero_alpha(tmp_path):
    px = np.zeros((4, 4, 4), np.uint8)
    px[..., 0] = 77
    px[..., 3] = 0
    px[0, 0] = (1, 2, 3, 255)
    TS.write_png(tmp_path / "a.png", px)
    np.testing.assert_array_equal(TS.read_png(tmp_path / "a.png"), px)
    # A plain OIIO read premultiplies (zeroes RGB under alpha 0): the reason read_png asks for
    # unassociated alpha.
    inp = oiio.ImageInput.open(str(tmp_path / "a.png"))
    plain = inp.read_image("uint8")
    inp.close()
    assert plain[1, 1, 0] == 0


def test_height_tile_png_round_trip_is_lossless(tmp_path):
    rng = np.random.default_rng(1)
    h = rng.uniform(-100, 4000, (256, 256)).astype(np.float32)
    h[10:20, 30:40] = np.nan
    rgba = encode_terrarium(h)
    p = TS.write_tile(tmp_path, "height", 3, 1, 2, rgba)
    assert p == tmp_path / "height" / "3" / "1" / "2.png"
    back = decode_terrarium(TS.read_png(p))
    np.testing.assert_array_equal(np.isnan(back), np.isnan(h))
    assert np.nanmax(np.abs(back - h)) <= 1 / 512 + 1e-3


def test_tilejson_is_3_0_0_with_relative_templates():
    tj = TS.make_tilejson("x", (-1.0, 2.0, 3.0, 4.0), 5, 9)
    assert tj["tilejson"] == "3.0.0" and tj["encoding"] == "terrarium"
    assert tj["tiles"] == ["height/{z}/{x}/{y}.png"] and tj["color_tiles"] == ["color/{z}/{x}/{y}.png"]
    assert tj["bounds"] == [-1.0, 2.0, 3.0, 4.0] and tj["center"][:2] == [1.0, 3.0]
    assert 5 <= tj["center"][2] <= 9 and tj["minzoom"] == 5 and tj["maxzoom"] == 9


def test_staging_renames_only_when_complete(tmp_path):
    out = tmp_path / "set"
    with pytest.raises(RuntimeError):
        with TS.staging(out) as st:
            (st / "half").write_text("x")
            raise RuntimeError("crash")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with TS.staging(out) as st:
        (st / "v").write_text("1")
    assert (out / "v").read_text() == "1"
    with pytest.raises(RuntimeError):
        with TS.staging(out) as st:
            (st / "v").write_text("2")
            raise RuntimeError("crash")
    assert (out / "v").read_text() == "1"  # the old set survives a failed replacement
    with TS.staging(out) as st:
        (st / "v").write_text("3")
    assert (out / "v").read_text() == "3" and sorted(p.name for p in tmp_path.iterdir()) == ["set"]


def _write_set(root, z=4):
    b = tile_bounds_lonlat(z, 5, 6)
    b2 = tile_bounds_lonlat(z, 6, 6)
    bounds = (b.xmin, b.ymin, b2.xmax, b.ymax)
    TS.write_json(root / "tilejson.json", TS.make_tilejson("t", bounds, z, z))
    TS.write_json(root / "metadata.json", {"name": "t"})
    h = np.full((256, 256), 100.0, np.float32)
    h[0, 0] = np.nan
    TS.write_tile(root, "height", z, 5, 6, encode_terrarium(h))
    c = np.zeros((256, 256, 4), np.uint8)
    c[..., 1] = 200
    c[..., 3] = 255
    TS.write_tile(root, "color", z, 5, 6, c)
    return bounds


def test_mosaic_assembles_tiles_and_reports_mercator_bounds(tmp_path):
    _write_set(tmp_path)
    ts = TS.TileSet(tmp_path)
    assert (ts.minzoom, ts.maxzoom) == (4, 4) and ts.metadata["name"] == "t"
    h, c, mb = ts.mosaic(4)
    assert h.shape == (256, 512) and c.shape == (256, 512, 4)
    assert np.isnan(h[0, 0]) and h[5, 5] == 100.0 and np.isnan(h[:, 256:]).all()  # (6, 6) missing
    assert c[5, 5, 1] == 200 and (c[:, 256:, 3] == 0).all()
    w, e = tile_bounds(4, 5, 6), tile_bounds(4, 6, 6)
    assert mb == pytest.approx((w.xmin, w.ymin, e.xmax, w.ymax))
    with pytest.raises(TS.TileSetError, match="zoom 3"):
        ts.mosaic(3)


def test_missing_metadata_is_a_tileset_error(tmp_path):
    (tmp_path / "tilejson.json").write_text(json.dumps({}))
    with pytest.raises(TS.TileSetError, match="metadata.json"):
        TS.TileSet(tmp_path)
