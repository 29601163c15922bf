// Live light only (issue 15 item 3, "moving the sun moves every shadow (no baked ones)") in Chromium
// against the real server on Jacksboro: colour tiles hold albedo, so every shadow and every shaded
// slope in the picture is the renderer's, from the panel's sun. A top-down orthographic view (every
// canvas pixel one ground point), the sun low in the west, then low in the east:
// - cast shadows: the pixels a hard shadow darkens (shadows hard vs off, same sun) under the west sun
//   are mostly lit under the east sun, and the other way round (only narrow valleys lie in both);
// - shading: with shadows off, many pixels are much darker under one sun than under the other, in
//   both directions (the slopes facing away from each sun);
// - nothing baked: under a sun straight overhead the brightness does not correlate with the slopes'
//   north-west aspect (the old --hillshade's sun), while the same measure finds r > 0.8 for the
//   west-sun frame against the west aspect, and for the overhead frame with a north-west shade multiplied in.
// A 200×150 canvas, atmosphere off (its haze would add the same tint to both). ~25 s after the server starts.
import assert from "node:assert/strict";
import { before, describe, test } from "node:test";
import { serverAndBrowser, watchConsole } from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

const SIDEBAR = 290; // web/src/style.css #sidebar
const CANVAS = [200, 150];
const SHADOW_DROP = 12; // levels (largest channel) a cast shadow must darken a pixel by to count
const SHADE_RATIO = 0.7; // a pixel "much darker" under one sun: luminance below 0.7 x the other's

const bytes = (img) => Buffer.from(img.base64, "base64");
const luminance = (px, i) => 0.299 * px[i] + 0.587 * px[i + 1] + 0.114 * px[i + 2];

async function frame(page, settings) {
  await page.evaluate((s) => window.__heightcast.set(s), settings);
  await page.evaluate(() => window.__heightcast.whenIdle());
  return bytes(await page.evaluate(() => window.__heightcast.capture()));
}

/** Pixels a cast shadow darkens: `on` (shadows hard) below `off` (shadows off) by > SHADOW_DROP. */
function shadowMask(on, off, terrain) {
  const mask = new Uint8Array(terrain.length);
  for (let p = 0; p < terrain.length; p++) {
    if (!terrain[p]) continue;
    let drop = 0;
    for (let k = 0; k < 3; k++) drop = Math.max(drop, off[p * 4 + k] - on[p * 4 + k]);
    mask[p] = drop > SHADOW_DROP ? 1 : 0;
  }
  return mask;
}

describe("live light only", () => {
  test("moving the sun moves every shadow and every shaded slope: none is baked into the colour", async (t) => {
    if (!suite.ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&at=0&shadows=off`);
    await page.waitForFunction((id) => {
      const s = window.__heightcast?.state();
      return s && (s.glError || s.loadError || (s.dataset === id && s.converged && s.frames > 0 && !s.loading));
    }, jacksboro.id, { timeout: 90000 });
    const st = await page.evaluate(() => window.__heightcast.state());
    assert.equal(st.glError ?? st.loadError, null);
    const [w, h] = st.texture;
    await page.evaluate(
      ([w, h]) => window.__heightcast.setView({ target: [w / 2, h / 2, 0], distance: 0.75 * Math.max(w, h), elevation: 89, azimuth: 180, projection: "orthographic" }),
      [w, h],
    );
    await page.evaluate(() => window.__heightcast.whenIdle());
    // terrain pixels: those the viewer's own pick finds ground under (the sky's are left out)
    const ground = await page.evaluate(([cw, ch]) => {
      const out = [];
      for (let y = 0; y < ch; y++) for (let x = 0; x < cw; x++) out.push(window.__heightcast.pick(x + 0.5, y + 0.5)?.position ?? null);
      return out;
    }, CANVAS);
    const terrain = ground.map((g) => (g ? 1 : 0));
    const nTerrain = terrain.reduce((a, b) => a + b, 0);
    assert.ok(nTerrain > 0.5 * CANVAS[0] * CANVAS[1], `terrain under ${nTerrain} of the canvas's pixels`);

    const sun = (azimuth) => ({ sunAzimuth: azimuth, sunElevation: 30 });
    const westOff = await frame(page, { ...sun(270), shadows: "off" });
    const westOn = await frame(page, { ...sun(270), shadows: "hard" });
    const eastOff = await frame(page, { ...sun(90), shadows: "off" });
    const eastOn = await frame(page, { ...sun(90), shadows: "hard" });

    const west = shadowMask(westOn, westOff, terrain);
    const east = shadowMask(eastOn, eastOff, terrain);
    const count = (m) => m.reduce((a, b) => a + b, 0);
    let both = 0;
    for (let p = 0; p < west.length; p++) both += west[p] & east[p];
    const [nw, ne] = [count(west), count(east)];
    t.diagnostic(`${nTerrain} terrain px; hard-shadowed: ${nw} under the west sun, ${ne} under the east sun, ${both} under both ` +
      `(${(100 * both / Math.min(nw, ne)).toFixed(1)} % of the smaller)`);
    assert.ok(nw > 0.02 * nTerrain && ne > 0.02 * nTerrain, `a sun 30° up casts shadows (${nw}, ${ne} px)`);
    // narrow north-south valleys lie in both suns' shadows (18 % of the smaller mask here at 30°, 28 % at
    // 20°); a shadow that did not move would put the whole of one mask in the other
    assert.ok(both < 0.3 * Math.min(nw, ne), `the shadows moved with the sun (${both} px shadowed under both)`);

    // shading, shadows off: slopes facing away from the sun darken, from both sides in turn
    let darkerWest = 0;
    let darkerEast = 0;
    for (let p = 0; p < terrain.length; p++) {
      if (!terrain[p]) continue;
      const a = luminance(westOff, p * 4);
      const b = luminance(eastOff, p * 4);
      if (a < SHADE_RATIO * b) darkerWest++;
      if (b < SHADE_RATIO * a) darkerEast++;
    }
    t.diagnostic(`shadows off: ${darkerWest} px much darker under the west sun, ${darkerEast} under the east sun`);
    assert.ok(darkerWest > 0.05 * nTerrain && darkerEast > 0.05 * nTerrain,
      `each sun leaves its own slopes dark (${darkerWest}, ${darkerEast} of ${nTerrain} px)`);

    // no baked hillshade: under a sun straight overhead the brightness does not follow the slopes'
    // aspect. Aspect term a(p) = -grad z . u (u a unit bearing), the lit side of a light from u; the
    // grey level of a baked 315° shade would correlate with a for u = north-west. Positive control:
    // the west-sun frame against u = west must correlate strongly (the measure sees shading).
    const overhead = await frame(page, { sunAzimuth: 180, sunElevation: 90, shadows: "off" });
    const aspect = (u) => {
      const out = new Float64Array(terrain.length).fill(NaN);
      const at = (x, y) => (x >= 0 && y >= 0 && x < CANVAS[0] && y < CANVAS[1] ? ground[y * CANVAS[0] + x] : null);
      for (let y = 0; y < CANVAS[1]; y++) for (let x = 0; x < CANVAS[0]; x++) {
        const [l, r, d, t2] = [at(x - 1, y), at(x + 1, y), at(x, y + 1), at(x, y - 1)];
        if (!l || !r || !d || !t2) continue;
        const gx = (r[2] - l[2]) / (r[0] - l[0]); // x east
        const gy = (t2[2] - d[2]) / (t2[1] - d[1]); // y north (screen up: the eye is to the south)
        out[y * CANVAS[0] + x] = -(gx * u[0] + gy * u[1]);
      }
      return out;
    };
    const correlation = (img, a) => {
      const xs = [];
      const ys = [];
      for (let p = 0; p < a.length; p++) if (Number.isFinite(a[p])) { xs.push(a[p]); ys.push(luminance(img, p * 4)); }
      const m = (v) => v.reduce((s, x) => s + x, 0) / v.length;
      const [mx, my] = [m(xs), m(ys)];
      let sxy = 0, sxx = 0, syy = 0;
      for (let i = 0; i < xs.length; i++) { sxy += (xs[i] - mx) * (ys[i] - my); sxx += (xs[i] - mx) ** 2; syy += (ys[i] - my) ** 2; }
      return { r: sxy / Math.sqrt(sxx * syy), n: xs.length };
    };
    const r2 = Math.SQRT1_2;
    const baked = correlation(overhead, aspect([-r2, r2]));
    const control = correlation(westOff, aspect([-1, 0]));
    t.diagnostic(`overhead sun vs the north-west aspect: r = ${baked.r.toFixed(3)} on ${baked.n} px; ` +
      `west sun vs the west aspect (control): r = ${control.r.toFixed(3)}`);
    assert.ok(control.r > 0.4, `the measure sees live shading (r = ${control.r})`);
    // and it would see a baked shade: the overhead frame times a Lambert shade from the north-west
    // at 45° (the old --hillshade's sun) correlates clearly with that aspect
    const nwAspect = aspect([-r2, r2]);
    const shadedOverhead = Buffer.from(overhead);
    for (let p = 0; p < nwAspect.length; p++) {
      if (!Number.isFinite(nwAspect[p])) continue;
      const f = Math.max(0, Math.min(1, (r2 + r2 * nwAspect[p]) / Math.sqrt(1 + nwAspect[p] * nwAspect[p])));
      for (let k = 0; k < 3; k++) shadedOverhead[p * 4 + k] = Math.round(overhead[p * 4 + k] * f);
    }
    const bakedControl = correlation(shadedOverhead, nwAspect);
    t.diagnostic(`the overhead frame with a baked north-west shade multiplied in: r = ${bakedControl.r.toFixed(3)}`);
    assert.ok(bakedControl.r > 0.3, `the measure would see a baked shade (r = ${bakedControl.r})`);
    assert.ok(Math.abs(baked.r) < 0.15, `no baked north-west shade under an overhead sun (r = ${baked.r})`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
