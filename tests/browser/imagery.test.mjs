// Imagery at a finer zoom than the heights appears finer (issue 15 item 2, docs/imagery.md) in
// Chromium against the real server. The set (tests/browser/imagery_set.py, written in setup, ~3 s):
// heights to z13 (Zh), colour to z15 (Zc = Zh + 2): a 2-pixel checkerboard at z15 whose box-filtered
// pyramid is a 1-pixel checkerboard at z14 and a uniform grey at z13 and coarser. So the heights' own
// colour pages show no pattern at all, and only the refinement colour pages (web/src/streaming.ts,
// stream/imagery.ts) can put the checkerboard on screen.
// - close view (perspective, 1 z15 texel ≈ 1 px near the target): the picture's high-frequency
//   energy (mean squared luminance step to the right / lower neighbour) with refinement is many
//   times that with `?imagery=0` (the colour no finer than the heights); state() reports refinement
//   pages at z15 (only tiles on screen: 2 here); a view over the z15 tile removed from the set asks for
//   it and drops it (a 404: the parent's colour there, still the z14 pattern), not a crash;
// - far view: no refinement pages;
// - the same view through the headless host (`heightcast render --view`, its own selection and colour
//   node table, stream.fragment.glsl under EGL): the same refinement tiles, and the pictures agree
//   through a 3 × 3 box filter (at ~1 px a z15 texel a ray that differs in its last bits takes the
//   neighbouring checker square: single pixels may differ by the full contrast).
// A 160×120 canvas, atmosphere and shadows off. ~30 s after the viewer is built.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { PYTHON, REPO, serverAndBrowser, watchConsole, waitReady } from "./harness.mjs";

const NAME = "imagery-fine";
const SIDEBAR = 290; // web/src/style.css #sidebar
const CANVAS = [160, 120];
const ZH = 13;
const ZC = 15;
// the z15 tile removed from the set (south of the close view's ground, off its screen): a view over it
// wants it; fetched, 404, dropped
const MISSING = "15/7447/13178";
const MIN_RATIO = 5; // energy with refinement / without, at least
// the close view as a URL-hash v= value (lon, lat, target height m, distance m, azimuth, elevation, fovy)
const VIEW = "-98.18,33.195,10,400,0,70,45";

let work = null;
let summary = null; // imagery_set.py's JSON: window size and north-west corner (ZH global pixels)

const suite = serverAndBrowser(async () => {
  work = mkdtempSync(join(tmpdir(), "heightcast-imagery-"));
  const gen = spawnSync(PYTHON, [join(REPO, "tests", "browser", "imagery_set.py"), join(work, "data", NAME)], { cwd: REPO, encoding: "utf8" });
  if (gen.status !== 0) throw new Error(`imagery_set.py failed: ${gen.stderr}`);
  summary = JSON.parse(gen.stdout);
  const [z, x, y] = MISSING.split("/");
  rmSync(join(work, "data", NAME, "color", z, x, `${y}.png`));
  return { samples: [NAME], extraArgs: ["--data", join(work, "data"), "--no-samples", "--log-level", "warning"] };
});
after(() => work && rmSync(work, { recursive: true, force: true })); // after the suite's: the server has stopped
let server = null;
let browser = null;
before(async () => ({ server, browser } = await suite.started()));
const ready = (t) => suite.ready(t);

/** Mean squared luminance step to the right and lower neighbours over the lower two thirds of the picture (terrain). */
function energy(img) {
  const px = Buffer.from(img.base64, "base64");
  const L = (x, y) => {
    const i = (y * img.width + x) * 4;
    return 0.299 * px[i] + 0.587 * px[i + 1] + 0.114 * px[i + 2];
  };
  let e = 0;
  let n = 0;
  for (let y = Math.floor(img.height / 3); y < img.height - 1; y++)
    for (let x = 0; x < img.width - 1; x++) {
      e += (L(x + 1, y) - L(x, y)) ** 2 + (L(x, y + 1) - L(x, y)) ** 2;
      n++;
    }
  return e / n;
}

/** Open the set (`query` added to ?testhook=1), look at the close view; its state and picture. */
async function closeView(ds, query) {
  const page = await browser.context.newPage();
  const watch = watchConsole(page);
  await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
  await page.goto(`${server.url}/?testhook=1${query}#ds=${ds.id}&at=0&shadows=off`);
  const s0 = await waitReady(page, ds.id, 90000);
  const [w, h] = s0.texture;
  // 25 frame units (z13 texels) from a point at the terrain's height (~10 m = 0.6 units), 70° down
  await page.evaluate(([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0.6], distance: 25, azimuth: 0, elevation: 70, fovy: 45, projection: "perspective" }), [w, h]);
  const s = await waitReady(page, ds.id, 90000);
  const img = await page.evaluate(() => window.__heightcast.capture());
  return { page, watch, state: s, img };
}

describe("imagery at its own resolution", () => {
  test("imagery at a finer zoom than the heights appears finer; a far view refines nothing", async (t) => {
    if (!ready(t)) return;
    const ds = server.datasets.find((d) => d.name === NAME);
    assert.ok(ds, `the server adopted ${NAME}`);

    const on = await closeView(ds, "");
    const r = on.state.stream.colourRefinement;
    t.diagnostic(`refinement on: ${JSON.stringify(r)}; drawn zooms ${on.state.stream.zooms}; readout "${on.state.streamReadout}"`);
    assert.equal(r.colourMaxzoom, ZC);
    assert.ok(r.layers > 0, "refinement layers allocated");
    assert.ok(r.pages > 0 && r.zooms.includes(ZC), `refinement pages drawn at z${ZC} (${r.zooms})`);
    assert.ok(r.zooms.every((z) => z > ZH && z <= ZC), `refinement zooms within z${ZH + 1}..z${ZC}`);
    assert.deepEqual(on.state.stream.zooms, [ZH], "the heights drawn at their max zoom");
    assert.match(on.state.streamReadout, new RegExp(`imagery ${r.pages} pages z\\d+–${ZC}`));
    const errors = on.watch.errors.filter((e) => !/404/.test(e)); // the removed tile's 404 may be logged
    assert.deepEqual(errors, []);

    const off = await closeView(ds, "&imagery=0");
    const r0 = off.state.stream.colourRefinement;
    assert.equal(r0.layers, 0, "?imagery=0: no refinement layers");
    assert.equal(r0.pages, 0);
    assert.deepEqual(off.watch.errors, []);

    const [eOn, eOff] = [energy(on.img), energy(off.img)];
    const ratio = eOn / Math.max(eOff, 1e-9);
    t.diagnostic(`high-frequency energy (mean squared luminance step): refined ${eOn.toFixed(1)}, heights' colour only ${eOff.toFixed(2)}, ratio ${ratio.toFixed(1)}`);
    assert.ok(eOn > 50, `the checkerboard is on screen with refinement (energy ${eOn})`);
    assert.ok(ratio > MIN_RATIO, `refined imagery is finer: energy ratio ${ratio} > ${MIN_RATIO}`);

    // over the removed tile (its centre in frame units: ZH texels east of the window's west edge,
    // north of its south edge): it is wanted, its 404 drops it, the picture still draws its parent's colour
    const [tz, tx, ty] = MISSING.split("/").map(Number);
    const per = 2 ** (tz - ZH); // ZC tiles per ZH tile side
    const [w0, h0] = summary.window;
    const [px0, py0] = summary.origin;
    const target = [((tx + 0.5) * 256) / per - px0, py0 + h0 - ((ty + 0.5) * 256) / per, 0.6];
    await on.page.evaluate((t) => window.__heightcast.setView({ target: t, distance: 25, azimuth: 0, elevation: 70, fovy: 45 }), target);
    const over = await waitReady(on.page, ds.id, 90000);
    const rm = over.stream.colourRefinement;
    t.diagnostic(`over the removed tile (frame ${target.map((v) => v.toFixed(1))} of ${w0}x${h0}): ${JSON.stringify(rm)}`);
    assert.ok(rm.failed >= 1, `the removed tile ${MISSING} was asked for and dropped (${rm.failed} failed)`);
    assert.ok(rm.pages > 0, "the other refinement pages still draw");
    assert.ok(energy(await on.page.evaluate(() => window.__heightcast.capture())) > 50, "the parent's colour shows where the tile is missing");

    // far: the whole set small on screen, no texel of the heights spans a pixel
    const [w, h] = on.state.texture;
    await on.page.evaluate(([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0.6], distance: 4 * Math.max(w, h), elevation: 50 }), [w, h]);
    const far = await waitReady(on.page, ds.id, 90000);
    const rf = far.stream.colourRefinement;
    t.diagnostic(`far view: ${JSON.stringify(rf)}; drawn zooms ${far.stream.zooms}`);
    assert.equal(rf.wanted, 0, "the far view wants no refinement tile");
    assert.equal(rf.pages, 0, "and draws none");
    await on.page.close();
    await off.page.close();
  });
});

/** Max-channel RGB differences of two RGBA images (rows top-down) after a (2r+1)² box filter of each. */
function boxDiff(pa, pb, [w, h], r) {
  const out = new Float32Array(w * h);
  for (let y = 0; y < h; y++)
    for (let x = 0; x < w; x++) {
      let d = 0;
      for (let c = 0; c < 3; c++) {
        let sa = 0;
        let sb = 0;
        let k = 0;
        for (let dy = -r; dy <= r; dy++)
          for (let dx = -r; dx <= r; dx++) {
            const i = (Math.min(h - 1, Math.max(0, y + dy)) * w + Math.min(w - 1, Math.max(0, x + dx))) * 4 + c;
            sa += pa[i];
            sb += pb[i];
            k++;
          }
        d = Math.max(d, Math.abs(sa - sb) / k);
      }
      out[y * w + x] = d;
    }
  return out;
}

describe("imagery: the viewer and the headless host", () => {
  test("draw the same refinement tiles and the same picture for the same view", async (t) => {
    if (!ready(t)) return;
    const ds = server.datasets.find((d) => d.name === NAME);
    const png = join(work, "headless.png");
    const run = spawnSync(PYTHON, ["-m", "server.cli", "render", join(work, "data", NAME), `--view=${VIEW}`, "--atmosphere", "off",
      "--json", "--size", `${CANVAS[0]}x${CANVAS[1]}`, "--out", png],
    { cwd: REPO, encoding: "utf8", env: { ...process.env, EGL_PLATFORM: "surfaceless", PYOPENGL_PLATFORM: "egl" } });
    assert.equal(run.status, 0, `headless render: ${run.stderr}`);
    const h = JSON.parse(run.stdout);
    const conv = spawnSync(PYTHON, ["-c", "import sys, numpy as np\nfrom PIL import Image\nsys.stdout.buffer.write(np.asarray(Image.open(sys.argv[1]).convert('RGBA')).tobytes())", png],
      { cwd: REPO, maxBuffer: 1 << 24 });
    assert.equal(conv.status, 0, String(conv.stderr));
    const hp = conv.stdout;

    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
    // the settings panel shifts the projection sideways (app.ts framing); the headless host has none
    await page.addInitScript(() => {
      document.addEventListener("DOMContentLoaded", () => {
        const st = document.createElement("style");
        st.textContent = ".lil-gui.lil-root, .lil-gui.root { display: none !important; }";
        document.head.appendChild(st);
      });
    });
    // the headless renderer's sun, (0.4, 0.3, 0.87) normalised, as a bearing and an elevation
    const az = (Math.atan2(0.4, 0.3) * 180) / Math.PI;
    const el = (Math.asin(0.87 / Math.hypot(0.4, 0.3, 0.87)) * 180) / Math.PI;
    await page.goto(`${server.url}/?testhook=1#ds=${ds.id}&v=${VIEW}&p=p&exaggeration=1&shadows=off&at=0&sunAzimuth=${az}&sunElevation=${el}`);
    const st = await waitReady(page, ds.id, 90000);
    assert.deepEqual(st.targetPixel, [CANVAS[0] / 2, CANVAS[1] / 2], "no framing shift (the panel is hidden)");
    const r = st.stream.colourRefinement;
    t.diagnostic(`browser: ${r.pages} refinement pages (zooms ${r.zooms}, ${r.failed} failed), heights ${st.stream.zooms}; ` +
      `headless: ${h.refinement} refinement pages (zooms ${h.refinement_zooms}), heights ${h.zooms}, on ${h.gl_renderer}`);
    assert.deepEqual(st.stream.zooms, h.zooms);
    assert.equal(r.wanted, h.refinement, "the same refinement selection's size");
    assert.deepEqual(r.zooms, h.refinement_zooms);
    const shot = await page.evaluate(() => window.__heightcast.capture());
    const px = Buffer.from(shot.base64, "base64");
    assert.equal(px.length, hp.length, "frame sizes");
    // every pixel (the terrain fills the frame)
    const raw = boxDiff(px, hp, CANVAS, 0);
    const box = boxDiff(px, hp, CANVAS, 1);
    const mean = (xs) => xs.reduce((a, b) => a + b, 0) / xs.length;
    const over = (xs, v) => xs.filter((d) => d > v).length / xs.length;
    t.diagnostic(`pictures: per pixel mean ${mean(raw).toFixed(2)}/255, ${(100 * over(raw, 8)).toFixed(1)} % > 8; ` +
      `3×3 filtered mean ${mean(box).toFixed(2)}/255, ${(100 * over(box, 8)).toFixed(2)} % > 8/255`);
    assert.ok(mean(box) <= 1.5, `3×3 filtered mean difference ${mean(box)}/255`);
    assert.ok(over(box, 8) <= 0.01, `${(100 * over(box, 8)).toFixed(2)} % of filtered pixels differ by > 8/255`);
    assert.deepEqual(watch.errors.filter((e) => !/404/.test(e)), []);
    await page.close();
  });
});
