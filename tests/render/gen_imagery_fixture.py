"""Write tests/web/fixtures/imagery_selection.json: the refinement colour selection
(``server.headless.stream.imagery.refine_colour``, docs/imagery.md "Refinement selection") on a few
views, so that the TypeScript port (``web/src/stream/imagery.ts``) is held to the same keys in the
same order by a vitest. Explicit command (run from the repo root):

    .venv/bin/python tests/render/gen_imagery_fixture.py

``tests/render/test_imagery_stream.py::test_fixture_is_current`` fails when the committed file is
not what this writes.

Each case: ``tilejson`` (the pyramid: bounds, minzoom, maxzoom = Zh, color_maxzoom = Zc,
color_tiles), ``color_maxzoom``, ``sse`` (pixels), ``capacity`` (E), ``camera`` (the residency
StreamCamera: eye in frame units, view_proj 16 floats column-major, projection, pixel_scale,
width, height; the view it came from is ``view``, frame units), ``drawn`` (the converged height
cut: key "z/x/y" and z_range [lo, hi] frame units each, the selection's order) and ``expected``
(the refinement keys "z/x/y" in layer order). Frames: docs/streaming.md (Zh texels, x east,
y north, z up). Floats are written by Python's repr (shortest round trip), so JSON.parse gives
the same doubles.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ingest.tileset import make_tilejson  # noqa: E402
from server.headless.stream import select  # noqa: E402
from server.headless.stream.budget import layers_for  # noqa: E402
from server.headless.stream.imagery import refine_colour  # noqa: E402
from server.headless.stream.quadtree import node_key, pyramid_from_tilejson  # noqa: E402
from server.headless.stream.view import ViewState  # noqa: E402

FIXTURE = REPO / "tests" / "web" / "fixtures" / "imagery_selection.json"
BOUNDS = (-98.2, 33.16, -98.1, 33.24)   # ~ 9 x 9 km: 5 x 5 tiles at Zh = 14 (tiles 9x9 at z15)
METADATA = {"min": 200.0, "max": 420.0}  # metres


def tilejson(zh: int = 14, zc: int = 16, minzoom: int = 11) -> dict:
    tj = make_tilejson("imagery-fixture", BOUNDS, minzoom, zh)
    tj["color_maxzoom"] = zc
    return tj


def view(x: float, y: float, z: float, distance: float, azimuth: float, elevation: float, fovy: float = 45.0,
         projection: str = "perspective") -> ViewState:
    return ViewState((x, y, z), distance, azimuth, elevation, fovy, projection)


# (name, tilejson kwargs, view in frame units, canvas, budget MiB, sse, capacity: None = layers_for's E)
CASES = [
    ("close oblique", {}, view(700, 600, 40, 120, 30, 20), (640, 480), 192, 1.0, None),
    ("close oblique, 12 layers", {}, view(700, 600, 40, 120, 30, 20), (640, 480), 192, 1.0, 12),
    ("close oblique, sse 2", {}, view(700, 600, 40, 120, 30, 20), (640, 480), 192, 2.0, None),
    ("low grazing, Zc = Zh + 3", {"zc": 17}, view(300, 900, 30, 60, 200, 8), (320, 240), 64, 1.0, None),
    ("top-down orthographic", {}, view(640, 640, 30, 90, 0, 90, 45, "orthographic"), (320, 240), 192, 1.0, None),
    ("far", {}, view(640, 640, 30, 6000, 0, 40), (320, 240), 192, 1.0, None),
    ("Zc = Zh", {"zc": 14}, view(700, 600, 40, 120, 30, 20), (640, 480), 192, 1.0, None),
]


def build() -> dict:
    cases = []
    for name, tjk, v, (w, h), budget, sse, cap in CASES:
        tj = tilejson(**tjk)
        p = pyramid_from_tilejson(tj)
        sel = select(SimpleNamespace(tilejson=tj, metadata=METADATA), v, w, h, budget_mb=budget, sse=sse,
                     refinement_capacity=cap)
        capacity = layers_for(budget, p.tile_size, True, p.colour_maxzoom > p.maxzoom)[1] if cap is None else cap
        ranges = {node_key(*d): r for d, r in zip(sel.drawn, sel.drawn_ranges)}
        expected = refine_colour(p, p.colour_maxzoom, sel.drawn, sel.camera, sse, capacity, ranges)
        assert tuple(expected) == sel.refinement, name   # select runs the same rule
        c = sel.camera
        cases.append({
            "name": name, "tilejson": tj, "color_maxzoom": p.colour_maxzoom, "sse": sse, "capacity": capacity,
            "view": {"target": list(v.target), "distance": v.distance, "azimuth": v.azimuth,
                     "elevation": v.elevation, "fovy": v.fovy, "projection": v.projection},
            "camera": {"eye": list(c.eye), "view_proj": list(c.view_proj), "projection": c.projection,
                       "pixel_scale": c.pixel_scale, "width": c.width, "height": c.height},
            "drawn": [{"key": node_key(*d), "z_range": list(r)} for d, r in zip(sel.drawn, sel.drawn_ranges)],
            "expected": [node_key(*k) for k in expected],
        })
    return {"format": "heightcast-imagery-selection", "version": 1,
            "generator": "tests/render/gen_imagery_fixture.py", "rule": "docs/imagery.md Refinement selection",
            "cases": cases}


def text() -> str:
    return json.dumps(build(), indent=1) + "\n"


def main() -> None:
    FIXTURE.write_text(text(), encoding="utf-8")
    doc = json.loads(FIXTURE.read_text(encoding="utf-8"))
    for c in doc["cases"]:
        zooms = sorted({int(k.split("/")[0]) for k in c["expected"]})
        print(f"{c['name']}: {len(c['drawn'])} drawn, {len(c['expected'])} refinement tiles of {c['capacity']} "
              f"(zooms {zooms})")
    print(f"wrote {FIXTURE.relative_to(REPO)}")


if __name__ == "__main__":
    main()
