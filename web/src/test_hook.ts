/**
 * `window.__heightcast`: the viewer's state and read-backs, so browser tests wait on facts, not
 * sleeps. Loaded only when the page's query says `?testhook=1` (main.ts): a chunk of its own, not
 * part of the page's main bundle.
 *
 * Streaming (what tests and bench/ can read; `state().stream`, null before a dataset streams):
 * - pagesResident, pagesWanted, pagesDrawn: pages uploaded, the wanted cut's leaves, the drawn cut
 * - residentBytes: GPU bytes of the resident pages (budget.ts bytesPerPage × pages);
 *   maxResidentBytes: the largest it has been since the open (checked after every upload and
 *   every residency update, the only places it changes); budgetBytes: the budget asked for
 *   (`?budget=` or the panel, MiB × 2^20); allocatedBytes: the page arrays as allocated
 *   (layers × bytesPerPage ≤ budgetBytes); layers, layersCappedBy (e.g. MAX_ARRAY_TEXTURE_LAYERS)
 * - complete: the drawn cut is the wanted cut; holes: some visible area has no resident page
 * - bytesDownloaded, tilesFetched, tileErrors: PNG bytes and tiles (height and colour) fetched
 * - zooms: zooms of the drawn pages; updates: residency updates run
 * - colourRefinement (docs/imagery.md): colourMaxzoom (Zc), layers (E refinement colour layers),
 *   pages (refinement tiles in the colour node table: drawn), wanted, resident, zooms (of the drawn
 *   ones), fetched, failed
 * - converged (`state().converged`): complete and nothing fetching, uploading or pending
 * - firstFrameMs / convergedMs (`state().stream`): ms from the TileJSON's arrival to the first
 *   frame drawn and to the first converged frame (null until then)
 * - budgetError: the one line a refused `?budget=` gave (null when none)
 * `setViewHash("LON,LAT,H,DIST,AZ,EL,FOV", ortho?)` sets the view from a URL-hash `v=` value
 * (and `p=o`), as a shared link does, and resolves once the view has converged.
 * `watchHoles(rect)` / `holes()`: after every frame, count sky-coloured pixels inside a canvas
 * rectangle (device pixels, top-down) — a hole in the terrain during refinement — and record the
 * resident bytes; `?watchholes=1` watches the whole canvas from the first frame.
 * Anti-aliasing (gl/accumulate.ts): `state().aa` = { samples: in the picture on the canvas, max:
 * the most a pixel (1 on a test-hook page unless `?samples=N`), format, unavailable };
 * `setSamples(n)` sets the most (and redraws), `whenRefined()` resolves once the samples are in.
 */
import { jobTransport, readAccess } from "./api";
import type { App } from "./app";
import { cameraJson, type ViewState } from "./camera";
import { viewFromGeo } from "./frames";
import { el } from "./dom";
import { parseHash } from "./hash";
import type { Settings } from "./settings";

/** RGBA bytes as base64 (for page.evaluate results). */
function toBase64(px: Uint8Array): string {
  let s = "";
  for (let i = 0; i < px.length; i += 0x8000) s += String.fromCharCode(...px.subarray(i, i + 0x8000));
  return btoa(s);
}

let holeWatch: {
  rect: { x0: number; y0: number; x1: number; y1: number };
  frames: number;
  worst: number;
  worstFrame: number;
  resident: number[];
} | null = null;

/** Sky-coloured pixels (the clear colour or the shader's sky below the horizon) in the watched rectangle. */
function countHoles(a: App): void {
  const w = holeWatch;
  if (!w || !a.renderer) return;
  const gl = a.renderer.gl;
  const { x0, y0, x1, y1 } = w.rect;
  const W = x1 - x0;
  const H = y1 - y0;
  const px = new Uint8Array(W * H * 4);
  gl.readPixels(x0, gl.drawingBufferHeight - y1, W, H, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let n = 0;
  for (let i = 0; i < W * H; i++) if (Math.abs(px[i * 4] - 191) <= 2 && Math.abs(px[i * 4 + 1] - 209) <= 2 && Math.abs(px[i * 4 + 2] - 230) <= 2) n++;
  if (n > w.worst) [w.worst, w.worstFrame] = [n, w.frames];
  w.frames++;
  w.resident.push(a.stream?.stats().residentBytes ?? 0);
}

/** Install `window.__heightcast` for app `a`. */
export function installTestHook(a: App): void {
  a.afterFrame = () => countHoles(a);
  // ?watchholes=1: watch the whole canvas from the first frame on
  if (new URLSearchParams(location.search).get("watchholes") === "1")
    holeWatch = { rect: { x0: 0, y0: 0, x1: a.canvas.width, y1: a.canvas.height }, frames: 0, worst: 0, worstFrame: -1, resident: [] };
  const hook = {
    app: a,
    state: () => ({
      webgl2: a.renderer !== null,
      glError: a.glError,
      serverError: a.catalogue.serverError,
      loadError: a.loader.error,
      loading: a.loader.loading,
      dataset: a.dataset?.id ?? null,
      datasetName: a.dataset?.name ?? null,
      datasets: a.catalogue.datasets.map((d) => ({ id: d.id, name: d.name, state: d.state })),
      zoom: a.zoom,
      /** At full detail: the stream converged (its drawn cut is the wanted one, nothing pending). */
      converged: a.converged(),
      /** The frame's extent in its texels (the streaming frame: the max-zoom window). */
      texture: a.extent(),
      stream: a.stream
        ? {
            ...a.stream.stats(),
            firstFrameMs: a.loader.firstFrameMs === null ? null : a.loader.firstFrameMs - a.loader.timings.tilejson,
            convergedMs: a.loader.finalFrameMs === null ? null : a.loader.finalFrameMs - a.loader.timings.tilejson,
            maxzoom: a.stream.pyramid.maxzoom,
            minzoom: a.stream.pyramid.minzoom,
            tileSize: a.stream.pyramid.tileSize,
          }
        : null,
      budgetError: a.budget.error,
      streamReadout: el("stream-readout").textContent,
      maxTextureSize: a.renderer?.maxTextureSize ?? null,
      frames: a.loop.frames,
      lastFrameMs: a.loop.lastFrameMs,
      firstFrameMs: a.loader.firstFrameMs,
      finalFrameMs: a.loader.finalFrameMs,
      view: a.view,
      geoView: a.geoView(),
      settings: { ...a.settings },
      upload: a.uploader ? { state: a.uploader.state, error: a.uploader.error } : null,
      private: readAccess.isPrivate,
      askingToken: a.catalogue.askingReadToken,
      jobTransport: { ...jobTransport },
      hash: location.hash,
      canvas: [a.canvas.width, a.canvas.height],
      targetPixel: a.targetPixel(),
      timings: { ...a.loader.timings },
      aa: { samples: a.aa?.count ?? 0, max: a.aaSamples.samples, format: a.aa?.format ?? null, unavailable: a.aa?.unavailable ?? null },
    }),
    whenIdle: () => a.loop.whenIdle(),
    whenRefined: () => a.loop.whenRefined(),
    setSamples: async (n: number) => {
      a.aaSamples.samples = n;
      await a.loop.now();
    },
    /** The read tickets of a --private server (api.ts). */
    readAccess,
    /** Change settings (and render); resolves after the frame. */
    set: async (s: Partial<Settings>) => {
      a.applySettings(s);
      a.hash.write();
      await a.loop.now();
    },
    /** Set the view (texels) and render. */
    setView: async (v: Partial<ViewState>) => {
      if (!a.view) return;
      a.view = { ...a.view, ...v };
      a.viewIsDefault = false;
      a.hash.write();
      await a.loop.now();
    },
    /** Set the view from a URL-hash `v=` value (and `p=o` when ortho), then wait for convergence. */
    setViewHash: async (v: string, ortho = false) => {
      const g = parseHash(`#v=${v}${ortho ? "&p=o" : ""}`).view;
      if (!g) throw new Error(`not a v= view: ${v}`);
      a.setView(viewFromGeo(g, a.frame()!));
      a.hash.write();
      await a.loop.whenIdle();
    },
    /** Count sky pixels inside `rect` (device pixels, top-down) after every frame from now on. */
    watchHoles: (rect: { x0: number; y0: number; x1: number; y1: number }) => {
      holeWatch = { rect, frames: 0, worst: 0, worstFrame: -1, resident: [] };
    },
    holes: () => holeWatch,
    /** The canvas pixels (RGBA, top-down) as base64, after the view's pages (a fresh frame). */
    capture: async () => {
      await a.loop.whenIdle();
      if (a.loop.dirty || a.loop.coarse || !a.loop.idle()) await a.loop.now();
      const px = a.renderer!.readPixels();
      return { width: px.width, height: px.height, base64: toBase64(px.data) };
    },
    /**
     * The streamed view as the headless host would draw it: the drawn cut's keys, the camera as
     * CAMERA.json (frame units, no lens shift) and this host's pixels of it at `size` (RGBA rows
     * top-down, base64), after the view converged.
     */
    renderStream: async (size: [number, number]) => {
      await a.loop.whenIdle();
      const p = a.drawParams()!;
      const stream = a.stream!;
      const px = a.renderer!.renderOffscreen({ ...p, shift: [0, 0] }, size[0], size[1]);
      return { width: size[0], height: size[1], base64: toBase64(px), drawn: stream.drawnKeys(), camera: cameraJson(p.view), heightScale: p.heightScale };
    },
    pick: (x: number, y: number) => a.pick(x, y),
    readout: () => ({ text: el("readout").textContent, value: a.lastReadout }),
    /**
     * The GPU chains' top levels vs the CPU: the largest top of the drawn pages' chains read back
     * vs the CPU's largest leaf value of those pages (frame units); levels: the pages read.
     */
    chainTop: () => {
      const c = a.stream!.topsOfChains();
      return { top: c.gpu, cpuMax: c.cpu, levels: c.layers };
    },
    screenshotSize: async (w: number, h: number) => {
      const b = await a.screenshotBlob(w, h);
      return b ? { type: b.type, bytes: b.size } : null;
    },
  };
  (window as unknown as { __heightcast: typeof hook }).__heightcast = hook;
}
