"""``python -m server.headless.stream_render``: a real process over a real tile set — the summary's
resident_bytes (budget.ts's bytesPerPage x pages), the dump's per-pixel zoom (-1 on a miss, the
drawn node's zoom on a hit, matching where the hit lies), and one-line errors with exit status 2."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import stream_render as S
from tests.helpers import REPO
from tests.render import render_cases as rc

ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    out = tmp_path_factory.mktemp("streamcli") / "syn1024"
    write_synthetic(out, side=1024, seed=5)        # z15..z17: 1 + 4 + 16 tiles
    return out


def _run(*args):
    return subprocess.run([sys.executable, "-m", "server.headless.stream_render", *map(str, args)], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.gl
def test_mixed_cut_json_and_dump(syn, tmp_path):
    rc.gl_context_or_skip()
    p = S.pyramid_from_tilejson(TileSet(syn).tilejson)
    z16 = S.one_zoom(p, 16)
    fine = [(17, 2 * z16[3][1] + dx, 2 * z16[3][2] + dy) for dy in (0, 1) for dx in (0, 1)]
    drawn = z16[:3] + fine                                    # the south-east quarter at z17
    cam = {"projection": "perspective", "eye": [1100.0, -600.0, 2600.0], "target": [512.0, 512.0, 900.0], "fovy_deg": 50}
    (tmp_path / "cam.json").write_text(json.dumps(cam))
    proc = _run(syn, "--drawn", ",".join("/".join(map(str, d)) for d in drawn), "--camera", tmp_path / "cam.json",
                "--size", "96x72", "--surface", "voxel", "--json", "--dump", tmp_path / "d.npz", "--out", tmp_path / "i.png")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["pages"] == 7 and summary["resident_bytes"] == 7 * 699_048      # docs/imagery.md "Budget"
    assert sorted(summary["drawn"]) == sorted("/".join(map(str, d)) for d in drawn)
    d = np.load(tmp_path / "d.npz")
    assert (d["zoom"][~d["hit"]] == -1).all()
    assert set(np.unique(d["zoom"][d["hit"]])) == {16, 17}
    # a hit's zoom is the zoom of the drawn node under (or, on a wall, beside) the hit point
    rects = {k: p.rect(*k) for k in drawn}
    for (r, c) in zip(*np.nonzero(d["hit"])):
        x, y, _ = d["position"][r, c]
        under = {k[0] for k, (x0, y0, x1, y1) in rects.items() if x0 - 1e-2 <= x <= x1 + 1e-2 and y0 - 1e-2 <= y <= y1 + 1e-2}
        assert d["zoom"][r, c] in under, (r, c, x, y, under)
    assert (tmp_path / "i.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args,message", [
    (["--drawn", "16/1/x"], "got '16/1/x'"),
    (["--zoom", "3"], "--zoom 3 is outside the set's zooms 15..17"),
    (["--drawn", "17/0/0"], "drawn node 17/0/0 is not a tile of the pyramid"),
])
def test_bad_cuts_are_one_line_errors(syn, args, message):
    proc = _run(syn, *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_a_folder_that_is_no_tile_set(tmp_path):
    proc = _run(tmp_path, "--zoom", "1")
    assert proc.returncode == 2 and "tilejson.json is missing" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
