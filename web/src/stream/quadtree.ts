/**
 * The tile pyramid as a sparse quadtree (pure geometry): which nodes (z, x, y) exist, and where
 * each one lies in the streaming frame.
 *
 * The streaming frame is the heightfield space of `camera.ts` for the data set laid out at its
 * **max zoom**: x = columns east from the west edge of the max-zoom texel window, y = rows north
 * from its south edge, z up, all in max-zoom texels (heights: metres / `metresPerTexel`). A node
 * at zoom z is the XYZ tile (z, x, y) (y from the north); its texels are 2^(maxzoom − z) frame
 * units wide. A node's rectangle is the tile's footprint clipped to the max-zoom window (the
 * data set's bounds snapped outward to max-zoom pixels), so the rectangles of one zoom's tiles
 * cover the window exactly once.
 */
import type { TileJson } from "../api";
import { groundMetresPerTexel, windowForBounds, type TexelWindow } from "../tiles";

/** An inclusive range of tile indices at one zoom (y from the north). */
export interface TileRange {
  x0: number;
  y0: number;
  x1: number;
  y1: number;
}

/** A rectangle in the streaming frame (frame units; x east, y north), x0 ≤ x1, y0 ≤ y1. */
export interface Rect {
  x0: number;
  x1: number;
  y0: number;
  y1: number;
}

export interface Pyramid {
  minzoom: number;
  maxzoom: number;
  /** Pixels per tile side (256 for heightcast sets). */
  tileSize: number;
  /** The max-zoom texel window: the streaming frame (width × height frame units). */
  win: TexelWindow;
  /** Whether the set has colour tiles (TileJSON `color_tiles`): pages carry a colour layer. */
  colour: boolean;
  /** Ground metres per frame unit at the window's central latitude (the height scale). */
  metresPerTexel: number;
  /** ranges[z − minzoom]: the tiles of zoom z that overlap the window. */
  ranges: TileRange[];
  /**
   * Zc: the colour tiles' max zoom, maxzoom..maxzoom + MAX_COLOUR_ZOOMS (TileJSON `color_maxzoom`,
   * docs/imagery.md; maxzoom where absent or where the set has no colour tiles). Colour tiles of
   * zooms maxzoom + 1..Zc refine the pages' colour (stream/imagery.ts).
   */
  colourMaxzoom: number;
}

/** Colour tiles reach at most maxzoom + 6 (docs/imagery.md "Tile set"). */
export const MAX_COLOUR_ZOOMS = 6;

/** What the pyramid needs of a TileJSON. */
export type PyramidSource = Pick<TileJson, "bounds" | "minzoom" | "maxzoom"> & { tileSize?: number; color_tiles?: string[]; color_maxzoom?: unknown };

/** The tiles of zoom z that overlap `bounds` (w, s, e, n degrees; `windowForBounds`'s window). */
export function tileRange(bounds: readonly number[], z: number, tileSize: number): TileRange {
  const w = windowForBounds(bounds, z, tileSize);
  return {
    x0: Math.floor(w.px0 / tileSize),
    y0: Math.floor(w.py0 / tileSize),
    x1: Math.floor((w.px0 + w.width - 1) / tileSize),
    y1: Math.floor((w.py0 + w.height - 1) / tileSize),
  };
}

/**
 * The pyramid of a TileJSON. Tile ranges come from `windowForBounds` at every zoom (the tiler's
 * own 1e-6-tile edge tolerance), so they are exactly the tiles the tiler writes for those bounds.
 * Throws an Error naming the offending value for bounds that are not [w, s, e, n] with w < e and
 * s < n, zooms that are not integers 0..30 with minzoom ≤ maxzoom, a tileSize that is not a
 * power of two, or a color_maxzoom that is not an integer maxzoom..maxzoom + MAX_COLOUR_ZOOMS.
 */
export function pyramidFromTileJson(tj: PyramidSource): Pyramid {
  const b = tj.bounds;
  if (!Array.isArray(b) || b.length !== 4 || !b.every(Number.isFinite) || !(b[0] < b[2] && b[1] < b[3]))
    throw new Error(`TileJSON bounds must be [west, south, east, north] degrees, got ${JSON.stringify(b)}`);
  const { minzoom, maxzoom } = tj;
  for (const [name, z] of [["minzoom", minzoom], ["maxzoom", maxzoom]] as const)
    if (!Number.isInteger(z) || z < 0 || z > 30) throw new Error(`TileJSON ${name} must be an integer 0..30, got ${z}`);
  if (minzoom > maxzoom) throw new Error(`TileJSON minzoom ${minzoom} is above maxzoom ${maxzoom}`);
  const tileSize = tj.tileSize ?? 256;
  if (!Number.isInteger(tileSize) || tileSize < 1 || (tileSize & (tileSize - 1)) !== 0)
    throw new Error(`TileJSON tileSize must be a power of two, got ${tileSize}`);
  const ranges: TileRange[] = [];
  for (let z = minzoom; z <= maxzoom; z++) ranges.push(tileRange(b, z, tileSize));
  const win = windowForBounds(b, maxzoom, tileSize);
  const colour = Array.isArray(tj.color_tiles) && tj.color_tiles.length > 0;
  const zc = tj.color_maxzoom ?? maxzoom;
  if (!(Number.isInteger(zc) && (zc as number) >= maxzoom && (zc as number) <= maxzoom + MAX_COLOUR_ZOOMS))
    throw new Error(`TileJSON color_maxzoom must be an integer ${maxzoom}..${maxzoom + MAX_COLOUR_ZOOMS} (maxzoom..maxzoom + ${MAX_COLOUR_ZOOMS}), got ${JSON.stringify(zc)}`);
  return { minzoom, maxzoom, tileSize, win, colour, metresPerTexel: groundMetresPerTexel(win), ranges, colourMaxzoom: colour ? (zc as number) : maxzoom };
}

/** "z/x/y": the key of a node (and of its page). */
export function nodeKey(z: number, x: number, y: number): string {
  return `${z}/${x}/${y}`;
}

export function parseKey(key: string): [number, number, number] {
  const p = key.split("/").map(Number);
  if (p.length !== 3 || !p.every(Number.isInteger)) throw new Error(`not a node key: ${JSON.stringify(key)}`);
  return [p[0], p[1], p[2]];
}

/** Whether tile (z, x, y) is part of the pyramid. */
export function exists(p: Pyramid, z: number, x: number, y: number): boolean {
  if (z < p.minzoom || z > p.maxzoom) return false;
  const r = p.ranges[z - p.minzoom];
  return x >= r.x0 && x <= r.x1 && y >= r.y0 && y <= r.y1;
}

/** The coarsest level's nodes (every tile of minzoom), row by row from the north. */
export function roots(p: Pyramid): [number, number, number][] {
  const r = p.ranges[0];
  const out: [number, number, number][] = [];
  for (let y = r.y0; y <= r.y1; y++) for (let x = r.x0; x <= r.x1; x++) out.push([p.minzoom, x, y]);
  return out;
}

/** The existing children of a node (none at maxzoom). */
export function children(p: Pyramid, z: number, x: number, y: number): [number, number, number][] {
  if (z >= p.maxzoom) return [];
  const out: [number, number, number][] = [];
  for (let dy = 0; dy < 2; dy++)
    for (let dx = 0; dx < 2; dx++) if (exists(p, z + 1, 2 * x + dx, 2 * y + dy)) out.push([z + 1, 2 * x + dx, 2 * y + dy]);
  return out;
}

/** The parent's key, or null for a node at minzoom. */
export function parentKey(p: Pyramid, z: number, x: number, y: number): string | null {
  return z > p.minzoom ? nodeKey(z - 1, x >> 1, y >> 1) : null;
}

/** Frame units per texel of zoom z: 2^(maxzoom − z). */
export function texelSize(p: Pyramid, z: number): number {
  return 2 ** (p.maxzoom - z);
}

/** The node's footprint in the frame, clipped to the window (may be empty: x0 = x1 or y0 = y1). */
export function nodeRect(p: Pyramid, z: number, x: number, y: number): Rect {
  const span = p.tileSize * texelSize(p, z); // frame units per tile side
  const w = p.win;
  const clampX = (v: number) => Math.min(w.width, Math.max(0, v));
  const clampY = (v: number) => Math.min(w.height, Math.max(0, v));
  const gx0 = x * span; // global max-zoom pixels, from the west / from the north
  const gy0 = y * span;
  return {
    x0: clampX(gx0 - w.px0),
    x1: clampX(gx0 + span - w.px0),
    y0: clampY(w.height - (gy0 + span - w.py0)),
    y1: clampY(w.height - (gy0 - w.py0)),
  };
}

/** Heights in metres → frame units (the max-zoom window's central-latitude ground scale). */
export function metresToFrame(p: Pyramid, metres: number): number {
  return metres / p.metresPerTexel;
}
