"""web/src/measure.ts's geodesic distances (the npm geographiclib-geodesic) against the Python
geographiclib on the same random pairs of points: within 1 mm (both are Karney's algorithm)."""
from __future__ import annotations

import json

from geographiclib.geodesic import Geodesic

from tests.helpers import run_vitest


def test_typescript_geodesic_distances_match_python_geographiclib(tmp_path):
    out = tmp_path / "geodesic.json"
    run_vitest("tests/web/measure.test.ts", {"HEIGHTCAST_GEODESIC_DUMP": str(out)})
    cases = json.loads(out.read_text(encoding="utf-8"))
    assert len(cases) == 1000
    worst = 0.0
    for c in cases:
        a, b = c["a"], c["b"]
        s12 = Geodesic.WGS84.Inverse(a["lat"], a["lon"], b["lat"], b["lon"])["s12"]
        worst = max(worst, abs(s12 - c["distance"]))
        assert abs(s12 - c["distance"]) <= 1e-3, (c, s12)
    assert max(c["distance"] for c in cases) > 1.5e7 and min(c["distance"] for c in cases) < 1e4
    assert worst < 1e-3
