/**
 * Tile worker: fetch a PNG and decode it exactly (png.ts), off the main thread. Messages:
 * in `{ id, url }`, out `{ id, width, height, rgba, bytes }` (rgba transferred; bytes: the PNG's size
 * as downloaded) or `{ id, error, status }`.
 */
import { decodePng } from "./png";

interface Request {
  id: number;
  url: string;
  headers: Record<string, string>;
}

self.onmessage = async (ev: MessageEvent<Request>) => {
  const { id, url, headers } = ev.data;
  try {
    const res = await fetch(url, { headers });
    if (!res.ok) {
      const text = await res.text();
      postMessage({ id, error: `${url}: HTTP ${res.status} ${text.slice(0, 300)}`, status: res.status });
      return;
    }
    const png = new Uint8Array(await res.arrayBuffer());
    const img = await decodePng(png);
    (self as unknown as Worker).postMessage({ id, width: img.width, height: img.height, rgba: img.rgba, bytes: png.byteLength }, [img.rgba.buffer]);
  } catch (e) {
    postMessage({ id, error: `${url}: ${(e as Error).message}`, status: 0 });
  }
};
