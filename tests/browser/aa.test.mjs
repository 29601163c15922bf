// Progressive anti-aliasing in the viewer (web/src/gl/accumulate.ts, issue 15 item 4) against the
// real server in Chromium (SwiftShader): with `?samples=4` a still view's sample count rises frame
// by frame to 4, a camera move draws a one-sample frame at once (the count restarts at 1), a
// screenshot waits for the samples, and the converged picture differs from the one-sample picture
// only near edges (where the 1-sample picture changes sharply between neighbours).
import assert from "node:assert/strict";
import { before, describe, test } from "node:test";
import { diffImages, serverAndBrowser, waitReady, watchConsole } from "./harness.mjs";

const suite = serverAndBrowser({ samples: ["jacksboro"] });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

const MAX = 4;
/** A pixel is "near an edge" within this many pixels of one whose 1-sample value differs from a 4-neighbour's by more than EDGE. */
const EDGE = 12;
const NEAR = 1;

/** Pixels (share of all) where a and b differ by more than tol, and the share of those near an edge of `single`. */
function edgeDiff(single, other, tol = 2) {
  const a = Buffer.from(single.base64, "base64");
  const b = Buffer.from(other.base64, "base64");
  const { width: w, height: h } = single;
  const lum = (px, i) => 0.299 * px[i * 4] + 0.587 * px[i * 4 + 1] + 0.114 * px[i * 4 + 2];
  const edge = new Uint8Array(w * h);
  for (let y = 0; y < h; y++)
    for (let x = 0; x < w; x++) {
      const i = y * w + x;
      const l = lum(a, i);
      if ((x + 1 < w && Math.abs(lum(a, i + 1) - l) > EDGE) || (y + 1 < h && Math.abs(lum(a, i + w) - l) > EDGE)) {
        edge[i] = 1;
        if (x + 1 < w) edge[i + 1] = 1;
        if (y + 1 < h) edge[i + w] = 1;
      }
    }
  let differ = 0;
  let near = 0;
  for (let y = 0; y < h; y++)
    for (let x = 0; x < w; x++) {
      const i = y * w + x;
      let d = 0;
      for (let c = 0; c < 3; c++) d = Math.max(d, Math.abs(a[i * 4 + c] - b[i * 4 + c]));
      if (d <= tol) continue;
      differ++;
      let found = false;
      for (let dy = -NEAR; dy <= NEAR && !found; dy++)
        for (let dx = -NEAR; dx <= NEAR && !found; dx++) {
          const xx = x + dx;
          const yy = y + dy;
          if (xx >= 0 && yy >= 0 && xx < w && yy < h && edge[yy * w + xx]) found = true;
        }
      if (found) near++;
    }
  return { differ: differ / (w * h), nearEdge: differ ? near / differ : 1 };
}

describe("progressive anti-aliasing", () => {
  test("a still view accumulates to ?samples=, a move restarts at one sample, the converged picture differs only near edges", async (t) => {
    if (!suite.ready(t)) return;
    const page = await browser.context.newPage();
    // a small canvas (240 x 300 beside the 290 px sidebar) without shadow rays: SwiftShader's cost is per pixel and ray
    await page.setViewportSize({ width: 530, height: 300 });
    const watch = watchConsole(page);
    await page.goto(`${server.url}/?testhook=1&samples=${MAX}#ds=${jacksboro.id}&shadows=off`);
    const t0 = Date.now();
    await waitReady(page, jacksboro.id);
    const t1 = Date.now();
    // the count after every plain frame, and polled at every animation frame until the samples are in
    const counts = await page.evaluate(async () => {
      const h = window.__heightcast;
      await h.whenIdle();
      const seen = [];
      let done = false;
      h.whenRefined().then(() => (done = true));
      while (!done) {
        seen.push(h.state().aa.samples);
        await new Promise((r) => requestAnimationFrame(r));
      }
      seen.push(h.state().aa.samples);
      return seen;
    });
    const s = await page.evaluate(() => window.__heightcast.state());
    assert.equal(s.aa.unavailable, null, "float targets render here");
    assert.ok(["RGBA32F", "RGBA16F"].includes(s.aa.format), s.aa.format);
    assert.equal(s.aa.max, MAX);
    assert.equal(counts.at(-1), MAX, `counts ${counts}`);
    for (let i = 1; i < counts.length; i++) assert.ok(counts[i] >= counts[i - 1], `the count only rises while still: ${counts}`);
    assert.ok(new Set(counts).size >= 2, `seen rising: ${counts}`);
    const t2 = Date.now();
    const converged = await page.evaluate(() => window.__heightcast.capture());
    assert.equal((await page.evaluate(() => window.__heightcast.state())).aa.samples, MAX, "a capture of the converged view leaves it converged");

    // a camera move: the frame drawn at once is one sample; the screenshot waits for all of them
    const after = await page.evaluate(async () => {
      const h = window.__heightcast;
      const atFrames = [];
      const prev = h.app.afterFrame;
      h.app.afterFrame = () => {
        prev?.();
        atFrames.push(h.app.aa.count);
      };
      await h.setView({ azimuth: h.state().view.azimuth + 3 });
      const right = h.state().aa.samples;
      await h.app.screenshotBlob();
      h.app.afterFrame = prev;
      return { atFrames, right, shot: h.state().aa.samples };
    });
    assert.ok(after.atFrames.length >= 1 && after.atFrames.every((c) => c === 1), `plain frames are one sample: ${after.atFrames}`);
    assert.ok(after.right < MAX, `right after the move: ${after.right} samples`);
    assert.equal(after.shot, MAX, "the screenshot waited for the samples");
    const moved = await page.evaluate(() => window.__heightcast.capture());
    const t3 = Date.now();
    t.diagnostic(`open ${t1 - t0} ms, ${MAX} samples ${t2 - t1} ms (counts ${counts}), move + screenshot ${t3 - t2} ms, canvas ${s.canvas}, frame ${s.lastFrameMs} ms`);
    assert.ok(diffImages(converged, moved).beyond > 0.01, "the move changed the picture");

    // the same view at one sample: the converged picture differs from it only near its edges
    await page.evaluate(() => window.__heightcast.setSamples(1));
    const single = await page.evaluate(() => window.__heightcast.capture());
    assert.equal((await page.evaluate(() => window.__heightcast.state())).aa.samples, 1);
    const d = edgeDiff(single, moved);
    assert.ok(d.differ > 0.001, `anti-aliasing changed some pixels: ${JSON.stringify(d)}`);
    assert.ok(d.differ < 0.25, `but not most: ${JSON.stringify(d)}`);
    assert.ok(d.nearEdge >= 0.9, `the changed pixels lie near edges: ${JSON.stringify(d)}`);

    // off screen (a screenshot at a chosen size): 1 sample through the float mean is the plain picture
    // byte for byte (RGBA8 -> float -> RGBA8), 4 samples change some pixels near edges
    const off = await page.evaluate(() => {
      const a = window.__heightcast.app;
      const p = a.drawParams();
      const b64 = (px) => { let s = ""; for (let i = 0; i < px.length; i += 0x8000) s += String.fromCharCode(...px.subarray(i, i + 0x8000)); return btoa(s); };
      const img = (px) => ({ width: 120, height: 90, base64: b64(px) });
      return { plain: img(a.renderer.renderOffscreen(p, 120, 90)), one: img(a.aa.renderOffscreen(p, 120, 90, 1)), four: img(a.aa.renderOffscreen(p, 120, 90, 4)) };
    });
    assert.deepEqual(diffImages(off.plain, off.one), { any: 0, beyond: 0 }, "one sample off screen is the plain picture");
    const d4 = edgeDiff(off.plain, off.four);
    assert.ok(d4.differ > 0.001 && d4.nearEdge >= 0.9, `four samples off screen: ${JSON.stringify(d4)}`);
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
