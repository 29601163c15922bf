/**
 * Opening a dataset, as the page shows it: its TileJSON and subtree ranges (ranges.json), handed
 * on to be streamed (streaming.ts); a newer open cancels an older one; a refused read (401) asks
 * for the token once and opens again; any other failure is one message with a Retry. Also the
 * open's timings. The tiles themselves are the stream's (streaming.ts: the pages the view needs).
 */
import { ApiError, getJson, getTileJson, OPEN_STATES, readAccess, type DatasetInfo, type TileJson } from "./api";
import { el } from "./dom";
import type { GeoView } from "./frames";
import { clearMessage, showMessage } from "./messages";
import type { SubtreeRanges } from "./streaming";
import { TileError, type TilePool } from "./tile_pool";

/** ranges.json's subtree ranges (metres), or null when the set has none (404). */
export async function getRanges(tilejsonUrl: string): Promise<SubtreeRanges | null> {
  const tjUrl = new URL(tilejsonUrl, location.href);
  const url = new URL("ranges.json", tjUrl);
  url.search = tjUrl.search; // a --private server's read ticket travels along
  try {
    const body = await getJson<{ format?: string; ranges?: SubtreeRanges }>(url.href);
    return body && typeof body.ranges === "object" ? body.ranges : null;
  } catch (e) {
    if (e instanceof ApiError && e.status === 404) return null;
    throw e;
  }
}

export interface LoadHooks {
  /** The catalogue's entry for `id`. */
  find(id: string): DatasetInfo | undefined;
  /** `info` is the dataset now being opened (the one on screen, if any, goes), at `geo` if given. */
  begin(info: DatasetInfo, geo: GeoView | null): void;
  /** The TileJSON (at absolute `url`) and the subtree ranges (null: none) arrived: stream the set. */
  stream(info: DatasetInfo, tj: TileJson, url: string, ranges: SubtreeRanges | null): void;
  /** The open ended: `ok`, the set is streaming; else it failed (and says so). */
  ended(ok: boolean): void;
  /** A read was refused (401): ask for the token; true when one was given. */
  askReadToken(): Promise<boolean>;
}

export class DatasetLoader {
  loading = false;
  /** Why the last open failed, for the page and the tests; null when it did not. */
  error: string | null = null;
  /** When the last open started and its TileJSON arrived (performance.now() ms), and its first
   * and full-detail (converged) frames (ms after the start). */
  startedAt = 0;
  tilejsonAt = 0;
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
      const url = new URL(info.tilejsonUrl, location.href).href;
      const [tj, ranges] = await Promise.all([getTileJson(info.tilejsonUrl), getRanges(url)]);
      this.tilejsonAt = performance.now();
      this.timings.tilejson = this.tilejsonAt - this.startedAt;
      if (signal.cancelled) return;
      this.hooks.stream(info, tj, url, ranges);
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

  /** A frame was drawn (`converged`: the view is at full detail): record the open's first and full-detail frames. */
  frameDrawn(datasetName: string | undefined, converged: boolean): void {
    if (this.firstFrameMs === null) {
      this.firstFrameMs = performance.now() - this.startedAt;
      console.info(`heightcast: first frame of ${datasetName} after ${this.firstFrameMs.toFixed(0)} ms`);
    }
    if (converged && this.finalFrameMs === null) this.finalFrameMs = performance.now() - this.startedAt;
  }
}
