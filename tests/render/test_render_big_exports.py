"""Thumbnails and USD export of a big tile set with bounded memory (issue 13 item 4's last line).

The set is the 32,768^2-post synthetic set (ingest.synthetic; a whole zoom 17 would be 4 GiB of
float32 heights and 16,384 tiles). Only the tiles the thumbnail's streamed view can fetch (the
unbounded selection's pages and wanted leaves, with their ancestors: any other tile is missing,
so a reader that asks for one fails) and the tiles of the zoom that fits the USD vertex budget are
written. The thumbnail (server.headless.thumbnail, the stream selection inside its GPU budget) and
the USD export (usdexport.terrain at ``auto_zoom_posts(max_vertices)``) must both work there, and
the numpy memory each allocates (tracemalloc's peak) stays far below the set's size.
"""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from ingest import synthetic as SYN
from ingest.tiles import TILE_SIZE
from server.headless import thumbnail as TH
from server.headless.stream import frame_setup, select
from tests.render import render_cases as rc

SIDE = 32768
SEED = 1
SIZE = (320, 200)   # the server's thumbnail
USD_VERTICES = 20_000
MIB = 1 << 20
MAX_ZOOM_BYTES = SIDE * SIDE * 4


def _keys(ks) -> set[tuple[int, int, int]]:
    return {tuple(int(t) for t in k.split("/")) for k in ks}


def _usd_zoom(pyr, max_posts: int) -> int:
    """The finest zoom whose whole tiles have at most max_posts posts (ingest.pyramid's rule, on
    the pyramid's tile ranges)."""
    best = pyr.minzoom
    for z in range(pyr.minzoom, pyr.maxzoom + 1):
        x0, y0, x1, y1 = pyr.ranges[z - pyr.minzoom]
        if (x1 - x0 + 1) * (y1 - y0 + 1) * TILE_SIZE * TILE_SIZE <= max_posts:
            best = z
    return best


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    from usdexport.terrain import auto_zoom_posts

    v = SYN.virtual_set(SIDE, seed=SEED, name="big-exports")
    pyr, hr, _ = frame_setup(v, TH.THUMBNAIL_EXAGGERATION)
    view = TH.thumbnail_view(pyr, hr)
    free = select(v, view, *SIZE, budget_mb=1e5, sse=TH.THUMBNAIL_SSE, exaggeration=TH.THUMBNAIL_EXAGGERATION)
    thumb = set(SYN.with_ancestors(_keys(free.resident) | set(free.wanted), pyr.minzoom))
    zu = _usd_zoom(pyr, auto_zoom_posts(USD_VERTICES))
    x0, y0, x1, y1 = pyr.ranges[zu - pyr.minzoom]
    usd = {(zu, x, y) for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)}
    out = tmp_path_factory.mktemp("big") / "set"
    SYN.write_synthetic(out, SIDE, seed=SEED, tiles=sorted(thumb | usd, key=lambda t: (t[0], t[2], t[1])))
    return {"out": out, "pyr": pyr, "thumb_tiles": thumb, "usd_zoom": zu, "tiles": len(thumb | usd)}


@pytest.mark.gl
def test_thumbnail_of_a_big_set_reads_the_view_inside_its_budget(big):
    rc.gl_context_or_skip()
    import OpenImageIO as oiio

    s: dict = {}
    tracemalloc.start()
    try:
        png = TH.render_thumbnail(big["out"], size=SIZE, summary=s)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert s["complete"] and s["resident_bytes"] <= s["budget_bytes"] == TH.THUMBNAIL_BUDGET_MB * MIB
    assert max(s["zooms"]) < big["pyr"].maxzoom      # the zooms a 320 x 200 view needs, not the finest
    assert s["hits"] > 0.3 * SIZE[0] * SIZE[1]
    assert big["tiles"] < 200, big["tiles"]                      # of 21,845 in the set
    assert peak < 256 * MIB < MAX_ZOOM_BYTES, f"{peak / MIB:.0f} MiB of numpy memory"
    path = big["out"].parent / "thumb.png"
    path.write_bytes(png)
    buf = oiio.ImageBuf(str(path))
    px = buf.get_pixels(oiio.UINT8)
    assert (buf.spec().width, buf.spec().height) == SIZE and px[..., :3].std() > 10
    print(f"\n# big thumbnail: {s['drawn']} pages drawn (zooms {s['zooms']}), {s['resident_bytes']} B resident "
          f"of {int(s['budget_bytes'])}, numpy peak {peak / MIB:.1f} MiB")


def test_usd_export_of_a_big_set_reads_the_zoom_that_fits_its_vertex_budget(big, tmp_path):
    from usdexport.terrain import auto_zoom_posts, export_usd

    tracemalloc.start()
    try:
        report = export_usd(big["out"], tmp_path / "big.usdz", max_vertices=USD_VERTICES)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert report.source.endswith(f" z{big['usd_zoom']}")
    assert big["usd_zoom"] < big["pyr"].maxzoom
    x0, y0, x1, y1 = big["pyr"].ranges[big["usd_zoom"] - big["pyr"].minzoom]
    assert (x1 - x0 + 1) * (y1 - y0 + 1) * TILE_SIZE ** 2 <= auto_zoom_posts(USD_VERTICES)
    assert 3 <= report.vertices <= USD_VERTICES and report.triangles > 0
    assert np.isfinite(report.max_error_m)
    assert peak < 256 * MIB < MAX_ZOOM_BYTES, f"{peak / MIB:.0f} MiB of numpy memory"
    assert (tmp_path / "big.usdz").stat().st_size > 10_000
    print(f"\n# big USD: z{big['usd_zoom']}, {report.vertices} vertices, max error {report.max_error_m:.2f} m, "
          f"numpy peak {peak / MIB:.1f} MiB")


def test_thumbnail_of_a_set_without_metadata_min_max_is_framed_by_its_heights(tmp_path):
    """A hand-made set whose metadata.json has no min/max (test_server_http's two-zoom set, 1,000-1,628 m)
    still gets a thumbnail: the range comes from its minzoom tile, so the terrain is in the picture; a set
    with no height tiles at all gives the sky (range 0..0), not a failure."""
    rc.gl_context_or_skip()
    from ingest.tileset import TileSet, read_png
    from tests.python.test_server_http import make_tileset

    make_tileset(tmp_path / "handmade")
    ts = TileSet(tmp_path / "handmade")
    assert "min" not in ts.metadata
    framed = TH._with_height_range(ts)
    h = ts.height_tile(0, 0, 0)
    assert framed.metadata["min"] == float(np.nanmin(h)) and framed.metadata["max"] == float(np.nanmax(h))
    assert "min" not in ts.metadata                       # the set's own metadata is left alone
    summary: dict = {}
    png = TH.render_thumbnail(ts, (96, 64), summary=summary)
    (tmp_path / "t.png").write_bytes(png)
    assert read_png(tmp_path / "t.png").shape[:2] == (64, 96)
    assert summary["hits"] > 0.2 * 96 * 64, summary

    import shutil
    shutil.rmtree(tmp_path / "handmade" / "height")
    empty = TileSet(tmp_path / "handmade")
    assert TH._with_height_range(empty).metadata["min"] == 0.0
    summary = {}
    TH.render_thumbnail(empty, (96, 64), summary=summary)
    assert summary["hits"] == 0
