"""The 32,768^2-post synthetic set at a 64 MiB budget, headless (issue 13, "Show it"): the half of
tests/browser/stream_big.test.mjs that needs no browser, and the set both halves open.

The set is written as the tiles one view of it needs (tests/stream_big.py: the headless selection
on the virtual 32,768^2 set names them; ingest.synthetic writes exactly those, byte for byte the
whole set's tiles) in a few seconds instead of ~400 s for the whole set:

- the written set is a small part of the pyramid and selects, for the view, what the whole set
  would (same TileJSON, same metadata, ranges.json bounding every tile by the metadata's min/max);
- at 64 MiB the budget binds (the view's pages and their ancestors would be 128 pages, 85 MiB), yet
  the converged cut is complete: every wanted page drawn, native z17 nearest, z12 farthest;
- ``heightcast render SET --view=... --budget-mb 64 --json --dump``: resident_bytes <= 64 MiB (the
  96 pages it holds, pages x 699,048 B), the drawn cut of the selection, no ray out of steps, and
  sharp: at every hit below z17 one texel of the level drawn there covers at most sse = 1 pixel at
  the hit's distance (the residency's rule, measured from the picture's own rays), z17 hits many.
  It reads only the written tiles (a missing one would fail the command).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from ingest import synthetic as SYN
from ingest.tileset import TileSet
from server.headless.stream import MIB, bytes_per_page, parse_view, select
from tests import stream_big as B
from tests.helpers import REPO
from tests.render import render_cases as rc

ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
W, H = 610, 420          # the browser test's canvas (its 900 x 420 viewport less the 290 px panel)
BUDGET = 64.0
PAGE = bytes_per_page(256)


@pytest.fixture(scope="module")
def view_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("big") / "syn32k-view"
    return out, B.write_view_set(out, B.VIEW, W, H, BUDGET)


def test_the_view_set_is_a_small_part_of_the_pyramid_and_selects_as_the_whole(view_set):
    out, info = view_set
    ts = TileSet(out)
    whole = SYN.virtual_set(B.SIDE, seed=B.SEED, name=B.NAME)
    assert ts.tilejson == whole.tilejson
    assert set(ts.ranges().values()) == {(whole.metadata["min"], whole.metadata["max"])}
    assert (ts.minzoom, ts.maxzoom) == (10, 17) and ts.metadata["shape"] == [[32768, 32768]]
    n = len(info["tiles"])
    assert 100 < n < 300, n                                     # of the pyramid's 21,845 tiles
    written = sorted(str(p.relative_to(out / "height"))[:-4] for p in (out / "height").rglob("*.png"))
    assert written == sorted(info["tiles"])
    a = select(whole, parse_view(B.VIEW), W, H, budget_mb=BUDGET)
    b = select(ts, parse_view(B.VIEW), W, H, budget_mb=BUDGET)
    assert a.drawn == b.drawn and a.resident == b.resident
    assert set(b.resident) <= set(info["tiles"]) and {"/".join(map(str, d)) for d in b.drawn} <= set(info["tiles"])


def test_at_64_mib_the_budget_binds_and_the_cut_is_still_complete(view_set):
    _, info = view_set
    s = info["selection"]
    free = select(SYN.virtual_set(B.SIDE, seed=B.SEED), parse_view(B.VIEW), W, H, budget_mb=B.UNBOUNDED_MB)
    assert free.resident_bytes > BUDGET * MIB                   # what the view would keep with no budget
    assert s["resident_bytes"] <= BUDGET * MIB and s["resident_bytes"] == s["pages"] * PAGE
    assert s["pages"] == int(BUDGET * MIB // PAGE) == 96        # the budget is used, not exceeded
    assert s["complete"] and s["drawn"] == s["wanted"] == len(free.wanted)
    assert s["zooms"][0] <= 12 and s["zooms"][-1] == 17 and len(s["zooms"]) >= 5


@pytest.mark.gl
@pytest.mark.slow
def test_headless_render_at_64_mib_stays_inside_and_is_sharp(view_set, tmp_path):
    rc.gl_context_or_skip()
    out, info = view_set
    png, npz = tmp_path / "big.png", tmp_path / "big.npz"
    p = subprocess.run([sys.executable, "-m", "server.cli", "render", str(out), f"--view={B.VIEW}", "--budget-mb",
                        str(BUDGET), "--json", "--dump", str(npz), "--size", f"{W}x{H}", "--out", str(png)],
                       cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    sel = info["selection"]
    assert s["resident_bytes"] <= BUDGET * MIB and s["resident_bytes"] == sel["resident_bytes"], s
    assert s["complete"] and s["drawn"] == sel["drawn"] and s["zooms"] == sel["zooms"], s
    assert s["exhausted"] == 0, s
    d = np.load(npz)
    hit, zoom = d["hit"].astype(bool), d["zoom"]
    assert 0.3 < hit.mean() < 1.0                               # terrain and sky
    assert (zoom[~hit] == -1).all() and set(np.unique(zoom[hit]).tolist()) <= set(sel["zooms"])
    # sharp: a texel of the level drawn at a hit covers <= sse px at the hit's distance
    fpx = H / (2 * math.tan(math.radians(parse_view(B.VIEW).fovy) / 2))    # pixels per radian
    dist = np.linalg.norm(d["position"][hit].astype(np.float64) - d["origin"][hit].astype(np.float64), axis=-1)
    texel = 2.0 ** (17 - zoom[hit])
    px = texel * fpx / dist
    coarse = zoom[hit] < 17
    print(f"hits {hit.mean():.1%}; zooms {np.unique(zoom[hit]).tolist()}; worst texel below z17 {px[coarse].max():.3f} px; "
          f"z17 hits {(~coarse).sum()}; {s['render_seconds']:.1f} s on {s['gl_renderer']}")
    assert px[coarse].max() <= 1.0 + 1e-3
    assert (~coarse).sum() > 0.01 * hit.sum()                   # native resolution reached nearest
