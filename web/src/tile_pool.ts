/**
 * A small pool of tile workers (png.worker.ts): fetch + exact PNG decode in parallel, results in
 * request order of completion. The main thread only places bytes.
 */
import type { DecodedImage } from "./png";

export class TileError extends Error {
  constructor(
    message: string,
    readonly status: number,
  ) {
    super(message);
    this.name = "TileError";
  }
}

/** A decoded tile and the bytes its PNG took on the wire. */
export type FetchedImage = DecodedImage & { bytes: number };

interface Pending {
  resolve: (img: FetchedImage) => void;
  reject: (e: Error) => void;
}

export class TilePool {
  private workers: Worker[] = [];
  private pending = new Map<number, Pending>();
  private next = 0;
  private turn = 0;

  constructor(size = Math.max(2, Math.min(6, navigator.hardwareConcurrency || 2))) {
    for (let i = 0; i < size; i++) {
      const w = new Worker(new URL("./png.worker.ts", import.meta.url), { type: "module" });
      w.onmessage = (ev) => this.onMessage(ev.data);
      w.onerror = (ev) => {
        for (const p of this.pending.values()) p.reject(new Error(`tile worker failed: ${ev.message}`));
        this.pending.clear();
      };
      this.workers.push(w);
    }
  }

  private onMessage(m: { id: number; width?: number; height?: number; rgba?: Uint8Array; bytes?: number; error?: string; status?: number }): void {
    const p = this.pending.get(m.id);
    if (!p) return;
    this.pending.delete(m.id);
    if (m.error !== undefined) p.reject(new TileError(m.error, m.status ?? 0));
    else p.resolve({ width: m.width!, height: m.height!, rgba: m.rgba!, bytes: m.bytes ?? 0 });
  }

  /** Fetch and decode one PNG (absolute URL). */
  decode(url: string, headers: Record<string, string> = {}): Promise<FetchedImage> {
    const id = this.next++;
    const worker = this.workers[this.turn++ % this.workers.length];
    return new Promise((resolve, reject) => {
      this.pending.set(id, { resolve, reject });
      worker.postMessage({ id, url, headers });
    });
  }

  dispose(): void {
    for (const w of this.workers) w.terminate();
    this.workers = [];
  }
}
