// bench/bench_stream.py's browser part (e): time from the TileJSON to the first frame and to the
// converged frame of a streamed tile set in Debian's Chromium (playwright-core, SwiftShader WebGL2)
// against the real server on loopback. Not a test: run by the bench, prints JSON.
//
//   node tests/browser/stream_timing.mjs SET_FOLDER [--view V] [--budget MB] [--runs N]
//
// SET_FOLDER is linked into a fresh data folder the server adopts (nothing is copied). Each run is a
// fresh page (the browser's HTTP cache is off for it: tiles come from the server every time). No
// --view: the viewer's default fitted view. Output: { runs: [{ firstFrameMs, convergedMs, wallMs,
// tilesFetched, bytesDownloaded, pagesDrawn, zooms, maxResidentBytes, budgetBytes }], canvas, renderer }.
import { mkdtempSync, readFileSync, rmSync, symlinkSync } from "node:fs";
import { tmpdir } from "node:os";
import { basename, join, resolve } from "node:path";
import { buildViewer, launchBrowser, startServer } from "./harness.mjs";

const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : dflt;
};
const folder = resolve(args[0]);
const view = opt("--view", null);
const budget = Number(opt("--budget", "192"));
const runs = Number(opt("--runs", "2"));
const name = basename(folder);
const metaName = JSON.parse(readFileSync(join(folder, "metadata.json"), "utf8")).name ?? name;

const work = mkdtempSync(join(tmpdir(), "heightcast-timing-"));
symlinkSync(folder, join(work, name), "dir");
buildViewer();
const server = await startServer({ samples: [metaName], extraArgs: ["--data", work, "--no-samples", "--log-level", "warning"] });
const browser = await launchBrowser();
const out = { runs: [], canvas: null, renderer: null, view, budget };
try {
  const ds = server.datasets.find((d) => d.name === metaName);
  for (let i = 0; i < runs; i++) {
    const page = await browser.context.newPage();
    // the settings panel floats over the canvas and shifts the projection (app.ts framing): hidden,
    // so a v= view is the one the headless selection computed the set's tiles for
    await page.addInitScript(() => {
      document.addEventListener("DOMContentLoaded", () => {
        const st = document.createElement("style");
        st.textContent = ".lil-gui.lil-root, .lil-gui.root { display: none !important; }";
        document.head.appendChild(st);
      });
    });
    const cdp = await browser.context.newCDPSession(page);
    await cdp.send("Network.setCacheDisabled", { cacheDisabled: true });
    const t0 = Date.now();
    await page.goto(`${server.url}/?testhook=1&budget=${budget}#ds=${ds.id}${view ? `&v=${view}&p=p` : ""}`);
    const s = await page
      .waitForFunction(() => {
        const st = window.__heightcast?.state();
        if (!st) return null;
        if (st.glError || st.serverError || st.loadError || st.budgetError) return st;
        return st.converged && st.stream && st.stream.convergedMs !== null ? st : null;
      }, null, { timeout: 300000, polling: 100 })
      .then((h) => h.jsonValue());
    if (s.glError || s.serverError || s.loadError || s.budgetError) throw new Error(`viewer: ${s.glError ?? s.serverError ?? s.loadError ?? s.budgetError}`);
    const r = s.stream;
    out.canvas = s.canvas;
    out.renderer ??= await page.evaluate(() => {
      const gl = document.createElement("canvas").getContext("webgl2");
      const ext = gl.getExtension("WEBGL_debug_renderer_info");
      return ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
    });
    out.runs.push({ firstFrameMs: r.firstFrameMs, convergedMs: r.convergedMs, wallMs: Date.now() - t0, tilesFetched: r.tilesFetched,
      bytesDownloaded: r.bytesDownloaded, pagesDrawn: r.pagesDrawn, zooms: r.zooms, maxResidentBytes: r.maxResidentBytes,
      budgetBytes: r.budgetBytes, tileErrors: r.tileErrors, complete: r.complete });
    await page.close();
  }
} finally {
  await browser.close();
  await server.stop();
  rmSync(work, { recursive: true, force: true });
}
process.stdout.write(JSON.stringify(out));
