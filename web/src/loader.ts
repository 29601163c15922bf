/**
 * Opening a dataset, as the page shows it: its TileJSON, the zooms to load (an overview first
 * when the fine zoom is big), each level's tiles with the progress bar, each level handed on to be
 * shown as it arrives; a newer open cancels an older one; a refused read (401) asks for the token
 * once and opens again; any other failure is one message with a Retry. Also the open's timings.
 */
import { ApiError, getTileJson, OPEN_STATES, readAccess, type DatasetInfo } from "./api";
import { loadLevel, zoomPlan, type Level } from "./dataset";
import { el } from "./dom";
import type { GeoView } from "./frames";
import { clearMessage, showMessage } from "./messages";
import { TileError, type TilePool } from "./tile_pool";

export type Stage = "overview" | "final";

export interface LoadHooks {
  /** The catalogue's entry for `id`. */
  find(id: string): DatasetInfo | undefined;
  /** `info` is the dataset now being opened (the one on screen, if any, goes), at `geo` if given. */
  begin(info: DatasetInfo, geo: GeoView | null): void;
  /** The texture side to plan the zooms for. */
  textureLimit(): number;
  /** A level arrived: put it on screen and draw it (`first`: the open's first level). */
  show(level: Level, zoom: number, stage: Stage, first: boolean): Promise<void>;
  /** The open ended: `ok`, every level is on screen; else it failed (and says so). */
  ended(ok: boolean): void;
  /** A read was refused (401): ask for the token; true when one was given. */
  askReadToken(): Promise<boolean>;
}

export class DatasetLoader {
  loading = false;
  /** Why the last open failed, for the page and the tests; null when it did not. */
  error: string | null = null;
  /** The level on screen is the fine one (the overview, if any, came before it). */
  finalLevel = false;
  /** When the last open started (performance.now() ms) and its first and full-detail frames (ms after). */
  startedAt = 0;
  firstFrameMs: number | null = null;
  finalFrameMs: number | null = null;
  /** Milliseconds spent in each step of start-up and the last open (for the test log). */
  readonly timings: Record<string, number> = {};
  /** Where tiles are fetched and decoded; null: the page has no renderer, nothing opens. */
  pool: TilePool | null = null;
  private signal = { cancelled: true };

  constructor(private readonly hooks: LoadHooks) {}

  /** Open dataset `id` (at `geo`, else a fitted view); `retried`: the token was asked after a 401. */
  async open(id: string, geo: GeoView | null = null, retried = false): Promise<void> {
    const pool = this.pool;
    if (!pool) return;
    this.signal.cancelled = true;
    const signal = { cancelled: false };
    this.signal = signal;
    this.loading = true;
    this.error = null;
    this.finalLevel = false;
    this.firstFrameMs = null;
    this.finalFrameMs = null;
    this.startedAt = performance.now();
    clearMessage();
    const info = this.hooks.find(id);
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
      this.hooks.begin(info, geo);
      label.textContent = `Opening ${info.name}…`;
      const tj = await getTileJson(info.tilejsonUrl);
      this.timings.tilejson = performance.now() - this.startedAt;
      if (signal.cancelled) return;
      const plan = zoomPlan(tj, this.hooks.textureLimit());
      const zooms = plan.overview === null ? [plan.fine] : [plan.overview, plan.fine];
      for (const [k, z] of zooms.entries()) {
        const stage: Stage = k === zooms.length - 1 ? "final" : "overview";
        label.textContent = `${info.name}: loading ${stage === "overview" ? "an overview" : "the detail"} (zoom ${z})`;
        const level = await loadLevel(pool, tj, new URL(info.tilejsonUrl, location.href).href, z, (done, total) => {
          bar.value = (k + done / total) / zooms.length;
        }, signal);
        if (signal.cancelled) return;
        this.timings[`${stage}Tiles`] = performance.now() - this.startedAt;
        this.finalLevel = stage === "final";
        await this.hooks.show(level, z, stage, k === 0);
      }
      this.loading = false;
      loadBox.hidden = true;
      this.hooks.ended(true);
    } catch (e) {
      if (signal.cancelled) return;
      const status = e instanceof ApiError || e instanceof TileError ? e.status : 0;
      if (status === 401 && !retried) {
        // the token was changed or revoked while the page was open: ask again, then reopen
        loadBox.hidden = true;
        this.loading = false;
        if (await this.hooks.askReadToken()) return this.open(id, geo, true);
      }
      this.loading = false;
      loadBox.hidden = true;
      this.error = `The dataset ${info?.name ?? id} could not be opened: ${(e as Error).message}`;
      showMessage(this.error, () => void this.open(id, geo));
      this.hooks.ended(false);
    }
  }

  /** A frame was drawn: record the open's first frame and its first full-detail frame. */
  frameDrawn(datasetName: string | undefined): void {
    if (this.firstFrameMs === null) {
      this.firstFrameMs = performance.now() - this.startedAt;
      console.info(`heightcast: first frame of ${datasetName} after ${this.firstFrameMs.toFixed(0)} ms`);
    }
    if (this.finalLevel && this.finalFrameMs === null) this.finalFrameMs = performance.now() - this.startedAt;
  }
}
