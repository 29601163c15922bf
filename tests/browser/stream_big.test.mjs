// The 32,768²-post synthetic set in Chromium at a 64 MiB budget (issue 13, "Show it"): the viewer
// streams it, converges to a sharp picture without ever holding more than the budget, asks only
// for tiles the headless selection says the view can need, and draws what the headless renderer
// draws for the same set, view and budget.
//
// The set: tests/stream_big.py writes the tiles one view of the whole 32,768² pyramid can fetch
// (the headless Python selection on the virtual set, parity-tested against the viewer's
// residency.ts; its wanted tree with ancestors, 128 of the pyramid's 21,845 tiles, a few seconds)
// with the whole set's TileJSON and metadata (and a ranges.json bounding every tile by the
// metadata's min/max, so both hosts bound every subtree as on the whole set). The real server serves it from its data folder. A tile the browser asks
// for outside that set is a 404: the browser and the headless selection disagree, and the test says so.
//
// The view (VIEW below) at 320 × 240 px, sse 1: z12..z17 drawn in 41 pages (70 resident with their
// ancestors, 40.8 MiB); tests/render/test_stream_big.py renders a view where 64 MiB binds headless.
import assert from "node:assert/strict";
import { spawn, spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import {
  buildViewer,
  launchBrowser,
  partsPresent,
  PYTHON,
  REPO,
  require,
  startServer,
  watchConsole,
} from "./harness.mjs";

const MIB = 1024 * 1024;
const BUDGET_MB = 64;
const NAME = "syn32k-view";
// over the middle of the set, 1.2 km from a point 1 km up, 12° down, looking north-east: z12..z17
const VIEW = "-122.167969,37.019969,1000,1200,-135,12,50";
// then 8 km north-east, looking south-west: its pages and the first view's together are 129 > the
// budget's 109, so the viewer must evict the first view's pages to converge on the second
const VIEW2 = "-122.10,37.06,1000,1000,45,10,50";
// SwiftShader draws a streamed frame in seconds at this size (its cost is per pixel); the viewport
// is the canvas plus the 290 px catalogue column
const CANVAS = [320, 240];
const SIDEBAR = 290;
const HOLE_MARGIN = 10;
// the headless renderer's sun, (0.4, 0.3, 0.87) normalised, as a bearing and an elevation (degrees)
const SUN_AZIMUTH = (Math.atan2(0.4, 0.3) * 180) / Math.PI;
const SUN_ELEVATION = (Math.asin(0.87 / Math.hypot(0.4, 0.3, 0.87)) * 180) / Math.PI;

const parts = partsPresent();
let work = null;
let server = null;
let browser = null;
let written = null;
let setupError = null;

before(async () => {
  if (!parts.chromium || !parts.heightcast) return;
  try {
    work = mkdtempSync(join(tmpdir(), "heightcast-big-"));
    // the set is written while the viewer builds and the browser starts
    const gen = new Promise((ok, fail) => {
      const out = [];
      const err = [];
      const child = spawn(PYTHON, ["-m", "tests.stream_big", "--out", join(work, "data", NAME), `--view=${VIEW}`, `--view=${VIEW2}`,
        "--size", `${CANVAS[0]}x${CANVAS[1]}`, "--budget-mb", String(BUDGET_MB)], { cwd: REPO });
      child.stdout.on("data", (b) => out.push(b));
      child.stderr.on("data", (b) => err.push(b));
      child.on("error", fail);
      child.on("exit", (code) => (code === 0 ? ok(JSON.parse(Buffer.concat(out).toString())) :
        fail(new Error(`tests.stream_big failed (${code}): ${Buffer.concat(err).toString()}`))));
    });
    gen.catch(() => {}); // awaited below; no unhandled rejection meanwhile
    buildViewer();
    browser = await launchBrowser();
    written = await gen;
    // the server adopts the set from its data folder (the later --data wins over the harness's own)
    server = await startServer({ samples: [NAME], extraArgs: ["--data", join(work, "data"), "--no-samples", "--log-level", "warning"] });
  } catch (e) {
    setupError = e;
  }
});

after(async () => {
  await browser?.close();
  await server?.stop();
  if (work) rmSync(work, { recursive: true, force: true });
});

function ready(t) {
  if (!require(t, parts.chromium, "no Chromium (apt-get install chromium)")) return false;
  if (!require(t, parts.heightcast, "no .venv/bin/heightcast (make the venv: pip install -e .)")) return false;
  if (setupError) throw setupError;
  return true;
}

/** `heightcast render SET --view=VIEW --budget-mb 64 --json`, its picture as RGBA rows top-down and its hit mask. */
function headless(dir) {
  const png = join(dir, "headless.png");
  const npz = join(dir, "headless.npz");
  const run = spawnSync(PYTHON, ["-m", "server.cli", "render", join(work, "data", NAME), `--view=${VIEW}`, "--budget-mb",
    String(BUDGET_MB), "--json", "--size", `${CANVAS[0]}x${CANVAS[1]}`, "--out", png, "--dump", npz],
  { cwd: REPO, encoding: "utf8", env: { ...process.env, EGL_PLATFORM: "surfaceless", PYOPENGL_PLATFORM: "egl" } });
  assert.equal(run.status, 0, `headless render: ${run.stderr}`);
  const summary = JSON.parse(run.stdout);
  const py = `
import sys, numpy as np, OpenImageIO as oiio
inp = oiio.ImageInput.open(sys.argv[1]); img = inp.read_image(0, 0, 0, 4, "uint8"); inp.close()
d = np.load(sys.argv[2])
open(sys.argv[3], "wb").write(np.ascontiguousarray(img, np.uint8).tobytes())
open(sys.argv[4], "wb").write(np.ascontiguousarray(d["hit"], np.uint8).tobytes())
open(sys.argv[5], "wb").write(np.ascontiguousarray(d["zoom"], np.int8).tobytes())
`;
  const conv = spawnSync(PYTHON, ["-c", py, png, npz, join(dir, "h.rgba"), join(dir, "h.hit"), join(dir, "h.zoom")], { encoding: "utf8" });
  assert.equal(conv.status, 0, conv.stderr);
  return {
    summary,
    rgba: readFileSync(join(dir, "h.rgba")),
    hit: readFileSync(join(dir, "h.hit")),
    zoom: new Int8Array(readFileSync(join(dir, "h.zoom")).buffer.slice(0)),
  };
}

/** RGB max-channel differences of two RGBA images (rows top-down), after a (2r+1)² box filter of each. */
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
            const yy = Math.min(h - 1, Math.max(0, y + dy));
            const xx = Math.min(w - 1, Math.max(0, x + dx));
            sa += pa[(yy * w + xx) * 4 + c];
            sb += pb[(yy * w + xx) * 4 + c];
            k++;
          }
        d = Math.max(d, Math.abs(sa - sb) / k);
      }
      out[y * w + x] = d;
    }
  return out;
}

const quantile = (xs, q) => {
  const s = Float32Array.from(xs).sort();
  return s[Math.min(s.length - 1, Math.floor(q * s.length))];
};

describe("a 32,768²-post tile set streamed in Chromium at 64 MiB", () => {
  test("converges to a sharp picture inside the budget, asks only for the view's tiles, and draws what the headless renderer draws", async (t) => {
    if (!ready(t)) return;
    const ds = server.datasets.find((d) => d.name === NAME);
    assert.ok(ds, `the server adopted ${NAME}`);
    // the headless render of the same set, view and budget first: its hit mask says where terrain is
    const h = headless(work);
    const sel = written.selection;
    t.diagnostic(`headless: ${h.summary.pages} pages resident (${(h.summary.resident_bytes / MIB).toFixed(1)} MiB), ` +
      `${h.summary.drawn} drawn, zooms ${h.summary.zooms}, ${h.summary.render_seconds.toFixed(1)} s on ${h.summary.gl_renderer}`);
    assert.ok(h.summary.resident_bytes <= BUDGET_MB * MIB, `headless resident_bytes ${h.summary.resident_bytes}`);
    assert.equal(h.summary.complete, true);
    assert.equal(h.summary.drawn, sel.drawn);
    const [W, H] = CANVAS;
    let row0 = H; // the first row from which every row is terrain in the headless picture
    while (row0 > 0 && h.hit.subarray((row0 - 1) * W, row0 * W).every((v) => v === 1)) row0--;
    assert.ok(row0 < H / 2, `terrain fills the lower half (from row ${row0})`);

    const page = await browser.context.newPage();
    await page.setViewportSize({ width: W + SIDEBAR, height: H });
    const watch = watchConsole(page);
    const tiles = [];
    page.on("response", (r) => {
      const m = /\/api\/datasets\/[^/]+\/(height|color)\/(\d+)\/(\d+)\/(\d+)\.png/.exec(r.url());
      if (m) tiles.push({ kind: m[1], key: `${m[2]}/${m[3]}/${m[4]}`, status: r.status() });
    });
    // the settings panel floats over the canvas's top right and shifts the projection sideways
    // (app.ts framing); the headless renderer has no panel: hide it before the first frame
    await page.addInitScript(() => {
      document.addEventListener("DOMContentLoaded", () => {
        const st = document.createElement("style");
        st.textContent = ".lil-gui.lil-root, .lil-gui.root { display: none !important; }";
        document.head.appendChild(st);
      });
    });
    const t0 = Date.now();
    // the headless streaming render's scene: heights 1:1, no shadows, its sun
    await page.goto(`${server.url}/?testhook=1&budget=${BUDGET_MB}#ds=${ds.id}&v=${VIEW}&p=p` +
      `&exaggeration=1&shadows=off&sunAzimuth=${SUN_AZIMUTH}&sunElevation=${SUN_ELEVATION}`);
    // after every frame from the first terrain frame on (before it the canvas is only cleared):
    // resident bytes, and sky pixels where the picture must be terrain. (maxResidentBytes covers
    // the time before: the hook checks it after every upload and update since the open.)
    await page.waitForFunction(() => window.__heightcast?.state().stream?.firstFrameMs != null, null, { timeout: 60000, polling: 20 });
    // (HOLE_MARGIN rows below the converged horizon: a coarser page drawn while the view refines may
    // put the far silhouette a few pixels lower, sky that is no hole)
    const watchFrom = row0 + HOLE_MARGIN;
    await page.evaluate((r) => window.__heightcast.watchHoles(r), { x0: 0, y0: watchFrom, x1: W, y1: H });
    const st = await page
      .waitForFunction(() => {
        const s = window.__heightcast.state();
        if (s.glError || s.serverError || s.loadError || s.budgetError) return s;
        return s.converged && s.stream && s.stream.complete ? s : null;
      }, null, { timeout: 90000, polling: 250 })
      .then((x) => x.jsonValue())
      .catch(async (e) => {
        const now = await page.evaluate(() => window.__heightcast.state()).catch(() => null);
        throw new Error(`${e.message}; viewer state: ${JSON.stringify({ ...now, datasets: undefined })}; ` +
          `tiles answered: ${tiles.length}, failed: ${JSON.stringify(tiles.filter((x) => x.status !== 200).slice(0, 5))}; ` +
          `console: ${watch.errors.slice(0, 5)}`);
      });
    assert.equal(st.glError ?? st.serverError ?? st.loadError ?? st.budgetError ?? null, null, "viewer error");
    const wall = Date.now() - t0;
    const s = st.stream;
    assert.deepEqual(st.canvas, CANVAS, "the canvas the tiles were chosen for");
    assert.deepEqual(st.targetPixel, [W / 2, H / 2], "no framing shift (the panel is hidden)");
    assert.equal(st.settings.exaggeration, 1);
    assert.equal(s.layersCappedBy, null, "the budget's pages fit the page arrays");
    assert.equal(s.budgetBytes, BUDGET_MB * MIB);
    // picture stable: two fresh captures are the same
    const shot = await page.evaluate(() => window.__heightcast.capture());
    const again = await page.evaluate(() => window.__heightcast.capture());
    assert.equal(shot.base64, again.base64, "the converged picture is stable");
    const watched = await page.evaluate(() => window.__heightcast.holes());
    const peakSampled = Math.max(...watched.resident);
    t.diagnostic(`converged in ${wall} ms wall (first frame ${s.firstFrameMs?.toFixed(0)} ms, converged ${s.convergedMs?.toFixed(0)} ms ` +
      `after the TileJSON, SwiftShader); ${s.pagesDrawn} pages drawn of ${s.pagesWanted} wanted, zooms ${s.zooms}; ` +
      `${(s.residentBytes / MIB).toFixed(1)} MiB resident, peak ${(s.maxResidentBytes / MIB).toFixed(1)} MiB ` +
      `(sampled over ${watched.frames} frames: ${(peakSampled / MIB).toFixed(1)} MiB); ${s.tilesFetched} tiles, ` +
      `${(s.bytesDownloaded / 1e6).toFixed(2)} MB fetched; worst frame ${watched.worst} sky pixels below row ${watchFrom}`);
    // inside the budget at every frame, upload and update; never a hole while refining
    assert.ok(watched.frames >= 2 && watched.resident.length === watched.frames, `frames watched: ${watched.frames}`);
    assert.ok(peakSampled <= BUDGET_MB * MIB, `resident ${peakSampled} B in some frame > ${BUDGET_MB} MiB`);
    assert.ok(s.maxResidentBytes <= BUDGET_MB * MIB, `peak ${s.maxResidentBytes} B > ${BUDGET_MB} MiB`);
    assert.equal(watched.worst, 0, `frame ${watched.worstFrame} showed ${watched.worst} sky pixels where terrain is`);
    // sharp: the wanted cut (every texel <= 1 px where it is seen) is drawn, and it is the headless selection's
    assert.equal(s.complete, true);
    assert.equal(s.holes, false);
    assert.equal(s.pagesDrawn, sel.drawn, `pages drawn: browser ${s.pagesDrawn}, headless ${sel.drawn}`);
    assert.equal(s.pagesWanted, sel.wanted);
    assert.deepEqual(s.zooms, sel.zooms);
    assert.ok(s.residentBytes <= BUDGET_MB * MIB);
    // only the view's tiles: every tile asked for was written (a 404 would be a disagreement)
    const allowed = new Set(written.tiles);
    const outside = tiles.filter((x) => !allowed.has(x.key) || x.status !== 200);
    assert.deepEqual(outside, [], "tiles outside the headless selection's set, or failed");
    assert.equal(s.tileErrors, 0);
    // the pictures, on the terrain (the hosts' skies differ: the viewer draws a gradient where the
    // headless renderer leaves its clear colour). At sse 1 a texel covers about a pixel, so a ray
    // that differs in the last float bits (SwiftShader vs llvmpipe, float32 camera) can hit the
    // neighbouring texel: single pixels differ by the texture's local contrast, unbiased. Seen
    // through a 3 × 3 box filter (the scale of a texel) the pictures must agree closely.
    const px = Buffer.from(shot.base64, "base64");
    assert.equal(px.length, h.rgba.length, "frame sizes");
    const raw = boxDiff(px, h.rgba, CANVAS, 0);
    const box = boxDiff(px, h.rgba, CANVAS, 1);
    const terrain = [];
    const terrainBox = [];
    for (let y = row0 + 1; y < H - 1; y++)
      for (let x = 1; x < W - 1; x++) {
        terrain.push(raw[y * W + x]);
        terrainBox.push(box[y * W + x]);
      }
    const mean = (xs) => xs.reduce((a, b) => a + b, 0) / xs.length;
    const over = (xs, v) => xs.filter((d) => d > v).length / xs.length;
    t.diagnostic(`picture on ${terrain.length} terrain pixels: per pixel median ${quantile(terrain, 0.5)}, p99 ${quantile(terrain, 0.99)}, ` +
      `mean ${mean(terrain).toFixed(2)}/255; 3×3 filtered mean ${mean(terrainBox).toFixed(2)}, p99 ${quantile(terrainBox, 0.99).toFixed(1)}, ` +
      `${(100 * over(terrainBox, 8)).toFixed(2)} % > 8/255`);
    assert.ok(quantile(terrain, 0.5) <= 2, "most pixels the same colour");
    assert.ok(mean(terrainBox) <= 2.5, `3×3 filtered mean difference ${mean(terrainBox)}/255`);
    assert.ok(over(terrainBox, 8) <= 0.01, `${(100 * over(terrainBox, 8)).toFixed(2)} % of filtered pixels differ by > 8/255`);

    // the second view: the budget binds on the way (its pages and the first's exceed it)
    const t1 = Date.now();
    await page.evaluate((v) => window.__heightcast.setViewHash(v), VIEW2);
    const st2 = await page
      .waitForFunction(() => {
        const s = window.__heightcast.state();
        return s.converged && s.stream.complete ? s : null;
      }, null, { timeout: 90000, polling: 250 })
      .then((x) => x.jsonValue());
    const s2 = st2.stream;
    const sel2 = written.selections[VIEW2];
    const pagesLoaded = new Set(tiles.filter((x) => x.kind === "height").map((x) => x.key)).size;
    const watched2 = await page.evaluate(() => window.__heightcast.holes());
    const peak2 = Math.max(...watched2.resident);
    t.diagnostic(`second view converged in ${Date.now() - t1} ms: ${s2.pagesDrawn} pages drawn of ${s2.pagesWanted} wanted, ` +
      `zooms ${s2.zooms}; ${s2.pagesResident} resident (${(s2.residentBytes / MIB).toFixed(1)} MiB), peak ` +
      `${(s2.maxResidentBytes / MIB).toFixed(1)} MiB; ${pagesLoaded} distinct pages loaded in all`);
    assert.equal(s2.complete, true);
    assert.equal(s2.pagesDrawn, sel2.drawn);
    assert.equal(s2.pagesWanted, sel2.wanted);
    assert.deepEqual(s2.zooms, sel2.zooms);
    assert.ok(pagesLoaded > Math.floor((BUDGET_MB * MIB) / 699048), `${pagesLoaded} pages loaded: more than the budget holds`);
    assert.ok(s2.pagesResident * 699048 <= BUDGET_MB * MIB && s2.residentBytes <= BUDGET_MB * MIB);
    assert.ok(s2.maxResidentBytes <= BUDGET_MB * MIB, `peak ${s2.maxResidentBytes} B > ${BUDGET_MB} MiB`);
    assert.ok(peak2 <= BUDGET_MB * MIB, `resident ${peak2} B in some frame > ${BUDGET_MB} MiB`);
    const outside2 = tiles.filter((x) => !allowed.has(x.key) || x.status !== 200);
    assert.deepEqual(outside2, [], "tiles outside the headless selections' set, or failed");
    assert.deepEqual(watch.errors, []);
    await page.close();
  });
});
