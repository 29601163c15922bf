// The sun from the clock in the viewer (ui/sun_clock.ts) against the real server in Chromium: a
// link's t= / tz= give the published sun position (NOAA's, server/headless/sun.py: within 0.1° of
// NREL's SPA table, tests/python/test_sun.py) seen from the dataset's centre; the panel's date
// field moves the sun and the hash; play runs the day.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { before, describe, test } from "node:test";
import { PYTHON, serverAndBrowser, watchConsole } from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

/** NOAA's sun (the Python twin of web/src/sun.ts) at (lon, lat) for an ISO 8601 instant. */
function pythonSun(lon, lat, iso) {
  const code = `import json,sys; from server.headless.sun import sun_position, parse_instant
p = sun_position(float(sys.argv[1]), float(sys.argv[2]), parse_instant(sys.argv[3]))
print(json.dumps({"azimuth": p.azimuth, "elevation": p.elevation}))`;
  const r = spawnSync(PYTHON, ["-c", code, String(lon), String(lat), iso], { encoding: "utf8" });
  assert.equal(r.status, 0, r.stderr);
  return JSON.parse(r.stdout);
}

/** The centre of the dataset's TileJSON bounds, degrees (what the clock sees the sun from). */
async function centreOf(ds) {
  const tj = await (await fetch(`${server.url}/api/datasets/${ds.id}/tilejson.json`)).json();
  const [w, s, e, n] = tj.bounds;
  return [(w + e) / 2, (s + n) / 2];
}

const state = (page) => page.evaluate(() => window.__heightcast.state());

/** Wait until the viewer has `id` open and has drawn it (the clock needs the dataset's centre). */
async function waitOpen(page, id) {
  await page.waitForFunction(
    (want) => {
      const s = window.__heightcast?.state();
      return s && (s.glError || s.loadError || (s.dataset === want && s.frames > 0));
    },
    id,
    { timeout: 60000 },
  );
  const s = await state(page);
  assert.equal(s.glError ?? s.loadError ?? null, null);
}

/** The lil-gui controller of the clock folder named `name`: its root element. */
function control(page, name) {
  return page.locator(".lil-controller", { has: page.locator(".lil-name", { hasText: name }) }).first();
}

describe("the sun from the clock", () => {
  test("a link's t= and tz= aim the sun as NOAA's algorithm does from the dataset's centre", async (t) => {
    if (!suite.ready(t)) return;
    const when = "2026-03-20T15:00:00Z";
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&t=${when}&tz=America%2FNew_York`);
    await waitOpen(page, jacksboro.id);
    const [lon, lat] = await centreOf(jacksboro);
    const want = pythonSun(lon, lat, when);
    const s = (await state(page)).settings;
    assert.equal(s.sunTime, when);
    assert.equal(s.timeZone, "America/New_York");
    // the panel keeps the angles to 0.01°
    assert.ok(Math.abs(s.sunAzimuth - want.azimuth) <= 0.006, `azimuth ${s.sunAzimuth} vs ${want.azimuth}`);
    assert.ok(Math.abs(s.sunElevation - want.elevation) <= 0.006, `elevation ${s.sunElevation} vs ${want.elevation}`);
    // the clock shows the wall time in the zone: 11:00 EDT
    await page.locator(".lil-title", { hasText: "Sun from the clock" }).click();
    assert.equal(await control(page, "date (YYYY-MM-DD)").locator("input").inputValue(), "2026-03-20");
    assert.equal(await control(page, "time (HH:MM)").locator("input").inputValue(), "11:00");
    assert.deepEqual(watch.errors, []);
    await page.close();
  });

  test("the panel's time moves the sun and the URL hash; play runs the day", async (t) => {
    if (!suite.ready(t)) return;
    const page = await browser.context.newPage();
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}&t=2026-06-21T14:00:00Z`);
    await waitOpen(page, jacksboro.id);
    await page.locator(".lil-title", { hasText: "Sun from the clock" }).click();
    const time = control(page, "time (HH:MM)").locator("input");
    await time.fill("18:30");
    await time.press("Enter");
    await page.waitForFunction(() => window.__heightcast.state().settings.sunTime === "2026-06-21T18:30:00Z");
    const [lon, lat] = await centreOf(jacksboro);
    const want = pythonSun(lon, lat, "2026-06-21T18:30:00Z");
    const s = (await state(page)).settings;
    assert.ok(Math.abs(s.sunAzimuth - want.azimuth) <= 0.006, `azimuth ${s.sunAzimuth} vs ${want.azimuth}`);
    assert.ok(Math.abs(s.sunElevation - want.elevation) <= 0.006, `elevation ${s.sunElevation} vs ${want.elevation}`);
    // while the clock runs the sliders are read-only
    assert.ok(await control(page, "sun azimuth").evaluate((e) => e.classList.contains("lil-disabled")));
    await page.waitForFunction(() => location.hash.includes("t=2026-06-21T18%3A30%3A00Z"));

    await control(page, "play the day").locator("button").click();
    await page.waitForTimeout(1500);
    await control(page, "pause").locator("button").click();
    const played = Date.parse((await state(page)).settings.sunTime) - Date.parse("2026-06-21T18:30:00Z");
    assert.ok(played > 0.5 * 3600e3 && played < 12 * 3600e3, `play moved the clock by ${played / 3600e3} h`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
