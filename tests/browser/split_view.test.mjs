// The split view (issue 15 item 7; web/src/split.ts, ui/split_view.ts) in Chromium against the real
// server: turned on by the link's hash (sv=) and by the panel's checkbox, the divider dragged and
// stepped with the keys; the frame's columns left of the divider equal a classic-only frame and
// those right of it an exact-only (maxmip) frame, pixel for pixel; classic's fixed steps alias
// (its pixels differ from the exact ones mostly along the picture's edges); picks, the readout and
// the screenshot keep working; anti-aliasing accumulates both halves. A 200×150 canvas, shadows off (classic's shadow march would differ
// everywhere and hide the edges). The headless twin: each half equals the headless host's render
// of the same cut and camera in that mode (server/headless/stream_render --mode classic / maxmip)
// within the browser-vs-headless parity test's tolerance (viewer.test.mjs).
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, mkdtempSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { before, describe, test } from "node:test";
import { compareToHeadless, headlessFrameArrays, PYTHON, REPO, serverAndBrowser, watchConsole } from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

const SIDEBAR = 290; // web/src/style.css #sidebar
const CANVAS = [200, 150];

/** RGBA bytes (top-down) of a capture. */
const bytes = (img) => Buffer.from(img.base64, "base64");

/** Largest channel difference (RGB) of two captures over columns [x0, x1); -1 for an empty range. */
function maxDiff(a, b, x0, x1) {
  const pa = bytes(a);
  const pb = bytes(b);
  let worst = -1;
  for (let y = 0; y < a.height; y++) {
    for (let x = x0; x < x1; x++) {
      const i = (y * a.width + x) * 4;
      for (let c = 0; c < 3; c++) worst = Math.max(worst, Math.abs(pa[i + c] - pb[i + c]));
    }
  }
  return worst;
}

/**
 * Where classic differs from exact (any channel by more than 8), on the exact frame's edges (a
 * luminance step over 20 to a 4-neighbour: silhouettes, ridges) and on the rest of its terrain.
 */
function aliasing(classic, exact) {
  const pc = bytes(classic);
  const pe = bytes(exact);
  const { width: w, height: h } = exact;
  const lum = (i) => 0.299 * pe[i * 4] + 0.587 * pe[i * 4 + 1] + 0.114 * pe[i * 4 + 2];
  const sky = (i) => Math.abs(pe[i * 4] - 191) <= 2 && Math.abs(pe[i * 4 + 1] - 209) <= 2 && Math.abs(pe[i * 4 + 2] - 230) <= 2;
  const edge = new Uint8Array(w * h);
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const i = y * w + x;
      for (const j of [x + 1 < w ? i + 1 : -1, y + 1 < h ? i + w : -1]) {
        if (j >= 0 && Math.abs(lum(i) - lum(j)) > 20) edge[i] = edge[j] = 1;
      }
    }
  }
  const n = { edge: 0, edgeDiff: 0, rest: 0, restDiff: 0 };
  for (let i = 0; i < w * h; i++) {
    let d = 0;
    for (let c = 0; c < 3; c++) d = Math.max(d, Math.abs(pc[i * 4 + c] - pe[i * 4 + c]));
    if (edge[i]) {
      n.edge++;
      if (d > 8) n.edgeDiff++;
    } else if (!sky(i)) {
      n.rest++;
      if (d > 8) n.restDiff++;
    }
  }
  return { edges: n.edge, onEdges: n.edgeDiff / Math.max(1, n.edge), elsewhere: n.restDiff / Math.max(1, n.rest) };
}

/** The divider's fraction, the hash and the divider's box (CSS px) on the page. */
async function splitState(page) {
  return page.evaluate(() => {
    const d = document.querySelector(".split-divider");
    const r = d.getBoundingClientRect();
    return { split: window.__heightcast.app.settings.split, hash: location.hash, hidden: d.hidden, x: r.left, labels: [...d.querySelectorAll(".split-label")].map((e) => e.textContent) };
  });
}

describe("the split view", () => {
  test("hash and panel turn it on, the divider drags; the halves are the classic and the exact frames", async (t) => {
    if (!suite.ready(t)) return;
    const started = Date.now();
    const page = await browser.context.newPage();
    await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
    const watch = watchConsole(page);
    // on through the link: the divider at a quarter of the width
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&shadows=off&sv=0.25`);
    await page.waitForFunction((id) => {
      const s = window.__heightcast?.state();
      return s && (s.glError || s.loadError || (s.dataset === id && s.converged && s.frames > 0 && !s.loading));
    }, jacksboro.id, { timeout: 90000 });
    const st = await page.evaluate(() => window.__heightcast.state());
    assert.equal(st.glError ?? st.loadError, null);
    assert.deepEqual(st.canvas, CANVAS);
    const canvas = await page.locator("#view").boundingBox();
    let s = await splitState(page);
    assert.equal(s.split, 0.25);
    assert.equal(s.hidden, false);
    assert.deepEqual(s.labels, ["classic · fixed steps", "exact · maxmip"]);
    assert.ok(Math.abs(s.x - (canvas.x + 0.25 * canvas.width)) <= 1, `divider at ${s.x}, canvas ${JSON.stringify(canvas)}`);

    // off and on again through the panel's checkbox: the divider comes back where it was
    const box = page.getByRole("checkbox", { name: "split view: classic | exact" });
    await box.click();
    await page.waitForFunction(() => !location.hash.includes("sv="));
    s = await splitState(page);
    assert.equal(s.split, null);
    assert.equal(s.hidden, true);
    await box.click();
    await page.waitForFunction(() => location.hash.includes("sv=0.25"));
    assert.equal((await splitState(page)).split, 0.25);

    // drag the handle (the panel folded away first: it lies over the canvas's right part)
    await page.locator(".lil-gui.lil-root > .lil-title").click();
    const handle = page.locator(".split-handle");
    const hb = await handle.boundingBox();
    const y = hb.y + hb.height / 2;
    // the panel's fold is animated: press once nothing lies over the handle any more
    await page.waitForFunction(([x, y]) => document.elementFromPoint(x, y)?.classList.contains("split-handle"), [hb.x + hb.width / 2, y]);
    await page.mouse.move(hb.x + hb.width / 2, y);
    await page.mouse.down();
    for (const f of [0.4, 0.5, 0.6]) await page.mouse.move(canvas.x + f * canvas.width, y);
    await page.mouse.up();
    await page.waitForFunction(() => location.hash.includes("sv=0.6"));
    s = await splitState(page);
    assert.ok(Math.abs(s.split - 0.6) < 1e-9, `dragged to ${s.split}`);
    assert.ok(Math.abs(s.x - (canvas.x + 0.6 * canvas.width)) <= 1);
    // the arrow keys step it by 1 % (the handle has the focus after the drag)
    await page.keyboard.press("ArrowLeft");
    s = await splitState(page);
    assert.ok(Math.abs(s.split - 0.59) < 1e-9, `stepped to ${s.split}`);
    const f = s.split;

    // the halves: columns [0, d) are the classic frame's, [d, width) the exact frame's
    const split = await page.evaluate(() => window.__heightcast.capture());
    const pick = await page.evaluate(([x, y]) => window.__heightcast.pick(x, y), [0.3 * canvas.width, 0.6 * canvas.height]);
    const shot = await page.evaluate(async () => {
      const blob = await window.__heightcast.app.screenshotBlob();
      const bmp = await createImageBitmap(blob, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
      const c = new OffscreenCanvas(bmp.width, bmp.height).getContext("2d");
      c.drawImage(bmp, 0, 0);
      const d = c.getImageData(0, 0, bmp.width, bmp.height).data;
      let s = "";
      for (let i = 0; i < d.length; i += 0x8000) s += String.fromCharCode(...d.subarray(i, i + 0x8000));
      return { width: bmp.width, height: bmp.height, base64: btoa(s) };
    });
    await page.evaluate(() => window.__heightcast.set({ split: null, mode: "classic" }));
    const classic = await page.evaluate(() => window.__heightcast.capture());
    const pickClassic = await page.evaluate(([x, y]) => window.__heightcast.pick(x, y), [0.3 * canvas.width, 0.6 * canvas.height]);
    await page.evaluate(() => window.__heightcast.set({ mode: "maxmip" }));
    const exact = await page.evaluate(() => window.__heightcast.capture());
    const d = Math.round(f * CANVAS[0]);
    assert.equal(maxDiff(split, classic, 0, d), 0, "left of the divider: the classic frame");
    assert.equal(maxDiff(split, exact, d, CANVAS[0]), 0, "right of the divider: the exact frame");
    // the screenshot (the canvas as it is) holds both halves
    assert.deepEqual([shot.width, shot.height], CANVAS);
    assert.equal(maxDiff(shot, split, 0, CANVAS[0]), 0, "the screenshot is the split frame");

    // classic's fixed steps alias: it differs from the exact frame, most along the edges
    const a = aliasing(classic, exact);
    t.diagnostic(`classic vs exact: ${(100 * a.onEdges).toFixed(1)} % of ${a.edges} edge pixels differ, ${(100 * a.elsewhere).toFixed(1)} % elsewhere on the terrain`);
    assert.ok(a.edges > 100, `edges in the view (${a.edges})`);
    assert.ok(a.onEdges > 0.05, `classic differs on ${a.onEdges} of the edges`);
    assert.ok(a.onEdges > 2 * a.elsewhere, `more on the edges (${a.onEdges}) than elsewhere (${a.elsewhere})`);

    // picks and the readout are the exact ground either way
    assert.ok(pick && pickClassic, "terrain under the pick");
    // (the same ground: a settings change re-places the camera from its ground point, ~1e-11 texels)
    assert.deepEqual(pick.cell, pickClassic.cell);
    assert.ok(pick.position.every((v, i) => Math.abs(v - pickClassic.position[i]) < 1e-6), `${pick.position} vs ${pickClassic.position}`);
    await page.evaluate(() => window.__heightcast.set({ split: 0.5 }));
    await page.mouse.move(canvas.x + 0.3 * canvas.width, canvas.y + 0.6 * canvas.height);
    await page.waitForFunction(() => /m/.test(document.getElementById("readout").textContent));
    assert.equal((await splitState(page)).labels[1], "exact · maxmip");
    // a chosen exact mode names itself; classic chosen, maxmip is the exact side
    await page.evaluate(() => window.__heightcast.set({ mode: "dda" }));
    assert.equal((await splitState(page)).labels[1], "exact · dda");
    await page.evaluate(() => window.__heightcast.set({ mode: "classic" }));
    assert.equal((await splitState(page)).labels[1], "exact · maxmip");
    // anti-aliasing accumulates both halves: the 4-sample split frame's halves are the 4-sample frames'
    const refined = () => page.evaluate(async () => {
      const h = window.__heightcast;
      await h.whenRefined();
      const px = h.app.renderer.readPixels();
      let s = "";
      for (let i = 0; i < px.data.length; i += 0x8000) s += String.fromCharCode(...px.data.subarray(i, i + 0x8000));
      return { width: px.width, height: px.height, base64: btoa(s), samples: h.state().aa.samples };
    });
    await page.evaluate(() => window.__heightcast.setSamples(4));
    await page.evaluate(() => window.__heightcast.set({ split: 0.5, mode: "maxmip" }));
    const aaSplit = await refined();
    await page.evaluate(() => window.__heightcast.set({ split: null, mode: "classic" }));
    const aaClassic = await refined();
    await page.evaluate(() => window.__heightcast.set({ mode: "maxmip" }));
    const aaExact = await refined();
    assert.deepEqual([aaSplit.samples, aaClassic.samples, aaExact.samples], [4, 4, 4]);
    const half = Math.round(0.5 * CANVAS[0]);
    // within 1 level: the set() between the frames re-places the camera (~1e-11 texels, above), and
    // the filtered colour (issue 15 item 2) varies smoothly, so a 4-sample mean may round the other way
    assert.ok(maxDiff(aaSplit, aaClassic, 0, half) <= 1, "4 samples: left of the divider the classic frame");
    assert.ok(maxDiff(aaSplit, aaExact, half, CANVAS[0]) <= 1, "4 samples: right of the divider the exact frame");
    assert.ok(maxDiff(aaSplit, split, 0, CANVAS[0]) > 0, "the samples changed the picture");
    assert.deepEqual(watch.errors, []);
    t.diagnostic(`split view test ${((Date.now() - started) / 1000).toFixed(1)} s`);
    await page.close();
  });

  test("each half equals the headless host's frame in its mode (stream_render --mode classic / maxmip)", async (t) => {
    if (!suite.ready(t)) return;
    const folder = join(server.dataDir, "data", "samples", "jacksboro");
    assert.ok(existsSync(join(folder, "tilejson.json")), `jacksboro's tile folder ${folder}`);
    const page = await browser.context.newPage();
    await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&shadows=off&sv=0.5`);
    await page.waitForFunction((id) => {
      const s = window.__heightcast?.state();
      return s && (s.glError || s.loadError || (s.dataset === id && s.converged && s.frames > 0 && !s.loading));
    }, jacksboro.id, { timeout: 90000 });
    await page.evaluate(() => window.__heightcast.set({ atmosphere: false }));
    const size = [160, 120];
    // the split frame of the converged cut, lens centred (as the headless host draws it)
    const b = await page.evaluate((size) => window.__heightcast.renderStream(size), size);
    const st = await page.evaluate(() => window.__heightcast.state());
    assert.equal(st.settings.split, 0.5);
    const rad = Math.PI / 180;
    const { sunAzimuth: az, sunElevation: el } = st.settings;
    const sun = [Math.sin(az * rad) * Math.cos(el * rad), Math.cos(az * rad) * Math.cos(el * rad), Math.sin(el * rad)];
    const camera = { ...b.camera, exaggeration: st.settings.exaggeration, atmosphere: false, light: { kind: "sun", direction: sun, shadows: "none" } };
    const dir = mkdtempSync(join(tmpdir(), "heightcast-split-"));
    writeFileSync(join(dir, "camera.json"), JSON.stringify(camera));
    const d = Math.round(0.5 * size[0]);
    const bp = Buffer.from(b.base64, "base64");
    for (const [mode, x0, x1] of [["classic", 0, d], ["maxmip", d, size[0]]]) {
      const out = join(dir, `${mode}.png`);
      const dump = join(dir, `${mode}.npz`);
      const run = spawnSync(PYTHON, ["-m", "server.headless.stream_render", folder, "--drawn", b.drawn.join(","), "--camera", join(dir, "camera.json"),
        "--surface", st.settings.surface, "--mode", mode, "--shadows", "none", "--size", `${size[0]}x${size[1]}`, "--out", out, "--dump", dump, "--json"],
      { cwd: REPO, encoding: "utf-8", env: { ...process.env, EGL_PLATFORM: "surfaceless", PYOPENGL_PLATFORM: "egl" } });
      assert.equal(run.status, 0, `stream_render --mode ${mode}: ${run.stderr}`);
      // the headless RGBA and the hits within 0.02 texel (of the hit page's zoom) of a texel or cell
      // side, where float rounding decides between two texels (viewer.test.mjs's parity rule)
      const frame = headlessFrameArrays(out, dump, st.stream.maxzoom, size);
      const { hits, edges, beyond, disagree } = compareToHeadless(frame, bp, size, [x0, x1]);
      t.diagnostic(`${mode} half (columns ${x0}..${x1 - 1}): ${hits} headless hits, ${edges} on a side, ${beyond} of the others differ by more than 3/255, ${disagree} terrain in one host only`);
      assert.ok(hits > 0.3 * (x1 - x0) * size[1], `${mode}: mostly terrain (${hits} hits)`);
      assert.ok(beyond <= 0.002 * (hits - edges), `${mode}: ${beyond} of ${hits - edges} terrain pixels off a side differ by more than 3/255`);
      assert.ok(disagree <= 0.005 * hits, `${mode}: ${disagree} pixels are terrain in one host only`);
    }
    rmSync(dir, { recursive: true, force: true });
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
