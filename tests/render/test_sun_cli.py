"""`heightcast render --sun-time ISO8601 [--sun-at LON,LAT]`: the sun's direction from the clock
(server/headless/sun.py), the same frame as a camera's explicit sun; one-line errors."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from server.cli import main
from server.headless import sun as S
from server.headless.cli import sun_for
from server.headless.errors import RenderError
from tests.render import render_cases as rc


def _ns(input_: Path, time: str | None, at=None) -> argparse.Namespace:
    return argparse.Namespace(input=input_, sun_time=S.parse_instant(time) if time else None, sun_at=at)


def test_sun_for_a_tile_set_is_seen_from_its_bounds_centre(tmp_path):
    (tmp_path / "tilejson.json").write_text(json.dumps({"bounds": [-98.4, 33.0, -98.0, 33.4]}))
    direction, az, el = sun_for(_ns(tmp_path, "2026-03-20T15:00:00Z"))
    want = S.sun_position(-98.2, 33.2, S.parse_instant("2026-03-20T15:00:00Z"))
    assert (az, el) == (want.azimuth, want.elevation)
    assert 90 < az < 140 and 20 < el < 45          # a Texan mid-morning sun: east-south-east, fairly low
    assert direction == pytest.approx(S.sun_direction(az, el))
    assert direction[0] > 0 and direction[1] < 0    # towards the east (x) and the south (-y)
    assert sun_for(_ns(tmp_path, None)) is None


def test_sun_for_a_file_needs_sun_at(tmp_path):
    with pytest.raises(RenderError, match="--sun-at"):
        sun_for(_ns(tmp_path / "m.npy", "2026-03-20T15:00:00Z"))
    with pytest.raises(RenderError, match="--sun-time"):
        sun_for(_ns(tmp_path / "m.npy", None, (0.0, 0.0)))


def test_render_cli_names_a_bad_sun_time_or_place(tmp_path, capsys):
    for argv, bad in ((["--sun-time", "teatime"], "teatime"), (["--sun-time", "2026-01-01T00:00Z", "--sun-at", "200,5"], "200,5")):
        with pytest.raises(SystemExit):
            main(["render", "x.npy", "--out", str(tmp_path / "x.png"), *argv])
        assert bad in capsys.readouterr().err
    np.save(tmp_path / "m.npy", np.zeros((4, 4), np.float32))
    assert main(["render", str(tmp_path / "m.npy"), "--sun-time", "2026-01-01T12:00Z", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--sun-at" in err
    cam = tmp_path / "point.json"
    cam.write_text(json.dumps({"projection": "perspective", "eye": [2, -4, 6], "target": [2, 2, 0], "up": [0, 0, 1],
                               "fovy_deg": 45, "light": {"kind": "point", "position": [2, 2, 9]}}))
    assert main(["render", str(tmp_path / "m.npy"), "--camera", str(cam), "--sun-time", "2026-01-01T12:00Z",
                 "--sun-at", "10,50", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'point'" in err
    # the streamed path refuses it the same way, before any page is read
    (tmp_path / "set").mkdir()
    (tmp_path / "set" / "tilejson.json").write_text(json.dumps({"bounds": [10, 50, 10.1, 50.1]}))
    (tmp_path / "light.json").write_text(json.dumps({"light": {"kind": "point", "position": [2, 2, 9]}}))
    assert main(["render", str(tmp_path / "set"), "--view=10.05,50.05,100,3000,-90,35,45", "--camera", str(tmp_path / "light.json"),
                 "--sun-time", "2026-01-01T12:00Z", "--out", str(tmp_path / "y.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'point'" in err


@pytest.mark.gl
def test_render_cli_sun_time_lights_as_the_camera_sun_of_that_direction(tmp_path, capsys):
    rc.gl_context_or_skip()
    metres = rc.smooth_with_holes() * 30.0
    np.save(tmp_path / "m.npy", metres)
    cam = {"projection": "orthographic", "eye": [-20.0, -30.0, 60.0], "target": [36.0, 28.0, 5.0],
           "up": [0, 0, 1], "ortho_height": 80.0, "light": {"kind": "sun", "direction": [0.0, 0.0, 1.0], "shadows": "hard"}}
    (tmp_path / "c.json").write_text(json.dumps(cam))
    when, at = "2026-03-20T15:00:00Z", (-98.2, 33.2)
    pos = S.sun_position(*at, S.parse_instant(when))
    explicit = dict(cam, light=dict(cam["light"], direction=S.sun_direction(pos.azimuth, pos.elevation)))
    (tmp_path / "e.json").write_text(json.dumps(explicit))
    common = ["--spacing", "30", "--size", "96x64", "--surface", "bilinear"]

    def render(name: str, *argv: str) -> np.ndarray:
        out = tmp_path / f"{name}.png"
        assert main(["render", str(tmp_path / "m.npy"), *common, "--out", str(out), *argv]) == 0
        return oiio.ImageBuf(str(out)).get_pixels(oiio.UINT8)

    by_clock = render("clock", "--camera", str(tmp_path / "c.json"), "--sun-time", when, "--sun-at=-98.2,33.2")
    assert f"sun az {pos.azimuth:.2f} el {pos.elevation:.2f}" in capsys.readouterr().out
    by_direction = render("direction", "--camera", str(tmp_path / "e.json"))
    assert np.array_equal(by_clock, by_direction)
    evening = render("evening", "--camera", str(tmp_path / "c.json"), "--sun-time", "2026-03-20T23:00:00Z",
                     "--sun-at=-98.2,33.2")
    changed = np.abs(evening[..., :3].astype(int) - by_clock[..., :3].astype(int)).max(axis=-1) > 8
    assert changed.mean() > 0.1, "the evening sun (from the west) should light the terrain differently"


@pytest.mark.gl
def test_streamed_render_takes_the_clock_sun_from_the_tile_sets_centre(tmp_path, capsys):
    rc.gl_context_or_skip()
    from ingest.synthetic import write_synthetic

    write_synthetic(tmp_path / "syn", side=512, seed=5)
    w, s, e, n = json.loads((tmp_path / "syn" / "tilejson.json").read_text())["bounds"]
    view = f"--view={(w + e) / 2},{(s + n) / 2},100,3000,-90,35,45"

    def run(when: str) -> tuple[dict, np.ndarray]:
        out = tmp_path / f"{when[11:13]}.png"
        assert main(["render", str(tmp_path / "syn"), view, "--size", "96x64", "--json", "--sun-time", when, "--out", str(out)]) == 0
        return json.loads(capsys.readouterr().out), oiio.ImageBuf(str(out)).get_pixels(oiio.UINT8)

    morning, img_m = run("2026-06-21T14:00:00Z")
    want = S.sun_position((w + e) / 2, (s + n) / 2, S.parse_instant("2026-06-21T14:00:00Z"))
    assert (morning["sun_azimuth"], morning["sun_elevation"]) == (want.azimuth, want.elevation)
    evening, img_e = run("2026-06-22T01:00:00Z")
    assert evening["sun_azimuth"] > 270 > 90 > morning["sun_azimuth"]   # west in the evening, east in the morning
    changed = np.abs(img_e[..., :3].astype(int) - img_m[..., :3].astype(int)).max(axis=-1) > 8
    assert morning["hits"] == evening["hits"] > 0
    assert changed.sum() > 0.1 * morning["hits"], "the evening sun should light the terrain differently"
