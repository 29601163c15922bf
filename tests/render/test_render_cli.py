"""`heightcast render` end to end: PNG + dump from .npy, a USGS DEM through ingest, a tile set; errors."""
from __future__ import annotations

import json

import numpy as np
import OpenImageIO as oiio
import pytest

from tests.render import render_cases as rc
from server.cli import main
from server.headless.thumbnail import render_thumbnail
from ingest.pipeline import run_ingest
from tests.render import reference as ref


def _camera(tmp_path, **extra):
    cam = {"projection": "orthographic", "eye": [-20.0, -30.0, 60.0], "target": [36.0, 28.0, 5.0],
           "up": [0, 0, 1], "ortho_height": 80.0, **extra}
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(cam))
    return p


@pytest.mark.gl
def test_render_cli_writes_png_and_a_self_consistent_dump(tmp_path, capsys):
    rc.gl_context_or_skip()
    metres = rc.smooth_with_holes() * 30.0
    np.save(tmp_path / "m.npy", metres)
    cam = _camera(tmp_path, exaggeration=2.0, light={"kind": "sun", "direction": [0.3, 0.2, 0.9], "shadows": "hard"})
    out, dump = tmp_path / "f.png", tmp_path / "d.npz"
    rc_ = main(["render", str(tmp_path / "m.npy"), "--camera", str(cam), "--spacing", "30", "--mode", "maxmip",
                "--surface", "voxel", "--size", "80x60", "--out", str(out), "--dump", str(dump)])
    assert rc_ == 0
    assert "80x60 maxmip/voxel" in capsys.readouterr().out
    img = oiio.ImageBuf(str(out))
    assert (img.spec().width, img.spec().height, img.spec().nchannels) == (80, 60, 4)
    d = np.load(dump)
    for key in ("origin", "direction", "hit", "t", "position", "fetches", "exhausted", "heights", "surface"):
        assert key in d.files, key
    assert str(d["surface"]) == "voxel"
    # heights as the shader saw them: metres * exaggeration / spacing, row 0 = south
    np.testing.assert_allclose(d["heights"], (metres * np.float32(2.0 / 30.0))[::-1], rtol=1e-6, equal_nan=True)
    hit = d["hit"]
    assert 0.1 < hit.mean() < 0.95 and not d["exhausted"].any()
    np.testing.assert_allclose(d["position"][hit], (d["origin"] + d["direction"] * d["t"][..., None])[hit], atol=1e-3)
    # the dump alone is enough to check the image against the reference (no camera convention needed)
    v = ref.view_reference(d["heights"], "voxel", d["origin"], d["direction"], d["box_min"], d["box_max"])
    assert np.array_equal(hit.ravel()[~v.ambiguous], v.hit[~v.ambiguous])


@pytest.mark.gl
def test_render_cli_reads_a_usgs_dem_on_its_source_grid(tmp_path, usgsdem_dir):
    rc.gl_context_or_skip()
    dem = usgsdem_dir / "San_Fran_North.dem"
    out, dump = tmp_path / "sf.png", tmp_path / "sf.npz"
    assert main(["render", str(dem), "--size", "64x48", "--out", str(out), "--dump", str(dump)]) == 0
    d = np.load(dump)
    gdal = np.load(usgsdem_dir / "reference" / "San_Fran_North.dem.npy")
    assert d["heights"].shape == gdal.shape
    np.testing.assert_allclose(d["heights"], (gdal / 30.0)[::-1], rtol=1e-5, atol=1e-5, equal_nan=True)
    assert d["hit"].any()


def test_render_cli_bad_camera_is_one_line_naming_the_value(tmp_path, capsys):
    np.save(tmp_path / "m.npy", np.zeros((4, 4), np.float32))
    cam = tmp_path / "c.json"
    cam.write_text(json.dumps({"projection": "fisheye", "eye": [0, 0, 1], "target": [1, 1, 0]}))
    assert main(["render", str(tmp_path / "m.npy"), "--camera", str(cam), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'fisheye'" in err


def test_render_cli_rejects_a_bad_size(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["render", "x.npy", "--size", "12by7", "--out", str(tmp_path / "x.png")])
    assert "12by7" in capsys.readouterr().err


@pytest.mark.gl
@pytest.mark.slow
def test_render_thumbnail_of_a_tile_set_is_a_png(tmp_path, usgsdem_dir):
    rc.gl_context_or_skip()

    ts = run_ingest([usgsdem_dir / "San_Fran_North.dem"], tmp_path / "sf", name="sf")
    png = render_thumbnail(ts, size=(120, 80))
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    p = tmp_path / "thumb.png"
    p.write_bytes(png)
    buf = oiio.ImageBuf(str(p))
    assert (buf.spec().width, buf.spec().height) == (120, 80)
    px = buf.get_pixels(oiio.UINT8)
    assert px[..., :3].std() > 10, "a thumbnail should show terrain, not a flat colour"
