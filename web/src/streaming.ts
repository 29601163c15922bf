/**
 * The streaming host (issue 13 items 1, 2, 6): a tile set's pyramid streamed into fixed page
 * arrays for web/shaders/stream.fragment.glsl. Per frame (`frame`): a few ms of page uploads,
 * a residency update when the view or the resident set changed (throttled while the camera
 * moves, a coarser sse meanwhile), evicted layers freed, queued tiles fetched and decoded in the
 * tile workers, and the node table rebuilt when the drawn cut changed. A parent stays drawn until
 * its children have landed (Residency), so no frame shows a hole.
 *
 * Frames: the streaming frame of stream/quadtree.ts (max-zoom texels, x east, y north, z up;
 * heights in frame units = metres × heightScale). Pages are kept on the CPU in metres in the GPU
 * layout (row 0 south, VOID holes) for the node table, the bilinear chains and the picks; on the
 * GPU in frame units. Budgets in MiB; bytes are GPU bytes (budget.ts bytesPerPage).
 *
 * Imagery at its own resolution (docs/imagery.md): a set whose colour tiles go finer than its
 * heights (TileJSON color_maxzoom Zc > maxzoom Zh) also keeps E refinement colour layers (budget.ts
 * pageLayers). After each residency update the refinement tiles the view wants are chosen
 * (stream/imagery.ts refineColour, at the update's camera and sse), fetched through the same tile
 * workers (after the height pages), uploaded paced with them into free extra layers (the least
 * recently wanted ones evicted when none is free), and the colour node table (node_table.ts
 * buildColourTable, unit 3) rebuilt when the set in it changes. A refinement tile that fails to
 * load is dropped with a console message (404 quietly: the set lacks it) and not asked again; the
 * page's own colour shows there.
 */
import type { TileJson } from "./api";
import { getToken } from "./api";
import type { SceneBox, ScreenShift, ViewState } from "./camera";
import type { Renderer, StreamFrame } from "./gl/renderer";
import { StreamPages } from "./gl/stream_pages";
import { colourByElevation } from "./ramps";
import type { Ramp, Surface } from "./settings";
import { bytesPerPage, colourLayerBytes, MIB, pageLayers } from "./stream/budget";
import { CutCaster } from "./stream/cast";
import { refineColour } from "./stream/imagery";
import { RefinementLayers } from "./stream/refinement";
import { buildColourTable, buildNodeTable, gpuPage, leafMax, maxChain, neighbourKey, seamSamples, VOID, type DrawnPage } from "./stream/node_table";
import { runPaced, UpdateThrottle } from "./stream/pacing";
import { nodeKey, pyramidFromTileJson, tileRange, type Pyramid } from "./stream/quadtree";
import { Residency, type NodeInfo, type ResidencyUpdate } from "./stream/residency";
import { streamCamera } from "./stream/view";
import { decodeTerrarium } from "./terrarium";
import { TileError, type TilePool } from "./tile_pool";
import { tileUrl } from "./tiles";

/**
 * Milliseconds of page uploads a frame may spend (at least one page is uploaded): UPLOAD_MS, or a
 * quarter of the last frame's own time where frames are slow (software GL: a frame of seconds
 * would otherwise take one page each).
 */
export const UPLOAD_MS = 4;
export const UPLOAD_FRAME_SHARE = 0.25;
/** Tiles fetched at once (height and colour of a page count as one). */
export const MAX_IN_FLIGHT = 12;
/** Screen-space error, pixels, while the camera moves (1 px once it stops). */
export const MOVING_SSE = 2;

/** subtree ranges (ranges.json's `ranges`): "z/x/y" → [min, max] metres. */
export type SubtreeRanges = Record<string, [number, number]>;

interface Page {
  layer: number;
  /** Heights, metres, row 0 south, VOID holes. */
  metres: Float32Array;
  /** The colour tile, RGBA row 0 south; null: the set has none (or it was missing). */
  tile: Uint8Array | null;
  /** What the GPU layer holds: level 0's scale, the chain's (surface, scale, neighbours), the colour's ramp. */
  level0Scale: number;
  chainSig: string;
  colourSig: string;
}

interface Arrived {
  key: string;
  heights: Float32Array | null;
  colour: Uint8Array | null;
}

/** The refinement colour tiles: what the readout and the test hook report (docs/imagery.md). */
export interface ColourRefinementStats {
  /** The colour tiles' max zoom Zc (= the heights' maxzoom: no refinement). */
  colourMaxzoom: number;
  /** Refinement layers allocated (E; 0 without refinement or with it turned off). */
  layers: number;
  /** Refinement tiles in the colour node table (wanted, resident and reachable): what is drawn. */
  pages: number;
  /** Refinement tiles the last selection wanted. */
  wanted: number;
  /** Refinement tiles resident in the extra layers (the drawn ones and a cache). */
  resident: number;
  /** Zooms of the drawn refinement tiles, finest last. */
  zooms: number[];
  /** Refinement tiles fetched, and those that failed (dropped). */
  fetched: number;
  failed: number;
}

/** What the frame asks of the stream. */
export interface StreamView {
  view: ViewState;
  /** Drawing buffer, pixels. */
  width: number;
  height: number;
  shift: ScreenShift;
  /** Frame units per metre. */
  heightScale: number;
  surface: Surface;
  ramp: Ramp;
  /** The camera moved within the last frames. */
  moving: boolean;
  /** The last frame's draw time, ms (paces the uploads). */
  lastFrameMs: number;
}

/** The readout's and the test hook's numbers. */
export interface StreamStats {
  pagesResident: number;
  pagesWanted: number;
  pagesDrawn: number;
  residentBytes: number;
  /** The largest residentBytes ever reached (checked after every upload and update). */
  maxResidentBytes: number;
  /** The budget asked for, bytes. */
  budgetBytes: number;
  /** Page layers allocated, and what capped them below the budget's pages (null: the budget). */
  layers: number;
  layersCappedBy: string | null;
  /** GPU bytes of the page arrays as allocated (layers × bytes per page). */
  allocatedBytes: number;
  complete: boolean;
  holes: boolean;
  bytesDownloaded: number;
  tilesFetched: number;
  tileErrors: number;
  /** Zooms of the drawn pages, finest last; and of the first frame drawn. */
  zooms: number[];
  firstFrameZooms: number[] | null;
  updates: number;
  /** The refinement colour tiles (imagery finer than the heights). */
  colourRefinement: ColourRefinementStats;
}

/**
 * Column-major 4×4 taking the window [0, W] × [0, H] (any z) to clip x, y in [−½, ½], z 0, w 1:
 * every node of the window passes the residency's frustum test (a tileable set's camera).
 */
export function windowClip(W: number, H: number): number[] {
  return [1 / W, 0, 0, 0, 0, 1 / H, 0, 0, 0, 0, 0, 0, -0.5, -0.5, 0, 1];
}

export interface StreamHooks {
  /** Ask for a frame (a page arrived, an update is due). */
  request(): void;
}

export class TerrainStream {
  readonly pyramid: Pyramid;
  readonly residency: Residency;
  readonly pageBytes: number;
  readonly budgetMB: number;
  /** The set's height range, metres. */
  readonly min: number;
  readonly max: number;
  readonly wrap: boolean;
  readonly hasColourTiles: boolean;
  readonly gpu: StreamPages;
  readonly layersCappedBy: string | null;
  /** Bytes of one refinement colour layer (budget.ts colourLayerBytes). */
  readonly extraBytes: number;
  private readonly refinement: RefinementLayers;
  private readonly refineArrived: { key: string; rgba: Uint8Array }[] = [];
  private colourSig = "";
  private colourInTable: string[] = [];
  private readonly refineStats = { fetched: 0 };
  private readonly pages = new Map<string, Page>();
  private readonly free: number[] = [];
  private readonly arrived: Arrived[] = [];
  private fetchQueue: NodeInfo[] = [];
  private inFlight = 0;
  private readonly blockCache = new Map<string, number>();
  private readonly northCache = new Map<string, Float32Array>();
  private last: ResidencyUpdate | null = null;
  private drawn: NodeInfo[] = [];
  private drawnSig = "";
  private table: { data: Float32Array; nodes: number } | null = null;
  private tableDirty = true;
  private caster: CutCaster | null = null;
  private scale = 1;
  private surface: Surface | null = null;
  private ramp: Ramp | null = null;
  private viewSig = "";
  private sse = 1;
  private dirty = true;
  private readonly throttle = new UpdateThrottle();
  private timer = 0;
  private disposed = false;
  private firstZooms: number[] | null = null;
  private readonly stats0 = { bytesDownloaded: 0, tilesFetched: 0, tileErrors: 0, maxResidentBytes: 0, updates: 0 };

  constructor(
    private readonly renderer: Renderer,
    private readonly pool: TilePool,
    readonly tj: TileJson,
    private readonly tilejsonUrl: string,
    ranges: SubtreeRanges | null,
    metaRange: [number, number] | null,
    budgetMB: number,
    private readonly hooks: StreamHooks,
    maxLayers = renderer.maxLayers,
    /** Refine the colour beyond the heights' max zoom where the set's colour goes finer (`?imagery=0`: off). */
    refineImagery = true,
  ) {
    const p = (this.pyramid = pyramidFromTileJson(tj));
    this.wrap = Boolean(tj.wrap);
    this.hasColourTiles = p.colour;
    this.budgetMB = budgetMB;
    this.pageBytes = bytesPerPage(p.tileSize, { colour: true }); // every page has a colour layer (tiles or a ramp)
    this.extraBytes = colourLayerBytes(p.tileSize);
    const refine = refineImagery && p.colour && p.colourMaxzoom > p.maxzoom;
    const split = pageLayers(budgetMB, p.tileSize, refine, maxLayers);
    let total = 0;
    for (const r of p.ranges) total += (r.x1 - r.x0 + 1) * (r.y1 - r.y0 + 1);
    let layers = split.pages;
    let capped = split.cappedBy;
    if (total < layers) [layers, capped] = [total, null]; // the whole pyramid fits: allocate no more
    // refinement layers: what the budget pays for, no more than the set's refinement tiles
    let refineTiles = 0;
    for (let z = p.maxzoom + 1; refine && z <= p.colourMaxzoom && refineTiles < split.extra; z++) {
      const r = tileRange(tj.bounds, z, p.tileSize);
      refineTiles += (r.x1 - r.x0 + 1) * (r.y1 - r.y0 + 1);
    }
    const extra = Math.min(split.extra, refineTiles);
    this.layersCappedBy = capped;
    // the set's heights: ranges.json's roots, else the metadata's, else the Earth's
    let lo = Infinity;
    let hi = -Infinity;
    const r0 = p.ranges[0];
    for (let y = r0.y0; y <= r0.y1; y++)
      for (let x = r0.x0; x <= r0.x1; x++) {
        const r = ranges?.[nodeKey(p.minzoom, x, y)];
        if (r) [lo, hi] = [Math.min(lo, r[0]), Math.max(hi, r[1])];
      }
    if (!(lo <= hi)) [lo, hi] = metaRange ?? [-11000, 9000];
    this.min = lo;
    this.max = hi;
    // capacity = layers exactly (+ half a byte against rounding)
    this.residency = new Residency(p, { heightRange: [lo, hi], budgetMB: (layers * this.pageBytes + 0.5) / MIB, pageBytes: this.pageBytes });
    if (ranges) for (const [k, r] of Object.entries(ranges)) if (Array.isArray(r) && r[0] <= r[1]) this.residency.setSubtreeRange(k, [r[0], r[1]]);
    this.gpu = new StreamPages(renderer.gl, p.tileSize, layers, extra);
    for (let i = layers - 1; i >= 0; i--) this.free.push(i);
    this.refinement = new RefinementLayers(Array.from({ length: extra }, (_, i) => layers + i));
  }

  dispose(): void {
    this.disposed = true;
    window.clearTimeout(this.timer);
    this.gpu.dispose();
  }

  /**
   * Fetches, uploads or an update still to come: the view is not yet settled. (Settled is not
   * always complete: a budget smaller than the wanted tree settles on the finest cut that fits.)
   */
  busy(): boolean {
    // (a cut chosen at the moving camera's coarser sse is not settled: the still view's update follows)
    return this.fetchQueue.length > 0 || this.inFlight > 0 || this.arrived.length > 0 || this.dirty || this.tableDirty || this.last === null || this.sse !== 1 ||
      this.refinement.pendingCount > 0 || this.refineArrived.length > 0;
  }

  /** The residency's view of things, for the readout and the test hook. */
  stats(): StreamStats {
    const u = this.last;
    const zooms = [...new Set(this.drawn.map((d) => d.z))].sort((a, b) => a - b);
    return {
      pagesResident: this.residency.residentKeys().length,
      pagesWanted: u?.wanted.length ?? 0,
      pagesDrawn: this.drawn.length,
      residentBytes: this.residentBytes(),
      maxResidentBytes: this.stats0.maxResidentBytes,
      budgetBytes: this.budgetMB * MIB,
      layers: this.gpu.layers,
      layersCappedBy: this.layersCappedBy,
      allocatedBytes: this.gpu.layers * this.pageBytes + this.gpu.extra * this.extraBytes,
      complete: u?.complete ?? false,
      holes: u?.holes ?? true,
      bytesDownloaded: this.stats0.bytesDownloaded,
      tilesFetched: this.stats0.tilesFetched,
      tileErrors: this.stats0.tileErrors,
      zooms,
      firstFrameZooms: this.firstZooms,
      updates: this.stats0.updates,
      colourRefinement: {
        colourMaxzoom: this.pyramid.colourMaxzoom,
        layers: this.gpu.extra,
        pages: this.colourInTable.length,
        wanted: this.refinement.wantedCount,
        resident: this.refinement.residentCount,
        zooms: [...new Set(this.colourInTable.map((k) => Number(k.split("/")[0])))].sort((a, b) => a - b),
        fetched: this.refineStats.fetched,
        failed: this.refinement.failedCount,
      },
    };
  }

  /** GPU bytes of the resident pages and refinement colour layers. */
  private residentBytes(): number {
    return this.residency.residentBytes + this.refinement.residentCount * this.extraBytes;
  }

  /** The drawn cut's keys ("z/x/y"), in the residency's order. */
  drawnKeys(): string[] {
    return this.drawn.map((d) => d.key);
  }

  /** The scene box in the frame (frame units) at `heightScale`. */
  box(heightScale: number): SceneBox {
    const w = this.pyramid.win;
    return { width: w.width, height: w.height, zmin: this.min * heightScale, zmax: this.max * heightScale };
  }

  /**
   * One frame's work; returns what to draw, or null before the first pages have landed (nothing
   * is drawn rather than an empty box). A view that sees none of the set (the wanted cut is empty
   * and nothing visible lacks a page) draws an empty table (`nodes` 0: the sky alone).
   */
  frame(v: StreamView): StreamFrame | null {
    if (this.disposed) return null;
    const now = () => performance.now();
    if (v.heightScale !== this.scale) {
      if (this.scale > 0) this.residency.scaleHeights(v.heightScale / this.scale);
      this.scale = v.heightScale;
      this.dirty = this.tableDirty = true;
    }
    if (v.surface !== this.surface || v.ramp !== this.ramp) {
      this.surface = v.surface;
      this.ramp = v.ramp;
      this.tableDirty = true;
    }
    const sig = JSON.stringify([v.view, v.width, v.height, v.shift]);
    if (sig !== this.viewSig) {
      this.viewSig = sig;
      this.dirty = true;
    }
    const sse = v.moving ? MOVING_SSE : 1;
    if (sse !== this.sse) this.dirty = true;
    // uploads: a few ms of them, oldest first (height pages before refinement colour)
    const tasks = this.arrived.map((a) => () => this.upload(a));
    const rtasks = this.refineArrived.map((a) => () => this.uploadRefined(a.key, a.rgba));
    const uploaded = runPaced([...tasks, ...rtasks], Math.max(UPLOAD_MS, UPLOAD_FRAME_SHARE * v.lastFrameMs), now);
    this.arrived.splice(0, Math.min(uploaded, tasks.length));
    this.refineArrived.splice(0, Math.max(0, uploaded - tasks.length));
    if (Math.min(uploaded, tasks.length) > 0) this.dirty = true;
    if (this.dirty) {
      const t = now();
      if (this.throttle.due(t, v.moving)) {
        this.throttle.ran(t);
        this.sse = sse;
        this.dirty = false;
        this.update(v, sse);
      } else {
        this.later(this.throttle.movingMs);
      }
    }
    if (v.moving || this.sse !== 1) this.later(this.throttle.movingMs + 30); // the still view's update follows
    this.refinement.fill(); // a layer a tile in flight held may be free now
    this.pump();
    if (!this.tableDirty && this.drawn.length > 0 && this.colourKey() !== this.colourSig) this.rebuildColourTable();
    if (this.tableDirty && this.drawn.length > 0) this.rebuildTable();
    else if (this.tableDirty && this.last && this.last.wanted.length === 0 && !this.last.holes) {
      this.table = { data: new Float32Array(0), nodes: 0 };
      this.tableDirty = false;
    }
    // more pages to upload: the next frame (after this one: the frame loop clears its request flag when it returns)
    if (this.arrived.length > 0 || this.refineArrived.length > 0) queueMicrotask(() => this.disposed || this.hooks.request());
    if (!this.table) return null;
    this.firstZooms ??= [...new Set(this.drawn.map((d) => d.z))].sort((a, b) => a - b);
    return {
      pages: this.gpu,
      width: this.pyramid.win.width,
      height: this.pyramid.win.height,
      min: this.min,
      max: this.max,
      nodes: this.table.nodes,
      colour: this.hasColourTiles || v.ramp !== "dataset",
      wrap: this.wrap,
    };
  }

  private later(ms: number): void {
    window.clearTimeout(this.timer);
    this.timer = window.setTimeout(() => this.hooks.request(), ms);
  }

  private update(v: StreamView, sse: number): void {
    // requests not yet sent are forgotten: the new view orders its own
    for (const n of this.fetchQueue) this.residency.failed(n.key);
    this.fetchQueue = [];
    let cam = streamCamera(v.view, v.width, v.height, this.box(v.heightScale), v.shift);
    // a tileable set: the view sees the window's period copies all around, and a copy's pages are
    // the window's own, so every node of the window counts as visible (the frustum test stands
    // aside: the window's rectangle mapped inside clip space); each still refines by its distance
    // from the eye, which the app keeps over the window (App.draw wraps the orbit target)
    if (this.wrap) cam = { ...cam, viewProj: windowClip(this.pyramid.win.width, this.pyramid.win.height) };
    const u = this.residency.update(cam, { sse });
    this.stats0.updates++;
    for (const k of u.evict) this.release(k);
    this.fetchQueue.push(...u.queue);
    this.last = u;
    this.note();
    const sig = u.drawn.map((d) => d.key).join(",");
    if (sig !== this.drawnSig) {
      this.drawnSig = sig;
      this.drawn = u.drawn;
      this.tableDirty = true;
      this.caster = null;
    }
    this.selectRefinement(cam, sse);
  }

  /**
   * The refinement tiles this view wants (refineColour over the drawn cut, at the residency's
   * camera and sse; chosen whatever the ramp, drawn only with the dataset's colour), handed to the
   * layers' bookkeeping (stream/refinement.ts: queued ones no longer wanted forgotten, the new ones
   * queued with layers reserved).
   */
  private selectRefinement(cam: ReturnType<typeof streamCamera>, sse: number): void {
    if (this.gpu.extra === 0) return;
    this.refinement.select(refineColour(this.pyramid, this.drawn, cam, sse, this.gpu.extra).map(([z, x, y]) => nodeKey(z, x, y)));
  }

  /** The refinement tiles in the colour table: wanted and resident, "key:layer" (drawn where a resident chain reaches them). */
  private colourKey(): string {
    if (this.gpu.extra === 0 || !(this.ramp === null || this.ramp === "dataset")) return "";
    return this.refinement.drawn().map(([k, l]) => `${k}:${l}`).join(",");
  }

  /** A refinement tile arrived: into its reserved layer (with its mips); resident from now on. */
  private uploadRefined(key: string, rgba: Uint8Array): void {
    const layer = this.refinement.landed(key);
    if (layer === undefined) return; // forgotten meanwhile (its layer went back to the free list)
    this.gpu.uploadColour(layer, southFirst(rgba, this.pyramid.tileSize));
    this.note();
  }

  private note(): void {
    this.stats0.maxResidentBytes = Math.max(this.stats0.maxResidentBytes, this.residentBytes());
  }

  private release(key: string): void {
    const pg = this.pages.get(key);
    if (!pg) return;
    this.pages.delete(key);
    this.free.push(pg.layer);
    this.blockCache.delete(`${key}:voxel`);
    this.blockCache.delete(`${key}:bilinear`);
    this.northCache.delete(key);
  }

  private url(template: string, z: number, x: number, y: number): string {
    return new URL(tileUrl(template, z, x, y), new URL(this.tilejsonUrl, location.href)).href;
  }

  /** Start fetches up to MAX_IN_FLIGHT, in the residency's order. */
  private pump(): void {
    const token = getToken();
    const headers: Record<string, string> = token ? { Authorization: `Bearer ${token}` } : {};
    while (this.inFlight < MAX_IN_FLIGHT && this.fetchQueue.length > 0) {
      const n = this.fetchQueue.shift()!;
      this.inFlight++;
      const one = async (template: string, decode: boolean) => {
        try {
          const rgba = await this.fetchTile(template, n.key, headers);
          return decode ? decodeTerrarium(rgba) : rgba;
        } catch (e) {
          if (e instanceof TileError && e.status === 404) return null; // a tile the set lacks: void
          throw e;
        }
      };
      const colourT = this.tj.color_tiles?.[0];
      Promise.all([one(this.tj.tiles[0], true), colourT ? one(colourT, false) : Promise.resolve(null)])
        .then(([h, c]) => {
          if (this.disposed) return;
          this.arrived.push({ key: n.key, heights: h as Float32Array | null, colour: c as Uint8Array | null });
        })
        .catch((e) => {
          if (this.disposed) return;
          this.stats0.tileErrors++;
          console.warn(`heightcast: page ${n.key} failed: ${(e as Error).message}`);
          this.residency.failed(n.key);
          this.dirty = true;
          this.later(1000); // asked again by a later update
        })
        .finally(() => {
          this.inFlight--;
          if (!this.disposed) this.hooks.request();
        });
    }
    const colourT = this.tj.color_tiles?.[0] ?? "";
    for (const key of colourT ? this.refinement.take(MAX_IN_FLIGHT - this.inFlight) : []) {
      this.inFlight++;
      this.fetchTile(colourT, key, headers)
        .then((rgba) => {
          if (this.disposed) return;
          this.refineStats.fetched++;
          this.refineArrived.push({ key, rgba });
        })
        .catch((e) => {
          if (this.disposed) return;
          this.refinement.failed(key); // not asked again: the page's own colour shows there
          if (!(e instanceof TileError && e.status === 404)) console.warn(`heightcast: refinement colour tile ${key} failed, dropped: ${(e as Error).message}`);
        })
        .finally(() => {
          this.inFlight--;
          if (!this.disposed) this.hooks.request();
        });
    }
  }

  /** Tile "z/x/y" of `template` decoded to RGBA (rows north first), counted in the stats; a TileError for a wrong size. */
  private async fetchTile(template: string, key: string, headers: Record<string, string>): Promise<Uint8Array> {
    const [z, x, y] = key.split("/").map(Number);
    const img = await this.pool.decode(this.url(template, z, x, y), headers);
    this.stats0.bytesDownloaded += img.bytes;
    this.stats0.tilesFetched++;
    const T = this.pyramid.tileSize;
    if (img.width !== T || img.height !== T) throw new TileError(`tile ${key} is ${img.width}×${img.height}, not ${T}×${T}`, 0);
    return img.rgba;
  }

  /** Upload an arrived page into a free layer; it is resident from now on. */
  private upload(a: Arrived): void {
    const T = this.pyramid.tileSize;
    if (this.pages.has(a.key)) throw new Error(`page ${a.key} arrived twice`);
    const layer = this.free.pop();
    if (layer === undefined) throw new Error(`no free page layer for ${a.key} (resident + pending exceed the arrays)`);
    const metres = a.heights ? gpuPage(a.heights, T, 1) : new Float32Array(T * T).fill(VOID);
    const tile = a.colour ? southFirst(a.colour, T) : null;
    const pg: Page = { layer, metres, tile, level0Scale: NaN, chainSig: "", colourSig: "" };
    this.pages.set(a.key, pg);
    this.writeHeights(a.key, pg, null);
    this.writeColour(pg);
    const r = this.residency;
    r.landed(a.key);
    this.note();
  }

  /** Frame-unit copy of a page (VOID stays VOID). */
  private scaled(m: Float32Array): Float32Array {
    const s = this.scale;
    const out = new Float32Array(m.length);
    for (let i = 0; i < m.length; i++) out[i] = m[i] <= -1e29 ? VOID : m[i] * s;
    return out;
  }

  /**
   * The leaf maxima of drawn page (z, x, y) (node_table.ts `leafMax`, frame units) and what they
   * depend on: its bilinear cells' drawn east / north / north-east neighbours (none: clamped;
   * wrap: across the window's edge, `neighbourKey`) and, wrap, the samples from across the seam
   * (`seamSamples`). `sig` changes when the leaves may.
   */
  private leaves(z: number, x: number, y: number, own: Float32Array, surface: Surface, drawn: Set<string> | null): { sig: string; leaf: () => Float32Array } {
    const p = this.pyramid;
    const nb = (dx: number, dq: number) => {
      const k = neighbourKey(p, z, x, y, dx, dq, this.wrap);
      return surface === "bilinear" && drawn?.has(k) && this.pages.has(k) ? k : null;
    };
    const ks = [nb(1, 0), nb(0, 1), nb(1, 1)];
    // the page itself, and the drawn ones (frame units, each scaled once)
    const ownKey = nodeKey(z, x, y);
    const memo = new Map<string, Float32Array | undefined>([[ownKey, own]]);
    const pageOf = (k: string) => {
      if (!memo.has(k)) memo.set(k, drawn?.has(k) && this.pages.has(k) ? this.scaled(this.pages.get(k)!.metres) : undefined);
      return memo.get(k);
    };
    const seam = seamSamples(p, z, x, y, pageOf, surface, this.wrap);
    const sig = `${surface}:${this.scale}:${ks.join(",")}:${seam.map((v) => v[2]).join(",")}`;
    const leaf = () => {
      const other = ks.map((k) => (k ? pageOf(k)! : null));
      return leafMax(own, p.tileSize, surface, other[0], other[1], other[2], seam);
    };
    return { sig, leaf };
  }

  /**
   * Make the layer's level 0 and chain those of the current scale and surface; `drawn` (the keys
   * drawn) gives a bilinear chain its neighbours and seam samples (`leaves`).
   */
  private writeHeights(key: string, pg: Page, drawn: Set<string> | null): void {
    const T = this.pyramid.tileSize;
    const surface = this.surface ?? "bilinear";
    const [z, x, y] = key.split("/").map(Number);
    const own = this.scaled(pg.metres);
    const { sig, leaf } = this.leaves(z, x, y, own, surface, drawn);
    const level0 = pg.level0Scale !== this.scale;
    if (!level0 && sig === pg.chainSig) return;
    const chain = maxChain(leaf(), T);
    this.gpu.uploadHeights(pg.layer, level0 ? own : null, chain);
    pg.level0Scale = this.scale;
    pg.chainSig = sig;
  }

  private writeColour(pg: Page): void {
    const ramp = this.ramp ?? "dataset";
    if (pg.colourSig === ramp) return;
    pg.colourSig = ramp;
    if (ramp === "dataset") {
      if (pg.tile) this.gpu.uploadColour(pg.layer, pg.tile);
      return;
    }
    const nan = Float32Array.from(pg.metres, (v) => (v <= -1e29 ? NaN : v));
    this.gpu.uploadColour(pg.layer, colourByElevation(nan, this.min, this.max, ramp));
  }

  private rebuildTable(): void {
    const surface = this.surface ?? "bilinear";
    const keys = new Set(this.drawn.map((d) => d.key));
    for (const d of this.drawn) {
      const pg = this.pages.get(d.key)!;
      this.writeHeights(d.key, pg, keys);
      this.writeColour(pg);
    }
    const drawn: DrawnPage[] = this.drawn.map((d) => ({ z: d.z, x: d.x, y: d.y, layer: this.pages.get(d.key)!.layer }));
    // field 7: drawn node i is colour node i (every page has a colour layer: tiles or a ramp)
    const index = new Map(this.drawn.map((d, i) => [d.key, i]));
    const coloured = this.hasColourTiles || (this.ramp ?? "dataset") !== "dataset";
    const t = buildNodeTable(this.pyramid, drawn, (k) => this.pages.get(k)!.metres, surface, this.blockCache, this.scale, this.wrap, coloured ? (k) => index.get(k) : null);
    this.gpu.setTable(t.data);
    this.table = { data: t.data, nodes: t.nodes.length };
    this.tableDirty = false;
    this.rebuildColourTable();
  }

  /** The colour node table of the drawn cut and the wanted resident refinement tiles (unit 3). */
  private rebuildColourTable(): void {
    this.colourSig = this.colourKey();
    const drawn: DrawnPage[] = this.drawn.map((d) => ({ z: d.z, x: d.x, y: d.y, layer: this.pages.get(d.key)!.layer }));
    const refined = new Map<string, number>();
    for (const [k, l] of this.gpu.extra > 0 && this.colourSig ? this.refinement.drawn() : []) refined.set(k, l);
    const c = buildColourTable(this.pyramid, drawn, refined);
    this.gpu.setColourTable(c.data);
    this.colourInTable = c.nodes.filter((k, i) => i >= drawn.length && c.layers[i] >= 0);
  }

  /** The CPU caster over the drawn cut (picks and readouts from the finest resident level). */
  cutCaster(surface: Surface, heightScale: number, zFloor: number): CutCaster | null {
    if (this.drawn.length === 0) return null;
    const c = this.caster;
    if (c && c.surface === surface && c.scale === heightScale && c.zFloor === zFloor) return c;
    const T = this.pyramid.tileSize;
    const north = (k: string): Float32Array => {
      let a = this.northCache.get(k);
      if (!a) {
        const m = this.pages.get(k)!.metres;
        a = new Float32Array(T * T);
        for (let q = 0; q < T; q++)
          for (let j = 0; j < T; j++) {
            const v = m[q * T + j];
            a[(T - 1 - q) * T + j] = v <= -1e29 ? NaN : v;
          }
        this.northCache.set(k, a);
      }
      return a;
    };
    this.caster = new CutCaster(this.pyramid, this.drawn, north, heightScale, zFloor, surface, this.wrap);
    return this.caster;
  }

  /** GPU read-back of each drawn layer's chain top against the CPU's max of its leaf values (frame units). */
  topsOfChains(): { gpu: number; cpu: number; layers: number } {
    const gl = this.renderer.gl;
    const T = this.pyramid.tileSize;
    const top = this.gpu.levels - 1;
    const fb = gl.createFramebuffer()!;
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    let g = -Infinity;
    let c = -Infinity;
    const keys = new Set(this.drawn.map((d) => d.key));
    const surface = this.surface ?? "bilinear";
    const px = new Float32Array(4);
    for (const d of this.drawn) {
      const pg = this.pages.get(d.key)!;
      gl.framebufferTextureLayer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, this.gpu.pages, top, pg.layer);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.FLOAT, px);
      g = Math.max(g, px[0]);
      for (const v of this.leaves(d.z, d.x, d.y, this.scaled(pg.metres), surface, keys).leaf()) c = Math.max(c, v);
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.deleteFramebuffer(fb);
    return { gpu: g, cpu: c, layers: this.drawn.length };
  }
}

/** A T × T RGBA tile with its rows reversed: north first (PNG order) -> row 0 south (the GPU layout). */
function southFirst(rgba: Uint8Array, T: number): Uint8Array {
  const out = new Uint8Array(T * T * 4);
  for (let q = 0; q < T; q++) out.set(rgba.subarray((T - 1 - q) * T * 4, (T - q) * T * 4), q * T * 4);
  return out;
}
