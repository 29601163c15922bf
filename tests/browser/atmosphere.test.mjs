// The atmosphere setting (issue 15 item 5; web/shaders/_stream_sky.glsl, Settings.atmosphere) in
// Chromium against the real server on Jacksboro: on by default (an old link without at= keeps it
// on), the panel's checkbox turns it off and writes at=0 to the hash; the haze changes the far
// terrain's pixels much more than the near terrain's (distances from the viewer's own pick, the
// CPU twin of the cast, on a grid of pixels); a link with at=0 opens with it off and draws the
// same picture as the toggled one; the sky above the terrain is the atmosphere's (sky.fragment.glsl)
// with it on and the clear colour with it off. A 200×150 canvas, shadows off. ~20 s after the server starts.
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
const STEP = 8; // CSS px between the grid's picks

const bytes = (img) => Buffer.from(img.base64, "base64");

async function open(page, hash) {
  await page.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
  await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&shadows=off${hash}`);
  await page.waitForFunction((id) => {
    const s = window.__heightcast?.state();
    return s && (s.glError || s.loadError || (s.dataset === id && s.converged && s.frames > 0 && !s.loading));
  }, jacksboro.id, { timeout: 90000 });
  const st = await page.evaluate(() => window.__heightcast.state());
  assert.equal(st.glError ?? st.loadError, null);
  assert.deepEqual(st.canvas, CANVAS);
  return st;
}

/** Eye-to-ground distance (frame units) under a grid of pixels, from the viewer's pick; null off the terrain. */
function distances(page) {
  return page.evaluate(([w, h, step]) => {
    const hook = window.__heightcast;
    const v = hook.state().view;
    const r = Math.PI / 180;
    // camera.ts eyeOf: azimuth a bearing (clockwise from north), elevation up
    const eye = [
      v.target[0] + v.distance * Math.cos(v.elevation * r) * Math.sin(v.azimuth * r),
      v.target[1] + v.distance * Math.cos(v.elevation * r) * Math.cos(v.azimuth * r),
      v.target[2] + v.distance * Math.sin(v.elevation * r),
    ];
    const out = [];
    for (let y = step / 2; y < h; y += step) {
      for (let x = step / 2; x < w; x += step) {
        const p = hook.pick(x, y);
        out.push({ x: Math.floor(x), y: Math.floor(y), d: p ? Math.hypot(...p.position.map((c, k) => c - eye[k])) : null });
      }
    }
    return out;
  }, [CANVAS[0], CANVAS[1], STEP]);
}

describe("the atmosphere", () => {
  test("on by default, the checkbox and at=0 turn it off; it changes the far terrain, not the near", async (t) => {
    if (!suite.ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    let st = await open(page, "");
    assert.equal(st.settings.atmosphere, true, "on without at= in the link");
    assert.ok(!st.hash.includes("at="), st.hash);
    // low over the set, looking across it: the ground from a few hundred to some thousands of texels
    const side = Math.max(...st.texture);
    await page.evaluate((d) => window.__heightcast.setView({ distance: d, elevation: 14 }), 0.6 * side);
    await page.evaluate(() => window.__heightcast.whenIdle());
    const on = await page.evaluate(() => window.__heightcast.capture());
    t.diagnostic(`extent ${st.texture}, view ${JSON.stringify((await page.evaluate(() => window.__heightcast.state())).view)}`);
    const grid = await distances(page);

    const box = page.getByRole("checkbox", { name: "atmosphere (haze, sun)" });
    assert.equal(await box.isChecked(), true);
    await box.click();
    await page.waitForFunction(() => location.hash.includes("at=0"));
    st = await page.evaluate(() => window.__heightcast.state());
    assert.equal(st.settings.atmosphere, false);
    const off = await page.evaluate(() => window.__heightcast.capture());
    assert.deepEqual(await distances(page), grid, "the same view and ground");

    // the change per grid pixel (largest channel), against its ground's distance
    const a = bytes(on);
    const b = bytes(off);
    const hits = grid.filter((g) => g.d !== null).map((g) => {
      const i = (g.y * CANVAS[0] + g.x) * 4;
      return { d: g.d, change: Math.max(...[0, 1, 2].map((c) => Math.abs(a[i + c] - b[i + c]))) };
    }).sort((p, q) => p.d - q.d);
    assert.ok(hits.length > 100, `terrain under ${hits.length} grid pixels`);
    const fifth = Math.floor(hits.length / 5);
    const mean = (xs) => xs.reduce((s, h) => s + h.change, 0) / xs.length;
    const near = mean(hits.slice(0, fifth));
    const far = mean(hits.slice(-fifth));
    t.diagnostic(`${hits.length} terrain grid pixels, distances ${hits[0].d.toFixed(0)}..${hits.at(-1).d.toFixed(0)} frame units; ` +
      `mean change near ${near.toFixed(1)}, far ${far.toFixed(1)} levels`);
    assert.ok(far > 2 * near && far > 4, `the haze grows with the distance (near ${near}, far ${far})`);

    // the link round-trips: opened with at=0 it is off (checkbox clear) and draws the same frame
    const hash = st.hash;
    const other = await browser.context.newPage();
    const watchOther = watchConsole(other);
    await other.setViewportSize({ width: SIDEBAR + CANVAS[0], height: CANVAS[1] });
    await other.goto(`${server.url}/?testhook=1${hash}`);
    await other.waitForFunction((id) => {
      const s = window.__heightcast?.state();
      return s && s.dataset === id && s.converged && s.frames > 0 && !s.loading;
    }, jacksboro.id, { timeout: 90000 });
    const st2 = await other.evaluate(() => window.__heightcast.state());
    assert.equal(st2.settings.atmosphere, false);
    assert.equal(await other.getByRole("checkbox", { name: "atmosphere (haze, sun)" }).isChecked(), false);
    const again = await other.evaluate(() => window.__heightcast.capture());
    const c = bytes(again);
    let worst = 0;
    for (let i = 0; i < c.length; i += 4) for (let k = 0; k < 3; k++) worst = Math.max(worst, Math.abs(c[i + k] - b[i + k]));
    assert.ok(worst <= 2, `the at=0 link draws the toggled frame (max difference ${worst})`);
    // the sky above the terrain, seen from above the box (sky.fragment.glsl's pass, not the box's):
    // without the atmosphere the clear colour (the horizon's), with it the gradient and the glow
    await other.evaluate((d) => window.__heightcast.setView({ distance: d, elevation: 3 }), 1.2 * side);
    const skyOff = bytes(await other.evaluate(() => window.__heightcast.capture()));
    await other.evaluate(() => window.__heightcast.set({ atmosphere: true }));
    assert.ok(!(await other.evaluate(() => location.hash)).includes("at="), "back on: no at= in the link");
    const skyOn = bytes(await other.evaluate(() => window.__heightcast.capture()));
    const clear = [191, 209, 230];
    const topRow = (px) => [...Array(CANVAS[0]).keys()].map((x) => [0, 1, 2].map((k) => px[x * 4 + k]));
    const isClear = (rgb) => rgb.every((v, k) => Math.abs(v - clear[k]) <= 1);
    t.diagnostic(`top row: off ${JSON.stringify(topRow(skyOff)[0])}, on ${JSON.stringify(topRow(skyOn)[0])}`);
    assert.ok(topRow(skyOff).every(isClear), "off: the top row is the clear colour");
    assert.ok(topRow(skyOn).every((rgb) => !isClear(rgb)), "on: the top row is the sky's gradient, not the clear colour");
    assert.deepEqual(watch.errors, []);
    assert.deepEqual(watchOther.errors, []);
    await other.close();
    await page.close();
  });
});
