/**
 * The catalogue: the server's dataset list in the picker, polled while thumbnails or ingests are
 * pending, and the read-token dialog of a `--private` server (one dialog however many reads
 * were refused at once).
 */
import { ApiError, getToken, listDatasets, OPEN_STATES, readAccess, setToken, type DatasetInfo } from "./api";
import { el } from "./dom";
import { showMessage, clearMessage } from "./messages";
import { askToken } from "./ui/token";
import { renderPicker } from "./ui/picker";

/** Catalogue polling while thumbnails or ingests are pending: interval and most polls in a row. */
const POLL_MS = 2000;
const POLL_LIMIT = 90;

/** What the picker shows of the catalogue: it is redrawn only when this changes. */
function pickerKey(list: DatasetInfo[]): string {
  return JSON.stringify(list.map((d) => [d.id, d.name, d.state, d.thumbnailUrl, d.bounds, d.posts, d.bytes, d.error]));
}

export interface CatalogueHooks {
  /** The user picked dataset `id` (or a retry after the server came back found one to open). */
  open(id: string): void;
  /** The dataset open now, if any (marked in the picker). */
  activeId(): string | null;
  /** A read failed and was reported (the page may now be idle). */
  failed(): void;
}

export class Catalogue {
  datasets: DatasetInfo[] = [];
  /** Why the catalogue cannot be read (shown in the picker and the message box); null when it can. */
  serverError: string | null = null;
  /** True while the token dialog is open for reading (a --private server). */
  askingReadToken = false;
  private tokenAsk: Promise<string | null> | null = null;
  private pickerShown = "";
  private pollTimer = 0;
  private polls = 0;

  constructor(private readonly hooks: CatalogueHooks) {}

  find(id: string): DatasetInfo | undefined {
    return this.datasets.find((d) => d.id === id);
  }

  /** The first dataset that can be opened. */
  firstOpenable(): DatasetInfo | undefined {
    return this.datasets.find((d) => OPEN_STATES.includes(d.state));
  }

  /** Read the catalogue again and redraw the picker if what it shows changed. */
  async refresh(): Promise<void> {
    try {
      this.datasets = await this.read();
      if (this.serverError) {
        this.serverError = null;
        clearMessage();
      }
    } catch (e) {
      this.serverError =
        e instanceof ApiError && e.status === 0
          ? `The heightcast server does not answer at ${location.origin}. Is \`heightcast serve\` running?`
          : `The catalogue could not be read: ${(e as Error).message}`;
      this.pickerShown = "";
      el("dataset-list").replaceChildren(Object.assign(document.createElement("li"), { className: "error", textContent: this.serverError }));
      showMessage(this.serverError, () => void this.refresh().then(() => {
        if (!this.serverError && !this.hooks.activeId()) {
          const first = this.firstOpenable();
          if (first) this.hooks.open(first.id);
        }
      }));
      this.hooks.failed();
      return;
    }
    const shown = pickerKey(this.datasets);
    if (shown !== this.pickerShown) {
      this.pickerShown = shown;
      this.drawPicker();
    }
    this.schedulePoll();
  }

  /** Draw the picker now, marking the active dataset. */
  drawPicker(): void {
    renderPicker(el("dataset-list"), this.datasets, this.hooks.activeId(), (d) => this.hooks.open(d.id));
  }

  /**
   * The catalogue, asking for the token when the server refuses the read (401: it runs with
   * `--private`) and asking again while the token given is refused; the user's cancel is an error.
   * With a token, a read ticket is fetched before the picker is drawn: it says whether the server
   * is private, and thumbnails' `<img>` need it there.
   */
  private async read(): Promise<DatasetInfo[]> {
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
  async askReadToken(): Promise<boolean> {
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
    this.pollTimer = window.setTimeout(() => void this.refresh(), POLL_MS);
  }
}
