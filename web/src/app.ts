/**
 * The viewer's state and its wiring: the renderer, the settings, the dataset and level on screen
 * and the view of it, joined to the parts that do one job each — the catalogue (catalogue.ts),
 * opening a dataset (loader.ts), the frame loop (frame_loop.ts), the URL hash (hash_sync.ts),
 * the frames (frames.ts), the readouts (readout.ts), screenshots (screenshot.ts), the camera
 * controls and the panel (ui/).
 */
import type { DatasetInfo } from "./api";
import { defaultView, framingShift, type Framing, type SceneBox, type ViewState } from "./camera";
import { Catalogue } from "./catalogue";
import type { Level } from "./dataset";
import { el } from "./dom";
import { FrameLoop } from "./frame_loop";
import { geoToTexel, heightScale, sceneBox, viewFromGeo, viewToGeo, type GeoView, type TexelFrame } from "./frames";
import { GLUnavailableError, Renderer, type DrawParams, type FrameInfo } from "./gl/renderer";
import { parseHash, type HashState } from "./hash";
import { HashSync } from "./hash_sync";
import { DatasetLoader, type Stage } from "./loader";
import { showFatal } from "./messages";
import { colourByElevation } from "./ramps";
import { pick, readoutText, scaleBar, type Readout } from "./readout";
import { downloadPng, screenshotBlob } from "./screenshot";
import { defaultSettings, type Settings } from "./settings";
import { TilePool } from "./tile_pool";
import { attachControls } from "./ui/controls";
import { createPanel, type Panel } from "./ui/panel";
import { attachSunClock, type SunClock } from "./ui/sun_clock";
import { attachUpload, type Uploader } from "./ui/upload";

export class App {
  readonly canvas = el<HTMLCanvasElement>("view");
  renderer: Renderer | null = null;
  /** Why the renderer is gone (it did not start, or the context was lost); null while it works. */
  glError: string | null = null;
  settings: Settings = defaultSettings();
  panel: Panel | null = null;
  sunClock: SunClock | null = null;
  uploader: Uploader | null = null;
  /** The dataset open (or opening) and its level on screen, at `zoom`. */
  dataset: DatasetInfo | null = null;
  level: Level | null = null;
  zoom: number | null = null;
  /** The view on screen (texels); null until a level is. */
  view: ViewState | null = null;
  /** The view on screen is the fitted default one (no input moved it since). */
  viewIsDefault = false;
  /** The view to take when the level being loaded arrives (from the link, or kept on a reopen). */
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
    textureLimit: () => this.textureLimit(),
    show: (level, zoom, stage, first) => this.show(level, zoom, stage, first),
    ended: (ok) => {
      if (ok) this.hash.write();
      this.loop.settle();
    },
    askReadToken: () => this.catalogue.askReadToken(),
  });
  readonly loop = new FrameLoop({
    draw: (scale) => this.draw(scale),
    drawn: (info) => this.drawn(info),
    busy: () => this.loader.loading,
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
    this.renderer?.warmUp(this.settings);
    if (this.renderer) {
      this.panel = createPanel(el("stage"), this.settings, (key) => this.onSetting(key), (w, h) => void this.screenshot(w, h));
      this.sunClock = attachSunClock(this.panel.gui, this.settings, () => this.datasetCentre(), (key) => this.onSetting(key));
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
    this.level = null;
    this.pendingGeo = keep;
    this.sunClock?.refresh(); // the clock's sun is seen from this dataset's centre
    this.hash.write(); // a reload while loading reopens this dataset
  }

  private async show(level: Level, zoom: number, stage: Stage, first: boolean): Promise<void> {
    const t = this.loader.timings;
    const t1 = performance.now();
    // an untouched default view is fitted again to the finer level's box (its heights differ)
    const geo = this.view && this.level && !this.viewIsDefault ? this.geoView() : this.pendingGeo;
    this.install(level, zoom, geo);
    t[`${stage}Install`] = performance.now() - t1;
    const t2 = performance.now();
    // the first frame of a dataset: coarse when the GPU is slow or not yet measured, refined right after
    await this.loop.now(first ? this.loop.firstFrameScale() : 1);
    t[`${stage}Draw`] = performance.now() - t2;
  }

  /**
   * The texture side to plan for: the device's MAX_TEXTURE_SIZE, or less when the page's query
   * says `?maxtexture=N` (to try a small device's behaviour on a big one).
   */
  textureLimit(): number {
    const max = this.renderer?.maxTextureSize ?? 4096;
    const asked = Number(new URLSearchParams(location.search).get("maxtexture"));
    return Number.isFinite(asked) && asked >= 1 ? Math.min(max, Math.floor(asked)) : max;
  }

  /** Make `level` the one on screen, keeping the camera at the same place on the ground. */
  private install(level: Level, zoom: number, geo: GeoView | null): void {
    const r = this.renderer!;
    this.level = level;
    this.zoom = zoom;
    r.setTerrain(
      { width: level.win.width, height: level.win.height, heights: level.heights, colour: this.colourFor(level), wrap: level.wrap, min: level.min, max: level.max },
      this.settings.surface,
    );
    this.panel?.setHeightRange(level.min, level.max);
    this.view = geo ? viewFromGeo(geo, this.frame()!) : defaultView(this.box(), this.framing());
    this.viewIsDefault = !geo;
  }

  private colourFor(level: Level): Uint8Array | null {
    const ramp = this.settings.ramp;
    if (ramp === "dataset") return level.colour;
    return colourByElevation(level.heights, level.min, level.max, ramp);
  }

  /** The open dataset's centre [lon°, lat°] (its bounds' middle); null without one. */
  datasetCentre(): [number, number] | null {
    const b = this.dataset?.bounds;
    return b && b.length === 4 ? [(b[0] + b[2]) / 2, (b[1] + b[3]) / 2] : null;
  }

  // ---- frames (frames.ts has the maps) -------------------------------------------------------
  /** The frame of the level on screen under the current settings; null without a level. */
  frame(level = this.level): TexelFrame | null {
    if (!level) return null;
    return { win: level.win, metresPerTexel: level.metresPerTexel, exaggeration: this.settings.exaggeration, surface: this.settings.surface };
  }

  /** Texels of z per metre of height (1 without a level). */
  heightScale(): number {
    const f = this.frame();
    return f ? heightScale(f) : 1;
  }

  /** The view on screen on the ground; null without one. */
  geoView(): GeoView | null {
    const f = this.frame();
    return this.view && f ? viewToGeo(this.view, f) : null;
  }

  box(): SceneBox {
    const l = this.level!;
    return sceneBox(this.frame()!, l.min, l.max);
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
    if (!this.level || !this.renderer) return 1000;
    const b = this.renderer.rayBox(this.drawParams()!);
    return Math.hypot(b.max[0], b.max[1], b.max[2] - b.min[2]);
  }

  drawParams(): DrawParams | null {
    const f = this.frame();
    if (!this.view || !f) return null;
    const pl = this.settings.pointLight;
    const pointLight = pl ? geoToTexel({ lon: pl[0], lat: pl[1], height: pl[2] }, f) : null;
    return { view: this.view, settings: { ...this.settings, pointLight }, heightScale: heightScale(f), shift: framingShift(this.framing()) };
  }

  /** Where the target (the orbit centre) is drawn: CSS pixels from the canvas's top left. */
  targetPixel(): [number, number] {
    const [sx, sy] = framingShift(this.framing());
    return [((1 + sx) / 2) * this.canvas.clientWidth, ((1 - sy) / 2) * this.canvas.clientHeight];
  }

  // ---- view and settings ---------------------------------------------------------------------
  setView(v: ViewState, isDefault = false): void {
    this.view = v;
    this.viewIsDefault = isDefault;
    el("toggle-projection").textContent = v.projection === "perspective" ? "Orthographic" : "Perspective";
    this.loop.request();
    this.hash.schedule();
  }

  resetView(): void {
    if (!this.level) return;
    const projection = this.view?.projection ?? "perspective";
    this.setView({ ...defaultView(this.box(), this.framing()), projection }, true);
  }

  toggleProjection(): void {
    if (!this.view) return;
    this.setView({ ...this.view, projection: this.view.projection === "perspective" ? "orthographic" : "perspective" });
  }

  /** Put the point light above the terrain under CSS pixel (x, y) and switch to it. */
  placeLight(x: number, y: number): void {
    const hit = this.pick(x, y);
    if (!hit || !this.level) return;
    const lift = (0.15 * Math.max(this.level.win.width, this.level.win.height)) / this.heightScale(); // metres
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
    if (this.level && this.renderer) {
      this.renderer.setColour(this.colourFor(this.level));
      if (geo) this.view = viewFromGeo(geo, this.frame()!);
    }
    this.loop.request();
  }

  /**
   * A panel control changed `key`. lil-gui has already written the new value, so the view stays
   * put in texels here (an exaggeration or surface change moves its ground point a little);
   * applySettings, which sees the settings before, keeps the ground point instead.
   */
  private onSetting(key: keyof Settings): void {
    if (key === "ramp" && this.level && this.renderer) this.renderer.setColour(this.colourFor(this.level));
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
    if (this.level) {
      this.view = s.view ? viewFromGeo(s.view, this.frame()!) : defaultView(this.box(), this.framing());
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
    const p = this.drawParams();
    if (!r || !p) return null;
    return scale < 1 ? r.drawScaled(p, scale) : r.draw(p);
  }

  private drawn(info: FrameInfo): void {
    this.loader.frameDrawn(this.dataset?.name);
    el("frame-time").textContent = `${info.ms.toFixed(1)} ms · ${info.width}×${info.height} · zoom ${this.zoom}`;
    if (this.view && this.level) {
      const bar = scaleBar(this.view, this.level.metresPerTexel, this.canvas.clientHeight);
      el("scalebar-bar").style.width = `${bar.px}px`;
      el("scalebar-label").textContent = bar.label;
    }
    this.updateReadout();
  }

  // ---- readouts ------------------------------------------------------------------------------
  /** CPU ray cast through CSS pixel (x, y) of the canvas against the heights on screen. */
  pick(x: number, y: number): Readout | null {
    const r = this.renderer;
    const p = this.drawParams();
    const f = this.frame();
    if (!r || !p || !f || !this.level) return null;
    const c = this.canvas;
    return pick(
      { view: p.view, shift: p.shift ?? [0, 0], frame: f, level: this.level, box: r.rayBox(p), css: [c.clientWidth, c.clientHeight], device: [c.width, c.height] },
      x,
      y,
    );
  }

  private updateReadout(): void {
    const box = el<HTMLElement>("readout");
    const c = this.cursor;
    const rd = c ? this.pick(c.x, c.y) : null;
    this.lastReadout = rd;
    box.textContent = rd ? readoutText(rd) : c && this.level ? "no terrain under the cursor" : "";
  }

  // ---- screenshot ----------------------------------------------------------------------------
  /** A PNG of the view: the canvas as it is, or rendered at `width`×`height`. */
  screenshotBlob(width?: number, height?: number): Promise<Blob | null> {
    const r = this.renderer;
    const p = this.drawParams();
    if (!r || !p) return Promise.resolve(null);
    return screenshotBlob(r, p, this.canvas, () => {
      if (this.loop.dirty || this.loop.coarse) this.loop.draw();
    }, width, height);
  }

  async screenshot(width?: number, height?: number): Promise<void> {
    const blob = await this.screenshotBlob(width, height);
    if (blob) downloadPng(blob, this.dataset?.name ?? "heightcast");
  }
}
