/** The dataset picker: one row per catalogue entry (thumbnail, name, extent, size, state). */
import { OPEN_STATES, readAccess, type DatasetInfo } from "../api";

function fmtBytes(n: number): string {
  if (n < 1024) return `${n} B`;
  if (n < 1 << 20) return `${(n / 1024).toFixed(1)} KiB`;
  if (n < 1 << 30) return `${(n / (1 << 20)).toFixed(1)} MiB`;
  return `${(n / (1 << 30)).toFixed(2)} GiB`;
}

function fmtExtent(b: number[]): string {
  const lat = (v: number) => `${Math.abs(v).toFixed(3)}°${v >= -5e-4 ? "N" : "S"}`;
  const lon = (v: number) => `${Math.abs(v).toFixed(3)}°${v >= -5e-4 ? "E" : "W"}`;
  return `${lat(b[1])}–${lat(b[3])}, ${lon(b[0])}–${lon(b[2])}`;
}

export function renderPicker(
  list: HTMLElement,
  datasets: DatasetInfo[],
  activeId: string | null,
  onPick: (d: DatasetInfo) => void,
): void {
  list.replaceChildren();
  if (datasets.length === 0) {
    const li = document.createElement("li");
    li.className = "muted";
    li.textContent = "No datasets yet: upload a DEM below.";
    list.append(li);
    return;
  }
  for (const d of datasets) {
    const li = document.createElement("li");
    const usable = OPEN_STATES.includes(d.state);
    li.className = `dataset${d.id === activeId ? " active" : ""}${usable ? "" : " unavailable"}`;
    li.dataset.id = d.id;
    li.title = usable ? `Open ${d.name}` : d.error ?? d.state;
    if (usable && d.thumbnailUrl) {
      const img = document.createElement("img");
      img.alt = "";
      img.loading = "lazy";
      const url = d.thumbnailUrl;
      // an <img> sends no header: on a private server it carries a read ticket
      const none = () => img.replaceWith(Object.assign(document.createElement("div"), { className: "thumb-none" }));
      if (readAccess.isPrivate && !readAccess.ticketNow()) {
        // no live ticket at hand: a bare URL would certainly be refused (401)
        void readAccess.ticket().then((t) => (t ? (img.src = readAccess.withTicket(url, t)) : none()), none);
      } else {
        img.src = readAccess.withTicket(url);
      }
      let retried = false;
      img.addEventListener("error", () => {
        if (readAccess.isPrivate && !retried) {
          // the ticket may have expired before a lazy image loaded: once more with a fresh one
          retried = true;
          void readAccess.ticket().then((t) => (img.src = readAccess.withTicket(url, t)), () => undefined);
          return;
        }
        // a missing thumbnail is not an error worth a broken image
        none();
      });
      li.append(img);
    } else {
      li.append(Object.assign(document.createElement("div"), { className: "thumb-none" }));
    }
    const text = document.createElement("div");
    const name = Object.assign(document.createElement("div"), { className: "ds-name", textContent: d.name });
    const meta = document.createElement("div");
    meta.className = "ds-meta";
    const parts: string[] = [];
    if (d.bounds) parts.push(fmtExtent(d.bounds));
    if (d.posts) parts.push(`${d.posts[0]}×${d.posts[1]} posts`);
    if (d.bytes) parts.push(fmtBytes(d.bytes));
    meta.textContent = parts.join(" · ");
    const state = Object.assign(document.createElement("span"), { className: `state ${d.state}`, textContent: d.state });
    text.append(name, meta, state);
    if (d.error) text.append(Object.assign(document.createElement("div"), { className: "ds-meta error", textContent: d.error }));
    li.append(text);
    if (usable) li.addEventListener("click", () => onPick(d));
    list.append(li);
  }
}
