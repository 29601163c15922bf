// Browser tests of the viewer against the real server (`heightcast serve` on a loopback port,
// fresh data folder, the samples it registers on first start) in Debian's Chromium, WebGL2 on
// SwiftShader. One server and one browser for the whole file; tests run in order.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, mkdtempSync, readdirSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { before, describe, test } from "node:test";
import {
  diffImages,
  compareToHeadless,
  headlessFrameArrays,
  pixelStats,
  PYTHON,
  REPO,
  require,
  serverAndBrowser,
  TEST_DATA,
  TOKEN,
  waitReady,
  waitForDatasetNamed,
  watchConsole,
} from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro", "fractal"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

/** Every test starts here: the parts are present (or CI fails), the setup worked. */
const ready = (t) => suite.ready(t);

async function openPage(hash = "") {
  const page = await browser.context.newPage();
  const watch = watchConsole(page);
  const response = await page.goto(`${server.url}/?testhook=1${hash}`);
  return { page, watch, response };
}

/** [width, height] from a PNG's IHDR chunk. */
function pngSize(buf) {
  assert.deepEqual([...buf.subarray(0, 8)], [137, 80, 78, 71, 13, 10, 26, 10], "a PNG signature");
  return [buf.readUInt32BE(16), buf.readUInt32BE(20)];
}

const capture = (page) => page.evaluate(() => window.__heightcast.capture());
const state = (page) => page.evaluate(() => window.__heightcast.state());

describe("viewer in Chromium against the real server", () => {
  test("platform: the built page opens with a WebGL2 context, under its CSP, without console errors", async (t) => {
    if (!ready(t)) return;
    const { page, watch, response } = await openPage();
    assert.equal(response.status(), 200);
    const csp = response.headers()["content-security-policy"] ?? "";
    assert.match(csp, /script-src 'self'(;|$)/, `the page's CSP allows only its own scripts: ${csp}`);
    const html = await response.text();
    for (const tag of html.match(/<script\b[^>]*>/g) ?? []) assert.match(tag, /\bsrc=/, `no inline script: ${tag}`);
    const s = await waitReady(page);
    assert.equal(s.webgl2, true);
    const probe = await page.evaluate(() => {
      const gl = document.createElement("canvas").getContext("webgl2");
      return gl ? { version: gl.getParameter(gl.VERSION), floatRT: !!gl.getExtension("EXT_color_buffer_float") } : null;
    });
    assert.ok(probe, "a WebGL2 context");
    assert.match(probe.version, /WebGL 2/);
    assert.equal(probe.floatRT, true);
    t.diagnostic(`WebGL: ${probe.version}; max texture ${s.maxTextureSize}`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("without ?testhook=1 the page draws the terrain and neither fetches nor installs the test hook", async (t) => {
    if (!ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    const requested = [];
    page.on("request", (r) => requested.push(r.url()));
    await page.goto(`${server.url}/#ds=${jacksboro.id}`);
    // a frame of the fine level was drawn: the frame-time line names its zoom, the progress is gone
    await page.waitForFunction(() => /zoom 11$/.test(document.getElementById("frame-time").textContent) && document.getElementById("load").hidden, null, { timeout: 60000 });
    assert.equal(await page.evaluate(() => typeof window.__heightcast), "undefined", "no test hook on the page");
    const scripts = requested.filter((u) => /\.js(\?|$)/.test(u)).map((u) => new URL(u).pathname);
    assert.ok(scripts.some((p) => /^\/assets\/index-.*\.js$/.test(p)), `the main chunk was loaded: ${scripts}`);
    assert.deepEqual(scripts.filter((p) => p.includes("test_hook")), [], "the hook's chunk was never fetched");
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("the picker shows a sample's thumbnail once the server has one (it polls while thumbnails are missing)", async (t) => {
    if (!ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    // the first two catalogue answers have no thumbnails yet, as before the server's artifacts job ran
    let answers = 0;
    await page.route("**/api/datasets", async (route) => {
      const res = await route.fetch();
      const list = await res.json();
      answers++;
      if (answers <= 2) for (const d of list) d.thumbnail_url = null;
      await route.fulfill({ response: res, json: list });
    });
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}`);
    await page.waitForFunction(() => document.querySelectorAll("#dataset-list li.dataset .thumb-none").length >= 2);
    const t0 = Date.now();
    await page.waitForFunction(
      () => {
        const imgs = [...document.querySelectorAll("#dataset-list li.dataset img")];
        return imgs.length >= 2 && imgs.every((i) => i.complete && i.naturalWidth > 0);
      },
      null,
      { timeout: 15000 },
    );
    t.diagnostic(`thumbnails shown ${Date.now() - t0} ms after the picker drew placeholders, after ${answers} catalogue answers`);
    assert.ok(answers >= 3, `the catalogue was asked again (${answers} answers)`);
    // and the polling stops once nothing is missing
    const settled = answers;
    await new Promise((r) => setTimeout(r, 3000)); // over one POLL_MS
    assert.equal(answers, settled, "no more catalogue requests once every thumbnail is there");
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("opens the Jacksboro sample: streamed coarse to fine, terrain on the canvas, max chains right, first frame time logged", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    const s = await waitReady(page, jacksboro.id);
    t.diagnostic(
      `time to first frame (Jacksboro, localhost): ${s.firstFrameMs.toFixed(0)} ms (goal < 2000 ms); ` +
        `full-resolution detail frame at ${s.finalFrameMs.toFixed(0)} ms; steps ${JSON.stringify(s.timings)}`,
    );
    console.log(`# heightcast time to first frame, Jacksboro: ${s.firstFrameMs.toFixed(0)} ms (goal < 2000 ms)`);
    assert.ok(s.firstFrameMs < 30000, `first frame after ${s.firstFrameMs} ms`);
    // streamed: the first frame drew coarse pages, the converged view draws the set's finest zoom
    t.diagnostic(`stream ${JSON.stringify(s.stream)}`);
    assert.equal(s.zoom, 11, "Jacksboro's finest zoom is drawn once converged");
    assert.equal(s.stream.maxzoom, 11);
    assert.ok(Math.max(...s.stream.firstFrameZooms) < 11, `the first frame drew coarser pages: zooms ${s.stream.firstFrameZooms}`);
    assert.ok(s.stream.firstFrameMs < s.stream.convergedMs, `first frame ${s.stream.firstFrameMs} ms before the converged one ${s.stream.convergedMs} ms`);
    assert.equal(s.stream.complete, true);
    assert.ok(s.stream.residentBytes <= s.stream.budgetBytes && s.stream.allocatedBytes <= s.stream.budgetBytes);
    const img = await capture(page);
    const st = pixelStats(img);
    t.diagnostic(`pixel stats ${JSON.stringify(st)}`);
    assert.ok(st.std > 15, `not uniform: luminance std ${st.std}`);
    assert.ok(st.distinct > 2000, `not blank: ${st.distinct} distinct colours`);
    // a good share of the canvas is terrain, not sky: compare with the empty background
    const px = Buffer.from(img.base64, "base64");
    const corner = [px[0], px[1], px[2]];
    let terrain = 0;
    for (let i = 0; i < img.width * img.height; i++) {
      if (Math.abs(px[i * 4] - corner[0]) + Math.abs(px[i * 4 + 1] - corner[1]) + Math.abs(px[i * 4 + 2] - corner[2]) > 30) terrain++;
    }
    assert.ok(terrain / (img.width * img.height) > 0.15, `terrain covers ${((100 * terrain) / (img.width * img.height)).toFixed(1)} % of the canvas`);
    // the uploaded pages' max chains: each drawn page's top level read back from the GPU, against the CPU's max
    const chain = await page.evaluate(() => window.__heightcast.chainTop());
    assert.ok(chain.levels >= 4, `${chain.levels} pages drawn`);
    assert.equal(chain.top, chain.cpuMax);
    assert.deepEqual(watch.errors, []);
    await page.close();

    // a device with few array layers (?maxlayers=12 stands in for MAX_ARRAY_TEXTURE_LAYERS): the
    // page arrays take that many layers, the readout says so, and the view settles inside them
    const small = await browser.context.newPage();
    const w2 = watchConsole(small);
    await small.goto(`${server.url}/?testhook=1&maxlayers=12#ds=${jacksboro.id}`);
    const s2 = await waitReady(small, jacksboro.id);
    t.diagnostic(`layer limit 12: ${JSON.stringify(s2.stream)}; readout ${s2.streamReadout}`);
    assert.equal(s2.stream.layers, 12);
    assert.match(s2.stream.layersCappedBy, /MAX_ARRAY_TEXTURE_LAYERS 12/);
    assert.match(s2.streamReadout, /12 pages: MAX_ARRAY_TEXTURE_LAYERS 12/);
    assert.ok(s2.stream.maxResidentBytes <= 12 * 699048, `at most 12 pages resident (${s2.stream.maxResidentBytes} B)`);
    assert.ok(s2.stream.pagesDrawn > 0 && !s2.stream.holes, "a cut drawn without holes");
    assert.deepEqual(w2.errors, []);
    await small.close();
  });

  test("on a grazing view classic differs from dda, and dda equals maxmip (no budget exhausted); an eye inside the box sees terrain", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    const s = await waitReady(page, jacksboro.id);
    const [w, h] = s.texture;
    await page.evaluate(
      ([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0], distance: 0.9 * Math.max(w, h), elevation: 4, azimuth: 160 }),
      [w, h],
    );
    const shots = {};
    for (const mode of ["classic", "dda", "maxmip"]) {
      await page.evaluate((mode) => window.__heightcast.set({ mode, shadows: "off", debug: "none" }), mode);
      shots[mode] = await capture(page);
    }
    const cd = diffImages(shots.classic, shots.dda);
    const dm = diffImages(shots.dda, shots.maxmip);
    t.diagnostic(`classic vs dda: ${(100 * cd.any).toFixed(2)} % pixels differ; dda vs maxmip: ${(100 * dm.any).toFixed(3)} % differ, ${(100 * dm.beyond).toFixed(3)} % by more than 2/255`);
    assert.ok(cd.beyond > 0.005, `classic should differ from dda on a grazing view (got ${cd.beyond})`);
    assert.ok(dm.beyond < 0.0005, `dda and maxmip should give the same image (got ${dm.beyond} beyond 2/255)`);
    // the eye inside the box (below the highest peak, a few texels over the ground): still terrain
    await page.evaluate(() => window.__heightcast.set({ mode: "maxmip" }));
    const inside = await page.evaluate(async () => {
      const a = window.__heightcast.app;
      const [w, h] = a.extent();
      // the ground under the box's centre, from the finest level on screen
      const z = a.heightUnder(Math.floor(w / 2) + 0.5, Math.floor(h / 2) + 0.5) + 3;
      await window.__heightcast.setView({ target: [w / 2, h / 2, z], distance: 2, elevation: 5, azimuth: 60 });
      const p = a.drawParams();
      const box = a.renderer.rayBox(p);
      return { z: z + 2 * Math.sin((5 * Math.PI) / 180), top: box.max[2], img: await window.__heightcast.capture() };
    });
    assert.ok(inside.z < inside.top, `the eye (${inside.z}) is inside the box (top ${inside.top})`);
    const ist = pixelStats(inside.img);
    assert.ok(ist.std > 5 && ist.distinct > 200, `terrain seen from inside the box: ${JSON.stringify(ist)}`);
    for (const mode of ["dda", "maxmip"]) {
      await page.evaluate((mode) => window.__heightcast.set({ mode, debug: "exhausted" }), mode);
      const img = await capture(page);
      const px = Buffer.from(img.base64, "base64");
      let red = 0;
      for (let i = 0; i < img.width * img.height; i++) if (px[i * 4] === 255 && px[i * 4 + 1] === 0 && px[i * 4 + 2] === 0) red++;
      assert.equal(red, 0, `${mode}: ${red} pixels ran out of budget`);
    }
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("dragging changes the view, and the URL hash reproduces it in a new page", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    await waitReady(page, jacksboro.id);
    const before = await state(page);
    const img0 = await capture(page);
    const box = await page.locator("#view").boundingBox();
    const cx = box.x + box.width / 2;
    const cy = box.y + box.height / 2;
    await page.mouse.move(cx, cy);
    await page.mouse.down();
    await page.mouse.move(cx + 80, cy + 30, { steps: 4 });
    await page.mouse.up();
    // right-drag pans
    await page.mouse.move(cx, cy);
    await page.mouse.down({ button: "right" });
    await page.mouse.move(cx - 40, cy + 20, { steps: 2 });
    await page.mouse.up({ button: "right" });
    await page.mouse.wheel(0, -200);
    await page.evaluate(() => window.__heightcast.whenIdle());
    const afterDrag = await state(page);
    assert.notEqual(afterDrag.view.azimuth, before.view.azimuth, "orbit changed the azimuth");
    assert.notEqual(afterDrag.view.elevation, before.view.elevation, "orbit changed the elevation");
    assert.notDeepEqual(afterDrag.view.target, before.view.target, "right-drag panned");
    assert.ok(afterDrag.view.distance < before.view.distance, "the wheel zoomed in");
    const img1 = await capture(page);
    assert.ok(diffImages(img0, img1).any > 0.05, "the picture changed");
    // settings travel in the hash too
    await page.evaluate(() => window.__heightcast.set({ surface: "voxel", exaggeration: 3, shadows: "penumbra" }));
    await page.waitForFunction(() => location.hash.includes("v=") && location.hash.includes("surface=voxel"));
    const s1 = await state(page);
    const img2 = await capture(page);

    const other = await openPage(s1.hash);
    const s2 = await waitReady(other.page, jacksboro.id);
    assert.deepEqual(s2.settings, s1.settings);
    for (const k of ["lon", "lat", "height"]) assert.ok(Math.abs(s2.geoView.target[k] - s1.geoView.target[k]) <= 1e-6 * Math.max(1, Math.abs(s1.geoView.target[k])), `target ${k}`);
    for (const key of ["distance", "azimuth", "elevation", "fovy"]) {
      assert.ok(Math.abs(s2.geoView[key] - s1.geoView[key]) <= 1e-6 * Math.max(1, Math.abs(s1.geoView[key])), `${key}: ${s2.geoView[key]} vs ${s1.geoView[key]}`);
    }
    assert.equal(s2.geoView.projection, s1.geoView.projection);
    assert.equal(s2.hash, s1.hash, "the reopened page writes back the same hash");
    const img3 = await capture(other.page);
    const d = diffImages(img2, img3);
    assert.ok(d.beyond < 0.002, `the same view gives the same picture (${d.beyond} of pixels differ)`);
    // an edited hash (a pasted link) applies at once
    await other.page.evaluate(() => (location.hash = location.hash.replace(/&?mode=[a-z]+/, "") + "&mode=dda"));
    await other.page.waitForFunction(() => window.__heightcast.state().settings.mode === "dda");
    await other.page.evaluate(() => window.__heightcast.whenIdle());
    // keyboard: + zooms in, an arrow orbits
    const k0 = (await state(other.page)).view;
    await other.page.locator("#view").focus();
    await other.page.keyboard.press("+");
    await other.page.keyboard.press("ArrowLeft");
    await other.page.evaluate(() => window.__heightcast.whenIdle());
    const k1 = (await state(other.page)).view;
    assert.ok(k1.distance < k0.distance, "+ zoomed in");
    assert.notEqual(k1.azimuth, k0.azimuth, "ArrowLeft orbited");
    // ctrl-drag places the point light above the terrain under the cursor (a spot with terrain
    // under it and 30 px to its right: the orbit centre need not be over the map)
    const obox = await other.page.locator("#view").boundingBox();
    const spot = await other.page.evaluate(() => {
      const a = window.__heightcast.app;
      const [w, h] = [a.canvas.clientWidth, a.canvas.clientHeight];
      for (let y = h / 2; y < h; y += 10) for (let x = w / 4; x < (3 * w) / 4; x += 10) if (a.pick(x, y) && a.pick(x + 30, y)) return [x, y];
      return null;
    });
    assert.ok(spot, "terrain somewhere on the canvas");
    const unlit = await capture(other.page);
    await other.page.keyboard.down("Control");
    await other.page.mouse.move(obox.x + spot[0], obox.y + spot[1]);
    await other.page.mouse.down();
    await other.page.mouse.move(obox.x + spot[0] + 30, obox.y + spot[1], { steps: 2 });
    await other.page.mouse.up();
    await other.page.keyboard.up("Control");
    const lit = (await state(other.page)).settings;
    assert.equal(lit.light, "point");
    assert.ok(Array.isArray(lit.pointLight) && lit.pointLight.length === 3, "the point light has a place");
    assert.ok(diffImages(unlit, await capture(other.page)).beyond > 0.05, "the point light changes the picture");
    // the screenshot button downloads a PNG of the view
    const [download] = await Promise.all([other.page.waitForEvent("download"), other.page.locator("#screenshot").click()]);
    assert.match(download.suggestedFilename(), /\.png$/);
    const file = await download.path();
    const head = readFileSync(file).subarray(0, 8);
    assert.deepEqual([...head], [137, 80, 78, 71, 13, 10, 26, 10]);
    const canvasSize = (await state(other.page)).canvas;
    assert.deepEqual(pngSize(readFileSync(file)), canvasSize, "the button's PNG has the canvas's size");
    // the panel's screenshot folder: a chosen width, the height from the canvas's aspect
    await other.page.evaluate(() => {
      const c = window.__heightcast.app.panel.gui.controllersRecursive();
      c.find((x) => x._name === "width px").setValue(320);
      c.find((x) => x._name === "height px").setValue(0);
    });
    const [sizedDownload] = await Promise.all([
      other.page.waitForEvent("download"),
      other.page.evaluate(() => window.__heightcast.app.panel.gui.controllersRecursive().find((x) => x._name === "save PNG").$button.click()),
    ]);
    assert.deepEqual(pngSize(readFileSync(await sizedDownload.path())), [320, Math.round((320 * canvasSize[1]) / canvasSize[0])], "the panel's PNG has the chosen width");
    const sized = await other.page.evaluate(() => window.__heightcast.screenshotSize(200, 120));
    assert.equal(sized.type, "image/png");
    assert.ok(sized.bytes > 1000);
    assert.deepEqual(watch.errors, []);
    assert.deepEqual(other.watch.errors, []);
    await other.page.close();
    await page.close();
  });

  test("touch: one finger orbits, two fingers pinch to zoom and move together to pan", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    await waitReady(page, jacksboro.id);
    // real touch input through the DevTools protocol: Chromium turns it into touch pointer events
    const cdp = await page.context().newCDPSession(page);
    await cdp.send("Emulation.setTouchEmulationEnabled", { enabled: true, maxTouchPoints: 5 });
    const box = await page.locator("#view").boundingBox();
    const cx = box.x + box.width * 0.4;
    const cy = box.y + box.height * 0.5;
    const touch = async (type, points) =>
      cdp.send("Input.dispatchTouchEvent", { type, touchPoints: points.map(([x, y], id) => ({ x, y, id })) });
    const gesture = async (from, to, steps = 6) => {
      await touch("touchStart", from);
      for (let k = 1; k <= steps; k++) {
        await touch("touchMove", from.map(([x, y], i) => [x + ((to[i][0] - x) * k) / steps, y + ((to[i][1] - y) * k) / steps]));
      }
      await touch("touchEnd", []);
      await page.evaluate(() => window.__heightcast.whenIdle());
      return (await state(page)).view;
    };
    const v0 = (await state(page)).view;
    const v1 = await gesture([[cx, cy]], [[cx + 90, cy + 40]]);
    assert.notEqual(v1.azimuth, v0.azimuth, "a one-finger drag orbits (azimuth)");
    assert.notEqual(v1.elevation, v0.elevation, "a one-finger drag orbits (elevation)");
    assert.deepEqual(v1.target, v0.target, "orbiting keeps the target");
    // fingers spreading apart about where the target is drawn: zoom in, no pan
    const [tx, ty] = (await state(page)).targetPixel;
    const mx = box.x + tx;
    const my = box.y + ty;
    const v2 = await gesture([[mx - 15, my], [mx + 15, my]], [[mx - 45, my], [mx + 45, my]]);
    assert.ok(v2.distance < 0.5 * v1.distance, `a pinch out zooms in: ${v1.distance} -> ${v2.distance}`);
    assert.equal(v2.azimuth, v1.azimuth, "a pinch does not orbit");
    const drift = Math.hypot(...[0, 1, 2].map((k) => v2.target[k] - v1.target[k]));
    assert.ok(drift < 1e-6 * v1.distance, `a pinch about the centre keeps the target (moved ${drift} texels)`);
    // about a point beside it: the zoom goes towards the fingers, so the target moves
    const v2b = await gesture([[mx - 100, my + 60], [mx - 40, my + 60]], [[mx - 130, my + 60], [mx - 10, my + 60]]);
    assert.ok(Math.hypot(...[0, 1, 2].map((k) => v2b.target[k] - v2.target[k])) > 0.05 * v2b.distance,
      "a pinch off the centre zooms towards the fingers");
    // both fingers moving together: pan, no zoom
    const v3 = await gesture([[cx - 40, cy], [cx + 40, cy]], [[cx + 20, cy + 50], [cx + 100, cy + 50]]);
    assert.ok(Math.abs(v3.distance - v2b.distance) < 1e-9 * v2b.distance, "moving together keeps the distance");
    assert.equal(v3.azimuth, v2b.azimuth, "moving together does not orbit");
    const moved = Math.hypot(...[0, 1, 2].map((k) => v3.target[k] - v2b.target[k]));
    assert.ok(moved > 0, "two fingers moving together pan the target");
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("layout: the default view frames the map beside the open panel, the page shows the canvas under the panel's column, reset and projection buttons", async (t) => {
    if (!ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    // tall enough that the panel (about 380 px) leaves canvas below it
    await page.setViewportSize({ width: 880, height: 560 });
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}`);
    await waitReady(page, jacksboro.id);
    await page.evaluate(() => window.__heightcast.whenIdle());
    const img = await capture(page);
    const geo = await page.evaluate(() => {
      const c = document.getElementById("view").getBoundingClientRect();
      const p = document.querySelector(".lil-root").getBoundingClientRect();
      return { cx: c.left, cy: c.top, cw: c.width, px: p.left, py: p.top, pw: p.width, pb: p.bottom };
    });
    assert.ok(geo.pb < 560, `the panel (bottom ${geo.pb}) leaves canvas below it`);
    // 1. no terrain under the panel's column: the default view fits the free part of the canvas
    const px = Buffer.from(img.base64, "base64");
    const sky = [px[0], px[1], px[2]];
    const isSky = (x, y) => {
      const i = (y * img.width + x) * 4;
      return Math.abs(px[i] - sky[0]) + Math.abs(px[i + 1] - sky[1]) + Math.abs(px[i + 2] - sky[2]) <= 6;
    };
    const x0 = Math.floor(geo.px - geo.cx);
    let covered = 0;
    for (let y = 0; y < img.height; y++) for (let x = x0; x < img.width; x++) if (!isSky(x, y)) covered++;
    let terrain = 0;
    for (let y = 0; y < img.height; y++) for (let x = 0; x < x0; x++) if (!isSky(x, y)) terrain++;
    t.diagnostic(`terrain pixels under the panel's column ${covered}; beside it ${((100 * terrain) / (x0 * img.height)).toFixed(1)} % of the free area`);
    assert.equal(covered, 0, "no terrain behind the panel");
    assert.ok(terrain > 0.25 * x0 * img.height, `the map fills the free part (${terrain} px)`);
    // 2. what the page shows below the panel is the canvas (Chromium once culled it: a band of page background)
    const shot = (await page.screenshot()).toString("base64");
    const band = await page.evaluate(
      async ([shot, g, cap]) => {
        // (no fetch of a data: URL: the page's CSP allows connections to its own origin only)
        const png = Uint8Array.from(atob(shot), (ch) => ch.charCodeAt(0));
        const bmp = await createImageBitmap(new Blob([png], { type: "image/png" }));
        const c = new OffscreenCanvas(bmp.width, bmp.height);
        const ctx = c.getContext("2d");
        ctx.drawImage(bmp, 0, 0);
        const page = ctx.getImageData(0, 0, bmp.width, bmp.height).data;
        const canvas = Uint8Array.from(atob(cap.base64), (ch) => ch.charCodeAt(0));
        // the HUD boxes drawn over the canvas (readouts, the measure tool) are not the canvas: left out
        const huds = [...document.querySelectorAll("#stage .hud")].map((e) => e.getBoundingClientRect()).filter((r) => r.width > 0 && r.height > 0);
        const overHud = (x, y) => huds.some((r) => x >= r.left - 1 && x <= r.right + 1 && y >= r.top - 1 && y <= r.bottom + 1);
        let n = 0;
        let bad = 0;
        for (let y = Math.ceil(g.pb) + 2; y < g.cy + cap.height - 2; y += 2) {
          for (let x = Math.ceil(g.px) + 2; x < g.px + g.pw - 2; x += 2) {
            if (overHud(x, y)) continue;
            const i = (y * bmp.width + x) * 4;
            const j = ((y - g.cy) * cap.width + (x - g.cx)) * 4;
            n++;
            if (Math.abs(page[i] - canvas[j]) + Math.abs(page[i + 1] - canvas[j + 1]) + Math.abs(page[i + 2] - canvas[j + 2]) > 9) bad++;
          }
        }
        return { n, bad };
      },
      [shot, geo, img],
    );
    assert.ok(band.n > 1000, `compared ${band.n} pixels below the panel`);
    assert.equal(band.bad, 0, `${band.bad} of ${band.n} page pixels below the panel are not the canvas's`);
    // 3. the map sits beside the panel by a lens shift, not by moving the orbit centre off the map:
    // the target is near the map's centre and is drawn at the centre of the free part
    const s0 = await state(page);
    const [w, h] = s0.texture;
    t.diagnostic(`target ${s0.view.target.map((v) => v.toFixed(1))} on a ${w}x${h} map, drawn at ${s0.targetPixel.map((v) => v.toFixed(0))} px`);
    assert.ok(Math.abs(s0.view.target[0] - w / 2) < 0.05 * Math.max(w, h), `target x ${s0.view.target[0]} near the map centre ${w / 2}`);
    assert.ok(Math.abs(s0.view.target[1] - h / 2) < 0.1 * Math.max(w, h), `target y ${s0.view.target[1]} near the map centre ${h / 2}`);
    assert.ok(Math.abs(s0.targetPixel[0] - x0 / 2) < 12, `the target is drawn at the free part's centre (${s0.targetPixel[0]} vs ${x0 / 2} px)`);
    // 4. reset view after orbiting returns to the default view; the projection button flips it
    const v0 = (await state(page)).view;
    await page.evaluate(() => window.__heightcast.setView({ azimuth: 70, elevation: 70, distance: 300 }));
    await page.locator("#reset-view").click();
    const v1 = (await state(page)).view;
    for (const k of ["distance", "azimuth", "elevation"]) assert.ok(Math.abs(v1[k] - v0[k]) < 1e-6 * Math.max(1, Math.abs(v0[k])), `reset ${k}: ${v1[k]} vs ${v0[k]}`);
    for (let k = 0; k < 3; k++) assert.ok(Math.abs(v1.target[k] - v0.target[k]) < 1e-6 * Math.max(1, Math.abs(v0.target[k])));
    assert.equal(await page.locator("#toggle-projection").textContent(), "Orthographic");
    await page.locator("#toggle-projection").click();
    assert.equal((await state(page)).view.projection, "orthographic");
    assert.equal(await page.locator("#toggle-projection").textContent(), "Perspective");
    const ortho = await capture(page);
    assert.ok(diffImages(img, ortho).beyond > 0.05, "the orthographic picture differs from the perspective one");
    await page.waitForFunction(() => location.hash.includes("p=o"));
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("every panel control changes the picture as it should (driven through the panel's own controls)", async (t) => {
    if (!ready(t)) return;
    // a small canvas (300×300 beside the sidebar): SwiftShader's cost is per pixel, and this takes ~20 frames
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.setViewportSize({ width: 590, height: 300 });
    // at=0: the atmosphere off, so the grey ramp's terrain stays grey and the sky one colour (the
    // atmosphere's own checks: tests/browser/atmosphere.test.mjs)
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&at=0`);
    const s = await waitReady(page, jacksboro.id);
    // the panel's controllers by label: setValue fires the same onChange a user's edit does
    const setCtl = (name, value) =>
      page.evaluate(
        ([name, value]) => {
          const c = window.__heightcast.app.panel.gui.controllersRecursive().find((c) => c._name === name);
          if (!c) throw new Error(`no panel control named ${name}`);
          c.setValue(value);
        },
        [name, value],
      );
    const select = (label, value) => page.locator(".lil-controller", { hasText: label }).locator("select").selectOption(value);
    const px = (img) => Buffer.from(img.base64, "base64");
    // a top-down orthographic view of the whole map: every canvas pixel maps to one ground point
    const [w, h] = s.texture;
    await page.evaluate(
      ([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0], distance: 0.75 * Math.max(w, h), elevation: 60, azimuth: 180, projection: "orthographic" }),
      [w, h],
    );
    await select("shadows", "off");
    await setCtl("sun elevation °", 12);
    const base = await capture(page);
    const differs = async (what, min = 0.02) => {
      const img = await capture(page);
      const d = diffImages(base, img);
      t.diagnostic(`${what}: ${(100 * d.beyond).toFixed(1)} % of pixels changed`);
      assert.ok(d.beyond > min, `${what} changes the picture (${(100 * d.beyond).toFixed(2)} % of pixels)`);
      return img;
    };
    // shadows: each kind darkens something, and the three kinds are not the same picture
    const shadow = {};
    for (const kind of ["hard", "translucent", "penumbra"]) {
      await select("shadows", kind);
      shadow[kind] = await differs(`shadows ${kind}`);
    }
    assert.ok(diffImages(shadow.hard, shadow.translucent).beyond > 0.01, "translucent shadows differ from hard ones");
    assert.ok(diffImages(shadow.hard, shadow.penumbra).beyond > 0.01, "penumbra shadows differ from hard ones");
    await select("shadows", "off");
    await select("kind (ctrl-drag: point)", "point");
    await differs("light sun → point (above the box centre)");
    assert.equal((await state(page)).settings.light, "point");
    await select("kind (ctrl-drag: point)", "sun");
    await setCtl("sun azimuth °", 135);
    await differs("sun azimuth 315° → 135°");
    await setCtl("sun azimuth °", 315);
    await setCtl("vertical exaggeration", 6);
    await differs("exaggeration 2 → 6");
    await setCtl("vertical exaggeration", 2);
    await select("surface model", "voxel");
    await differs("surface bilinear → voxel", 0.01);
    await select("surface model", "bilinear");
    // colour ramp: grey makes every terrain pixel grey (the sky is the corner's colour)
    await select("colour ramp", "grey");
    const grey = px(await differs("ramp dataset → grey"));
    const sky = [grey[0], grey[1], grey[2]];
    let terrain = 0;
    let greyish = 0;
    for (let i = 0; i < grey.length; i += 4) {
      if (grey[i] === sky[0] && grey[i + 1] === sky[1] && grey[i + 2] === sky[2]) continue;
      terrain++;
      if (Math.max(grey[i], grey[i + 1], grey[i + 2]) - Math.min(grey[i], grey[i + 1], grey[i + 2]) <= 3) greyish++;
    }
    assert.ok(terrain > 0.3 * (grey.length / 4) && greyish > 0.97 * terrain, `grey ramp: ${greyish} of ${terrain} terrain pixels grey`);
    await select("colour ramp", "dataset");
    // water: on at mid height changes the pixels whose ground is below the level, not those above
    const [lo, hi] = await page.evaluate(() => window.__heightcast.app.heightRange());
    const level = (lo + hi) / 2;
    await setCtl("level (m)", level);
    assert.deepEqual(diffImages(base, await capture(page)), { any: 0, beyond: 0 }, "the level alone (water off) changes nothing");
    // like with like: water on below every height is the dry picture
    await page.evaluate((l) => window.__heightcast.set({ waterLevel: l, water: true }), lo - 50);
    const dry = await capture(page);
    await setCtl("level (m)", level);
    const wet = await capture(page);
    const grid = await page.evaluate(() => {
      const a = window.__heightcast.app;
      const out = [];
      const [cw, ch] = [a.canvas.clientWidth, a.canvas.clientHeight];
      for (let y = 8; y < ch; y += 16) for (let x = 8; x < cw; x += 16) {
        const r = a.pick(x, y);
        if (r) out.push([Math.round((x * a.canvas.width) / cw), Math.round((y * a.canvas.height) / ch), r.elevation]);
      }
      return out;
    });
    const pd = px(dry);
    const pw = px(wet);
    const changed = ([x, y]) => {
      const i = (y * dry.width + x) * 4;
      return Math.max(Math.abs(pd[i] - pw[i]), Math.abs(pd[i + 1] - pw[i + 1]), Math.abs(pd[i + 2] - pw[i + 2])) > 2;
    };
    // a margin around the level: the CPU pick and the shader differ at the shoreline's pixels
    const below = grid.filter((g) => g[2] < level - 15);
    const above = grid.filter((g) => g[2] > level + 15);
    const wetBelow = below.filter(changed).length / below.length;
    const wetAbove = above.filter(changed).length / above.length;
    t.diagnostic(`water at ${level.toFixed(1)} m: ${(100 * wetBelow).toFixed(1)} % of ${below.length} points below changed, ${(100 * wetAbove).toFixed(1)} % of ${above.length} above`);
    assert.ok(below.length > 20 && above.length > 20, `points on both sides of the level (${below.length} / ${above.length})`);
    assert.ok(wetBelow > 0.95, `water covers the ground below its level (${wetBelow})`);
    assert.ok(wetAbove < 0.05, `and leaves the ground above it (${wetAbove})`);
    await setCtl("on", false);
    // debug views
    await select("debug view", "exhausted");
    const ex = px(await differs("debug exhausted"));
    const pb = px(base);
    let lifted = 0;
    for (let i = 0; i < pb.length; i += 4) {
      let ok = true;
      for (let c = 0; c < 3; c++) if (Math.abs(ex[i + c] - (64 + 0.5 * pb[i + c])) > 2.5) ok = false;
      if (ok) lifted++;
    }
    assert.ok(lifted > 0.97 * (pb.length / 4), `the budget view shows 0.25 + 0.5 × the shaded colour where no ray ran out (${lifted} of ${pb.length / 4})`);
    await select("debug view", "normals");
    const nm = px(await differs("debug normals"));
    let up = 0;
    let n = 0;
    for (let i = 0; i < nm.length; i += 4) {
      if (nm[i] === 0 && nm[i + 1] === 0 && nm[i + 2] === 0) continue; // a miss
      n++;
      if (nm[i + 2] >= 126) up++; // n.z ≥ 0 on a heightfield
    }
    assert.ok(n > 0.3 * (nm.length / 4) && up > 0.99 * n, `normals face up: ${up} of ${n}`);
    await select("debug view", "fetches");
    const heatMaxmip = await differs("debug fetches (maxmip)");
    await select("traversal", "dda");
    const heatDda = await capture(page);
    const hd = diffImages(heatMaxmip, heatDda);
    t.diagnostic(`fetch heat map dda vs maxmip: ${(100 * hd.beyond).toFixed(1)} % of pixels differ`);
    assert.ok(hd.beyond > 0.2, `dda fetches more than maxmip: the heat maps differ (${hd.beyond})`);
    // the panel edits reached the settings and the hash
    const end = await state(page);
    assert.equal(end.settings.mode, "dda");
    assert.equal(end.settings.debug, "fetches");
    await page.waitForFunction(() => location.hash.includes("mode=dda"));
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("the elevation readout under the cursor matches the dataset's tile at that point", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    let s = await waitReady(page, jacksboro.id);
    await page.evaluate(() => window.__heightcast.set({ surface: "voxel" }));
    s = await state(page);
    const [w, h] = s.texture;
    // look almost straight down, orthographic, at the middle of one texel
    const cell = [Math.floor(w * 0.4) + 0.5, Math.floor(h * 0.6) + 0.5];
    await page.evaluate(
      ([x, y]) => window.__heightcast.setView({ target: [x, y, 0], distance: 60, elevation: 89.5, azimuth: 180, projection: "orthographic" }),
      cell,
    );
    const box = await page.locator("#view").boundingBox();
    const [tx, ty] = (await state(page)).targetPixel; // where the target is drawn (beside the panel)
    await page.mouse.move(box.x + tx, box.y + ty);
    const r = await page.waitForFunction(() => window.__heightcast.readout().value, null, { timeout: 10000 }).then((h) => h.jsonValue());
    const text = await page.locator("#readout").textContent();
    assert.match(text, /elevation -?\d+\.\d m/);
    assert.match(text, /° N .*° W/);
    assert.match(text, /distance \d/);
    // the independent reading: the server's height tile at this lon/lat, decoded by OpenImageIO
    // and the Terrarium formula, with the tiler's own Web Mercator maths
    const py = `
import sys, json, math, urllib.request, tempfile
import numpy as np, OpenImageIO as oiio
from ingest.tiles import tile_for_lonlat, lonlat_to_mercator, tile_bounds, tile_resolution
lon, lat, z, base, ds = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
t = tile_for_lonlat(lon, lat, z)
data = urllib.request.urlopen(f"{base}/api/datasets/{ds}/height/{z}/{t.x}/{t.y}.png").read()
with tempfile.NamedTemporaryFile(suffix=".png") as f:
    f.write(data); f.flush()
    px = oiio.ImageBuf(f.name).get_pixels(oiio.UINT8)
b = tile_bounds(z, t.x, t.y)
mx, my = lonlat_to_mercator(lon, lat)
res = tile_resolution(z)
col, row = int(math.floor((float(mx) - b.xmin) / res)), int(math.floor((b.ymax - float(my)) / res))
r, g, bl, a = (int(v) for v in px[row, col])
print(json.dumps({"height": None if a == 0 else r * 256 + g + bl / 256 - 32768, "col": col, "row": row}))
`;
    // the readout comes from the finest resident level: the zoom of the page the ray hit
    assert.equal(r.zoom, 11, `the readout's hit is on the finest zoom (${r.zoom})`);
    const out = spawnSync(PYTHON, ["-c", py, String(r.lon), String(r.lat), String(r.zoom), server.url, jacksboro.id], { encoding: "utf8" });
    assert.equal(out.status, 0, out.stderr);
    const ref = JSON.parse(out.stdout);
    t.diagnostic(`readout ${r.elevation} m at ${r.lat}, ${r.lon}; tile pixel (${ref.col}, ${ref.row}) = ${ref.height} m`);
    assert.notEqual(ref.height, null);
    assert.ok(Math.abs(r.elevation - ref.height) < 1e-3, `readout ${r.elevation} m vs the tile's ${ref.height} m`);
    // the distance readout: eye plane to the hit, metres (the eye is 60 texels from a target at z = 0)
    const sc = await page.evaluate(() => ({ hs: window.__heightcast.app.heightScale(), mpt: window.__heightcast.app.frame().metresPerTexel }));
    const el = (89.5 * Math.PI) / 180;
    const expected = Math.hypot(60 * Math.cos(el) * sc.mpt, (60 * Math.sin(el)) / sc.hs - r.elevation);
    assert.ok(Math.abs(r.distance - expected) < 0.01 * expected, `distance readout ${r.distance} m vs ${expected} m`);
    // the scale bar: its length on screen spans its label's ground distance (measured by two CPU picks)
    const bar = await page.evaluate(() => ({
      px: document.getElementById("scalebar-bar").getBoundingClientRect().width,
      label: document.getElementById("scalebar-label").textContent,
      metresPerTexel: window.__heightcast.app.frame().metresPerTexel,
    }));
    const m = bar.label.match(/^([\d.]+) (m|km)$/);
    assert.ok(m, `scale bar label ${bar.label}`);
    const labelled = Number(m[1]) * (m[2] === "km" ? 1000 : 1);
    const ends = await page.evaluate((half) => {
      const a = window.__heightcast.app;
      const [cx, cy] = [a.canvas.clientWidth / 2, a.canvas.clientHeight / 2];
      return [a.pick(cx - half, cy), a.pick(cx + half, cy)];
    }, bar.px / 2);
    const ground = Math.hypot(ends[1].position[0] - ends[0].position[0], ends[1].position[1] - ends[0].position[1]) * bar.metresPerTexel;
    t.diagnostic(`scale bar ${bar.label} over ${bar.px} px; two picks that far apart are ${ground.toFixed(2)} m apart`);
    assert.ok(Math.abs(ground - labelled) < 0.03 * labelled, `scale bar ${bar.label} spans ${ground} m`);
    assert.match(await page.locator("#frame-time").textContent(), /^\d+\.\d ms · \d+×\d+ · zoom \d+$/);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("uploading a USGS DEM from the shared data ends with the new dataset open", async (t) => {
    if (!ready(t)) return;
    const file = join(TEST_DATA, "San_Fran_North.dem");
    if (!require(t, existsSync(file), `test data not found at ${file} (set HEIGHTCAST_TEST_DATA)`)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    await waitReady(page, jacksboro.id);
    await page.locator("#file-input").setInputFiles(file);
    // the token is asked once, in the page's dialog
    await page.locator("#token-input").fill(TOKEN);
    await page.locator("#token-ok").click();
    await page.waitForFunction(() => ["done", "failed"].includes(window.__heightcast.state().upload.state), null, { timeout: 180000 });
    const up = (await state(page)).upload;
    assert.equal(up.state, "done", `upload ended ${up.state}: ${up.error}`);
    const s = await waitForDatasetNamed(page, "San_Fran_North");
    assert.ok(s.datasets.some((d) => d.id === s.dataset), "the new dataset is in the picker");
    assert.equal(await page.locator("#upload-progress").evaluate((e) => e.value), 1, "the progress bar ran to the end");
    assert.match(await page.locator("#upload-label").textContent(), /is ready/);
    assert.equal(await page.locator(`#dataset-list li.active`).getAttribute("data-id"), s.dataset, "the picker marks it open");
    assert.equal(await page.evaluate(() => sessionStorage.getItem("heightcast.token")), TOKEN, "the token is kept for the session");
    const st = pixelStats(await capture(page));
    assert.ok(st.std > 10 && st.distinct > 500, `the new dataset shows terrain: ${JSON.stringify(st)}`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("a bad file dropped on the page shows the server's own error", async (t) => {
    if (!ready(t)) return;
    const bytes = Buffer.from("this is not a DEM, a GeoTIFF or an image\n".repeat(40));
    // what the server says about these bytes, asked directly
    const direct = await fetch(`${server.url}/api/datasets?filename=notes.dem`, {
      method: "POST",
      headers: { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/octet-stream" },
      body: bytes,
    });
    assert.ok(direct.status >= 400 && direct.status < 500, `the server refuses it (${direct.status})`);
    const detail = (await direct.json()).detail;
    assert.equal(typeof detail, "string");
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    await waitReady(page, jacksboro.id);
    await page.evaluate((token) => sessionStorage.setItem("heightcast.token", token), TOKEN);
    watch.expectError(new RegExp(`status of ${direct.status}`)); // the browser logs the refused request
    await page.evaluate((b64) => {
      const bin = atob(b64);
      const u8 = Uint8Array.from(bin, (c) => c.charCodeAt(0));
      const dt = new DataTransfer();
      dt.items.add(new File([u8], "notes.dem", { type: "application/octet-stream" }));
      window.dispatchEvent(new DragEvent("drop", { dataTransfer: dt, bubbles: true, cancelable: true }));
    }, bytes.toString("base64"));
    await page.waitForFunction(() => window.__heightcast.state().upload.state === "failed", null, { timeout: 30000 });
    const shown = await page.locator("#upload-error").textContent();
    assert.ok(shown.includes(detail), `the page shows the server's words: ${shown} / ${detail}`);
    assert.ok(await page.locator("#upload-error").isVisible());
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("the viewer streams what `heightcast render --view` renders: the same v= view, budget and sse give the same cut and pixels", async (t) => {
    if (!ready(t)) return;
    // One real tile set (the server's own Jacksboro folder) in two hosts: the viewer streams the
    // URL-hash view v= inside its budget (residency, node table and stream.fragment.glsl in the
    // browser, SwiftShader), and the real CLI renders the same v= value with the same budget and
    // sse on a picture of the canvas's size (server/headless/stream + stream_render, Mesa's
    // llvmpipe). The two residencies must pick the same cut (a mixed z10/z11 one here), and the
    // frames must agree: the hit masks, normals and shaded colours off texel and cell sides (there
    // float rounding decides between two texels, patches or a voxel's top and wall, and each host
    // builds its own matrices), and the fetch counts on most pixels and in the mean.
    const folder = join(server.dataDir, "data", "samples", "jacksboro");
    assert.ok(existsSync(join(folder, "tilejson.json")), `jacksboro's tile folder ${folder}`);
    const tj = JSON.parse(readFileSync(join(folder, "tilejson.json"), "utf-8"));
    const [west, south, east, north] = tj.bounds;
    // LON,LAT,H,DIST,AZ,EL,FOV: an oblique view over the whole quad, 30 km away
    const v = [((west + east) / 2).toFixed(6), ((south + north) / 2).toFixed(6), 400, 30000, 60, 35, 45].join(",");
    const BUDGET = 192;
    const SSE = 1;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.setViewportSize({ width: 640, height: 220 }); // the canvas: the viewport less the sidebar
    await page.goto(`${server.url}/?testhook=1&budget=${BUDGET}#ds=${jacksboro.id}&v=${v}&exaggeration=1`);
    await waitReady(page, jacksboro.id, 120000);
    // the panel floats over the canvas and shifts the target off centre; hidden, the lens is centred as the CLI's
    await page.evaluate(async (v) => {
      window.__heightcast.app.panel.gui.domElement.style.display = "none";
      await window.__heightcast.setViewHash(v);
    }, v);
    const s0 = await state(page);
    const [W, H] = s0.canvas;
    assert.deepEqual(s0.targetPixel, [W / 2, H / 2], "no lens shift");
    const rad = Math.PI / 180;
    const sun = [Math.sin(s0.settings.sunAzimuth * rad) * Math.cos(s0.settings.sunElevation * rad),
      Math.cos(s0.settings.sunAzimuth * rad) * Math.cos(s0.settings.sunElevation * rad), Math.sin(s0.settings.sunElevation * rad)];
    const dir = mkdtempSync(join(tmpdir(), "heightcast-view-parity-"));
    const cases = [
      { mode: "dda", surface: "voxel", debug: "normals", shadows: "off" },
      { mode: "maxmip", surface: "bilinear", debug: "none", shadows: "hard" },
      { mode: "maxmip", surface: "bilinear", debug: "fetches", shadows: "hard" },
    ];
    const n = W * H;
    for (const c of cases) {
      const label = `${c.mode}/${c.surface}/${c.debug}/shadows ${c.shadows}`;
      const t0 = Date.now();
      await page.evaluate((c) => window.__heightcast.set(c), c);
      const img = await capture(page);
      const st = await state(page);
      const tb = Date.now() - t0;
      assert.equal(st.converged, true, `${label}: converged`);
      assert.equal(st.settings.exaggeration, 1);
      const out = join(dir, label.replace(/[^\w]+/g, "_"));
      const light = { light: { kind: "sun", direction: sun, shadows: c.shadows === "off" ? "none" : c.shadows } };
      writeFileSync(join(dir, "light.json"), JSON.stringify(light));
      const t1 = Date.now();
      const run = spawnSync(PYTHON, [join("tests", "browser", "headless_frame.py"), folder, out, `--view=${v}`, "--mode", c.mode,
        "--surface", c.surface, "--debug", c.debug, "--size", `${W}x${H}`, "--budget-mb", String(BUDGET), "--sse", String(SSE),
        "--camera", join(dir, "light.json")],
      { cwd: REPO, encoding: "utf-8", env: { ...process.env, EGL_PLATFORM: "surfaceless", PYOPENGL_PLATFORM: "egl" } });
      assert.equal(run.status, 0, `heightcast render --view ${label}: ${run.stderr}`);
      const meta = JSON.parse(readFileSync(join(out, "frame.json"), "utf-8"));
      const hp = readFileSync(join(out, "frame.rgba"));
      const hit = readFileSync(join(out, "hit.u8"));
      const edge = readFileSync(join(out, "edge.u8"));
      const bp = Buffer.from(img.base64, "base64");
      assert.equal(bp.length, hp.length, `${label}: frame sizes`);
      // the same cut: pages drawn, their zooms, the wanted leaves, inside the same budget
      const where = `headless ${meta.drawn} pages (zooms ${meta.zooms}) on ${meta.gl_renderer}, browser ${st.stream.pagesDrawn} (zooms ${st.stream.zooms}); ` +
        `browser ${tb} ms, CLI ${Date.now() - t1} ms`;
      assert.equal(st.stream.pagesDrawn, meta.drawn, `${label}: pages drawn; ${where}`);
      assert.deepEqual(st.stream.zooms, meta.zooms, `${label}: zooms; ${where}`);
      assert.equal(st.stream.pagesWanted, meta.wanted, `${label}: pages wanted; ${where}`);
      assert.ok(meta.resident_bytes <= BUDGET * (1 << 20) && st.stream.residentBytes <= BUDGET * (1 << 20));
      const hits = hit.reduce((k, x) => k + x, 0);
      let edges = 0;
      for (let i = 0; i < n; i++) edges += edge[i];
      assert.ok(hits > 0.3 * n, `${label}: mostly terrain (${hits} of ${n} pixels)`);
      assert.ok(edges < 0.3 * hits, `${label}: ${edges} of ${hits} hits on a side`);
      const maxDiff = (i) => Math.max(Math.abs(hp[4 * i] - bp[4 * i]), Math.abs(hp[4 * i + 1] - bp[4 * i + 1]), Math.abs(hp[4 * i + 2] - bp[4 * i + 2]));
      if (c.debug === "normals") {
        // a miss is black inside the box and the clear colour outside it (neither is a unit normal's colour)
        const miss = (i) => (bp[4 * i] === 0 && bp[4 * i + 1] === 0 && bp[4 * i + 2] === 0) ||
          (Math.abs(bp[4 * i] - 191) <= 2 && Math.abs(bp[4 * i + 1] - 209) <= 2 && Math.abs(bp[4 * i + 2] - 230) <= 2);
        let disagree = 0;
        let beyond = 0;
        for (let i = 0; i < n; i++) {
          if (Boolean(hit[i]) === miss(i)) disagree++;
          else if (hit[i] && !edge[i] && maxDiff(i) > 2) beyond++;
        }
        t.diagnostic(`${label}: ${hits} headless hits, ${edges} on a side; ${disagree} pixels hit in one host only, ` +
          `${beyond} of the others differ by more than 2/255; ${where}`);
        assert.ok(disagree <= 0.002 * hits, `${label}: ${disagree} pixels are terrain in one host only`);
        assert.ok(beyond <= 0.005 * (hits - edges), `${label}: ${beyond} of ${hits - edges} normals off a side differ by more than 2/255`);
      } else if (c.debug === "none") {
        let beyond = 0;
        for (let i = 0; i < n; i++) if (hit[i] && !edge[i] && maxDiff(i) > 3) beyond++;
        t.diagnostic(`${label}: ${hits} headless hits, ${edges} on a side; ${beyond} of the others differ by more than 3/255; ${where}`);
        assert.ok(beyond <= 0.01 * (hits - edges), `${label}: ${beyond} of ${hits - edges} shaded pixels off a side differ by more than 3/255`);
      } else {
        // heat: red = 1.5 * fetches / heat_max up to 2/3 of full scale, so fetches = R / 255 / 1.5 * heat_max
        const fetches = (x) => (x / 255 / 1.5) * meta.heat_max;
        let counted = 0;
        let same = 0;
        let sumB = 0;
        let sumH = 0;
        for (let i = 0; i < n; i++) {
          if (!hit[i] || bp[4 * i] >= 250 || hp[4 * i] >= 250) continue;
          counted++;
          const fb = fetches(bp[4 * i]);
          const fh = fetches(hp[4 * i]);
          sumB += fb;
          sumH += fh;
          if (Math.abs(fb - fh) < 0.5) same++;
        }
        t.diagnostic(`${label}: ${counted} hits below the heat map's saturation, ${same} with the same fetch count; ` +
          `mean fetches browser ${(sumB / counted).toFixed(2)}, headless ${(sumH / counted).toFixed(2)}; ${where}`);
        assert.ok(counted > 0.9 * hits, `${label}: ${counted} of ${hits} hits decodable`);
        assert.ok(same >= 0.85 * counted, `${label}: only ${same} of ${counted} pixels made the same number of fetches`);
        assert.ok(Math.abs(sumB - sumH) <= 0.01 * sumH, `${label}: mean fetches ${sumB / counted} vs ${sumH / counted}`);
      }
    }
    rmSync(dir, { recursive: true, force: true });
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("a tileable (wrapping) set streams: the fractal sample converges, repeats beyond its edges, and no single-texture program is compiled", async (t) => {
    if (!ready(t)) return;
    const fractal = server.datasets.find((d) => d.name === "fractal");
    assert.ok(fractal, "the fractal sample is listed");
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    // every shader source the page compiles, from before its first script
    await page.addInitScript(() => {
      window.__shaderSources = [];
      const orig = WebGL2RenderingContext.prototype.shaderSource;
      WebGL2RenderingContext.prototype.shaderSource = function (shader, source) {
        window.__shaderSources.push(source);
        return orig.call(this, shader, source);
      };
    });
    await page.goto(`${server.url}/?testhook=1#ds=${fractal.id}&shadows=off`);
    const s = await waitReady(page, fractal.id, 120000);
    const tj = await (await fetch(`${server.url}/api/datasets/${fractal.id}/tilejson.json`)).json();
    assert.equal(tj.wrap, true, "the sample is tileable");
    t.diagnostic(`fractal: ${JSON.stringify(s.stream)}`);
    assert.equal(s.converged, true);
    assert.equal(s.stream.complete, true);
    assert.ok(s.zoom >= tj.minzoom && s.zoom <= tj.maxzoom, `zoom ${s.zoom}`);
    assert.ok(s.stream.tileErrors === 0 && s.stream.pagesDrawn > 0);
    // across the seam: a top-down orthographic view (from the south: east to the right) half a
    // period wide centred on the window's west edge (its left half the copy west of the window)
    // against one centred three quarters across (its right half the window's east quarter, which
    // that copy repeats); normals, so that neither light nor haze enters, and a miss is black
    const [w, h] = s.texture;
    const [W, H] = s.canvas;
    const shots = [];
    for (const cx of [0, 0.75]) {
      await page.evaluate(async (v) => {
        await window.__heightcast.set({ debug: "normals" });
        await window.__heightcast.setView(v);
        await window.__heightcast.whenIdle();
      }, { target: [cx * w, h / 2, 0], distance: (0.25 * w) / ((W / H) * Math.tan((22.5 * Math.PI) / 180)), azimuth: 180, elevation: 89, fovy: 45, projection: "orthographic" });
      shots.push({ img: await capture(page), st: await state(page) });
    }
    const [seam, east] = shots.map((x) => Buffer.from(x.img.base64, "base64"));
    let misses = 0;
    let beyond = 0;
    const half = W / 2;
    for (let row = 0; row < H; row++)
      for (let k = 0; k < W; k++) {
        const i = 4 * (row * W + k);
        if (seam[i] === 0 && seam[i + 1] === 0 && seam[i + 2] === 0) misses++;
        if (k >= half) continue;
        const j = 4 * (row * W + k + half);
        if (Math.max(Math.abs(seam[i] - east[j]), Math.abs(seam[i + 1] - east[j + 1]), Math.abs(seam[i + 2] - east[j + 2])) > 2) beyond++;
      }
    t.diagnostic(`seam view: ${JSON.stringify(shots[0].st.stream)}; ${misses} sky pixels; its west half against the east quarter: ${beyond} of ${half * H} pixels differ by more than 2/255`);
    assert.equal(shots[0].st.view.target[0], 0, "the orbit target stays in the window");
    assert.ok(shots.every((x) => x.st.converged), "both views converge");
    assert.equal(misses, 0, "no hole in the copy west of the window");
    assert.ok(beyond <= 0.002 * half * H, `the copy repeats the window: ${beyond} of ${half * H} pixels differ`);
    assert.ok(pixelStats(shots[1].img).distinct > 500, "terrain (normals) in view");
    // one program draws: the stream program, never the single texture's (its sampler uHeights)
    const sources = await page.evaluate(() => window.__shaderSources);
    assert.ok(sources.some((x) => /\buPages\b/.test(x)), "the stream program was compiled");
    const single = sources.filter((x) => /\buHeights\b/.test(x));
    assert.equal(single.length, 0, `no single-texture program compiled (${single.length} sources declare uHeights)`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("streaming: inside a 6 MB budget the view refines without a hole in any frame and converges, and a second view evicts pages to stay inside it; the readout shows pages and MB", async (t) => {
    if (!ready(t)) return;
    // a top-down orthographic view of the quad's interior: every canvas pixel is terrain at every
    // level, so a sky pixel in any frame (sampled after every frame by the hook) is a hole
    const tj = await (await fetch(`${server.url}/api/datasets/${jacksboro.id}/tilejson.json`)).json();
    const [w, s_, e, n] = tj.bounds;
    const view = (dx, dy, dist) => [(w + e) / 2 + dx, (s_ + n) / 2 + dy, 300, dist, -90, 89, 45].join(",");
    const v = view(0, 0, 3500);
    const BUDGET = 6; // MiB: 10 pages, fewer than the two views need together
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1&budget=${BUDGET}&watchholes=1#ds=${jacksboro.id}&v=${v}&p=o`);
    const st = await waitReady(page, jacksboro.id, 120000);
    const holes = await page.evaluate(() => window.__heightcast.holes());
    t.diagnostic(`${BUDGET} MB: ${JSON.stringify(st.stream)}; ${holes.frames} frames watched, worst ${holes.worst} sky pixels; readout "${st.streamReadout}"`);
    assert.ok(holes.frames >= 2, `frames were watched during refinement (${holes.frames})`);
    assert.equal(holes.worst, 0, `frame ${holes.worstFrame} showed ${holes.worst} sky pixels inside the terrain`);
    const MiB = 1 << 20;
    assert.equal(st.stream.budgetBytes, BUDGET * MiB);
    assert.equal(st.stream.layers, Math.floor((BUDGET * MiB) / 699048), "the arrays hold what the budget pays for");
    assert.ok(st.stream.allocatedBytes <= BUDGET * MiB, `page arrays ${st.stream.allocatedBytes} B within ${BUDGET} MiB`);
    assert.ok(st.stream.maxResidentBytes <= BUDGET * MiB, `resident bytes peaked at ${st.stream.maxResidentBytes} B`);
    assert.ok(Math.max(...holes.resident) <= BUDGET * MiB, "and within the budget at every frame");
    assert.equal(st.stream.complete, true, "the view converged: the drawn cut is the wanted cut");
    assert.equal(st.zoom, 11, "to the finest zoom");
    assert.ok(st.stream.tileErrors === 0 && st.stream.tilesFetched > 0 && st.stream.bytesDownloaded > 0);
    assert.ok(st.stream.convergedMs !== null && st.stream.firstFrameMs <= st.stream.convergedMs);
    const m = st.streamReadout.match(/^pages (\d+) resident \/ (\d+) needed · ([\d.]+) of ([\d.]+) MB/);
    assert.ok(m, `readout: ${st.streamReadout}`);
    assert.equal(Number(m[1]), st.stream.pagesResident);
    assert.equal(Number(m[2]), st.stream.pagesWanted);
    assert.equal(Number(m[4]), BUDGET);
    assert.ok(Math.abs(Number(m[3]) - st.stream.residentBytes / MiB) < 0.06);
    assert.ok(await page.locator("#stream-readout").isVisible());
    // a second view of the interior (set through the hook as a v= value, as bench/ does): other
    // pages, so some of the first view's are evicted; still no hole, still inside the budget
    const first = await page.evaluate(() => window.__heightcast.app.stream.drawnKeys());
    const v2 = view(0.02, -0.025, 3500);
    const again = await page.evaluate(async (v) => {
      await window.__heightcast.setViewHash(v, true);
      return { s: window.__heightcast.state(), holes: window.__heightcast.holes(), drawn: window.__heightcast.app.stream.drawnKeys() };
    }, v2);
    t.diagnostic(`second view: ${JSON.stringify(again.s.stream)}; ${again.holes.frames} frames watched in all, worst ${again.holes.worst}`);
    assert.ok(Math.abs(again.s.geoView.target.lon - ((w + e) / 2 + 0.02)) < 1e-9 && again.s.converged, `setViewHash: ${JSON.stringify(again.s.geoView)}`);
    assert.equal(again.s.stream.complete, true);
    assert.ok(again.drawn.some((k) => !first.includes(k)), "the second view draws other pages");
    assert.ok(again.s.stream.tilesFetched > st.stream.tilesFetched, "fetched for the second view");
    assert.ok(st.stream.pagesResident + (again.s.stream.tilesFetched - st.stream.tilesFetched) / 2 > st.stream.layers, "more pages than the arrays hold were needed in all");
    assert.ok(again.s.stream.maxResidentBytes <= BUDGET * MiB, `resident bytes peaked at ${again.s.stream.maxResidentBytes} B`);
    assert.equal(again.holes.worst, 0, `frame ${again.holes.worstFrame} showed ${again.holes.worst} sky pixels`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("streaming: a view that sees none of the set settles on an empty cut (the sky alone, no stale picture) and comes back", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    const s0 = await waitReady(page, jacksboro.id);
    const [w, h] = s0.texture;
    const onSet = await capture(page);
    // top-down, orthographic, five set widths west of it: the residency wants nothing
    const away = await page.evaluate(async (v) => {
      const hk = window.__heightcast;
      const frames = hk.state().frames;
      await hk.setView(v);
      await hk.whenIdle();
      return { s: hk.state(), frames, img: await hk.capture() };
    }, { target: [-5 * w, h / 2, 0], distance: h / 4, azimuth: 0, elevation: 89, fovy: 45, projection: "orthographic" });
    const gone = diffImages(onSet, away.img).beyond;
    t.diagnostic(`away: ${JSON.stringify(away.s.stream)}; ${(100 * gone).toFixed(1)} % of pixels changed, ${JSON.stringify(pixelStats(away.img))}`);
    assert.equal(away.s.converged, true, "the empty view converges (the frame loop goes idle)");
    assert.equal(away.s.stream.pagesDrawn, 0);
    assert.equal(away.s.stream.pagesWanted, 0);
    assert.ok(away.s.frames > away.frames, "a frame was drawn for it");
    assert.ok(gone > 0.1, "the old picture (its terrain) is gone");
    assert.ok(pixelStats(away.img).distinct < 50, `no terrain: ${JSON.stringify(pixelStats(away.img))}`);
    // and back to the set: its pages again, converged
    const back = await page.evaluate(async (v) => {
      await window.__heightcast.setView(v);
      await window.__heightcast.whenIdle();
      return window.__heightcast.state();
    }, s0.view);
    assert.equal(back.converged, true);
    assert.ok(back.stream.pagesDrawn > 0 && back.stream.complete);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("streaming: ?budget= sets the budget, a bad one says so in one line and uses 192 MB; a screenshot waits for the view's pages", async (t) => {
    if (!ready(t)) return;
    const bad = await browser.context.newPage();
    const w1 = watchConsole(bad);
    await bad.goto(`${server.url}/?testhook=1&budget=lots#ds=${jacksboro.id}`);
    // a screenshot asked before the view has its pages resolves only once it has them
    await bad.waitForFunction(() => window.__heightcast?.app.stream, null, { polling: 10 });
    const shot = await bad.evaluate(async () => {
      const h = window.__heightcast;
      const before = h.state().converged;
      const b = await h.screenshotSize(200, 120);
      return { before, after: h.state().converged, bytes: b?.bytes ?? 0, stream: h.state().stream };
    });
    t.diagnostic(`screenshot asked when converged=${shot.before}, made when converged=${shot.after} (${shot.bytes} B)`);
    assert.equal(shot.before, false, "asked while pages were still streaming");
    assert.equal(shot.after, true, "made once the view converged");
    assert.ok(shot.bytes > 1000);
    const s1 = await state(bad);
    assert.equal(s1.stream.budgetBytes, 192 * (1 << 20), "the default budget is used");
    assert.match(s1.budgetError, /^\?budget=lots is not a GPU budget in MB .*; using the default 192 MB$/);
    assert.ok(s1.streamReadout.includes(s1.budgetError), `the readout shows it: ${s1.streamReadout}`);
    assert.deepEqual(w1.errors, []);
    await bad.close();
    const good = await browser.context.newPage();
    const w2 = watchConsole(good);
    await good.goto(`${server.url}/?testhook=1&budget=24#ds=${jacksboro.id}`);
    const s2 = await waitReady(good, jacksboro.id);
    assert.equal(s2.stream.budgetBytes, 24 * (1 << 20));
    assert.equal(s2.budgetError, null);
    assert.match(s2.streamReadout, / of 24\.0 MB/);
    assert.deepEqual(w2.errors, []);
    await good.close();
  });

  test("the streamed view: the viewer draws the headless stream renderer's pixels for the same drawn cut and camera", async (t) => {
    if (!ready(t)) return;
    // the browser's converged cut and camera (frame units, no lens shift) go to
    // server/headless/stream_render (the same stream.fragment.glsl under EGL, its own node table
    // packing in Python); the colours must agree wherever both hosts' rays meet the terrain
    // the server's own tile folder of the sample (samples live at data/samples/NAME)
    const folder = join(server.dataDir, "data", "samples", "jacksboro");
    assert.ok(existsSync(join(folder, "tilejson.json")), `jacksboro's tile folder ${folder} (${readdirSync(join(server.dataDir, "data"))})`);
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&shadows=off`);
    const s0 = await waitReady(page, jacksboro.id);
    // closer than the default (which leaves room for the panel): terrain over most of the frame
    await page.evaluate((d) => window.__heightcast.setView({ distance: d }), 0.55 * s0.view.distance);
    const size = [240, 150];
    const dir = mkdtempSync(join(tmpdir(), "heightcast-stream-parity-"));
    for (const surface of ["bilinear", "voxel"]) {
      await page.evaluate((surface) => window.__heightcast.set({ surface, mode: "maxmip" }), surface);
      const b = await page.evaluate((size) => window.__heightcast.renderStream(size), size);
      const st = await state(page);
      const rad = Math.PI / 180;
      const sun = [Math.sin(st.settings.sunAzimuth * rad) * Math.cos(st.settings.sunElevation * rad),
        Math.cos(st.settings.sunAzimuth * rad) * Math.cos(st.settings.sunElevation * rad), Math.sin(st.settings.sunElevation * rad)];
      const camera = { ...b.camera, exaggeration: st.settings.exaggeration, light: { kind: "sun", direction: sun, shadows: "none" } };
      writeFileSync(join(dir, "camera.json"), JSON.stringify(camera));
      const out = join(dir, `${surface}.png`);
      const dump = join(dir, `${surface}.npz`);
      const run = spawnSync(PYTHON, ["-m", "server.headless.stream_render", folder, "--drawn", b.drawn.join(","), "--camera", join(dir, "camera.json"),
        "--surface", surface, "--mode", "maxmip", "--shadows", "none", "--size", `${size[0]}x${size[1]}`, "--out", out, "--dump", dump, "--json"],
      { cwd: REPO, encoding: "utf-8", env: { ...process.env, EGL_PLATFORM: "surfaceless", PYOPENGL_PLATFORM: "egl" } });
      assert.equal(run.status, 0, `stream_render: ${run.stderr}`);
      const summary = JSON.parse(run.stdout);
      assert.equal(summary.pages, b.drawn.length);
      // the headless frame's RGBA, its hits, and the hits within 0.02 texel (of the hit page's
      // zoom) of a texel side or a bilinear cell side: there float rounding decides between two
      // colour texels or two patches' normals, and each host builds its own matrices
      const frame = headlessFrameArrays(out, dump, st.stream.maxzoom, size);
      const bp = Buffer.from(b.base64, "base64");
      assert.equal(bp.length, 4 * size[0] * size[1]);
      const { hits, edges, beyond, disagree } = compareToHeadless(frame, bp, size);
      t.diagnostic(`${surface}: ${b.drawn.length} pages (${summary.nodes} nodes, zooms ${st.stream.zooms}), ${hits} headless hits, ${edges} on a texel or cell side, ` +
        `${beyond} of the others differ by more than 3/255, ${disagree} pixels hit in one host only; headless on ${summary.gl_renderer}`);
      assert.ok(hits > 0.3 * size[0] * size[1], `${surface}: mostly terrain (${hits} hits)`);
      assert.ok(edges < 0.3 * hits, `${surface}: ${edges} of ${hits} hits on a side`);
      assert.ok(beyond <= 0.002 * (hits - edges), `${surface}: ${beyond} of ${hits - edges} terrain pixels off a side differ by more than 3/255`);
      assert.ok(disagree <= 0.005 * hits, `${surface}: ${disagree} pixels are terrain in one host only`);
    }
    rmSync(dir, { recursive: true, force: true });
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("clear messages, not a blank page: no WebGL2, a dataset that fails to load, the server down", async (t) => {
    if (!ready(t)) return;
    // no WebGL2
    const noGl = await browser.context.newPage();
    const w1 = watchConsole(noGl);
    await noGl.addInitScript(() => {
      const orig = HTMLCanvasElement.prototype.getContext;
      HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
        return kind === "webgl2" ? null : orig.call(this, kind, ...rest);
      };
    });
    await noGl.goto(`${server.url}/?testhook=1`);
    await noGl.waitForFunction(() => window.__heightcast?.state().glError);
    assert.match(await noGl.locator("#message").textContent(), /WebGL2/);
    assert.ok(await noGl.locator("#message").isVisible());
    assert.deepEqual(w1.errors, []);
    await noGl.close();
    // WebGL2 without float render targets
    const noFloat = await browser.context.newPage();
    const w1f = watchConsole(noFloat);
    await noFloat.addInitScript(() => {
      const orig = WebGL2RenderingContext.prototype.getExtension;
      WebGL2RenderingContext.prototype.getExtension = function (name) {
        return name === "EXT_color_buffer_float" ? null : orig.call(this, name);
      };
    });
    await noFloat.goto(`${server.url}/?testhook=1`);
    await noFloat.waitForFunction(() => window.__heightcast?.state().glError);
    assert.match(await noFloat.locator("#message").textContent(), /EXT_color_buffer_float/);
    assert.ok(await noFloat.locator("#message").isVisible());
    assert.deepEqual(w1f.errors, []);
    await noFloat.close();

    // a dataset whose TileJSON cannot be read
    const broken = await browser.context.newPage();
    const w2 = watchConsole(broken);
    await broken.route("**/tilejson.json", (r) => r.fulfill({ status: 500, contentType: "application/json", body: '{"detail":"tile set unreadable (test)"}' }));
    w2.expectError(/status of 500/);
    await broken.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}`);
    await broken.waitForFunction(() => window.__heightcast?.state().loadError);
    const m2 = await broken.locator("#message").textContent();
    assert.match(m2, /could not be opened: tile set unreadable \(test\)/);
    assert.deepEqual(w2.errors, []);
    await broken.close();

    // the server stops answering the API
    const down = await browser.context.newPage();
    const w3 = watchConsole(down);
    await down.route("**/api/datasets", (r) => r.abort("connectionrefused"));
    w3.expectError(/ERR_CONNECTION_REFUSED|Failed to load/);
    await down.goto(`${server.url}/?testhook=1`);
    await down.waitForFunction(() => window.__heightcast?.state().serverError);
    assert.match(await down.locator("#message").textContent(), /server does not answer/);
    assert.deepEqual(w3.errors, []);
    await down.close();
  });
});
