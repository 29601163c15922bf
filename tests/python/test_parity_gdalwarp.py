"""Decoded max-zoom height tiles agree with GDAL's warper on the same tile pixel grid.

GDAL is pinned to the same 3-parameter NAD27 -> WGS84 shift (+towgs84=-8,160,176 on Clarke 1866)
so the comparison measures our reprojection and sampling, not a choice of datum transformation.
``-et 0`` makes gdalwarp transform every pixel exactly (its default approximates to 1/8 pixel).
Pass: over pixels valid in both, the 95th percentile of |ours - GDAL| is under 0.5 m.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from tests.helpers import gdalwarp_tile_grid, pinned_srs, require
from ingest.pipeline import run_ingest
from ingest.tileset import TileSet
from ingest.usgsdem import read

UTM10_NAD27 = pinned_srs(26710)  # the 3-parameter shift ingest uses
GEO_NAD27 = pinned_srs(4267)
CASES = [("San_Fran_North.dem", UTM10_NAD27), ("San_Fran_North_unblocked.dem", UTM10_NAD27),
         ("jacksboro_geo.dem", GEO_NAD27)]


@pytest.mark.gdal
@pytest.mark.parametrize("name,s_srs", CASES, ids=[c[0] for c in CASES])
def test_max_zoom_tiles_match_gdalwarp(usgsdem_dir, tmp_path, name, s_srs):
    require(shutil.which("gdalwarp") is not None, "gdalwarp (Debian gdal-bin) not installed")
    src = usgsdem_dir / name
    out = run_ingest([read(src).to_grid()], tmp_path / "set", executor="serial")
    ts = TileSet(out)
    z = ts.maxzoom
    ours, _, _ = ts.mosaic(z)
    ref = gdalwarp_tile_grid([(src, s_srs)], z, ts.tile_range(z), tmp_path)
    both = np.isfinite(ours) & np.isfinite(ref)
    assert both.sum() > 0.5 * np.isfinite(ref).sum()  # we cover (nearly) what GDAL covers
    diff = np.abs(ours[both] - ref[both])
    p95 = float(np.percentile(diff, 95))
    print(f"{name}: z{z}, {both.sum()} px, p95 {p95:.3f} m, max {diff.max():.3f} m, "
          f"valid ours {np.isfinite(ours).sum()} gdal {np.isfinite(ref).sum()}")
    assert p95 < 0.5
    # Coverage agrees to a rim of pixels (voids and edges decided alike).
    assert abs(int(np.isfinite(ours).sum()) - int(np.isfinite(ref).sum())) < 0.01 * np.isfinite(ref).sum()
