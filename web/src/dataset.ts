/**
 * Opening a dataset: TileJSON → the zooms to load → every tile fetched and decoded exactly in the
 * workers → one height array (metres, NaN void, row 0 south) and one RGBA colour array.
 */
import { getToken, type TileJson } from "./api";
import { decodeTerrarium } from "./terrarium";
import { finiteRange } from "./raycast_cpu";
import { TileError, TilePool } from "./tile_pool";
import {
  chooseZoom,
  groundMetresPerTexel,
  overviewZoom,
  placeTile,
  placements,
  tileUrl,
  windowForBounds,
  type TexelWindow,
} from "./tiles";

/** The largest texture side the viewer asks for, even where the device allows more. */
export const MAX_TEXELS = 8192;

export interface Level {
  win: TexelWindow;
  heights: Float32Array;
  colour: Uint8Array | null;
  min: number;
  max: number;
  /** Ground metres per texel at the map's central latitude. */
  metresPerTexel: number;
  wrap: boolean;
}

/** The zooms to load: an overview (null when the fine zoom is already small) and the fine one. */
export function zoomPlan(tj: TileJson, maxTextureSize: number): { overview: number | null; fine: number } {
  const size = tj.tileSize ?? 256;
  const fine = chooseZoom(tj.bounds, tj.minzoom, tj.maxzoom, Math.min(MAX_TEXELS, maxTextureSize), size);
  const over = overviewZoom(tj.bounds, tj.minzoom, fine, 512, size);
  return { overview: over < fine ? over : null, fine };
}

/** Resolve a (possibly relative) template against the TileJSON's URL, after filling it. */
function resolveTile(template: string, base: string, z: number, x: number, y: number): string {
  return new URL(tileUrl(template, z, x, y), new URL(base, location.href)).href;
}

/**
 * Load every tile of `zoom`, reporting (done, total) as tiles arrive. At most `inFlight` tiles
 * are requested at once so memory stays bounded on big maps.
 */
export async function loadLevel(
  pool: TilePool,
  tj: TileJson,
  tilejsonUrl: string,
  zoom: number,
  onProgress: (done: number, total: number) => void,
  signal: { cancelled: boolean },
  inFlight = 24,
): Promise<Level> {
  const size = tj.tileSize ?? 256;
  const win = windowForBounds(tj.bounds, zoom, size);
  const heights = new Float32Array(win.width * win.height).fill(NaN);
  const colourTemplate = tj.color_tiles?.[0] ?? null;
  const colour = colourTemplate ? new Uint8Array(win.width * win.height * 4) : null;
  const list = placements(win);
  const jobs: (() => Promise<void>)[] = [];
  let done = 0;
  const total = list.length * (colour ? 2 : 1);
  // a tile the server does not have (404) is void; any other failure fails the load
  const token = getToken();
  const headers: Record<string, string> = token ? { Authorization: `Bearer ${token}` } : {}; // --private servers
  const fetchTile = async (url: string) => {
    try {
      return await pool.decode(url, headers);
    } catch (e) {
      if (e instanceof TileError && e.status === 404) return null;
      throw e;
    }
  };
  for (const p of list) {
    jobs.push(async () => {
      const img = await fetchTile(resolveTile(tj.tiles[0], tilejsonUrl, p.z, p.x, p.y));
      if (signal.cancelled) return;
      if (!img) return void onProgress(++done, total);
      placeTile(heights, win, decodeTerrarium(img.rgba), img.width, p, 1);
      onProgress(++done, total);
    });
    if (colour && colourTemplate) {
      jobs.push(async () => {
        const img = await fetchTile(resolveTile(colourTemplate, tilejsonUrl, p.z, p.x, p.y));
        if (signal.cancelled) return;
        if (!img) return void onProgress(++done, total);
        placeTile(colour, win, img.rgba, img.width, p, 4);
        onProgress(++done, total);
      });
    }
  }
  let next = 0;
  const runner = async () => {
    while (next < jobs.length && !signal.cancelled) await jobs[next++]();
  };
  await Promise.all(Array.from({ length: Math.min(inFlight, jobs.length) }, runner));
  const [min, max] = finiteRange(heights);
  return { win, heights, colour, min, max, metresPerTexel: groundMetresPerTexel(win), wrap: Boolean(tj.wrap) };
}
