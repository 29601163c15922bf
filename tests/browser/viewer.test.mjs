// Browser tests of the viewer against the real server (`heightcast serve` on a loopback port,
// fresh data folder, the samples it registers on first start) in Debian's Chromium, WebGL2 on
// SwiftShader. One server and one browser for the whole file; tests run in order.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import {
  buildViewer,
  CHROMIUM,
  diffImages,
  launchBrowser,
  partsPresent,
  pixelStats,
  PYTHON,
  require,
  startServer,
  TEST_DATA,
  TOKEN,
  waitReady,
  watchConsole,
} from "./harness.mjs";

const parts = partsPresent();
let server = null;
let browser = null;
let jacksboro = null;
let setupError = null;

before(async () => {
  if (!parts.chromium || !parts.heightcast) return;
  try {
    buildViewer();
    server = await startServer({ samples: ["jacksboro", "fractal"] });
    jacksboro = server.datasets.find((d) => d.name === "jacksboro");
    browser = await launchBrowser();
  } catch (e) {
    setupError = e;
  }
});

after(async () => {
  await browser?.close();
  await server?.stop();
});

/** Every test starts here: the parts are present (or CI fails), the setup worked. */
function ready(t) {
  if (!require(t, parts.chromium, `no Chromium at ${CHROMIUM} (apt-get install chromium)`)) return false;
  if (!require(t, parts.heightcast, `no .venv/bin/heightcast (make the venv: pip install -e .)`)) return false;
  if (setupError) throw setupError;
  return true;
}

async function openPage(hash = "") {
  const page = await browser.context.newPage();
  const watch = watchConsole(page);
  const response = await page.goto(`${server.url}/${hash}`);
  return { page, watch, response };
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

  test("opens the Jacksboro sample: terrain on the canvas, max mips right, first frame time logged", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    const s = await waitReady(page, jacksboro.id);
    t.diagnostic(
      `time to first frame (Jacksboro, localhost): ${s.firstFrameMs.toFixed(0)} ms (goal < 2000 ms); ` +
        `full-resolution detail frame at ${s.finalFrameMs.toFixed(0)} ms; steps ${JSON.stringify(s.timings)}`,
    );
    console.log(`# heightcast time to first frame, Jacksboro: ${s.firstFrameMs.toFixed(0)} ms (goal < 2000 ms)`);
    assert.ok(s.firstFrameMs < 30000, `first frame after ${s.firstFrameMs} ms`);
    // the finest zoom that fits the texture size was loaded, after an overview
    assert.equal(s.zoom, 11, "Jacksboro's finest zoom fits the texture");
    assert.ok(s.timings.overviewTiles < s.timings.finalTiles, `an overview came first: ${JSON.stringify(s.timings)}`);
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
    // the GPU-built max chain's top is the max of the heights
    const chain = await page.evaluate(() => window.__heightcast.chainTop());
    assert.equal(chain.top, chain.cpuMax);
    assert.deepEqual(watch.errors, []);
    await page.close();

    // a device with small textures gets a coarser zoom that fits them
    const small = await browser.context.newPage();
    const w2 = watchConsole(small);
    await small.goto(`${server.url}/?maxtexture=200#ds=${jacksboro.id}`);
    const s2 = await waitReady(small, jacksboro.id);
    t.diagnostic(`texture limit 200: zoom ${s2.zoom}, texture ${s2.texture.join("x")}`);
    assert.ok(s2.zoom < s.zoom, `zoom ${s2.zoom} is coarser than ${s.zoom}`);
    assert.ok(Math.max(...s2.texture) <= 200, `texture ${s2.texture} fits 200`);
    assert.ok(Math.max(...s2.texture) > 100, `and it is the finest that fits (${s2.texture} at zoom ${s2.zoom}; one finer would double it)`);
    assert.deepEqual(w2.errors, []);
    await small.close();
  });

  test("on a grazing view classic differs from dda, and dda equals maxmip (no budget exhausted); an eye inside the box sees terrain", async (t) => {
    if (!ready(t)) return;
    const { page, watch } = await openPage(`#ds=${jacksboro.id}`);
    const s = await waitReady(page, jacksboro.id);
    const [w, h] = s.texture;
    await page.evaluate(
      ([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0], distance: 0.9 * Math.max(w, h), elevation: 4, azimuth: -70 }),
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
      const l = a.level;
      const [w, h] = [l.win.width, l.win.height];
      const i = Math.floor(h / 2) * w + Math.floor(w / 2);
      const z = l.heights[i] * a.heightScale() + 3;
      await window.__heightcast.setView({ target: [w / 2, h / 2, z], distance: 2, elevation: 5, azimuth: 30 });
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
    for (let k = 0; k < 3; k++) assert.ok(Math.abs(s2.geoView.target[k] - s1.geoView.target[k]) <= 1e-6 * Math.max(1, Math.abs(s1.geoView.target[k])));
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
    // ctrl-drag places the point light above the terrain under the cursor
    const obox = await other.page.locator("#view").boundingBox();
    await other.page.keyboard.down("Control");
    await other.page.mouse.move(obox.x + obox.width / 2, obox.y + obox.height / 2);
    await other.page.mouse.down();
    await other.page.mouse.move(obox.x + obox.width / 2 + 30, obox.y + obox.height / 2, { steps: 2 });
    await other.page.mouse.up();
    await other.page.keyboard.up("Control");
    const lit = (await state(other.page)).settings;
    assert.equal(lit.light, "point");
    assert.ok(Array.isArray(lit.pointLight) && lit.pointLight.length === 3, "the point light has a place");
    // the screenshot button downloads a PNG of the view
    const [download] = await Promise.all([other.page.waitForEvent("download"), other.page.locator("#screenshot").click()]);
    assert.match(download.suggestedFilename(), /\.png$/);
    const file = await download.path();
    const head = readFileSync(file).subarray(0, 8);
    assert.deepEqual([...head], [137, 80, 78, 71, 13, 10, 26, 10]);
    const sized = await other.page.evaluate(() => window.__heightcast.screenshotSize(200, 120));
    assert.equal(sized.type, "image/png");
    assert.ok(sized.bytes > 1000);
    assert.deepEqual(watch.errors, []);
    assert.deepEqual(other.watch.errors, []);
    await other.page.close();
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
      ([x, y]) => window.__heightcast.setView({ target: [x, y, 0], distance: 60, elevation: 89.5, azimuth: -90, projection: "orthographic" }),
      cell,
    );
    const box = await page.locator("#view").boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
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
    const out = spawnSync(PYTHON, ["-c", py, String(r.lon), String(r.lat), String(s.zoom), server.url, jacksboro.id], { encoding: "utf8" });
    assert.equal(out.status, 0, out.stderr);
    const ref = JSON.parse(out.stdout);
    t.diagnostic(`readout ${r.elevation} m at ${r.lat}, ${r.lon}; tile pixel (${ref.col}, ${ref.row}) = ${ref.height} m`);
    assert.notEqual(ref.height, null);
    assert.ok(Math.abs(r.elevation - ref.height) < 1e-3, `readout ${r.elevation} m vs the tile's ${ref.height} m`);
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
    const s = await page.waitForFunction(
      () => {
        const s = window.__heightcast.state();
        return s.datasetName && s.datasetName.includes("San_Fran_North") && s.finalLevel && !s.loading ? s : null;
      },
      null,
      { timeout: 60000 },
    ).then((h) => h.jsonValue());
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
    await noGl.goto(`${server.url}/`);
    await noGl.waitForFunction(() => window.__heightcast?.state().glError);
    assert.match(await noGl.locator("#message").textContent(), /WebGL2/);
    assert.ok(await noGl.locator("#message").isVisible());
    assert.deepEqual(w1.errors, []);
    await noGl.close();

    // a dataset whose TileJSON cannot be read
    const broken = await browser.context.newPage();
    const w2 = watchConsole(broken);
    await broken.route("**/tilejson.json", (r) => r.fulfill({ status: 500, contentType: "application/json", body: '{"detail":"tile set unreadable (test)"}' }));
    w2.expectError(/status of 500/);
    await broken.goto(`${server.url}/#ds=${jacksboro.id}`);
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
    await down.goto(`${server.url}/`);
    await down.waitForFunction(() => window.__heightcast?.state().serverError);
    assert.match(await down.locator("#message").textContent(), /server does not answer/);
    assert.deepEqual(w3.errors, []);
    await down.close();
  });
});
