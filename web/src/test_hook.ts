/**
 * `window.__heightcast`: the viewer's state and read-backs, so browser tests wait on facts, not
 * sleeps, and draw arrays with the viewer's renderer. Loaded only when the page's query says
 * `?testhook=1` (main.ts): a chunk of its own, not part of the page's main bundle.
 */
import { jobTransport, readAccess } from "./api";
import type { App } from "./app";
import type { ViewState } from "./camera";
import { el } from "./dom";
import { Renderer } from "./gl/renderer";
import { defaultSettings, type Settings } from "./settings";

/** RGBA bytes as base64 (for page.evaluate results). */
function toBase64(px: Uint8Array): string {
  let s = "";
  for (let i = 0; i < px.length; i += 0x8000) s += String.fromCharCode(...px.subarray(i, i + 0x8000));
  return btoa(s);
}

/** A heightfield and a view to draw as the headless renderer would (tests/browser, parity test). */
interface ArrayFrame {
  /** Samples per row, rows. */
  width: number;
  height: number;
  /** Float32 little-endian, base64: texels, row 0 = south, NaN = void (the dump's `heights`). */
  heights: string;
  view: ViewState;
  settings: Partial<Settings>;
  /** Pixels [width, height]. */
  size: [number, number];
}

let arrayRenderer: Renderer | null = null;

/**
 * Draw `f` with the viewer's Renderer (a second one, on a canvas of its own, so the app's state is
 * untouched) off screen, heights already in texels (height scale 1); RGBA rows top-down, base64.
 */
function renderArray(f: ArrayFrame): { width: number; height: number; base64: string } {
  const bytes = Uint8Array.from(atob(f.heights), (c) => c.charCodeAt(0));
  const heights = new Float32Array(bytes.buffer);
  if (heights.length !== f.width * f.height) throw new Error(`heights: ${heights.length} values for ${f.width}×${f.height}`);
  let min = Infinity;
  let max = -Infinity;
  for (const v of heights) {
    if (Number.isFinite(v)) {
      min = Math.min(min, v);
      max = Math.max(max, v);
    }
  }
  arrayRenderer ??= new Renderer(document.createElement("canvas"));
  const settings = { ...defaultSettings(), ...f.settings };
  arrayRenderer.setTerrain({ width: f.width, height: f.height, heights, colour: null, wrap: false, min, max }, settings.surface);
  const px = arrayRenderer.renderOffscreen({ view: f.view, settings, heightScale: 1 }, f.size[0], f.size[1]);
  return { width: f.size[0], height: f.size[1], base64: toBase64(px) };
}

/** Install `window.__heightcast` for app `a`. */
export function installTestHook(a: App): void {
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
      finalLevel: a.loader.finalLevel,
      texture: a.level ? [a.level.win.width, a.level.win.height] : null,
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
    }),
    whenIdle: () => a.loop.whenIdle(),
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
    /** The canvas pixels (RGBA, top-down) as base64, after a fresh frame. */
    capture: async () => {
      if (a.loop.dirty || a.loop.coarse || !a.loop.idle()) await a.loop.now();
      const px = a.renderer!.readPixels();
      return { width: px.width, height: px.height, base64: toBase64(px.data) };
    },
    renderArray,
    pick: (x: number, y: number) => a.pick(x, y),
    readout: () => ({ text: el("readout").textContent, value: a.lastReadout }),
    /** Max of the chain's top level vs the CPU's max of the heights (metres). */
    chainTop: () => {
      const r = a.renderer!;
      const top = r.readChainLevel(r.levels).data[0];
      return { top, cpuMax: a.level?.max ?? null, levels: r.levels };
    },
    screenshotSize: async (w: number, h: number) => {
      const b = await a.screenshotBlob(w, h);
      return b ? { type: b.type, bytes: b.size } : null;
    },
  };
  (window as unknown as { __heightcast: typeof hook }).__heightcast = hook;
}
