"""The two hosts send the shaders the same scene parameters (web/shaders/scene.json, the one source).

The vitest tests/web/scene_params.test.ts, run with HEIGHTCAST_SCENE_CASES / HEIGHTCAST_SCENE_DUMP,
writes the uniform values the browser host (web/src/gl/scene_params.ts, as renderer.ts calls it)
sets for shared maps and settings, with the CAMERA.json its view and light amount to; the headless
host's values for the same (server/headless/scene_params.py, as render.py and stream_render.py call
it) must equal them uniform by uniform, the view-projection matrices (the near/far rule) included.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess

import numpy as np
import pytest

from server.headless import scene_params as P
from server.headless.camera import parse_camera, view_projection
from server.headless.scene import make_scene
from server.headless.stream_render import effects
from tests.helpers import require
from tests.render.render_cases import REPO

VIEW = {"target": [30, 24, 6], "distance": 140, "azimuth": 200, "elevation": 32, "fovy": 45, "projection": "perspective"}
STREAM = [
    ("window_sun_hard", {"width": 1000, "height": 600, "min": 2.0, "max": 40.0, "tileSize": 256, "colour": True,
      "metresPerUnit": 30.0},
     {"mode": "maxmip", "surface": "bilinear", "shadows": "hard"}, {**VIEW, "target": [500, 300, 20], "distance": 1500}),
    ("window_point_dda_water_below", {"width": 700, "height": 900, "min": 12.0, "max": 90.0, "tileSize": 256, "colour": False,
      "metresPerUnit": 12.5},
     {"mode": "dda", "surface": "voxel", "light": "point", "water": True, "waterLevel": -5.0, "debug": "fetches",
      "shadows": "off", "atmosphere": False}, {**VIEW, "target": [350, 450, 50], "distance": 1200}),
    # the settings the single-texture half covered, on the stream program (one path)
    ("array_wrap_penumbra_water", {"width": 64, "height": 64, "min": 0.0, "max": 16.0, "tileSize": 64, "colour": False,
      "metresPerUnit": 1.0, "wrap": True},
     {"mode": "maxmip", "surface": "bilinear", "shadows": "penumbra", "water": True, "waterLevel": 5.0}, VIEW),
    ("array_classic_ortho_point_low_water", {"width": 64, "height": 64, "min": 0.5, "max": 12.0, "tileSize": 256,
      "colour": False, "metresPerUnit": 1.0},
     {"mode": "classic", "surface": "voxel", "shadows": "translucent", "light": "point", "pointLightTexel": [20, 40, 30],
      "water": True, "waterLevel": 0.2, "debug": "exhausted"}, {**VIEW, "projection": "orthographic"}),
    ("array_voxel_normals_sun_low", {"width": 72, "height": 56, "min": 0.0, "max": 14.0, "tileSize": 256, "colour": True,
      "metresPerUnit": 1.0},
     {"mode": "maxmip", "surface": "voxel", "debug": "normals", "sunAzimuth": 10, "sunElevation": 5},
     {**VIEW, "target": [36, 28, 4], "elevation": 60}),
]
SIZE = (320, 200)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    vitest = REPO / "node_modules" / ".bin" / "vitest"
    require(shutil.which("node") is not None and vitest.exists(), "node and node_modules/.bin/vitest (npm ci)")
    tmp = tmp_path_factory.mktemp("scene_params")
    cases = {"stream": []}
    for name, frame, settings, view in STREAM:
        cases["stream"].append({"name": name, **frame, "heightScale": 1.0, "settings": settings, "view": view,
                                "viewport": list(SIZE)})
    (tmp / "cases.json").write_text(json.dumps(cases))
    env = dict(os.environ, HEIGHTCAST_SCENE_CASES=str(tmp / "cases.json"), HEIGHTCAST_SCENE_DUMP=str(tmp / "out.json"))
    proc = subprocess.run([str(vitest), "run", "tests/web/scene_params.test.ts"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((tmp / "out.json").read_text())


def _compare(name: str, ts: dict, py: dict) -> None:
    assert set(ts) == set(py), f"{name}: uniforms only one host sets: {sorted(set(ts) ^ set(py))}"
    for u in sorted(ts):
        kind_t, vt = ts[u]
        kind_p, vp = py[u]
        assert kind_t == kind_p, f"{name} {u}: {kind_t} vs {kind_p}"
        a, b = np.asarray(vt, np.float64), np.asarray(vp, np.float64)
        if kind_t == "m4":   # gl-matrix keeps columns, numpy rows
            a = a.reshape(4, 4).T.ravel()
        assert a.shape == b.shape, f"{name} {u}: {vt} vs {vp}"
        if kind_t.endswith("i"):
            assert a.tolist() == b.tolist(), f"{name} {u}: browser {vt}, headless {vp}"
        else:
            assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(b).max()))), \
                f"{name} {u}: browser {vt}, headless {vp}"


@pytest.mark.parametrize("case", STREAM, ids=[c[0] for c in STREAM])
def test_stream_hosts_send_the_same_uniforms(browser, case):
    name, frame, settings, _ = case
    got = browser["stream"][name]
    camera = got["camera"]
    cam = parse_camera(camera)
    fx = effects(camera)
    water = fx.water_level if fx.water else None
    wrap = frame.get("wrap", False)
    box = P.stream_box(frame["width"], frame["height"], frame["min"], frame["max"], water, wrap)
    vp = view_projection(cam, SIZE, *P.draw_box(*box))
    T = frame["tileSize"]
    py = P.stream_uniforms(width=frame["width"], height=frame["height"], zmin=frame["min"], zmax=frame["max"],
                           tile_size=T, has_colour=frame["colour"], fx=fx, cam=cam, size=SIZE, vp=vp,
                           mode=settings["mode"], surface=settings["surface"], debug=got["debug"],
                           heat=P.heat_max(int(math.log2(T)), settings["surface"]),
                           steps=P.DEFAULTS["streamMaxSteps"], classic_steps=P.DEFAULTS["classicSteps"],
                           atmosphere=P.atmosphere_on(camera.get("atmosphere")), metres_per_unit=frame["metresPerUnit"],
                           height_scale=1.0, wrap=wrap)
    _compare(name, got["uniforms"], py)


def test_the_aliases_give_the_canonical_codes_in_both_spellings():
    """The viewer's old spellings (shadows off, debug fetches) and the headless names reach the
    shader as one code, and the CAMERA.json parse keeps the canonical name."""
    from server.headless.modes import DEBUG, SHADOWS

    assert SHADOWS["off"] == SHADOWS["none"] == 0 and DEBUG["fetches"] == DEBUG["heat"] == 1
    scene = make_scene(np.ones((4, 4), np.float32), {"light": {"shadows": "off"}}, mode="dda", surface="voxel")
    assert scene.shadows == "none"
