"""Aerial perspective and the sun in the sky (issue 15 item 5): web/shaders/_stream_sky.glsl through
the real stream program under EGL, against its CPU twin server/headless/atmosphere.py.

One small synthetic set (512^2 posts at z12, ~30.5 m a texel: ~15.6 km across, relief ~200..1,600 m)
seen from inside the box just above its highest sample, looking towards a low sun, at 160 x 120:

- the haze per pixel: atmosphere on = mix(off, horizon + glow, f) with f = atmosphere.haze_fraction
  of the dump's own ray and hit distance (the CPU's closed form of Beer-Lambert through exp(-z / H)),
  within the two 8-bit roundings (1/2 + (1 - f)/2 levels, + 0.02); the same for water pixels (by
  the water distance, their reflected ray's sky with the sun's glow);
- off is the raw picture: its sky is frame.sky's plain gradient, its colours are those the
  (raw) exhausted debug view composes; on differs from it by many levels far away, little near;
- the sun's disc is centred where uSun projects (within 1 px) and the sky pixels are the twin's
  (1 level); with a point light there is no disc and no glow;
- the debug views (heat, exhausted, normals) are identical with the atmosphere on and off;
- ``heightcast render --view ... --atmosphere on|off`` and the camera's "atmosphere".
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from ingest.synthetic import write_synthetic
from ingest.tileset import TileSet
from server.headless import atmosphere as A
from server.headless import frame
from server.headless import stream_render as S
from server.headless.camera import parse_camera, view_projection
from tests.helpers import REPO
from tests.render import render_cases as rc

SIZE = (160, 120)
ROUNDING = 0.02          # levels of float slack on top of the two 8-bit roundings


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    """A synthetic set of 512^2 posts at z12 (z11..z12, colour)."""
    out = tmp_path_factory.mktemp("atmosphere") / "syn512"
    write_synthetic(out, side=512, maxzoom=12, seed=3)
    return out


@pytest.fixture(scope="module")
def cut(syn):
    rc.gl_context_or_skip()
    ts = TileSet(syn)
    p = S.pyramid_from_tilejson(ts.tilejson)
    return S.cut_from_tileset(ts, S.one_zoom(p, p.maxzoom), "bilinear")


def _sun(azimuth_rad: float, elevation_deg: float) -> list[float]:
    e = math.radians(elevation_deg)
    return [math.cos(e) * math.cos(azimuth_rad), math.cos(e) * math.sin(azimuth_rad), math.sin(e)]


def _camera(cut, *, sun_offset_deg: float = 4.0, sun_elevation: float = 8.0, point: bool = False,
            water: float | None = None, lift: float = -0.5) -> dict:
    """From the south-west corner ``lift`` above the highest sample (-0.5: inside the box; > 0.01:
    above it, where the sky is not drawn by the box), looking north-east 8 degrees down across the
    set; the sun sun_offset_deg to the left of the view, sun_elevation up."""
    W, H = cut.pyramid.win.width, cut.pyramid.win.height
    eye = np.array([0.06 * W, 0.06 * H, cut.z_top + lift])
    az = math.atan2(H, W)                                       # towards the north-east corner
    fwd = np.array([math.cos(az), math.sin(az), -math.tan(math.radians(8.0))])
    cam = {"projection": "perspective", "eye": eye.tolist(), "target": (eye + 100 * fwd).tolist(),
           "up": [0, 0, 1], "fovy_deg": 50}
    if point:
        cam["light"] = {"kind": "point", "position": [0.5 * W, 0.5 * H, cut.z_top + 200], "shadows": "hard"}
    else:
        cam["light"] = {"kind": "sun", "direction": _sun(az + math.radians(sun_offset_deg), sun_elevation),
                        "shadows": "hard"}
    if water is not None:
        cam["water"] = {"level": water}
    return cam


def _pair(cut, cam, **kw):
    off = S.render_cut(cut, dict(cam, atmosphere=False), size=SIZE, mode="maxmip", **kw)
    on = S.render_cut(cut, dict(cam, atmosphere=True), size=SIZE, mode="maxmip", **kw)
    # the atmosphere changes colours only: the same rays, hits and distances
    assert np.array_equal(off.hit, on.hit) and np.array_equal(off.water, on.water)
    assert np.array_equal(off.t[off.hit], on.t[on.hit])
    return off, on


def _scales(cut) -> tuple[float, float]:
    return cut.pyramid.metres_per_texel, cut.scale


def _sun_of(cam) -> np.ndarray | None:
    light = cam.get("light") or {}
    if light.get("kind") == "point":
        return None
    s = np.asarray(light["direction"], np.float64)
    return s / np.linalg.norm(s)


def _check_prediction(on_rgb: np.ndarray, off_rgb: np.ndarray, f: np.ndarray, predicted: np.ndarray, what: str):
    """on (8-bit) equals the prediction from off (8-bit) within the two roundings."""
    err = np.abs(on_rgb.astype(np.float64) - np.clip(predicted, 0.0, 1.0) * 255.0)
    bound = 0.5 + 0.5 * (1.0 - f)[:, None] + ROUNDING
    print(f"{what}: {len(f)} pixels, haze fraction {f.min():.3f}..{f.max():.3f}, "
          f"max error {err.max():.3f} levels (bound {bound.min():.2f}..{bound.max():.2f})")
    assert (err <= bound).all(), f"{what}: {(err > bound).any(axis=1).sum()} pixels off by up to {err.max():.2f} levels"


def test_haze_fraction_is_the_cpu_formula_of_the_hit_distance(cut):
    cam = _camera(cut)
    off, on = _pair(cut, cam)
    m = on.hit & ~on.water
    assert m.sum() > 0.3 * m.size
    o, d, t = on.origin[m], on.direction[m], on.t[m]
    f = A.haze_fraction(o, d, t, *_scales(cut))
    # a range of haze across the view: the check below sees near and far terrain
    assert f.min() < 0.5 * f.max() and f.max() > 0.2, (f.min(), f.max())
    c = off.image[m][:, :3] / 255.0
    _check_prediction(on.image[m][:, :3], off.image[m][:, :3], f,
                      c * (1 - f[:, None]) + A.haze_colour(d, _sun_of(cam)) * f[:, None], "terrain")
    # far pixels change by many levels, near ones by few
    diff = np.abs(on.image[m][:, :3].astype(int) - off.image[m][:, :3].astype(int)).max(axis=1)
    near, far = t <= np.percentile(t, 10), t >= np.percentile(t, 90)
    print(f"mean change near {diff[near].mean():.1f}, far {diff[far].mean():.1f} levels")
    assert diff[far].mean() > 3 * diff[near].mean() and diff[far].mean() > 20


def test_water_is_hazed_by_the_water_distance_and_reflects_the_sun_lit_sky(cut):
    level = float(np.nanpercentile(cut.pages, 35))
    cam = _camera(cut, water=level)
    off, on = _pair(cut, cam)
    m = on.water & np.isnan(on.reflect_t)              # the reflected ray leaves into the sky
    assert m.sum() > 100, m.sum()
    o, d, tw = on.origin[m].astype(np.float64), on.direction[m].astype(np.float64), on.water_t[m]
    sun = _sun_of(cam)
    rd = d * np.array([1.0, 1.0, -1.0])
    fresnel = (0.02 + 0.98 * (1.0 - np.clip(-d[:, 2], 0.0, 1.0)) ** 5)[:, None]
    # off = mix(bed, plain sky, F); on = haze(mix(bed, sky with the sun, F), the water distance)
    raw = off.image[m][:, :3] / 255.0 + fresnel * (A.sky(rd, sun) - A.sky_gradient(rd))
    f = A.haze_fraction(o, d, tw, *_scales(cut))
    _check_prediction(on.image[m][:, :3], off.image[m][:, :3], f,
                      raw * (1 - f[:, None]) + A.haze_colour(d, sun) * f[:, None], "water")
    # reflected terrain is hazed too: those water pixels change with the atmosphere
    hit_refl = on.water & ~np.isnan(on.reflect_t)
    assert hit_refl.sum() > 0
    assert (on.image[hit_refl] != off.image[hit_refl]).any()


def test_off_is_the_raw_picture(cut):
    cam = _camera(cut)
    off = S.render_cut(cut, dict(cam, atmosphere="off"), size=SIZE, mode="maxmip")
    sky = off.drawn & ~off.hit & ~off.water
    assert sky.sum() > 0.2 * sky.size
    plain = frame.sky(off.direction[sky].astype(np.float64))[:, :3].astype(int)
    assert np.abs(off.image[sky][:, :3].astype(int) - plain).max() <= 1
    # where the box is not drawn (the eye above it): the clear colour, the sky's horizon, as before
    high = S.render_cut(cut, dict(_camera(cut, lift=40.0), atmosphere=False), size=SIZE, mode="maxmip")
    assert (~high.drawn).sum() > 0.1 * high.drawn.size
    clear = np.rint(np.array(A.SKY_HORIZON) * 255).astype(np.uint8)
    assert (high.image[~high.drawn][:, :3] == clear).all()
    # the colours the exhausted view composes (raw in any case): 0.25 + 0.5 x the colour
    ex = S.render_cut(cut, dict(cam, atmosphere="on"), size=SIZE, mode="maxmip", debug="exhausted")
    assert not ex.exhausted.any()
    want = 63.75 + 0.5 * off.image[..., :3].astype(np.float64)
    assert np.abs(ex.image[..., :3] - want).max() <= 0.75 + ROUNDING


def _sun_pixel(cut, cam, sun) -> np.ndarray:
    """Where the direction ``sun`` projects: (column, row from the top), pixel-centre coordinates."""
    c = parse_camera(cam)
    vp = view_projection(c, SIZE, np.zeros(3), np.array([cut.pyramid.win.width, cut.pyramid.win.height, cut.z_top]))
    clip = vp @ np.append(sun, 0.0)                    # the point at infinity in that direction
    ndc = clip[:2] / clip[3]
    return np.array([(ndc[0] + 1) / 2 * SIZE[0] - 0.5, (1 - ndc[1]) / 2 * SIZE[1] - 0.5])


def test_the_sun_disc_is_centred_where_the_sun_projects(cut):
    # inside the box (the stream program's sky()), and above it (the sky behind the box: the
    # headless host's twin, the viewer's sky.fragment.glsl pass)
    for offset, elevation, lift in ((4.0, 8.0, -0.5), (-9.0, 12.5, -0.5), (6.0, 14.0, 40.0)):
        cam = _camera(cut, sun_offset_deg=offset, sun_elevation=elevation, lift=lift)
        sun = _sun_of(cam)
        r = S.render_cut(cut, dict(cam, atmosphere=True), size=SIZE, mode="maxmip")
        sky = ~r.hit & ~r.water
        if lift > 0:
            assert (~r.drawn).sum() > 0.1 * r.drawn.size
        d = r.direction.astype(np.float64)
        # the twin: every sky pixel within one level of atmosphere.sky
        twin = frame.sky(d[sky], True, sun)[:, :3].astype(int)
        assert np.abs(r.image[sky][:, :3].astype(int) - twin).max() <= 1
        # the disc: the red channel's excess over the sky without it (gradient + glow)
        base = np.clip(A.sky_gradient(d) + A.sun_glow(d, sun), 0, 1)[..., 0] * 255
        excess = np.where(sky, r.image[..., 0] - base, 0.0)
        w = np.where(excess > 1.5, excess, 0.0)
        rows, cols = np.nonzero(w)
        assert len(rows) >= 4, f"no disc: {len(rows)} pixels"
        centre = np.array([(w[rows, cols] * cols).sum(), (w[rows, cols] * rows).sum()]) / w[rows, cols].sum()
        want = _sun_pixel(cut, cam, sun)
        print(f"sun offset {offset} el {elevation} lift {lift}: disc {len(rows)} px centred at {centre.round(2)}, "
              f"uSun projects to {want.round(2)}")
        assert np.hypot(*(centre - want)) <= 1.0
        # its size: the disc's angular radius over the pixel's angle (fovy / rows)
        radius_px = A.ATMOSPHERE["sunDiscRadiusDeg"] / (cam["fovy_deg"] / SIZE[1])
        assert 0.3 * math.pi * radius_px ** 2 <= len(rows) <= 2.0 * math.pi * (radius_px + 1) ** 2


def test_a_point_light_has_no_disc_and_no_glow(cut):
    cam = _camera(cut, point=True)
    off, on = _pair(cut, cam)
    sky = on.drawn & ~on.hit & ~on.water
    assert sky.sum() > 0.2 * sky.size
    assert np.array_equal(on.image[sky], off.image[sky])          # the plain sky
    m = on.hit & ~on.water                                        # haze towards the plain horizon
    f = A.haze_fraction(on.origin[m], on.direction[m], on.t[m], *_scales(cut))
    c = off.image[m][:, :3] / 255.0
    _check_prediction(on.image[m][:, :3], off.image[m][:, :3], f,
                      c * (1 - f[:, None]) + A.haze_colour(on.direction[m], None) * f[:, None], "point light")


@pytest.mark.parametrize("debug", ["heat", "exhausted", "normals"])
def test_debug_views_are_the_same_with_the_atmosphere_on_and_off(cut, debug):
    level = float(np.nanpercentile(cut.pages, 35))
    cam = _camera(cut, water=level)
    off = S.render_cut(cut, dict(cam, atmosphere=False), size=SIZE, mode="maxmip", debug=debug)
    on = S.render_cut(cut, dict(cam, atmosphere=True), size=SIZE, mode="maxmip", debug=debug)
    assert np.array_equal(on.image, off.image)


def test_bad_atmosphere_values_are_one_line_errors(cut):
    with pytest.raises(S.RenderError, match="atmosphere must be true, false, 'on' or 'off', got 'maybe'"):
        S.render_cut(cut, dict(_camera(cut), atmosphere="maybe"), size=(8, 6))


ENV = dict(os.environ, EGL_PLATFORM="surfaceless", PYOPENGL_PLATFORM="egl")
VIEW = "-122.08,37.09,800,6000,-135,12,50"     # the set (lon -122.17..-121.99, lat 37.02..37.16) from the south-west


def _cli(syn, tmp_path, name, *args):
    out, dump = tmp_path / f"{name}.png", tmp_path / f"{name}.npz"
    proc = subprocess.run([sys.executable, "-m", "server.cli", "render", str(syn), f"--view={VIEW}",
                           "--size", "96x64", "--out", str(out), "--dump", str(dump), *args],
                          cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300)
    return proc, out, dump


def test_cli_atmosphere_on_off_and_the_camera_key(syn, tmp_path):
    rc.gl_context_or_skip()
    p_off, png_off, dump = _cli(syn, tmp_path, "off", "--atmosphere", "off")
    assert p_off.returncode == 0, p_off.stderr
    (tmp_path / "cam.json").write_text(json.dumps({"atmosphere": "off"}))
    p_cam, png_cam, _ = _cli(syn, tmp_path, "cam", "--camera", str(tmp_path / "cam.json"))
    assert p_cam.returncode == 0, p_cam.stderr
    assert png_cam.read_bytes() == png_off.read_bytes()
    p_on, png_on, _ = _cli(syn, tmp_path, "on")            # the default: on
    assert p_on.returncode == 0, p_on.stderr
    from PIL import Image

    a = np.asarray(Image.open(png_off).convert("RGB"), int)
    b = np.asarray(Image.open(png_on).convert("RGB"), int)
    d = dict(np.load(dump))
    hit = d["hit"]
    t = d["t"]
    change = np.abs(a - b).max(axis=2)
    near, far = hit & (t <= np.nanpercentile(t[hit], 20)), hit & (t >= np.nanpercentile(t[hit], 80))
    print(f"cli: mean change near {change[near].mean():.1f}, far {change[far].mean():.1f} levels")
    assert change[far].mean() > 2 * change[near].mean() and change[far].mean() > 5
    bad, _, _ = _cli(syn, tmp_path, "bad", "--atmosphere", "maybe")
    assert bad.returncode == 2 and "--atmosphere" in bad.stderr and "maybe" in bad.stderr
