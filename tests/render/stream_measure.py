"""Fetches per pixel and times of the stream shader's modes and effects, and of building the pages'
max chains on the GPU or the CPU (the numbers docs/streaming.md quotes; not a test):

    EGL_PLATFORM=surfaceless PYOPENGL_PLATFORM=egl .venv/bin/python -m tests.render.stream_measure [SET]

SET: a tile set folder (default: a 2,048^2 synthetic set written to a temporary folder). The cut is
test_stream_gpu.mixed_cut (28 pages of z15..z17), the view its across_y border camera, 320 x 240.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import stream_render as S
from tests.render.test_stream_gpu import border_cameras, mixed_cut

SUN = [-0.6, 0.3, 0.6]


def main(argv: list[str]) -> int:
    if argv:
        folder = Path(argv[0])
    else:
        folder = Path(tempfile.mkdtemp()) / "syn2048"
        write_synthetic(folder, side=2048, seed=3)
    ts = TileSet(folder)
    p = S.pyramid_from_tilejson(ts.tilejson)
    out = {}
    for surface in ("voxel", "bilinear"):
        cut = S.cut_from_tileset(ts, mixed_cut(p), surface)
        cam = border_cameras(p, cut.z_floor, cut.z_top)["across_y"]
        level = float(np.nanpercentile(cut.pages, 50))
        effects = {"plain": {}, "penumbra": {"light": {"direction": SUN, "shadows": "penumbra"}},
                   "translucent": {"light": {"direction": SUN, "shadows": "translucent"}},
                   "water+hard": {"light": {"direction": SUN, "shadows": "hard"}, "water": {"level": level}}}
        for mode in ("classic", "dda", "maxmip"):
            for name, fx in effects.items():
                S.render_cut(cut, dict(cam, **fx), size=(8, 6), mode=mode)          # link the program first
                r = S.render_cut(cut, dict(cam, **fx), size=(320, 240), mode=mode)
                out[f"{surface}/{mode}/{name}"] = {"mean_fetches": round(float(r.fetches.mean()), 1),
                                                   "draw_seconds": round(r.draw_seconds, 3),
                                                   "exhausted": int(r.exhausted.sum())}
        for chains in ("cpu", "gpu"):
            best = min(S.render_cut(cut, cam, size=(8, 6), chains=chains).seconds for _ in range(3))
            out[f"{surface}/chains_{chains}_seconds"] = round(best, 3)   # upload + chains + a tiny draw
        out["gl_renderer"] = r.gl_renderer
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
