/**
 * The viewer: one App object wiring the catalogue, the tile loader, the renderer, the camera
 * controls, the panel, the readouts, the URL hash and the upload. GL lives in gl/renderer.ts,
 * camera math in camera.ts, the pieces of UI in ui/.
 */
import "lil-gui/lil-gui.css";
import "./style.css";
import { ApiError, getTileJson, getToken, jobTransport, listDatasets, OPEN_STATES, readAccess, setToken, type DatasetInfo } from "./api";
import {
  defaultView,
  eyeOf,
  type Framing,
  framingShift,
  orthoHalfHeight,
  pixelToNdc,
  rayAt,
  type ViewState,
} from "./camera";
import { loadLevel, zoomPlan, type Level } from "./dataset";
import { GLUnavailableError, Renderer, type DrawParams } from "./gl/renderer";
import { formatHash, parseHash } from "./hash";
import { colourByElevation } from "./ramps";
import { castRay, type CpuHit, type Heightfield } from "./raycast_cpu";
import { defaultSettings, type Settings } from "./settings";
import { lonLatToTexel, texelToLonLat } from "./tiles";
import { TileError, TilePool } from "./tile_pool";
import { attachControls } from "./ui/controls";
import { createPanel, type Panel } from "./ui/panel";
import { renderPicker } from "./ui/picker";
import { askToken } from "./ui/token";
import { attachUpload, type Uploader } from "./ui/upload";

/** Catalogue polling while thumbnails or ingests are pending: interval and most polls in a row. */
const POLL_MS = 2000;
const POLL_LIMIT = 90;

/** What the picker shows of the catalogue: it is redrawn only when this changes. */
function pickerKey(list: DatasetInfo[]): string {
  return JSON.stringify(list.map((d) => [d.id, d.name, d.state, d.thumbnailUrl, d.bounds, d.posts, d.bytes, d.error]));
}

function el<T extends HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`the page has no #${id}`);
  return e as T;
}

/** A view in a zoom-independent frame: lon/lat degrees, metres (what the hash stores). */
type GeoView = ViewState;

export interface Readout {
  elevation: number;
  lon: number;
  lat: number;
  /** Eye (perspective) or view plane (orthographic) to the hit, metres. */
  distance: number;
  /** Hit point, heightfield space (texels). */
  position: [number, number, number];
  cell: [number, number];
}

class App {
  renderer: Renderer | null = null;
  settings: Settings = defaultSettings();
  view: ViewState | null = null;
  level: Level | null = null;
  dataset: DatasetInfo | null = null;
  datasets: DatasetInfo[] = [];
  pool: TilePool | null = null;
  panel: Panel | null = null;
  uploader: Uploader | null = null;
  loading = false;
  loadStage = "";
  loadError: string | null = null;
  serverError: string | null = null;
  glError: string | null = null;
  frames = 0;
  lastFrameMs = 0;
  openStartedAt = 0;
  firstFrameMs: number | null = null;
  finalFrameMs: number | null = null;
  zoom: number | null = null;
  /** The view on screen is the fitted default one (no input moved it since). */
  viewIsDefault = false;
  finalLevel = false;
  private loadSignal = { cancelled: true };
  private pendingGeo: GeoView | null = null;
  private renderQueued = false;
  private cursor: { x: number; y: number } | null = null;
  lastReadout: Readout | null = null;
  private hashWritten = "";
  private hashTimer = 0;
  private idleWaiters: (() => void)[] = [];
  readonly canvas = el<HTMLCanvasElement>("view");

  /** Milliseconds spent in each step of start-up and the last open (for the test log). */
  timings: Record<string, number> = {};

  start(): void {
    try {
      const t0 = performance.now();
      this.renderer = new Renderer(this.canvas);
      this.timings.renderer = performance.now() - t0;
      this.pool = new TilePool();
    } catch (e) {
      this.glError = (e as Error).message;
      this.showMessage(e instanceof GLUnavailableError ? e.message : `The renderer could not start: ${(e as Error).message}`);
    }
    const fromHash = parseHash(location.hash);
    this.settings = fromHash.settings;
    this.pendingGeo = fromHash.view;
    this.renderer?.warmUp(this.settings);
    if (this.renderer) {
      this.panel = createPanel(el("stage"), this.settings, (key) => this.onSetting(key), (w, h) => void this.screenshot(w, h));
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
        this.showMessage(this.glError, () => location.reload());
      });
      this.resize();
    }
    el("reset-view").addEventListener("click", () => this.resetView());
    el("toggle-projection").addEventListener("click", () => this.toggleProjection());
    el("screenshot").addEventListener("click", () => void this.screenshot());
    this.uploader = attachUpload({
      onDone: (id) => void this.refreshCatalogue().then(() => this.open(id)),
      onCatalogueChanged: () => void this.refreshCatalogue(),
    });
    window.addEventListener("hashchange", () => this.onHashChange());
    void this.refreshCatalogue().then(() => {
      if (this.serverError) return;
      const want = fromHash.dataset ?? this.datasets.find((d) => OPEN_STATES.includes(d.state))?.id ?? null;
      if (want) void this.open(want, this.pendingGeo);
      else this.settle();
    });
  }

  // ---- messages ----------------------------------------------------------------------------
  showMessage(text: string, retry?: () => void): void {
    const box = el<HTMLElement>("message");
    box.replaceChildren(document.createTextNode(text));
    if (retry) {
      const b = Object.assign(document.createElement("button"), { type: "button", textContent: "Retry" });
      b.addEventListener("click", () => {
        box.hidden = true;
        retry();
      });
      box.append(document.createElement("br"), b);
    }
    box.hidden = false;
  }

  clearMessage(): void {
    if (!this.glError) el<HTMLElement>("message").hidden = true;
  }

  // ---- catalogue ---------------------------------------------------------------------------
  async refreshCatalogue(): Promise<void> {
    try {
      this.datasets = await this.readCatalogue();
      if (this.serverError) {
        this.serverError = null;
        this.clearMessage();
      }
    } catch (e) {
      this.serverError =
        e instanceof ApiError && e.status === 0
          ? `The heightcast server does not answer at ${location.origin}. Is \`heightcast serve\` running?`
          : `The catalogue could not be read: ${(e as Error).message}`;
      this.pickerShown = "";
      el("dataset-list").replaceChildren(Object.assign(document.createElement("li"), { className: "error", textContent: this.serverError }));
      this.showMessage(this.serverError, () => void this.refreshCatalogue().then(() => {
        if (!this.serverError && !this.dataset) {
          const first = this.datasets.find((d) => OPEN_STATES.includes(d.state));
          if (first) void this.open(first.id);
        }
      }));
      this.settle();
      return;
    }
    const shown = pickerKey(this.datasets);
    if (shown !== this.pickerShown) {
      this.pickerShown = shown;
      renderPicker(el("dataset-list"), this.datasets, this.dataset?.id ?? null, (d) => void this.open(d.id));
    }
    this.schedulePoll();
  }

  /** True while the token dialog is open for reading (a --private server). */
  askingReadToken = false;
  private tokenAsk: Promise<string | null> | null = null;

  /**
   * The catalogue, asking for the token when the server refuses the read (401: it runs with
   * `--private`) and asking again while the token given is refused; the user's cancel is an error.
   * With a token, a read ticket is fetched before the picker is drawn: it says whether the server
   * is private, and thumbnails' `<img>` need it there.
   */
  private async readCatalogue(): Promise<DatasetInfo[]> {
    for (;;) {
      try {
        const list = await listDatasets();
        if (getToken()) {
          try {
            await readAccess.ticket();
          } catch {
            /* a public server refusing a stale token: reads need none */
          }
        }
        return list;
      } catch (e) {
        if (!(e instanceof ApiError && e.status === 401)) throw e;
        if (!(await this.askReadToken())) throw new ApiError(`${e.message} (no token given)`, 401);
      }
    }
  }

  /**
   * A read was refused (401): the server is private and the session's token is missing or no
   * longer right. Ask for it (one dialog however many reads were refused at once); true when the
   * user gave one (it is then the session's token), false when they cancelled.
   */
  private async askReadToken(): Promise<boolean> {
    readAccess.isPrivate = true;
    if (!this.tokenAsk) {
      readAccess.reset();
      setToken(null);
      this.askingReadToken = true;
      this.tokenAsk = askToken("read").finally(() => {
        this.askingReadToken = false;
        this.tokenAsk = null;
      });
    }
    const token = await this.tokenAsk;
    if (token) setToken(token);
    return token !== null;
  }

  private pickerShown = "";
  private pollTimer = 0;
  private polls = 0;

  /**
   * While a dataset is still processing, or is open but has no thumbnail yet (the server renders
   * thumbnails in a job after the tiles), ask the catalogue again every 2 s, at most POLL_LIMIT
   * times in a row: a thumbnail that never comes (its render failed) stops the polling.
   */
  private schedulePoll(): void {
    window.clearTimeout(this.pollTimer);
    const waiting = this.datasets.some((d) => (OPEN_STATES.includes(d.state) ? !d.thumbnailUrl : d.state === "processing"));
    if (!waiting || this.polls >= POLL_LIMIT) {
      if (!waiting) this.polls = 0;
      return;
    }
    this.polls++;
    this.pollTimer = window.setTimeout(() => void this.refreshCatalogue(), POLL_MS);
  }

  // ---- opening a dataset -------------------------------------------------------------------
  /** Open dataset `id` (at `geo`, else a fitted view); `retried`: the token was asked after a 401. */
  async open(id: string, geo: GeoView | null = null, retried = false): Promise<void> {
    const r = this.renderer;
    if (!r || !this.pool) return;
    this.loadSignal.cancelled = true;
    const signal = { cancelled: false };
    this.loadSignal = signal;
    this.loading = true;
    this.loadError = null;
    this.finalLevel = false;
    this.firstFrameMs = null;
    this.finalFrameMs = null;
    this.openStartedAt = performance.now();
    this.clearMessage();
    const info = this.datasets.find((d) => d.id === id);
    const loadBox = el<HTMLElement>("load");
    const label = el<HTMLElement>("load-label");
    const bar = el<HTMLProgressElement>("load-progress");
    loadBox.hidden = false;
    bar.value = 0;
    try {
      if (!info) throw new Error(`there is no dataset ${id} in the catalogue`);
      if (!OPEN_STATES.includes(info.state)) throw new Error(`${info.name} is ${info.state}${info.error ? `: ${info.error}` : ""}`);
      // a private server: a live ticket before the picker's thumbnails are drawn again (a refused
      // token shows here first, as a 401, and is asked again below)
      if (readAccess.isPrivate) await readAccess.ticket();
      if (signal.cancelled) return;
      const same = this.dataset?.id === id;
      this.dataset = info;
      renderPicker(el("dataset-list"), this.datasets, id, (d) => void this.open(d.id));
      // keep the camera when re-opening the same dataset; else the link's or a fresh one
      const keep = geo ?? (same && this.view && this.level ? this.toGeo(this.view, this.level) : null);
      this.view = null;
      this.level = null;
      this.pendingGeo = keep;
      this.writeHash(); // a reload while loading reopens this dataset
      label.textContent = `Opening ${info.name}…`;
      const tj = await getTileJson(info.tilejsonUrl);
      this.timings.tilejson = performance.now() - this.openStartedAt;
      if (signal.cancelled) return;
      const plan = zoomPlan(tj, this.textureLimit());
      const zooms = plan.overview === null ? [plan.fine] : [plan.overview, plan.fine];
      for (const [k, z] of zooms.entries()) {
        const stage = k === zooms.length - 1 ? "final" : "overview";
        this.loadStage = stage;
        label.textContent = `${info.name}: loading ${stage === "overview" ? "an overview" : "the detail"} (zoom ${z})`;
        const level = await loadLevel(this.pool, tj, new URL(info.tilejsonUrl, location.href).href, z, (done, total) => {
          bar.value = (k + done / total) / zooms.length;
        }, signal);
        if (signal.cancelled) return;
        this.timings[`${stage}Tiles`] = performance.now() - this.openStartedAt;
        const t1 = performance.now();
        // an untouched default view is fitted again to the finer level's box (its heights differ)
        this.install(level, z, this.view && this.level && !this.viewIsDefault ? this.toGeo(this.view, this.level) : keep);
        this.timings[`${stage}Install`] = performance.now() - t1;
        this.finalLevel = stage === "final";
        const t2 = performance.now();
        // the first frame of a dataset: a third of the resolution (a ninth of the pixels) when
        // the GPU is slow or not yet measured, refined right after
        await this.renderNow(k === 0 && (this.fullFrameMs === 0 || this.fullFrameMs > 60) ? 1 / 3 : 1);
        this.timings[`${stage}Draw`] = performance.now() - t2;
      }
      this.loading = false;
      loadBox.hidden = true;
      this.writeHash();
      this.settle();
    } catch (e) {
      if (signal.cancelled) return;
      const status = e instanceof ApiError || e instanceof TileError ? e.status : 0;
      if (status === 401 && !retried) {
        // the token was changed or revoked while the page was open: ask again, then reopen
        loadBox.hidden = true;
        this.loading = false;
        if (await this.askReadToken()) return this.open(id, geo, true);
      }
      this.loading = false;
      loadBox.hidden = true;
      this.loadError = `The dataset ${info?.name ?? id} could not be opened: ${(e as Error).message}`;
      this.showMessage(this.loadError, () => void this.open(id, geo));
      this.settle();
    }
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
    this.view = geo ? this.fromGeo(geo, level) : defaultView(this.box(), this.framing());
    this.viewIsDefault = !geo;
  }

  private colourFor(level: Level): Uint8Array | null {
    const ramp = this.settings.ramp;
    if (ramp === "dataset") return level.colour;
    return colourByElevation(level.heights, level.min, level.max, ramp);
  }

  // ---- frames: texels ↔ ground -------------------------------------------------------------
  heightScale(level = this.level): number {
    return level ? this.settings.exaggeration / level.metresPerTexel : 1;
  }

  /** The texel offset of a sample's footprint centre: bilinear samples stand at grid points. */
  private sampleOffset(): number {
    return this.settings.surface === "bilinear" ? 0.5 : 0;
  }

  toGeo(v: ViewState, level: Level): GeoView {
    const o = this.sampleOffset();
    const [lon, lat] = texelToLonLat(level.win, v.target[0] + o, v.target[1] + o);
    return { ...v, target: [lon, lat, v.target[2] / this.heightScale(level)], distance: v.distance * level.metresPerTexel };
  }

  fromGeo(g: GeoView, level: Level): ViewState {
    const o = this.sampleOffset();
    const [x, y] = lonLatToTexel(level.win, g.target[0], g.target[1]);
    return { ...g, target: [x - o, y - o, g.target[2] * this.heightScale(level)], distance: g.distance / level.metresPerTexel };
  }

  box() {
    const l = this.level!;
    const s = this.heightScale();
    return { width: l.win.width, height: l.win.height, zmin: l.min * s, zmax: l.max * s };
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
    if (!this.view || !this.level) return null;
    const scale = this.heightScale();
    const pl = this.settings.pointLight;
    let pointLight: [number, number, number] | null = null;
    if (pl) {
      const o = this.sampleOffset();
      const [x, y] = lonLatToTexel(this.level.win, pl[0], pl[1]);
      pointLight = [x - o, y - o, pl[2] * scale];
    }
    return { view: this.view, settings: { ...this.settings, pointLight }, heightScale: scale, shift: framingShift(this.framing()) };
  }

  /** Where the target (the orbit centre) is drawn: CSS pixels from the canvas's top left. */
  targetPixel(): [number, number] {
    const [sx, sy] = framingShift(this.framing());
    return [((1 + sx) / 2) * this.canvas.clientWidth, ((1 - sy) / 2) * this.canvas.clientHeight];
  }

  // ---- view ----------------------------------------------------------------------------------
  setView(v: ViewState, isDefault = false): void {
    this.view = v;
    this.viewIsDefault = isDefault;
    el("toggle-projection").textContent = v.projection === "perspective" ? "Orthographic" : "Perspective";
    this.requestRender();
    this.scheduleHash();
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
    this.requestRender();
    this.scheduleHash();
  }

  /** Change several settings at once (the test hook, a pasted hash), keeping the camera's ground point. */
  applySettings(s: Partial<Settings>): void {
    const geo = this.view && this.level ? this.toGeo(this.view, this.level) : null;
    Object.assign(this.settings, s);
    this.panel?.refresh();
    if (this.level && this.renderer) {
      this.renderer.setColour(this.colourFor(this.level));
      if (geo) this.view = this.fromGeo(geo, this.level);
    }
    this.requestRender();
  }

  private onSetting(key: keyof Settings): void {
    const geo = this.view && this.level ? this.toGeo(this.view, this.level) : null;
    if (key === "ramp" && this.level && this.renderer) this.renderer.setColour(this.colourFor(this.level));
    if ((key === "exaggeration" || key === "surface") && geo && this.level) {
      // exaggeration and the sample offset change texel coordinates: keep the ground point
      this.view = this.fromGeo(geo, this.level);
    }
    this.requestRender();
    this.scheduleHash();
  }

  // ---- hash ----------------------------------------------------------------------------------
  private hashNow(): string {
    const geo = this.view && this.level ? this.toGeo(this.view, this.level) : this.pendingGeo;
    return formatHash({ dataset: this.dataset?.id ?? null, view: geo, settings: this.settings });
  }

  writeHash(): void {
    window.clearTimeout(this.hashTimer);
    const h = this.hashNow();
    if (h === this.hashWritten && location.hash === h) return;
    this.hashWritten = h;
    history.replaceState(null, "", h === "#" ? location.pathname + location.search : h);
  }

  private scheduleHash(): void {
    window.clearTimeout(this.hashTimer);
    this.hashTimer = window.setTimeout(() => this.writeHash(), 150);
  }

  private onHashChange(): void {
    if (location.hash === this.hashWritten) return;
    const s = parseHash(location.hash);
    if (s.dataset && s.dataset !== this.dataset?.id) {
      Object.assign(this.settings, s.settings);
      this.panel?.refresh();
      void this.open(s.dataset, s.view);
      return;
    }
    this.applySettings(s.settings);
    if (this.level) {
      this.view = s.view ? this.fromGeo(s.view, this.level) : defaultView(this.box(), this.framing());
      this.viewIsDefault = !s.view;
    }
    this.hashWritten = location.hash;
    this.requestRender();
  }

  // ---- rendering -----------------------------------------------------------------------------
  private resize(): void {
    // at most 2 device pixels per CSS pixel: the ray caster's cost is per pixel
    const dpr = Math.min(2, window.devicePixelRatio || 1);
    const w = Math.max(1, Math.round(this.canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(this.canvas.clientHeight * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
      this.requestRender();
    }
  }

  /**
   * Queue a frame. Interactive frames on a slow GPU are drawn at a lower resolution (sized from
   * the last full frame's time to about 40 ms); a full-resolution frame follows once input pauses.
   */
  requestRender(quick = true): void {
    this.dirty = true;
    if (quick && this.fullFrameMs > 60) this.nextScale = Math.max(0.25, Math.min(1, Math.sqrt(40 / this.fullFrameMs)));
    else if (!quick) this.nextScale = 1;
    window.clearTimeout(this.refineTimer);
    if (this.renderQueued) return;
    this.renderQueued = true;
    requestAnimationFrame(() => {
      this.renderQueued = false;
      // a frame drawn since the request (renderNow) already shows it: drawing again here at a
      // reduced scale would replace a full-resolution frame with a coarse one
      if (this.dirty) this.drawFrame(this.nextScale);
      else this.settle();
    });
  }

  /** Draw now at `scale` (not waiting for an animation frame) and yield once to the event loop. */
  renderNow(scale = 1): Promise<void> {
    window.clearTimeout(this.refineTimer);
    this.drawFrame(scale);
    return new Promise((r) => setTimeout(r, 0));
  }

  private nextScale = 1;
  private fullFrameMs = 0;
  private refineTimer = 0;
  /** True while the canvas shows a reduced-resolution frame that a full one will replace. */
  coarse = false;
  /** True when the view or settings changed since the last frame. */
  dirty = true;

  private drawFrame(scale = 1): void {
    const r = this.renderer;
    const p = this.drawParams();
    if (!r || !p) return;
    const info = scale < 1 ? r.drawScaled(p, scale) : r.draw(p);
    this.dirty = false;
    if (scale < 1) {
      this.coarse = true;
      this.nextScale = 1;
      this.refineTimer = window.setTimeout(() => this.requestRender(false), 120);
    } else {
      this.coarse = false;
      this.fullFrameMs = info.ms;
    }
    this.frames++;
    this.lastFrameMs = info.ms;
    if (this.firstFrameMs === null) {
      this.firstFrameMs = performance.now() - this.openStartedAt;
      console.info(`heightcast: first frame of ${this.dataset?.name} after ${this.firstFrameMs.toFixed(0)} ms`);
    }
    if (this.finalLevel && this.finalFrameMs === null) this.finalFrameMs = performance.now() - this.openStartedAt;
    el("frame-time").textContent = `${info.ms.toFixed(1)} ms · ${info.width}×${info.height} · zoom ${this.zoom}`;
    this.updateScaleBar();
    this.updateReadout();
    this.settle();
  }

  private updateScaleBar(): void {
    if (!this.view || !this.level) return;
    // ground metres per CSS pixel at the target's depth
    const perPx = ((2 * orthoHalfHeight(this.view)) / Math.max(1, this.canvas.clientHeight)) * this.level.metresPerTexel;
    const want = perPx * 120;
    const pow = 10 ** Math.floor(Math.log10(want));
    const nice = [5, 2, 1].map((k) => k * pow).find((x) => x <= want) ?? pow;
    el("scalebar-bar").style.width = `${Math.round(nice / perPx)}px`;
    el("scalebar-label").textContent = nice >= 1000 ? `${nice / 1000} km` : `${nice} m`;
  }

  // ---- readouts ------------------------------------------------------------------------------
  /** CPU ray cast through CSS pixel (x, y) of the canvas against the heights on screen. */
  pick(x: number, y: number): Readout | null {
    const r = this.renderer;
    const p = this.drawParams();
    const level = this.level;
    if (!r || !p || !level) return null;
    const box = r.rayBox(p);
    const diag = Math.hypot(box.max[0], box.max[1], box.max[2] - box.min[2]);
    const [nx, ny] = pixelToNdc(x, y, this.canvas.clientWidth, this.canvas.clientHeight);
    const ray = rayAt(p.view, this.canvas.width / this.canvas.height, diag, nx, ny, p.shift);
    const hf: Heightfield = {
      heights: level.heights,
      width: level.win.width,
      height: level.win.height,
      scale: p.heightScale,
      min: level.min,
      max: level.max,
    };
    const hit: CpuHit | null = castRay(hf, p.settings.surface, ray.origin, ray.direction);
    if (!hit) return null;
    const o = this.sampleOffset();
    const [lon, lat] = texelToLonLat(level.win, hit.position[0] + o, hit.position[1] + o);
    const from = p.view.projection === "perspective" ? eyeOf(p.view) : ray.origin;
    const m = level.metresPerTexel;
    const d = [(hit.position[0] - from[0]) * m, (hit.position[1] - from[1]) * m, (hit.position[2] - from[2]) / p.heightScale];
    if (p.view.projection === "orthographic") {
      // distance from the eye's plane, along the view direction
      const e = eyeOf(p.view);
      d[0] = (hit.position[0] - e[0]) * m;
      d[1] = (hit.position[1] - e[1]) * m;
      d[2] = (hit.position[2] - e[2]) / p.heightScale;
    }
    return {
      elevation: hit.position[2] / p.heightScale,
      lon,
      lat,
      distance: Math.hypot(d[0], d[1], d[2]),
      position: hit.position,
      cell: hit.cell,
    };
  }

  private updateReadout(): void {
    const box = el<HTMLElement>("readout");
    const c = this.cursor;
    const rd = c ? this.pick(c.x, c.y) : null;
    this.lastReadout = rd;
    if (!rd) {
      box.textContent = c && this.level ? "no terrain under the cursor" : "";
      return;
    }
    const ns = rd.lat >= 0 ? "N" : "S";
    const ew = rd.lon >= 0 ? "E" : "W";
    const dist = rd.distance >= 10000 ? `${(rd.distance / 1000).toFixed(2)} km` : `${rd.distance.toFixed(0)} m`;
    box.textContent =
      `elevation ${rd.elevation.toFixed(1)} m\n` +
      `${Math.abs(rd.lat).toFixed(5)}° ${ns}  ${Math.abs(rd.lon).toFixed(5)}° ${ew}\n` +
      `distance ${dist}`;
  }

  // ---- screenshot ----------------------------------------------------------------------------
  /** A PNG of the view: the canvas as it is, or rendered at `width`×`height`. */
  async screenshotBlob(width?: number, height?: number): Promise<Blob | null> {
    const r = this.renderer;
    const p = this.drawParams();
    if (!r || !p) return null;
    let source: HTMLCanvasElement = this.canvas;
    // one side given: keep the canvas's aspect
    if (width && !height) height = Math.max(1, Math.round((width * this.canvas.height) / this.canvas.width));
    if (height && !width) width = Math.max(1, Math.round((height * this.canvas.width) / this.canvas.height));
    if (width && height && (width !== this.canvas.width || height !== this.canvas.height)) {
      const px = r.renderOffscreen(p, width, height);
      source = document.createElement("canvas");
      source.width = width;
      source.height = height;
      source.getContext("2d")!.putImageData(new ImageData(new Uint8ClampedArray(px.buffer as ArrayBuffer), width, height), 0, 0);
    } else if (this.dirty || this.coarse) {
      this.drawFrame(); // the canvas keeps its last frame (preserveDrawingBuffer): redraw only if stale
    }
    return new Promise((resolve) => source.toBlob(resolve, "image/png"));
  }

  async screenshot(width?: number, height?: number): Promise<void> {
    const blob = await this.screenshotBlob(width, height);
    if (!blob) return;
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = `${(this.dataset?.name ?? "heightcast").replace(/[^\w.-]+/g, "_")}.png`;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  }

  // ---- readiness for tests -------------------------------------------------------------------
  idle(): boolean {
    return !this.loading && !this.renderQueued && !this.coarse;
  }

  private settle(): void {
    if (!this.idle()) return;
    const w = this.idleWaiters;
    this.idleWaiters = [];
    for (const f of w) f();
  }

  whenIdle(): Promise<void> {
    if (this.idle()) return Promise.resolve();
    return new Promise((r) => this.idleWaiters.push(r));
  }
}

const app = new App();
app.start();
installTestHook(app);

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

/** `window.__heightcast`: state and read-backs, so browser tests wait on facts, not sleeps. */
function installTestHook(a: App): void {
  const hook = {
    app: a,
    state: () => ({
      webgl2: a.renderer !== null,
      glError: a.glError,
      serverError: a.serverError,
      loadError: a.loadError,
      loading: a.loading,
      dataset: a.dataset?.id ?? null,
      datasetName: a.dataset?.name ?? null,
      datasets: a.datasets.map((d) => ({ id: d.id, name: d.name, state: d.state })),
      zoom: a.zoom,
      finalLevel: a.finalLevel,
      texture: a.level ? [a.level.win.width, a.level.win.height] : null,
      maxTextureSize: a.renderer?.maxTextureSize ?? null,
      frames: a.frames,
      lastFrameMs: a.lastFrameMs,
      firstFrameMs: a.firstFrameMs,
      finalFrameMs: a.finalFrameMs,
      view: a.view,
      geoView: a.view && a.level ? a.toGeo(a.view, a.level) : null,
      settings: { ...a.settings },
      upload: a.uploader ? { state: a.uploader.state, error: a.uploader.error } : null,
      private: readAccess.isPrivate,
      askingToken: a.askingReadToken,
      jobTransport: { ...jobTransport },
      hash: location.hash,
      canvas: [a.canvas.width, a.canvas.height],
      targetPixel: a.targetPixel(),
      timings: { ...a.timings },
    }),
    whenIdle: () => a.whenIdle(),
    /** The read tickets of a --private server (api.ts). */
    readAccess,
    /** Change settings (and render); resolves after the frame. */
    set: async (s: Partial<Settings>) => {
      a.applySettings(s);
      a.writeHash();
      await a.renderNow();
    },
    /** Set the view (texels) and render. */
    setView: async (v: Partial<ViewState>) => {
      if (!a.view) return;
      a.view = { ...a.view, ...v };
      a.viewIsDefault = false;
      a.writeHash();
      await a.renderNow();
    },
    /** The canvas pixels (RGBA, top-down) as base64, after a fresh frame. */
    capture: async () => {
      if (a.dirty || a.coarse || !a.idle()) await a.renderNow();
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
