// Browser-test harness: the real server on a free loopback port with a fresh data folder, the
// built viewer, and Debian's Chromium driven by playwright-core (never a downloaded browser).
// Under CI=true a missing part (chromium, the venv's heightcast) fails with the reason; locally
// it skips with the reason.
import { spawn, spawnSync } from "node:child_process";
import { existsSync, mkdtempSync, rmSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { after, before } from "node:test";
import { fileURLToPath } from "node:url";

export const REPO = resolve(fileURLToPath(new URL("../..", import.meta.url)));
export const CHROMIUM = process.env.HEIGHTCAST_CHROMIUM ?? "/usr/bin/chromium";
export const HEIGHTCAST = join(REPO, ".venv", "bin", "heightcast");
export const PYTHON = join(REPO, ".venv", "bin", "python");
export const TOKEN = "browser-test-token-0123456789abcdef";
export const TEST_DATA = process.env.HEIGHTCAST_TEST_DATA ?? resolve(REPO, "..", "shared", "data", "usgsdem");
export const ON_CI = ["1", "true", "yes"].includes((process.env.CI ?? "").toLowerCase());

/** Skip (locally) or fail (CI=true) when a system part is missing; returns true when present. */
export function require(t, condition, reason) {
  if (condition) return true;
  if (ON_CI) throw new Error(`missing system part (CI=true forbids skipping): ${reason}`);
  t.skip(reason);
  return false;
}

/** Chrome flags that work here (SwiftShader WebGL2, no network side traffic). */
export const CHROME_ARGS = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--enable-unsafe-swiftshader",
];

function freePort() {
  return new Promise((ok, fail) => {
    const s = createServer();
    s.once("error", fail);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => ok(port));
    });
  });
}

/** Build web/dist once (vite, a fraction of a second) so the test serves what the sources say. */
export function buildViewer() {
  const r = spawnSync(process.execPath, [join(REPO, "node_modules", "vite", "bin", "vite.js"), "build", "--logLevel", "error"], {
    cwd: REPO,
    encoding: "utf8",
  });
  if (r.status !== 0) throw new Error(`vite build failed: ${r.stderr || r.stdout}`);
}

/**
 * Start `heightcast serve` with a temporary data folder; resolves when the samples are listed
 * and readable. `privateReads` starts it with `--private` (reads need the token too; the harness
 * itself reads with the bearer header). `extraArgs` go to `heightcast serve` as they are (with
 * `--no-samples`, pass `samples: []`: ready once the catalogue answers). Returns { url, dataDir, stop() }.
 */
export async function startServer({ samples = ["jacksboro"], timeoutMs = 120000, privateReads = false, extraArgs = [] } = {}) {
  const port = await freePort();
  const dataDir = mkdtempSync(join(tmpdir(), "heightcast-browser-"));
  const log = [];
  const args = ["serve", "--data", join(dataDir, "data"), "--port", String(port), "--host", "127.0.0.1", "--workers", "1"];
  if (privateReads) args.push("--private");
  args.push(...extraArgs);
  const child = spawn(HEIGHTCAST, args, {
    cwd: REPO,
    env: { ...process.env, HEIGHTCAST_TOKEN: TOKEN },
    stdio: ["ignore", "pipe", "pipe"],
  });
  child.stdout.on("data", (b) => log.push(String(b)));
  child.stderr.on("data", (b) => log.push(String(b)));
  let exited = null;
  child.on("exit", (code) => (exited = code));
  const url = `http://127.0.0.1:${port}`;
  const stop = async () => {
    if (exited === null) {
      child.kill("SIGTERM");
      await new Promise((r) => {
        const timer = setTimeout(() => {
          child.kill("SIGKILL");
          r();
        }, 8000);
        child.once("exit", () => {
          clearTimeout(timer);
          r();
        });
      });
    }
    rmSync(dataDir, { recursive: true, force: true });
  };
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    if (exited !== null) throw new Error(`heightcast serve exited with ${exited}:\n${log.join("").slice(-3000)}`);
    if (Date.now() > deadline) {
      await stop();
      throw new Error(`the server's samples were not ready after ${timeoutMs} ms:\n${log.join("").slice(-3000)}`);
    }
    try {
      const res = await fetch(`${url}/api/datasets`, { headers: privateReads ? { Authorization: `Bearer ${TOKEN}` } : {} });
      if (res.ok) {
        const list = await res.json();
        const ready = samples.every((name) => list.some((d) => d.name === name && ["ready", "published"].includes(d.state)));
        if (ready) return { url, dataDir, stop, log, datasets: list };
      }
    } catch {
      /* not listening yet */
    }
    await new Promise((r) => setTimeout(r, 250));
  }
}

/** Launch Chromium with a fresh profile; returns { context, close() }. */
export async function launchBrowser() {
  const { chromium } = await import("playwright-core");
  const profile = mkdtempSync(join(tmpdir(), "heightcast-chromium-"));
  // launchPersistentContext passes the fresh --user-data-dir itself
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: CHROME_ARGS,
    // small: SwiftShader's cost is per pixel (the canvas is the viewport less the 290 px sidebar)
    viewport: { width: 900, height: 420 },
    acceptDownloads: true,
  });
  return {
    context,
    close: async () => {
      await context.close();
      rmSync(profile, { recursive: true, force: true });
    },
  };
}

export function partsPresent() {
  return {
    chromium: existsSync(CHROMIUM),
    heightcast: existsSync(HEIGHTCAST),
  };
}

/**
 * Record console errors, page errors and failed requests of a page. Entries registered with
 * `expectError(re, urlRe?)` are consumed once each (a step that expects a 415 says so); `urlRe`,
 * when given, must also match the URL the browser names as the message's source.
 */
export function watchConsole(page) {
  const errors = [];
  const expected = [];
  const note = (kind, text, url = "") => {
    const i = expected.findIndex(([re, urlRe]) => re.test(text) && (!urlRe || urlRe.test(url)));
    if (i >= 0) {
      expected.splice(i, 1);
      return;
    }
    errors.push(`${kind}: ${text}`);
  };
  page.on("console", (m) => {
    if (m.type() === "error") note("console", m.text(), m.location()?.url ?? "");
  });
  page.on("pageerror", (e) => note("pageerror", String(e)));
  return {
    errors,
    expectError: (re, urlRe = null) => expected.push([re, urlRe]),
    /** Expected messages not seen (yet). */
    unmet: () => expected.map(([re, urlRe]) => `${re}${urlRe ? ` at ${urlRe}` : ""}`),
  };
}

/** Pixel statistics of a captured RGBA image (top-down): mean / std of luminance, distinct colours. */
export function pixelStats(img) {
  const px = Buffer.from(img.base64, "base64");
  const n = img.width * img.height;
  let sum = 0;
  let sum2 = 0;
  const colours = new Set();
  for (let i = 0; i < n; i++) {
    const l = 0.299 * px[i * 4] + 0.587 * px[i * 4 + 1] + 0.114 * px[i * 4 + 2];
    sum += l;
    sum2 += l * l;
    if (colours.size < 100000) colours.add((px[i * 4] << 16) | (px[i * 4 + 1] << 8) | px[i * 4 + 2]);
  }
  const mean = sum / n;
  return { mean, std: Math.sqrt(Math.max(0, sum2 / n - mean * mean)), distinct: colours.size };
}

/** Compare two captures: share of pixels differing at all, and by more than `tol` in any channel. */
export function diffImages(a, b, tol = 2) {
  const pa = Buffer.from(a.base64, "base64");
  const pb = Buffer.from(b.base64, "base64");
  if (pa.length !== pb.length) throw new Error(`images differ in size: ${a.width}x${a.height} vs ${b.width}x${b.height}`);
  const n = a.width * a.height;
  let any = 0;
  let beyond = 0;
  for (let i = 0; i < n; i++) {
    let d = 0;
    for (let c = 0; c < 3; c++) d = Math.max(d, Math.abs(pa[i * 4 + c] - pb[i * 4 + c]));
    if (d > 0) any++;
    if (d > tol) beyond++;
  }
  return { any: any / n, beyond: beyond / n };
}

/** Wait until the viewer has opened, at its final zoom, a dataset whose name contains `name`; its state. */
export async function waitForDatasetNamed(page, name, timeout = 60000) {
  return page
    .waitForFunction(
      (n) => {
        const s = window.__heightcast.state();
        return s.datasetName && s.datasetName.includes(n) && s.converged && !s.loading ? s : null;
      },
      name,
      { timeout },
    )
    .then((h) => h.jsonValue());
}

/** Wait until the viewer has its dataset loaded at the final zoom and nothing pending. */
export async function waitReady(page, datasetId = null, timeout = 60000) {
  await page.waitForFunction(
    (id) => {
      const h = window.__heightcast;
      if (!h) return false;
      const s = h.state();
      if (s.glError || s.serverError || s.loadError) return true; // fail fast with the reason
      return !s.loading && s.converged && s.frames > 0 && (id === null || s.dataset === id);
    },
    datasetId,
    { timeout },
  );
  const s = await page.evaluate(() => window.__heightcast.state());
  if (s.glError || s.serverError || s.loadError) throw new Error(`viewer error: ${s.glError ?? s.serverError ?? s.loadError}`);
  return s;
}

/**
 * One real server and one browser for a whole test file (`serverOptions`: startServer's, or an async
 * function that writes the file's data and returns them). Registers the file's node:test before and
 * after hooks and returns `{ server, browser, jacksboro, started(), ready(t) }`. Node runs a file's
 * top-level before hooks concurrently, so a hook of the file that needs them awaits `started()`
 * (the one setup, whoever asks first). `ready(t)` is every test's first step: the parts are present
 * (or, under CI, the test fails with the reason) and the setup worked (or its error is thrown).
 * `beforeClose` runs first at the end.
 */
export function serverAndBrowser(serverOptions, { beforeClose = async () => {} } = {}) {
  const parts = partsPresent();
  const suite = { server: null, browser: null, jacksboro: null, error: null };
  let setup = null;
  suite.started = () => (setup ??= (async () => {
    if (!parts.chromium || !parts.heightcast) return suite;
    try {
      buildViewer();
      // a function: the file's own data written first (a folder for --data), then its options
      suite.server = await startServer(typeof serverOptions === "function" ? await serverOptions() : serverOptions);
      suite.jacksboro = suite.server.datasets.find((d) => d.name === "jacksboro");
      suite.browser = await launchBrowser();
    } catch (e) {
      suite.error = e;
    }
    return suite;
  })());
  before(() => suite.started());
  after(async () => {
    await beforeClose();
    await suite.browser?.close();
    await suite.server?.stop();
  });
  suite.ready = (t) => {
    if (!require(t, parts.chromium, `no Chromium at ${CHROMIUM} (apt-get install chromium)`)) return false;
    if (!require(t, parts.heightcast, `no .venv/bin/heightcast (make the venv: pip install -e .)`)) return false;
    if (suite.error) throw suite.error;
    return true;
  };
  return suite;
}

/**
 * A headless frame as the browser parity tests read it: `heightcast render`'s PNG (`pngPath`) and
 * --dump (`dumpPath`, .npz) as { rgba, hit, edge } byte arrays of `size` = [w, h] pixels, row 0 = top.
 * edge: hits within 0.02 texel (of the hit page's zoom; `maxzoom` the set's) of a texel side or a
 * bilinear cell side, where float rounding decides between two colour texels or two patches, and
 * each host builds its own matrices.
 */
export function headlessFrameArrays(pngPath, dumpPath, maxzoom, size) {
  const py = [
    "import sys, numpy as np",
    "from PIL import Image",
    "img = np.asarray(Image.open(sys.argv[1]).convert('RGBA'))",
    "d = np.load(sys.argv[2]); hit = d['hit']; pos = d['position']; z = np.where(d['zoom'] >= 0, d['zoom'], int(sys.argv[3]))",
    "t = 2.0 ** (int(sys.argv[3]) - z)",
    "near = lambda f: (np.minimum(f, 1 - f) < 0.02) | (np.abs(f - 0.5) < 0.02)",
    "edge = hit & (near(np.mod(pos[..., 0] / t, 1)) | near(np.mod(pos[..., 1] / t, 1)))",
    "sys.stdout.buffer.write(img.tobytes() + hit.astype(np.uint8).tobytes() + edge.astype(np.uint8).tobytes())",
  ].join("\n");
  const conv = spawnSync(PYTHON, ["-c", py, pngPath, dumpPath, String(maxzoom)], { cwd: REPO, maxBuffer: 1 << 26 });
  if (conv.status !== 0) throw new Error(`reading the headless frame ${pngPath}: ${String(conv.stderr)}`);
  const n = size[0] * size[1];
  return { rgba: conv.stdout.subarray(0, 4 * n), hit: conv.stdout.subarray(4 * n, 5 * n), edge: conv.stdout.subarray(5 * n, 6 * n) };
}

/**
 * The browser-vs-headless count over the columns [x0, x1) of a `size` = [w, h] frame: `frame` is
 * headlessFrameArrays' { rgba, hit, edge }, `browser` the browser's RGBA bytes. hits: headless hits;
 * edges: those on a texel or cell side (left out of the colour test); beyond: the other hits whose
 * RGB differs by more than `tol`/255; disagree: pixels terrain in one host and the plain sky
 * (191, 209, 230 within 2) in the other.
 */
export function compareToHeadless(frame, browser, size, [x0, x1] = [0, size[0]], tol = 3) {
  const { rgba, hit, edge } = frame;
  const sky = (i) => Math.abs(browser[i] - 191) <= 2 && Math.abs(browser[i + 1] - 209) <= 2 && Math.abs(browser[i + 2] - 230) <= 2;
  const c = { hits: 0, edges: 0, beyond: 0, disagree: 0 };
  for (let y = 0; y < size[1]; y++)
    for (let x = x0; x < x1; x++) {
      const i = y * size[0] + x;
      if (!hit[i]) {
        if (!sky(4 * i)) c.disagree++;
        continue;
      }
      c.hits++;
      if (sky(4 * i)) c.disagree++;
      if (edge[i]) {
        c.edges++;
        continue;
      }
      let m = 0;
      for (let k = 0; k < 3; k++) m = Math.max(m, Math.abs(rgba[4 * i + k] - browser[4 * i + k]));
      if (m > tol) c.beyond++;
    }
  return c;
}
