/**
 * The server's HTTP API as the viewer uses it (paths from issue 5): the catalogue, TileJSON, the
 * upload (XHR for its progress events) and job progress (Server-Sent Events, falling back to
 * polling). Errors carry the server's own words.
 */

export interface DatasetInfo {
  id: string;
  name: string;
  /** "published", "queued", "running", "failed", ... as the server says. */
  state: string;
  thumbnailUrl: string | null;
  tilejsonUrl: string;
  /** [west, south, east, north] WGS84 degrees, when known. */
  bounds: number[] | null;
  /** Source size in bytes, when known. */
  bytes: number | null;
  /** The raster size in posts (cols × rows), when the metadata gives it. */
  posts: [number, number] | null;
  /** The set's lowest and highest height (metres, metadata's min/max), when the metadata gives them. */
  heightRange: [number, number] | null;
  error: string | null;
  raw: Record<string, unknown>;
}

export interface TileJson {
  tiles: string[];
  color_tiles?: string[];
  bounds: number[];
  minzoom: number;
  maxzoom: number;
  tileSize?: number;
  wrap?: boolean;
  name?: string;
  [key: string]: unknown;
}

export interface JobStatus {
  id: string;
  state: string;
  progress: number;
  message: string;
  error: string | null;
  datasetId: string | null;
}

/** An HTTP failure with the server's message (FastAPI's `detail`, or the body text). */
export class ApiError extends Error {
  constructor(
    message: string,
    readonly status: number,
  ) {
    super(message);
    this.name = "ApiError";
  }
}

/** The server's wording of an error response body. */
export function serverMessage(status: number, body: string): string {
  try {
    const j = JSON.parse(body) as { detail?: unknown; error?: unknown; message?: unknown };
    const d = j.detail ?? j.error ?? j.message;
    if (typeof d === "string") return d;
    if (Array.isArray(d)) return d.map((x) => (x && typeof x === "object" && "msg" in x ? String(x.msg) : JSON.stringify(x))).join("; ");
    if (d !== undefined) return JSON.stringify(d);
  } catch {
    /* not JSON: the text itself */
  }
  const text = body.trim();
  return text.length > 0 ? text.slice(0, 500) : `HTTP ${status}`;
}

/** GET a JSON document (with the read credentials); ApiError with the server's message on failure. */
export async function getJson<T>(url: string, signal?: AbortSignal): Promise<T> {
  let res: Response;
  try {
    res = await fetch(url, { signal, headers: authHeaders() });
  } catch (e) {
    if ((e as Error).name === "AbortError") throw e;
    throw new ApiError(`the server does not answer (${url}): ${(e as Error).message}`, 0);
  }
  const text = await res.text();
  if (!res.ok) throw new ApiError(serverMessage(res.status, text), res.status);
  return JSON.parse(text) as T;
}

const TOKEN_KEY = "heightcast.token";

export function getToken(): string | null {
  try {
    return sessionStorage.getItem(TOKEN_KEY);
  } catch {
    return null;
  }
}

export function setToken(token: string | null): void {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage disabled: the token lives only as long as this call */
  }
}

export function authHeaders(): Record<string, string> {
  const t = getToken();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

/** A read ticket as `GET /api/read-ticket` gives it (server/routes/tickets.py). */
export interface ReadTicket {
  ticket: string;
  /** Unix seconds. */
  expires: number;
  ttl_s: number;
  /** The query parameter GET requests carry it in ("ticket"). */
  param: string;
  /** The server runs with `--private` (reads need the token or a ticket). */
  private: boolean;
}

/** A ticket is renewed this many seconds before it expires (and never used closer to it). */
export const TICKET_MARGIN_S = 60;

/**
 * Read access to a `--private` server for what cannot send the bearer header: the job events'
 * EventSource and thumbnails' `<img>` carry `?ticket=` (tile and JSON fetches send the header).
 * Tickets come from `GET /api/read-ticket` with the token, are cached until TICKET_MARGIN_S before
 * their expiry, and renewed by a timer while the server is known to be private.
 */
class ReadAccess {
  private current: ReadTicket | null = null;
  private tokenOfCurrent: string | null = null;
  private inflight: Promise<ReadTicket | null> | null = null;
  private timer: ReturnType<typeof setTimeout> | null = null;
  /** True once the server said it is private (a 401 on a read, or the ticket's `private`). */
  isPrivate = false;
  /** Called with each new ticket (the picker re-points thumbnails that have not loaded). */
  onRenew: ((t: ReadTicket) => void) | null = null;

  /** A live ticket, fetched when none is cached; null without a token or on a public server. */
  async ticket(now = Date.now() / 1000): Promise<ReadTicket | null> {
    const token = getToken();
    if (!token) return null;
    const c = this.current;
    if (c && this.tokenOfCurrent === token && c.expires - now > TICKET_MARGIN_S) return c;
    if (!this.inflight) this.inflight = this.fetchTicket(token).finally(() => (this.inflight = null));
    return this.inflight;
  }

  /** The cached ticket when still usable (synchronous, for `<img src>`). */
  ticketNow(now = Date.now() / 1000): ReadTicket | null {
    const c = this.current;
    return c && this.tokenOfCurrent === getToken() && c.expires - now > TICKET_MARGIN_S ? c : null;
  }

  /** `url` with the live ticket when the server is private, else `url` unchanged. */
  withTicket(url: string, t: ReadTicket | null = this.ticketNow()): string {
    return this.isPrivate && t ? withQuery(url, t.param, t.ticket) : url;
  }

  /** Forget the ticket (the token changed or was refused). */
  reset(): void {
    this.current = null;
    this.tokenOfCurrent = null;
    if (this.timer) clearTimeout(this.timer);
    this.timer = null;
  }

  /** Fetch the next ticket now; on failure (the server is away) try again in 20 s. */
  private renew(): void {
    this.ticket(Infinity).catch(() => {
      this.timer = setTimeout(() => this.renew(), 20000);
    });
  }

  private async fetchTicket(token: string): Promise<ReadTicket | null> {
    const t = await getJson<ReadTicket>("/api/read-ticket");
    if (getToken() !== token) return null;
    this.current = t;
    this.tokenOfCurrent = token;
    this.isPrivate = Boolean(t.private);
    if (this.timer) clearTimeout(this.timer);
    this.timer = null;
    if (this.isPrivate) {
      // renew ahead of the margin so ticketNow() always has one while the page is open
      const inS = Math.max(5, t.expires - Date.now() / 1000 - TICKET_MARGIN_S - 5);
      this.timer = setTimeout(() => this.renew(), inS * 1000);
    }
    this.onRenew?.(t);
    return t;
  }
}

/** The page's one read-access state. */
export const readAccess = new ReadAccess();

/** `url` (absolute or path) with `name=value` added to its query. */
export function withQuery(url: string, name: string, value: string): string {
  const hash = url.indexOf("#");
  const base = hash >= 0 ? url.slice(0, hash) : url;
  const frag = hash >= 0 ? url.slice(hash) : "";
  const sep = base.includes("?") ? "&" : "?";
  return `${base}${sep}${encodeURIComponent(name)}=${encodeURIComponent(value)}${frag}`;
}

function str(x: unknown): string | null {
  return typeof x === "string" && x.length > 0 ? x : null;
}

function num(x: unknown): number | null {
  return typeof x === "number" && Number.isFinite(x) ? x : null;
}

/** [min, max] when both are finite numbers with min <= max, else null. */
function heightRangeOf(min: unknown, max: unknown): [number, number] | null {
  const lo = num(min), hi = num(max);
  return lo !== null && hi !== null && lo <= hi ? [lo, hi] : null;
}

/** States in which a dataset's tiles can be read. */
export const OPEN_STATES = ["ready", "published"];

/** Normalise one catalogue entry (tolerant of the optional fields). */
export function toDatasetInfo(raw: Record<string, unknown>): DatasetInfo {
  const id = String(raw.id);
  const meta = (raw.metadata && typeof raw.metadata === "object" ? raw.metadata : raw) as Record<string, unknown>;
  const bounds = (Array.isArray(raw.bounds) ? raw.bounds : Array.isArray(meta.bounds) ? meta.bounds : null) as number[] | null;
  // shape: [rows, cols], or a list of them (one per input grid)
  let shape = (raw.shape ?? meta.shape) as unknown;
  if (Array.isArray(shape) && Array.isArray(shape[0])) shape = shape[0];
  let posts: [number, number] | null = null;
  if (Array.isArray(shape) && shape.length >= 2) posts = [Number(shape[1]), Number(shape[0])];
  const source = (raw.source && typeof raw.source === "object" ? raw.source : {}) as Record<string, unknown>;
  return {
    id,
    name: str(raw.name) ?? id,
    state: str(raw.state) ?? "unknown",
    // only a URL the server gives: a guessed one may 404 (and log an error) while it renders
    thumbnailUrl: str(raw.thumbnail_url),
    tilejsonUrl: str(raw.tilejson_url) ?? `/api/datasets/${id}/tilejson.json`,
    bounds: bounds && bounds.length === 4 ? bounds.map(Number) : null,
    bytes: num(source.bytes) ?? num(raw.source_bytes) ?? num(raw.bytes),
    posts,
    heightRange: heightRangeOf(raw.min ?? meta.min, raw.max ?? meta.max),
    error: str(raw.error),
    raw,
  };
}

export async function listDatasets(signal?: AbortSignal): Promise<DatasetInfo[]> {
  const body = await getJson<unknown>("/api/datasets", signal);
  const list = Array.isArray(body) ? body : ((body as { datasets?: unknown[] }).datasets ?? []);
  return (list as Record<string, unknown>[]).map(toDatasetInfo);
}

export async function getDataset(id: string, signal?: AbortSignal): Promise<DatasetInfo> {
  return toDatasetInfo(await getJson<Record<string, unknown>>(`/api/datasets/${encodeURIComponent(id)}`, signal));
}

export async function getTileJson(url: string, signal?: AbortSignal): Promise<TileJson> {
  const tj = await getJson<TileJson>(url, signal);
  if (!Array.isArray(tj.tiles) || tj.tiles.length === 0 || !Array.isArray(tj.bounds)) {
    throw new ApiError(`the TileJSON at ${url} has no tiles or bounds`, 200);
  }
  return tj;
}

export function toJobStatus(raw: Record<string, unknown>): JobStatus {
  return {
    id: String(raw.id ?? raw.job_id ?? ""),
    state: str(raw.state) ?? "unknown",
    progress: num(raw.progress) ?? 0,
    message: str(raw.message) ?? "",
    error: str(raw.error),
    datasetId: str(raw.dataset_id),
  };
}

export interface UploadAccepted {
  datasetId: string;
  jobUrl: string;
  jobId: string;
}

/**
 * Upload a file as the raw body (`?filename=`), reporting the bytes sent.
 * Rejects with an ApiError in the server's words (401 when the token is wrong or missing).
 */
export function uploadFile(file: File, onProgress: (sent: number, total: number) => void): Promise<UploadAccepted> {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    const q = new URLSearchParams({ filename: file.name, name: file.name.replace(/\.[^.]*$/, "") });
    xhr.open("POST", `/api/datasets?${q}`);
    xhr.setRequestHeader("Content-Type", "application/octet-stream");
    const token = getToken();
    if (token) xhr.setRequestHeader("Authorization", `Bearer ${token}`);
    xhr.upload.onprogress = (e) => onProgress(e.loaded, e.lengthComputable ? e.total : file.size);
    xhr.onerror = () => reject(new ApiError("the upload failed: the server does not answer", 0));
    xhr.onload = () => {
      if (xhr.status < 200 || xhr.status >= 300) {
        reject(new ApiError(serverMessage(xhr.status, xhr.responseText), xhr.status));
        return;
      }
      try {
        const j = JSON.parse(xhr.responseText) as Record<string, unknown>;
        const datasetId = String(j.dataset_id ?? j.id ?? "");
        const jobId = String(j.job_id ?? (j.job as Record<string, unknown> | undefined)?.id ?? "");
        const jobUrl = str(j.job_url) ?? (jobId ? `/api/jobs/${jobId}` : "");
        if (!datasetId || !jobUrl) throw new Error(`no dataset id or job URL in ${xhr.responseText.slice(0, 200)}`);
        resolve({ datasetId, jobUrl, jobId: jobId || jobUrl.split("/").pop()! });
      } catch (e) {
        reject(new ApiError(`the server's answer to the upload is unreadable: ${(e as Error).message}`, xhr.status));
      }
    };
    xhr.send(file);
  });
}

/** Which transport delivered job statuses (counts, for the test hook): Server-Sent Events or polling. */
export const jobTransport = { sse: 0, poll: 0 };

/**
 * Follow a job to its end: SSE from `${jobUrl}/events`, falling back to polling `jobUrl` when the
 * stream breaks. On a private server the stream carries a read ticket (`?ticket=`: an EventSource
 * sends no headers); polling sends the bearer header. Resolves with the final status (state "done"
 * or "failed").
 */
export function followJob(jobUrl: string, onStatus: (s: JobStatus) => void): Promise<JobStatus> {
  return new Promise((resolve) => {
    let finished = false;
    const finish = (s: JobStatus) => {
      if (finished) return;
      finished = true;
      resolve(s);
    };
    const handle = (raw: Record<string, unknown>, via: "sse" | "poll") => {
      const s = toJobStatus(raw);
      jobTransport[via]++;
      onStatus(s);
      if (s.state === "done" || s.state === "failed") finish(s);
      return s;
    };
    const poll = async () => {
      while (!finished) {
        try {
          handle(await getJson<Record<string, unknown>>(jobUrl), "poll");
        } catch (e) {
          if (e instanceof ApiError && e.status === 404) {
            finish({ id: "", state: "failed", progress: 0, message: "", error: e.message, datasetId: null });
          }
        }
        if (!finished) await new Promise((r) => setTimeout(r, 500));
      }
    };
    if (typeof EventSource === "undefined") {
      void poll();
      return;
    }
    const stream = (url: string) => {
      const es = new EventSource(url);
      const onMessage = (ev: MessageEvent) => {
        try {
          handle(JSON.parse(ev.data) as Record<string, unknown>, "sse");
        } catch {
          /* a keep-alive or a non-JSON line */
        }
        if (finished) es.close();
      };
      es.onmessage = onMessage;
      for (const name of ["progress", "status", "job", "done", "failed", "state"]) es.addEventListener(name, onMessage as EventListener);
      es.onerror = () => {
        es.close();
        if (!finished) void poll();
      };
    };
    const open = async () => {
      let t: ReadTicket | null = null;
      if (getToken()) {
        try {
          t = await readAccess.ticket();
        } catch {
          /* no ticket: a private server refuses the stream and the poll (bearer header) takes over */
        }
      }
      if (!finished) stream(readAccess.withTicket(`${jobUrl}/events`, t));
    };
    void open();
  });
}
