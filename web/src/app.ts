/**
 * The viewer's state and its wiring: the renderer, the settings, the dataset on screen (streamed
 * within the GPU budget: streaming.ts) and the view of it, joined to the parts that do one job each — the catalogue (catalogue.ts),
 * opening a dataset (loader.ts), the frame loop (frame_loop.ts), the URL hash (hash_sync.ts),
 * the frames (frames.ts), the readouts (readout.ts), screenshots (screenshot.ts), the camera
 * controls and the panel (ui/).
 */
import type { DatasetInfo, TileJson } from "./api";
import { defaultView, framingShift, viewProjection, type Framing, type SceneBox, type ViewState } from "./camera";
import { Catalogue } from "./catalogue";
import { el } from "./dom";
import { FrameLoop } from "./frame_loop";
import { geoToTexel, heightScale, sceneBox, viewFromGeo, viewToGeo, type GeoView, type TexelFrame } from "./frames";
import { GLUnavailableError, Renderer, type DrawParams, type FrameInfo, type StreamFrame } from "./gl/renderer";
import { Accumulator, MAX_SAMPLES, samplesFromQuery } from "./gl/accumulate";
import { parseHash, type HashState } from "./hash";
import { HashSync } from "./hash_sync";
import { DatasetLoader } from "./loader";
import { showFatal } from "./messages";
import { pick, readoutText, scaleBar, type PickCaster, type Readout } from "./readout";
import { downloadPng, screenshotBlob } from "./screenshot";
import { defaultSettings, type Settings } from "./settings";
import { budgetFromQuery, type BudgetChoice } from "./stream/pacing";
import { TerrainStream, type SubtreeRanges } from "./streaming";
import { TilePool } from "./tile_pool";
import { attachControls } from "./ui/controls";
import { createPanel, type Panel } from "./ui/panel";
import { attachSunClock, type SunClock } from "./ui/sun_clock";
import { attachSplitView, type SplitView } from "./ui/split_view";
import { splitSettings } from "./split";
import { attachMeasure, projectToCss, type MeasureTool } from "./ui/measure";
import { attachUpload, type Uploader } from "./ui/upload";

/** `v` with its target's x, y taken into the window [0, W) × [0, H) by whole periods. */
export function wrapTarget(v: ViewState, W: number, H: number): ViewState {
  const [x, y, z] = v.target;
  const wx = x - Math.floor(x / W) * W;
  const wy = y - Math.floor(y / H) * H;
  return wx === x && wy === y ? v : { ...v, target: [wx, wy, z] };
}

export class App {
  readonly canvas = el<HTMLCanvasElement>("view");
  renderer: Renderer | null = null;
  /** Why the renderer is gone (it did not start, or the context was lost); null while it works. */
  glError: string | null = null;
  settings: Settings = defaultSettings();
  panel: Panel | null = null;
  sunClock: SunClock | null = null;
  splitView: SplitView | null = null;
  measure: MeasureTool | null = null;
  /** Progressive anti-aliasing of the still view (gl/accumulate.ts); aaSamples.samples: the most a pixel (the panel, `?samples=`; 1 = off). */
  aa: Accumulator | null = null;
  readonly aaSamples = samplesFromQuery(location.search);
  uploader: Uploader | null = null;
  /** The dataset open (or opening), and its stream once the TileJSON arrived. */
  dataset: DatasetInfo | null = null;
  stream: TerrainStream | null = null;
  /** The GPU budget (`?budget=`, the panel), MiB, and why the query's value was refused. */
  budget: BudgetChoice = budgetFromQuery(location.search);
  /** The stream's draw of the last frame (null before its first pages landed). */
  private streamFrame: StreamFrame | null = null;
  /** When the view last changed (performance.now() ms): the camera moves. */
  private viewChangedAt = -Infinity;
  /** The view on screen (frame units); null until the stream is open. */
  view: ViewState | null = null;
  /** The view on screen is the fitted default one (no input moved it since). */
  viewIsDefault = false;
  /** The view to take when the stream opens (from the link, or kept on a reopen). */
  private pendingGeo: GeoView | null = null;
  private cursor: { x: number; y: number } | null = null;
  lastReadout: Readout | null = null;

  readonly catalogue = new Catalogue({
    open: (id) => void this.open(id),
    activeId: () => this.dataset?.id ?? null,
    failed: () => this.loop.settle(),
  });
  readonly loader = new DatasetLoader({
    find: (id) => this.catalogue.find(id),
    begin: (info, geo) => this.begin(info, geo),
    stream: (info, tj, url, ranges) => this.startStream(info, tj, url, ranges),
    ended: (ok) => {
      if (ok) this.hash.write();
      this.loop.settle();
    },
    askReadToken: () => this.catalogue.askReadToken(),
  });
  readonly loop = new FrameLoop({
    draw: (scale) => this.draw(scale),
    drawn: (info) => this.drawn(info),
    busy: () => this.loader.loading || (this.stream?.busy() ?? false),
    refine: () => this.refine(),
  });
  readonly hash = new HashSync({
    current: () => this.hashState(),
    changed: (s) => this.onHashChange(s),
  });

  start(): void {
    try {
      const t0 = performance.now();
      this.renderer = new Renderer(this.canvas);
      this.loader.timings.renderer = performance.now() - t0;
      this.loader.pool = new TilePool();
    } catch (e) {
      this.glError = (e as Error).message;
      showFatal(e instanceof GLUnavailableError ? e.message : `The renderer could not start: ${(e as Error).message}`);
    }
    const fromHash = parseHash(location.hash);
    this.settings = fromHash.settings;
    this.pendingGeo = fromHash.view;
    for (const s of splitSettings(this.settings)) this.renderer?.warmUp(s); // split view: classic's program too
    if (this.renderer) {
      this.panel = createPanel(el("stage"), this.settings, (key) => this.onSetting(key), (w, h) => void this.screenshot(w, h), {
        budget: this.budget.mb,
        setBudget: (mb) => this.setBudget(mb),
      });
      this.sunClock = attachSunClock(this.panel.gui, this.settings, () => this.datasetCentre(), (key) => this.onSetting(key));
      this.splitView = attachSplitView(this.panel.gui, el("stage"), this.canvas, this.settings, (key) => this.onSetting(key));
      this.measure = attachMeasure(this.canvas, el("stage"), {
        pick: (x, y) => this.pick(x, y),
        heightAt: (lon, lat) => this.groundHeight(lon, lat),
        toScreen: (lon, lat, h) => this.groundPixel(lon, lat, h),
      });
      attachControls(this.canvas, {
        view: () => this.view,
        apply: (v) => this.setView(v),
        hover: (x, y) => {
          this.cursor = { x, y };
          this.updateReadout();
        },
        leave: () => {
          this.cursor = null;
          this.updateReadout();
        },
        maxDistance: () => this.sceneSize() * 20,
        placeLight: (x, y) => this.placeLight(x, y),
        targetPixel: () => this.targetPixel(),
      });
      new ResizeObserver(() => this.resize()).observe(this.canvas);
      this.canvas.addEventListener("webglcontextlost", (e) => {
        e.preventDefault();
        this.glError = "The WebGL context was lost (the GPU was reset or ran out of memory). Reload the page to continue.";
        showFatal(this.glError, () => location.reload());
      });
      this.aa = new Accumulator(this.renderer);
      if (this.aaSamples.error) console.warn(`heightcast: ${this.aaSamples.error}`);
      this.panel.gui.add(this.aaSamples, "samples", 1, MAX_SAMPLES, 1).name("anti-aliasing samples").onFinishChange(() => this.loop.request(false));
      this.resize();
    }
    el("reset-view").addEventListener("click", () => this.resetView());
    el("toggle-projection").addEventListener("click", () => this.toggleProjection());
    el("screenshot").addEventListener("click", () => void this.screenshot());
    this.uploader = attachUpload({
      onDone: (id) => void this.catalogue.refresh().then(() => this.open(id)),
      onCatalogueChanged: () => void this.catalogue.refresh(),
    });
    this.hash.listen();
    void this.catalogue.refresh().then(() => {
      if (this.catalogue.serverError) return;
      const want = fromHash.dataset ?? this.catalogue.firstOpenable()?.id ?? null;
      if (want) void this.open(want, this.pendingGeo);
      else this.loop.settle();
    });
  }

  // ---- opening a dataset (loader.ts loads, these put it on screen) --------------------------
  /** Open dataset `id` (at `geo`, else a fitted view). */
  open(id: string, geo: GeoView | null = null): Promise<void> {
    if (!this.renderer) return Promise.resolve();
    return this.loader.open(id, geo);
  }

  private begin(info: DatasetInfo, geo: GeoView | null): void {
    const same = this.dataset?.id === info.id;
    this.dataset = info;
    this.catalogue.drawPicker();
    // keep the camera when re-opening the same dataset; else the link's or a fresh one
    const keep = geo ?? (same ? this.geoView() : null);
    this.view = null;
    this.stream?.dispose();
    this.stream = null;
    this.streamFrame = null;
    this.pendingGeo = keep;
    this.sunClock?.refresh(); // the clock's sun is seen from this dataset's centre
    this.hash.write(); // a reload while loading reopens this dataset
  }

  /** The TileJSON arrived: stream the set (a small set is the case of a few pages). */
  private startStream(info: DatasetInfo, tj: TileJson, url: string, ranges: SubtreeRanges | null): void {
    const r = this.renderer!;
    const range = info.heightRange; // the residency's box heights where ranges.json is missing
    this.stream = new TerrainStream(r, this.loader.pool!, tj, url, ranges, range, this.budget.mb, { request: () => this.loop.request() }, this.layerLimit(),
      new URLSearchParams(location.search).get("imagery") !== "0"); // ?imagery=0: the colour no finer than the heights
    this.panel?.setHeightRange(this.stream.min, this.stream.max);
    this.view = this.pendingGeo ? viewFromGeo(this.pendingGeo, this.frame()!) : defaultView(this.box()!, this.framing());
    this.viewIsDefault = !this.pendingGeo;
    this.loop.request(false);
  }

  /** A new GPU budget (MiB) from the panel: the stream starts again inside it. */
  setBudget(mb: number): void {
    this.budget = { mb, error: null };
    const info = this.dataset;
    if (info && this.stream) {
      const geo = this.geoView();
      void this.open(info.id, geo);
    }
  }

  /**
   * The page arrays' most layers: the device's MAX_ARRAY_TEXTURE_LAYERS, or less when the page's
   * query says `?maxlayers=N` (a small device's limit on a big one).
   */
  layerLimit(): number {
    const max = this.renderer?.maxLayers ?? 256;
    const asked = Number(new URLSearchParams(location.search).get("maxlayers"));
    return Number.isFinite(asked) && asked >= 1 ? Math.min(max, Math.floor(asked)) : max;
  }

  /** The ground's height (frame units of z) under frame point (x, y) in the finest resident level; NaN off the terrain. */
  heightUnder(x: number, y: number): number {
    const f = this.frame();
    const p = this.drawParams();
    const c = f && p && this.renderer ? this.stream?.cutCaster(f.surface, heightScale(f), this.renderer.rayBox(p).min[2] - 1) : null;
    return c ? c.heightAt(x, y) : NaN;
  }

  /** The zoom on screen: the stream's finest drawn zoom. */
  get zoom(): number | null {
    const z = this.stream?.stats().zooms;
    return z && z.length > 0 ? z[z.length - 1] : null;
  }

  /** The view on screen is at full detail: the stream converged (its drawn cut is the wanted one, nothing pending). */
  converged(): boolean {
    return this.stream !== null && !this.stream.busy() && this.streamFrame !== null;
  }

  /** The open dataset's centre [lon°, lat°] (its bounds' middle); null without one. */
  datasetCentre(): [number, number] | null {
    const b = this.dataset?.bounds;
    return b && b.length === 4 ? [(b[0] + b[2]) / 2, (b[1] + b[3]) / 2] : null;
  }

  // ---- frames (frames.ts has the maps) -------------------------------------------------------
  /**
   * The frame on screen under the current settings: the streaming frame (max-zoom texels,
   * samples at texel centres); null before a stream is open.
   */
  frame(): TexelFrame | null {
    const { exaggeration, surface } = this.settings;
    if (!this.stream) return null;
    const p = this.stream.pyramid;
    return { win: p.win, metresPerTexel: p.metresPerTexel, exaggeration, surface, centred: true };
  }

  /** The frame's extent [width, height] in its texels. */
  extent(): [number, number] | null {
    const f = this.frame();
    return f ? [f.win.width, f.win.height] : null;
  }

  /** Frame units of z per metre of height (1 without a stream). */
  heightScale(): number {
    const f = this.frame();
    return f ? heightScale(f) : 1;
  }

  /** The view on screen on the ground; null without one. */
  geoView(): GeoView | null {
    const f = this.frame();
    return this.view && f ? viewToGeo(this.view, f) : null;
  }

  /** The scene box of the set (frame units; the default view fits it); null before a stream is open. */
  box(): SceneBox | null {
    return this.stream ? sceneBox(this.frame()!, this.stream.min, this.stream.max) : null;
  }

  /** The set's height range on screen, metres. */
  heightRange(): [number, number] | null {
    return this.stream ? [this.stream.min, this.stream.max] : null;
  }

  /**
   * The part of the canvas the default view may use: all of it, less the column of the settings
   * panel where the panel lies over the canvas (it floats at the top right), unless that would leave
   * under 40 % of the width (a narrow window: the panel is then the user's to close).
   */
  framing(): Framing {
    const c = this.canvas.getBoundingClientRect();
    const aspect = Math.max(1, this.canvas.width) / Math.max(1, this.canvas.height);
    const visible = { x0: -1, x1: 1, y0: -1, y1: 1 };
    const panel = this.panel?.gui.domElement.getBoundingClientRect();
    if (panel && c.width > 0 && panel.width > 0 && panel.left < c.right && panel.right > c.left && panel.bottom > c.top) {
      const free = panel.left - c.left - 10; // CSS px left of the panel, less a gap
      if (free >= 0.4 * c.width) visible.x1 = -1 + (2 * free) / c.width;
    }
    return { aspect, visible };
  }

  sceneSize(): number {
    const p = this.drawParams();
    if (!p || !this.renderer) return 1000;
    const b = this.renderer.rayBox(p);
    return Math.hypot(b.max[0], b.max[1], b.max[2] - b.min[2]);
  }

  /** What the renderer draws now; null until the stream's first pages landed. */
  drawParams(): DrawParams | null {
    const f = this.frame();
    const stream = this.streamFrame;
    if (!this.view || !f || !stream) return null;
    const pl = this.settings.pointLight;
    const pointLight = pl ? geoToTexel({ lon: pl[0], lat: pl[1], height: pl[2] }, f) : null;
    return { view: this.view, settings: { ...this.settings, pointLight }, heightScale: heightScale(f), shift: framingShift(this.framing()), stream };
  }

  /** Where the target (the orbit centre) is drawn: CSS pixels from the canvas's top left. */
  targetPixel(): [number, number] {
    const [sx, sy] = framingShift(this.framing());
    return [((1 + sx) / 2) * this.canvas.clientWidth, ((1 - sy) / 2) * this.canvas.clientHeight];
  }

  // ---- view and settings ---------------------------------------------------------------------
  setView(v: ViewState, isDefault = false): void {
    this.view = v;
    this.viewChangedAt = performance.now();
    this.viewIsDefault = isDefault;
    el("toggle-projection").textContent = v.projection === "perspective" ? "Orthographic" : "Perspective";
    this.loop.request();
    this.hash.schedule();
  }

  resetView(): void {
    const box = this.box();
    if (!box) return;
    const projection = this.view?.projection ?? "perspective";
    this.setView({ ...defaultView(box, this.framing()), projection }, true);
  }

  toggleProjection(): void {
    if (!this.view) return;
    this.setView({ ...this.view, projection: this.view.projection === "perspective" ? "orthographic" : "perspective" });
  }

  /** Put the point light above the terrain under CSS pixel (x, y) and switch to it. */
  placeLight(x: number, y: number): void {
    const hit = this.pick(x, y);
    const f = this.frame();
    if (!hit || !f) return;
    const lift = (0.15 * Math.max(f.win.width, f.win.height)) / this.heightScale(); // metres
    this.settings.pointLight = [hit.lon, hit.lat, hit.elevation + lift];
    this.settings.light = "point";
    this.panel?.refresh();
    this.loop.request();
    this.hash.schedule();
  }

  /** Change several settings at once (the test hook, a pasted hash), keeping the camera's ground point. */
  applySettings(s: Partial<Settings>): void {
    const geo = this.geoView();
    Object.assign(this.settings, s);
    this.sunClock?.refresh();
    this.panel?.refresh();
    if (geo && this.frame()) this.view = viewFromGeo(geo, this.frame()!);
    this.loop.request();
  }

  /**
   * A panel control changed `key`. lil-gui has already written the new value, so the view stays
   * put in texels here (an exaggeration or surface change moves its ground point a little);
   * applySettings, which sees the settings before, keeps the ground point instead.
   */
  private onSetting(_key: keyof Settings): void {
    this.loop.request();
    this.hash.schedule();
  }

  // ---- hash ----------------------------------------------------------------------------------
  private hashState(): HashState {
    return { dataset: this.dataset?.id ?? null, view: this.geoView() ?? this.pendingGeo, settings: this.settings };
  }

  private onHashChange(s: HashState): boolean {
    if (s.dataset && s.dataset !== this.dataset?.id) {
      Object.assign(this.settings, s.settings);
      this.panel?.refresh();
      void this.open(s.dataset, s.view);
      return false;
    }
    this.applySettings(s.settings);
    const box = this.box();
    if (box) {
      this.view = s.view ? viewFromGeo(s.view, this.frame()!) : defaultView(box, this.framing());
      this.viewIsDefault = !s.view;
    }
    this.loop.request();
    return true;
  }

  // ---- drawing -------------------------------------------------------------------------------
  private resize(): void {
    // at most 2 device pixels per CSS pixel: the ray caster's cost is per pixel
    const dpr = Math.min(2, window.devicePixelRatio || 1);
    const w = Math.max(1, Math.round(this.canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(this.canvas.clientHeight * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
      this.loop.request();
    }
  }

  private draw(scale: number): FrameInfo | null {
    const r = this.renderer;
    const st = this.stream;
    if (!r || !this.view || !st) return null;
    const f = this.frame()!;
    // a tileable set repeats: the orbit target stays over the window (the same picture), so the
    // eye the residency refines by is near the window's own pages
    if (st.wrap) this.view = wrapTarget(this.view, f.win.width, f.win.height);
    this.streamFrame = st.frame({
      view: this.view,
      width: this.canvas.width,
      height: this.canvas.height,
      shift: framingShift(this.framing()),
      heightScale: heightScale(f),
      surface: this.settings.surface,
      ramp: this.settings.ramp,
      moving: performance.now() - this.viewChangedAt < 150,
      lastFrameMs: this.loop.lastFrameMs,
    });
    this.showStreamReadout();
    if (!this.streamFrame) return null; // nothing has landed yet: no empty frame
    const p = this.drawParams();
    if (!p) return null;
    const info = scale < 1 ? r.drawScaled(p, scale) : r.draw(p);
    this.aa?.restart(info.width === this.canvas.width && info.height === this.canvas.height); // sample 0 of a new picture
    return info;
  }

  /** One anti-aliasing step of the still view (the frame loop's refine hook); true while more samples are wanted. */
  private refine(): boolean {
    const p = this.drawParams();
    if (!this.aa || !p || !this.aa.wants(p, this.aaSamples.samples)) return false;
    // not between the frames of a moving camera (the same 150 ms as the stream's `moving`): ask again
    if (performance.now() - this.viewChangedAt < 150) return true;
    return this.aa.refine(p, this.aaSamples.samples);
  }

  /** The streaming readout: pages resident / needed, MB used of the budget (and a refused ?budget=). */
  private showStreamReadout(): void {
    const st = this.stream;
    const box = el<HTMLElement>("stream-readout");
    if (!st) return void (box.textContent = "");
    const s = st.stats();
    const mb = (b: number) => (b / (1 << 20)).toFixed(1);
    let text = `pages ${s.pagesResident} resident / ${s.pagesWanted} needed · ${mb(s.residentBytes)} of ${mb(s.budgetBytes)} MB`;
    if (s.layersCappedBy) text += ` (${s.layers} pages: ${s.layersCappedBy})`;
    const c = s.colourRefinement;
    if (c.layers > 0) text += ` · imagery ${c.pages} pages${c.zooms.length ? ` z${c.zooms[0]}–${c.zooms[c.zooms.length - 1]}` : ""} (of z${c.colourMaxzoom})`;
    if (this.budget.error) text += `\n${this.budget.error}`;
    box.textContent = text;
  }

  /** Called after every frame drawn (the test hook watches frames through it). */
  afterFrame: (() => void) | null = null;

  private drawn(info: FrameInfo): void {
    this.afterFrame?.();
    this.loader.frameDrawn(this.dataset?.name, this.converged());
    el("frame-time").textContent = `${info.ms.toFixed(1)} ms · ${info.width}×${info.height} · zoom ${this.zoom}`;
    const f = this.frame();
    if (this.view && f) {
      const bar = scaleBar(this.view, f.metresPerTexel, this.canvas.clientHeight);
      el("scalebar-bar").style.width = `${bar.px}px`;
      el("scalebar-label").textContent = bar.label;
    }
    this.updateReadout();
    this.measure?.redraw();
    this.splitView?.redraw();
  }

  // ---- readouts ------------------------------------------------------------------------------
  /** The ground's height (metres) at (lon°, lat°) in the heights on screen (the measure tool's profile); null off them. */
  groundHeight(lon: number, lat: number): number | null {
    const f = this.frame();
    const r = this.renderer;
    const p = this.drawParams();
    if (!f || !r || !p) return null;
    const [x, y] = geoToTexel({ lon, lat, height: 0 }, f);
    const h = this.stream?.cutCaster(f.surface, heightScale(f), r.rayBox(p).min[2] - 1)?.heightAt(x, y) ?? NaN;
    return Number.isFinite(h) ? h / heightScale(f) : null;
  }

  /** The CSS pixel where a ground point is drawn, or null (off the canvas, behind the eye). */
  groundPixel(lon: number, lat: number, height: number): [number, number] | null {
    const f = this.frame();
    const p = this.drawParams();
    if (!f || !p) return null;
    const c = this.canvas;
    const vp = viewProjection(p.view, c.width / Math.max(1, c.height), this.sceneSize(), p.shift ?? [0, 0]);
    return projectToCss(vp, [c.clientWidth, c.clientHeight], geoToTexel({ lon, lat, height }, f));
  }

  /** CPU ray cast through CSS pixel (x, y) of the canvas against the heights on screen. */
  pick(x: number, y: number): Readout | null {
    const r = this.renderer;
    const p = this.drawParams();
    const f = this.frame();
    if (!r || !p || !f) return null;
    const box = r.rayBox(p);
    const caster = this.stream?.cutCaster(f.surface, heightScale(f), box.min[2] - 1);
    if (!caster) return null;
    const cast: PickCaster = (o, d) => {
      const h = caster.cast(o, d);
      return h ? { position: h.position, cell: h.texel, zoom: h.z } : null;
    };
    const c = this.canvas;
    return pick({ view: p.view, shift: p.shift ?? [0, 0], frame: f, cast, box, css: [c.clientWidth, c.clientHeight], device: [c.width, c.height] }, x, y);
  }

  private updateReadout(): void {
    const box = el<HTMLElement>("readout");
    const c = this.cursor;
    const rd = c ? this.pick(c.x, c.y) : null;
    this.lastReadout = rd;
    box.textContent = rd ? readoutText(rd) : c && this.frame() ? "no terrain under the cursor" : "";
  }

  // ---- screenshot ----------------------------------------------------------------------------
  /** A PNG of the view: the canvas as it is, or rendered at `width`×`height`. */
  async screenshotBlob(width?: number, height?: number): Promise<Blob | null> {
    await this.loop.whenRefined(); // the view's pages and its anti-aliasing samples first
    const r = this.renderer;
    const p = this.drawParams();
    if (!r || !p) return null;
    return screenshotBlob(r, p, this.canvas, () => {
      if (this.loop.dirty || this.loop.coarse) this.loop.draw();
    }, width, height, (w, h) => (p.stream ? this.aa?.renderOffscreen(p, w, h, this.aaSamples.samples) : null) ?? r.renderOffscreen(p, w, h));
  }

  async screenshot(width?: number, height?: number): Promise<void> {
    const blob = await this.screenshotBlob(width, height);
    if (blob) downloadPng(blob, this.dataset?.name ?? "heightcast");
  }
}
