"""``heightcast export-usd``: a real DEM file and a real tile set in, a usdz out; bad input is one line."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from ingest.pipeline import run_ingest
from ingest.tileset import TileSet
from tests.python._sfnorth import sf_grid_named
from usdexport import terrain as usd

pytestmark = pytest.mark.slow  # each test exports through a heightcast process (~1-3 s)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server.cli", "export-usd", *args],
                          capture_output=True, text=True, timeout=120)


def _points(path):
    stage = Usd.Stage.Open(str(path))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    return stage, np.array(mesh.GetPointsAttr().Get())


def test_exports_a_usgs_dem_file_to_a_budget(usgsdem_dir, tmp_path):
    out = tmp_path / "sf.usdz"
    r = run_cli(str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(out), "--max-vertices", "20000",
                "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert 15_000 < report["vertices"] <= 20_000
    assert 0 < report["max_error_m"] <= report["threshold_m"] < 10
    stage, points = _points(out)
    assert len(points) == report["vertices"]
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    # The quad is ~11 km east-west and ~14 km north-south around its centre.
    span = points.max(0) - points.min(0)
    assert 10_500 < span[0] < 11_500 and 13_500 < span[1] < 14_500


@pytest.fixture(scope="module")
def sf_tileset(usgsdem_dir, tmp_path_factory):
    return run_ingest([sf_grid_named(usgsdem_dir)], tmp_path_factory.mktemp("ts") / "sf", name="sf")


def test_exports_a_tile_set_at_a_chosen_zoom(sf_tileset, tmp_path, usgsdem_dir):
    ts = TileSet(sf_tileset)
    zoom = max(ts.minzoom, ts.maxzoom - 1)
    out = tmp_path / "ts.usdc"
    r = run_cli(str(sf_tileset), "--out", str(out), "--zoom", str(zoom), "--max-error", "3", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["max_error_m"] <= 3.0
    _, points = _points(out)
    # The same quad as from the file: centre near 37.81 N 122.44 W, the same spans within a
    # few Web Mercator pixels (~15 m at this zoom) plus the resampling margin.
    lat0, lon0, _ = report["origin"]
    assert abs(lat0 - 37.812) < 0.01 and abs(lon0 + 122.438) < 0.01
    span = points.max(0) - points.min(0)
    assert 10_500 < span[0] < 11_500 and 13_500 < span[1] < 14_500
    assert 300 < points[:, 2].max() < 360  # the quad's highest post is 343 m


def test_bad_input_is_one_line_and_exit_code_2(usgsdem_dir, tmp_path):
    r = run_cli(str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(tmp_path / "x.obj"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "'.obj'" in lines[0]
    r = run_cli(str(tmp_path / "missing.dem"), "--out", str(tmp_path / "x.usdz"))
    assert r.returncode == 2 and "missing.dem" in r.stderr
    r = run_cli(str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(tmp_path / "x.usdz"),
                "--max-vertices", "2")
    assert r.returncode == 2 and "at least 3" in r.stderr
    r = run_cli(str(usgsdem_dir / "San_Fran_North.dem"), "--out", str(tmp_path / "x.usdz"),
                "--exaggeration", "-1")
    assert r.returncode == 2 and "-1" in r.stderr


def test_a_tile_set_without_zoom_exports_the_deepest_zoom_under_the_post_limit(sf_tileset, tmp_path,
                                                                                monkeypatch):
    ts = TileSet(sf_tileset)
    x0, y0, x1, y1 = ts.tile_range(ts.maxzoom - 1)
    monkeypatch.setattr(usd, "AUTO_ZOOM_MAX_POSTS", (x1 - x0 + 1) * (y1 - y0 + 1) * 256 * 256)
    report = usd.export_usd(sf_tileset, tmp_path / "auto.usdz", max_error=5.0)
    assert report.source.endswith(f" z{ts.maxzoom - 1}")
    monkeypatch.setattr(usd, "AUTO_ZOOM_MAX_POSTS", 1 << 40)
    report = usd.export_usd(sf_tileset, tmp_path / "auto.usdz", max_error=5.0)
    assert report.source.endswith(f" z{ts.maxzoom}")
