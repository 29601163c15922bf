"""The viewer in Firefox (Debian's firefox-esr) with WebGL2, against the real server and the Jacksboro sample.

Driven over W3C WebDriver by geckodriver (``cargo install geckodriver --locked --root .cargo-tools``)
through Python selenium, never a downloaded browser. Firefox's headless mode has no GL of its own
on Linux (Mozilla bug 1375585: "Exhausted GL driver options"); with an X display it gets Mesa's
llvmpipe over GLX, so the test starts a private Xvfb display (``xvfb`` package) unless ``DISPLAY``
is already set, and still runs Firefox with ``-headless`` (no window on that display).

WebDriver classic has no console log in Firefox, so errors come over WebDriver BiDi (geckodriver
speaks it; selenium's ``enable_bidi``), both ways from before the page's first script runs: a
listener installed as a BiDi preload script (``console.error``, ``error``, ``unhandledrejection``
into ``window.__ffErrors``), and BiDi's own console-message and JavaScript-error events.

Under CI=true a missing part (firefox-esr, geckodriver, Xvfb, selenium, web/dist) fails with the
reason; locally it skips. Pixels are compared in the canvas's own RGBA, top-down (``capture()``).
"""
from __future__ import annotations

import base64
import json
import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.browser.headless_frame import frame
from tests.helpers import REPO, require
from tests.python.server_harness import ServerProcess

FIREFOX = os.environ.get("HEIGHTCAST_FIREFOX") or shutil.which("firefox-esr") or shutil.which("firefox") or ""
GECKODRIVER = (os.environ.get("HEIGHTCAST_GECKODRIVER")
               or next((str(p) for p in [REPO / ".cargo-tools" / "bin" / "geckodriver"] if p.is_file()), None)
               or shutil.which("geckodriver") or "")
XVFB = shutil.which("Xvfb") or ""
DIST = REPO / "web" / "dist" / "index.html"
# the canvas is the viewport less the 290 px sidebar; llvmpipe's cost is per pixel, so keep it small
WINDOW = (900, 420)

pytestmark = pytest.mark.timeout(180)

# Installed in the page: records what a user's console would show as errors.
LISTEN = r"""() => {
if (!window.__ffErrors) {
  window.__ffErrors = [];
  const push = (s) => window.__ffErrors.push(s);
  const orig = console.error.bind(console);
  console.error = (...a) => { push("console.error: " + a.map(String).join(" ")); orig(...a); };
  window.addEventListener("error", (e) => push("error: " + (e.message || e.type) + " at " + (e.filename || "") + ":" + (e.lineno || 0)));
  window.addEventListener("unhandledrejection", (e) => push("unhandledrejection: " + String(e.reason)));
}
}"""

# Waits like tests/browser/harness.mjs waitReady: the dataset at its final zoom, a frame drawn, idle.
WAIT_READY = r"""
const [id, timeoutMs, done] = arguments;
const t0 = performance.now();
(async () => {
  for (;;) {
    const h = window.__heightcast;
    if (h) {
      const s = h.state();
      if (s.glError || s.serverError || s.loadError) return s;
      if (!s.loading && s.converged && s.frames > 0 && s.dataset === id) { await h.whenIdle(); return h.state(); }
    }
    if (performance.now() - t0 > timeoutMs) return { timeout: true, state: h ? h.state() : null };
    await new Promise((r) => setTimeout(r, 100));
  }
})().then(done, (e) => done({ exception: String(e) }));
"""

CAPTURE = "const done = arguments[arguments.length - 1]; window.__heightcast.capture().then(done, (e) => done({ exception: String(e) }));"


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """A private Xvfb display; its number comes back on a pipe (-displayfd), so no number is guessed."""
    r, w = os.pipe()
    proc = subprocess.Popen([XVFB, "-displayfd", str(w), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        raise RuntimeError(f"Xvfb gave no display number (exit {proc.poll()})")
    return proc, f":{number}"


def _rgba(img: dict) -> np.ndarray:
    assert "exception" not in img, f"capture() failed: {img}"
    px = np.frombuffer(base64.b64decode(img["base64"]), np.uint8)
    return px.reshape(img["height"], img["width"], 4)


def _beyond(a: np.ndarray, b: np.ndarray, tol: int = 2) -> float:
    """Share of pixels whose RGB differ by more than ``tol`` (of 255) in any channel."""
    assert a.shape == b.shape, f"images differ in size: {a.shape} vs {b.shape}"
    d = np.abs(a[..., :3].astype(np.int16) - b[..., :3].astype(np.int16)).max(axis=-1)
    return float((d > tol).mean())


@pytest.fixture(scope="module")
def firefox_session(tmp_path_factory):
    """(driver, server, jacksboro id, firefox log path): the real server with samples, Firefox on it."""
    require(bool(FIREFOX) and Path(FIREFOX).is_file(), "firefox-esr not installed (apt-get install firefox-esr)")
    require(bool(GECKODRIVER) and Path(GECKODRIVER).is_file(),
            "geckodriver not found (cargo install geckodriver --locked --root .cargo-tools, or HEIGHTCAST_GECKODRIVER)")
    require(bool(os.environ.get("DISPLAY")) or bool(XVFB),
            "no X display for Firefox's WebGL: set DISPLAY or apt-get install xvfb")
    require(DIST.is_file(), f"{DIST} missing: build the viewer (npx vite build --logLevel warn)")
    try:
        from selenium import webdriver
        from selenium.webdriver.firefox.options import Options
        from selenium.webdriver.firefox.service import Service
    except ImportError as e:
        require(False, f"selenium not installed in the venv ({e}); pip install -e '.[dev]'")

    tmp = tmp_path_factory.mktemp("firefox")
    server = ServerProcess(tmp / "data", samples=True).start()
    xvfb = None
    driver = None
    try:
        deadline = time.monotonic() + 120
        jacksboro = None
        while jacksboro is None:
            listing = httpx.get(server.url + "/api/datasets", timeout=10).json()
            jacksboro = next((d["id"] for d in listing if d["name"] == "jacksboro" and d["state"] in ("ready", "published")), None)
            if jacksboro is None:
                assert time.monotonic() < deadline, f"the jacksboro sample was not ready in 120 s: {listing}\n{server.log()}"
                time.sleep(0.25)

        env = dict(os.environ)
        if not env.get("DISPLAY"):
            xvfb, env["DISPLAY"] = _start_xvfb()
        env.pop("MOZ_HEADLESS", None)
        opts = Options()
        opts.binary_location = FIREFOX
        opts.add_argument("-headless")
        opts.add_argument("-profile")
        opts.add_argument(str(tmp / "profile"))
        (tmp / "profile").mkdir()
        # Firefox's defaults for WebGL (no webgl.force-enabled: llvmpipe over GLX is allowed as is);
        # only first-run and update noise is turned off
        for k, v in {
            "browser.shell.checkDefaultBrowser": False,
            "datareporting.policy.dataSubmissionEnabled": False,
            "toolkit.telemetry.reportingpolicy.firstRun": False,
            "app.update.enabled": False,
            "browser.startup.homepage_override.mstone": "ignore",
            "network.proxy.type": 0,
        }.items():
            opts.set_preference(k, v)
        opts.enable_bidi = True
        service = Service(executable_path=GECKODRIVER, log_output=str(tmp / "geckodriver.log"), env=env)
        driver = webdriver.Firefox(options=opts, service=service)
        driver.set_script_timeout(90)
        driver.set_window_size(290 + WINDOW[0], WINDOW[1])
        errors: list[str] = []
        driver.script.add_console_message_handler(
            lambda m: errors.append(f"console.{m.level}: {m.text}") if m.level == "error" else None)
        driver.script.add_javascript_error_handler(lambda m: errors.append(f"javascript error: {m.text}"))
        driver.script.add_preload_script(LISTEN)
        yield driver, server, jacksboro, errors
    finally:
        if driver is not None:
            driver.quit()
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(10)
        server.stop()


def test_firefox_webgl2_draws_jacksboro_and_dda_equals_maxmip(firefox_session):
    driver, server, jacksboro, bidi_errors = firefox_session
    t0 = time.monotonic()
    driver.get(f"{server.url}/?testhook=1#ds={jacksboro}")
    assert driver.execute_script("return Array.isArray(window.__ffErrors)"), "the preload listener is in the page"
    s = driver.execute_async_script(WAIT_READY, jacksboro, 60000)
    assert not s.get("timeout") and "exception" not in s, f"viewer not ready in Firefox: {s}"
    assert not (s["glError"] or s["serverError"] or s["loadError"]), f"viewer error: {s}"
    ready_s = time.monotonic() - t0
    print(f"# firefox: jacksboro ready in {ready_s:.1f} s, first frame {s['firstFrameMs']:.0f} ms, "
          f"zoom {s['zoom']}, texture {s['texture']}, canvas {s['canvas']}")

    # WebGL2 is what draws, not a WebGL1 fallback
    assert s["webgl2"] is True
    gl = driver.execute_script(
        "const g = window.__heightcast.app.renderer.gl;"
        "return { is2: g instanceof WebGL2RenderingContext, version: g.getParameter(g.VERSION),"
        " cbf: !!g.getExtension('EXT_color_buffer_float'), renderer: g.getParameter(g.RENDERER) };")
    print(f"# firefox GL: {gl}")
    assert gl["is2"] and gl["version"].startswith("WebGL 2.0"), gl

    # terrain on the canvas: not blank, not uniform, and a good share of it differs from the background
    img = _rgba(driver.execute_async_script(CAPTURE))
    assert img.shape[:2] == (s["canvas"][1], s["canvas"][0])
    rgb = img[..., :3].astype(np.float64)
    lum = rgb @ np.array([0.299, 0.587, 0.114])
    distinct = len(np.unique((img[..., 0].astype(np.uint32) << 16) | (img[..., 1].astype(np.uint32) << 8) | img[..., 2]))
    print(f"# firefox pixel stats: std {lum.std():.1f}, distinct {distinct}")
    assert lum.std() > 15, f"not uniform: luminance std {lum.std()}"
    assert distinct > 2000, f"not blank: {distinct} distinct colours"
    terrain = float((np.abs(rgb - rgb[0, 0]).sum(axis=-1) > 30).mean())
    assert terrain > 0.15, f"terrain covers {100 * terrain:.1f} % of the canvas"

    # a grazing view where the traversal matters: classic differs from dda, dda equals maxmip
    w, h = s["texture"]
    driver.execute_async_script(
        "const [v, done] = arguments; window.__heightcast.setView(v).then(() => done(true));",
        {"target": [w / 2, h / 2, 0], "distance": 0.9 * max(w, h), "elevation": 4, "azimuth": 160})
    shots = {}
    for mode in ("classic", "dda", "maxmip"):
        driver.execute_async_script(
            "const [m, done] = arguments;"
            " window.__heightcast.set({ mode: m, shadows: 'off', debug: 'none' }).then(() => done(true));", mode)
        shots[mode] = _rgba(driver.execute_async_script(CAPTURE))
    cd = _beyond(shots["classic"], shots["dda"])
    dm = _beyond(shots["dda"], shots["maxmip"])
    print(f"# firefox grazing view: classic vs dda {100 * cd:.2f} %, dda vs maxmip {100 * dm:.3f} % pixels beyond 2/255")
    assert cd > 0.005, f"classic should differ from dda on a grazing view (got {cd})"
    assert dm < 0.0005, f"dda and maxmip should give the same image in Firefox (got {dm} beyond 2/255)"
    settings = driver.execute_script("return window.__heightcast.state().settings")
    assert settings["mode"] == "maxmip"

    # no JavaScript errors, from before the first script: the preload listener and BiDi's events
    driver.set_window_size(290 + WINDOW[0], WINDOW[1])
    errors = driver.execute_script("return window.__ffErrors")
    assert errors == [], f"JavaScript errors in Firefox (page listener): {errors}"
    assert bidi_errors == [], f"JavaScript errors in Firefox (WebDriver BiDi): {bidi_errors}"


def test_firefox_streams_what_the_cli_renders_for_the_same_view(firefox_session, tmp_path):
    """The viewer in Firefox streams what ``heightcast render TILESET --view V --budget-mb N --sse
    PX`` renders (as tests/browser/viewer.test.mjs checks in Chromium): the server's Jacksboro tile
    folder opened at a URL-hash ``v=`` view, the CLI given the same ``v=`` value, budget and sse on a
    picture of the canvas's size. The two residencies pick the same cut; normals and the hit mask
    agree off texel sides, and fetch counts (decoded from the heat map) on most pixels and in the
    mean. (Each host builds its own camera matrices, so rays differ in their last bits.)"""
    driver, server, jacksboro, bidi_errors = firefox_session
    folder = server.data_dir / "samples" / "jacksboro"
    assert (folder / "tilejson.json").is_file(), f"jacksboro's tile folder {folder}"
    west, south, east, north = json.loads((folder / "tilejson.json").read_text())["bounds"]
    view = f"{(west + east) / 2:.6f},{(south + north) / 2:.6f},400,30000,60,35,45"
    budget, sse = 192, 1
    driver.set_window_size(290 + 400, 260)  # a smaller canvas: both hosts' cost is per pixel
    driver.get(f"{server.url}/?testhook=1&budget={budget}#ds={jacksboro}&v={view}&exaggeration=1")
    s = driver.execute_async_script(WAIT_READY, jacksboro, 60000)
    assert not s.get("timeout") and "exception" not in s, f"viewer not ready in Firefox: {s}"
    # the panel floats over the canvas and shifts the target off centre; hidden, the lens is centred as the CLI's
    driver.execute_async_script(
        "const [v, done] = arguments; window.__heightcast.app.panel.gui.domElement.style.display = 'none';"
        " window.__heightcast.setViewHash(v).then(() => done(true));", view)
    s = driver.execute_script("return window.__heightcast.state()")
    w, h = s["canvas"]
    assert s["targetPixel"] == [w / 2, h / 2], f"no lens shift: {s['targetPixel']} on {w}x{h}"
    az, el = math.radians(s["settings"]["sunAzimuth"]), math.radians(s["settings"]["sunElevation"])
    sun = [math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)]
    for mode, surface, debug, shadows in (("dda", "voxel", "normals", "off"), ("maxmip", "bilinear", "fetches", "hard")):
        label = f"{mode}/{surface}/{debug}/shadows {shadows}"
        driver.execute_async_script(
            "const [c, done] = arguments; window.__heightcast.set(c).then(() => done(true));",
            {"mode": mode, "surface": surface, "debug": debug, "shadows": shadows})
        got = _rgba(driver.execute_async_script(CAPTURE))
        st = driver.execute_script("return window.__heightcast.state()")
        assert st["converged"] and st["settings"]["exaggeration"] == 1, label
        f = frame(folder, tmp_path / label.replace("/", "_").replace(" ", "_"), view=view, mode=mode, surface=surface,
                  debug=debug, size=f"{w}x{h}", budget_mb=budget, sse=sse,
                  camera={"light": {"kind": "sun", "direction": sun, "shadows": "none" if shadows == "off" else shadows}})
        want, hit, edge, meta = f["image"], f["hit"], f["edge"], f["meta"]
        assert got.shape == want.shape, label
        assert (st["stream"]["pagesDrawn"], st["stream"]["zooms"], st["stream"]["pagesWanted"]) == \
            (meta["drawn"], meta["zooms"], meta["wanted"]), f"{label}: the same cut: browser {st['stream']}, CLI {meta}"
        assert hit.mean() > 0.3, f"{label}: the view should be mostly terrain"
        if debug == "normals":
            # a miss is black inside the box and the clear colour outside it (neither a unit normal's colour)
            rgb = got[..., :3].astype(int)
            miss = (rgb == 0).all(axis=-1) | (np.abs(rgb - [191, 209, 230]) <= 2).all(axis=-1)
            disagree = int((hit == miss).sum())
            d = np.abs(rgb - want[..., :3].astype(int)).max(axis=-1)
            off = hit & ~edge
            beyond = int((d[off] > 2).sum())
            print(f"# firefox parity {label}: {int(hit.sum())} terrain pixels, {int(edge.sum())} on a side, "
                  f"{disagree} hit in one host only; of the others {beyond} differ by more than 2/255; "
                  f"{meta['drawn']} pages, zooms {meta['zooms']}")
            assert edge.sum() < 0.3 * hit.sum()
            assert disagree <= 0.002 * hit.sum(), f"{label}: {disagree} pixels are terrain in one host only"
            assert beyond <= 0.005 * off.sum(), f"{label}: {beyond} of {int(off.sum())} pixels differ"
        else:
            # heat: red = 1.5 * fetches / heat_max up to 2/3 of full scale
            ok = hit & (got[..., 0] < 250) & (want[..., 0] < 250)
            fb = got[..., 0][ok] / 255 / 1.5 * meta["heat_max"]
            fh = want[..., 0][ok] / 255 / 1.5 * meta["heat_max"]
            same = float((np.abs(fb - fh) < 0.5).mean())
            print(f"# firefox parity {label}: {int(ok.sum())} pixels, {100 * same:.1f} % with the same fetch count, "
                  f"mean fetches {fb.mean():.2f} vs {fh.mean():.2f}")
            assert ok.sum() > 0.9 * hit.sum()
            assert same >= 0.85, f"{label}: only {100 * same:.1f} % of pixels made the same number of fetches"
            assert abs(fb.sum() - fh.sum()) <= 0.01 * fh.sum()
    driver.set_window_size(290 + WINDOW[0], WINDOW[1])
    errors = driver.execute_script("return window.__ffErrors")
    assert errors == [], f"JavaScript errors in Firefox (page listener): {errors}"
    assert bidi_errors == [], f"JavaScript errors in Firefox (WebDriver BiDi): {bidi_errors}"
