"""Write the imagery browser test's tile set (tests/browser/imagery.test.mjs): colour tiles that go
ZC - ZH = 2 zooms beyond the heights (docs/imagery.md "Tile set").

    .venv/bin/python tests/browser/imagery_set.py OUT_FOLDER

Heights, zooms MINZOOM..ZH: a gentle swell (10 +- 3 m, wavelength ~ 40 height texels), so the
shading is smooth and the picture's fine detail is the colour's. Colour, zooms MINZOOM..ZC: at ZC a
checkerboard of CELL x CELL pixel squares (DARK / LIGHT grey; global pixel coordinates, so it is
seamless across tiles), each coarser zoom the box-filtered (a + b + c + d + 2) >> 2 pyramid of it:
at ZC - 1 a 1-pixel checkerboard, at ZH and coarser a uniform grey (a 4 x 4 ZC block is half dark,
half light). So a viewer drawing the heights' own colour pages sees no pattern at all, and one that
refines the colour to ZC sees the checkerboard. Prints a JSON summary (tile counts, the window: its
size and its north-west corner, ZH global pixels).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from ingest.tiles import encode_terrarium  # noqa: E402
from ingest.tileset import make_tilejson, write_json, write_ranges, write_tile  # noqa: E402
from server.headless.stream.quadtree import window_for_bounds  # noqa: E402

NAME = "imagery-fine"
BOUNDS = (-98.20, 33.18, -98.16, 33.21)   # ~ 3.7 x 3.3 km
MINZOOM, ZH, ZC = 11, 13, 15
T = 256
CELL = 2                                   # ZC pixels a checker square
DARK, LIGHT = 40, 220
LO, HI = 7.0, 13.0                         # metres: the heights' bounds


def tiles(z: int):
    w = window_for_bounds(BOUNDS, z, T)
    for y in range(w.py0 // T, (w.py0 + w.height - 1) // T + 1):
        for x in range(w.px0 // T, (w.px0 + w.width - 1) // T + 1):
            yield x, y


def heights(z: int, x: int, y: int) -> np.ndarray:
    """Metres at the tile's pixel centres (T x T, row 0 north), a function of the ZH position."""
    r, c = np.mgrid[0:T, 0:T].astype(np.float64)
    s = 2.0 ** (ZH - z)
    gx = (x * T + c + 0.5) * s
    gy = (y * T + r + 0.5) * s
    return (10.0 + 1.5 * np.sin(gx / 6.4) + 1.5 * np.cos(gy / 7.1)).astype(np.float32)


def colour(z: int, x: int, y: int) -> np.ndarray:
    """RGBA uint8 (T x T, row 0 north): the ZC checkerboard reduced to zoom z by the 2 x 2 rule."""
    k = ZC - z
    n = T << k
    r, c = np.mgrid[0:n, 0:n]
    gx = x * n + c
    gy = y * n + r
    v = np.where(((gx // CELL) + (gy // CELL)) % 2 == 0, DARK, LIGHT).astype(np.int32)
    for _ in range(k):
        v = (v[0::2, 0::2] + v[0::2, 1::2] + v[1::2, 0::2] + v[1::2, 1::2] + 2) >> 2
    rgba = np.empty((T, T, 4), np.uint8)
    rgba[..., 0] = v
    rgba[..., 1] = v
    rgba[..., 2] = v
    rgba[..., 3] = 255
    return rgba


def main(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    counts = {}
    ranges = {}
    for z in range(MINZOOM, ZC + 1):
        n = 0
        for x, y in tiles(z):
            if z <= ZH:
                write_tile(out, "height", z, x, y, encode_terrarium(heights(z, x, y)))
                ranges[(z, x, y)] = (LO, HI)
            write_tile(out, "color", z, x, y, colour(z, x, y))
            n += 1
        counts[z] = n
    tj = make_tilejson(NAME, BOUNDS, MINZOOM, ZH, color_maxzoom=ZC)
    write_json(out / "tilejson.json", tj)
    w = window_for_bounds(BOUNDS, ZH, T)
    write_json(out / "metadata.json", {
        "name": NAME, "source": ["tests/browser/imagery_set.py"], "vertical_units": "metre",
        "min": LO, "max": HI, "void_count": 0, "bounds": list(BOUNDS), "minzoom": MINZOOM, "maxzoom": ZH,
        "tile_count": sum(counts.values()), "encoding": "terrarium",
        "colour": {"ramp": None, "image": "checkerboard", "hillshade": False, "maxzoom": ZC}, "wrap": False,
    })
    write_ranges(out, ranges)
    return {"name": NAME, "tiles": counts, "window": [w.width, w.height], "origin": [w.px0, w.py0], "zh": ZH, "zc": ZC}


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]))))
