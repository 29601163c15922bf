// The measure tool in the viewer (ui/measure.ts) against the real server in Chromium: clicks on
// the terrain add the picked ground points; the line's length is GeographicLib's (the Python
// geographiclib, within 1 mm); the profile's ends are the picked elevations (within 0.5 m: the
// profile reads the same heights through CutCaster.heightAt, the pick through a ray) and its range
// lies in the dataset's; the plot is drawn.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { before, describe, test } from "node:test";
import { PYTHON, serverAndBrowser, watchConsole } from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

/** Geodesic distance (metres) on WGS84 by the Python geographiclib. */
function pythonDistance(a, b) {
  const code = `import sys; from geographiclib.geodesic import Geodesic
a = [float(v) for v in sys.argv[1:5]]
print(repr(Geodesic.WGS84.Inverse(a[1], a[0], a[3], a[2])["s12"]))`;
  const r = spawnSync(PYTHON, ["-c", code, String(a.lon), String(a.lat), String(b.lon), String(b.lat)], { encoding: "utf8" });
  assert.equal(r.status, 0, r.stderr);
  return Number(r.stdout);
}

describe("the measure tool", () => {
  test("clicks measure along the ground: GeographicLib's length, the picked elevations at the ends, a plot", async (t) => {
    if (!suite.ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}`);
    await page.waitForFunction((id) => {
      const s = window.__heightcast?.state();
      return s && (s.glError || s.loadError || (s.dataset === id && s.frames > 0 && !s.loading));
    }, jacksboro.id, { timeout: 60000 });
    const canvas = await page.locator("#view").boundingBox();
    // two points on the terrain either side of where the view's target is drawn (a click lands within
    // a fraction of a pixel of them: 1e-6° here is about 0.1 m)
    const [tx, ty] = await page.evaluate(() => window.__heightcast.app.targetPixel());
    const at = [
      [tx - 0.12 * canvas.width, ty + 0.05 * canvas.height],
      [tx + 0.12 * canvas.width, ty - 0.05 * canvas.height],
    ];
    const picks = await page.evaluate((xy) => xy.map(([x, y]) => window.__heightcast.pick(x, y)), at);
    assert.ok(picks.every((p) => p), `terrain under both points: ${JSON.stringify(picks)}`);

    await page.getByRole("button", { name: "measure" }).click();
    for (const [x, y] of at) await page.mouse.click(canvas.x + x, canvas.y + y);
    const got = await page.evaluate(() => {
      const m = window.__heightcast.app.measure;
      const p = m.profile();
      return { points: m.points(), length: p?.length, min: p?.min, max: p?.max, first: p?.samples[0].elevation, last: p?.samples.at(-1).elevation };
    });
    assert.equal(got.points.length, 2);
    for (let i = 0; i < 2; i++) {
      assert.ok(Math.abs(got.points[i].lon - picks[i].lon) < 1e-6 && Math.abs(got.points[i].lat - picks[i].lat) < 1e-6, JSON.stringify([got.points[i], picks[i]]));
    }
    const want = pythonDistance(got.points[0], got.points[1]);
    assert.ok(Math.abs(got.length - want) <= 1e-3, `length ${got.length} vs geographiclib ${want}`);
    assert.ok(Math.abs(got.first - picks[0].elevation) <= 0.5, `start ${got.first} vs picked ${picks[0].elevation}`);
    assert.ok(Math.abs(got.last - picks[1].elevation) <= 0.5, `end ${got.last} vs picked ${picks[1].elevation}`);
    // the dataset's own range (its metadata.json fields, as the API lists them), metres
    assert.equal(typeof jacksboro.min, "number");
    assert.ok(got.min >= jacksboro.min - 1 && got.max <= jacksboro.max + 1, `profile ${got.min}..${got.max} in ${jacksboro.min}..${jacksboro.max}`);
    assert.ok(got.max > got.min, "a profile across hills is not flat");
    // the readouts and the plot on the page
    const stats = await page.locator(".measure-stats").textContent();
    assert.match(stats, /min .* m · max .* m · ascent .* m · descent .* m/);
    assert.match(await page.locator(".measure-text").textContent(), /2 points · [\d.]+ (m|km)/);
    const inked = await page.locator(".measure-plot").evaluate((c) => {
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      return n;
    });
    assert.ok(inked > 500, `the profile plot is drawn (${inked} pixels)`);
    await page.getByRole("button", { name: "clear" }).click();
    assert.equal(await page.evaluate(() => window.__heightcast.app.measure.points().length), 0);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
