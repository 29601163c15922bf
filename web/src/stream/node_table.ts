/**
 * The node table and the page max chains that web/shaders/stream.fragment.glsl reads (pure; the
 * TypeScript twin of server/headless/stream_render.py `build_cut`, `leaf_max`, `max_chain`; a
 * vitest test holds both to the same numbers on a shared cut).
 *
 * Frame: the streaming frame of `quadtree.ts` (max-zoom texels, x east, y north, z up; heights in
 * frame units = metres × scale). GPU pages are `T × T` float32, row 0 = SOUTH, VOID_HEIGHT holes.
 *
 * The table: NODE_FIELDS RGBA32F texels a node (node i's field k is texel i·NODE_FIELDS + k,
 * NODE_ROW texels a row); node 0 is the root above the whole cut, an inner node has four child
 * slots in QUADRANTS order (SW, SE, NW, NE; an absent child a placeholder with a void bound):
 *
 *     field 0  rect x0, y0, x1, y1                     frame units (clipped to the window)
 *     field 1  bound, layer, first child, child count  bound: max surface height below the node
 *                                                      (VOID_HEIGHT: all void); layer: the page's
 *                                                      array layer, −1 for an inner node
 *     field 2  ox, oy, texel, z                        the tile's unclipped south-west corner
 *     field 3  j0, j1, q0, q1                          the cells that meet the rect (q from the south)
 *     field 4  layers of the W, E, S, N neighbours     same zoom, drawn; −1 none
 *     field 5  layers of the SW, SE, NW, NE neighbours
 *     field 6  bounds of the four child slots          inner nodes
 *     field 7  colour node, 0, 0, 0                    a drawn node's index in the colour node
 *                                                      table (`buildColourTable`); −1 for other
 *                                                      nodes and where the set has no colour
 *
 * Wrap (a tileable set; docs/streaming.md "Wrap"): neighbours across the window's edge where a
 * zoom's tiles fill the window (`neighbourKey`), and a bilinear sample whose point lies outside the
 * window comes from the same-zoom drawn node at its period copy (`seamSource`).
 */
import type { Surface } from "../settings";
import { nodeKey, nodeRect, texelSize, type Pyramid } from "./quadtree";

export const NODE_FIELDS = 8;
/** Texels a row of the node table texture (128 nodes). */
export const NODE_ROW = 1024;
/** The shaders' VOID_HEIGHT (_prelude.glsl). */
export const VOID = -1.0e30;
/** (dx, dy) of the child slots, XYZ child (2x + dx, 2y + dy): SW, SE, NW, NE. */
export const QUADRANTS: readonly [number, number][] = [
  [0, 1],
  [1, 1],
  [0, 0],
  [1, 0],
];
/** (dx, dq) of the neighbours in fields 4 and 5 (dq: rows north, tile y − dq). */
export const NEIGHBOURS: readonly [number, number][] = [
  [-1, 0],
  [1, 0],
  [0, -1],
  [0, 1],
  [-1, -1],
  [1, -1],
  [-1, 1],
  [1, 1],
];

/** A drawn node and the array layer its page sits in. */
export interface DrawnPage {
  z: number;
  x: number;
  y: number;
  layer: number;
}

export interface NodeTable {
  /** NODE_FIELDS × 4 floats per node, in table order. */
  data: Float32Array;
  /** Node keys in table order (index 0 the root). */
  nodes: string[];
  /** The root's bound: the largest surface height of the cut (frame units; VOID when all void). */
  top: number;
}

/** [ox, oy] frame units: the tile's unclipped south-west corner. */
export function nodeOrigin(p: Pyramid, z: number, x: number, y: number): [number, number] {
  const span = p.tileSize * texelSize(p, z);
  return [x * span - p.win.px0, p.win.height - ((y + 1) * span - p.win.py0)];
}

/** Whether zoom z's tiles fill the window exactly along x and along y (stream_render `wrap_axes`). */
export function wrapAxes(p: Pyramid, z: number): [boolean, boolean] {
  const span = p.tileSize * texelSize(p, z);
  const r = p.ranges[z - p.minzoom];
  const [ox, oy] = nodeOrigin(p, z, r.x0, r.y1);
  return [ox === 0 && (r.x1 - r.x0 + 1) * span === p.win.width, oy === 0 && (r.y1 - r.y0 + 1) * span === p.win.height];
}

/**
 * The same-zoom neighbour (dx east, dq north) of tile (z, x, y) as [z, x, y]; wrap: across the
 * window's edge the tile at the opposite edge, along an axis where zoom z's tiles fill the window
 * (stream_render `neighbour_key`).
 */
export function neighbourKey(p: Pyramid, z: number, x: number, y: number, dx: number, dq: number, wrap: boolean): string {
  let nx = x + dx;
  let ny = y - dq;
  if (wrap) {
    const [ax, ay] = wrapAxes(p, z);
    const r = p.ranges[z - p.minzoom];
    const mod = (a: number, n: number) => ((a % n) + n) % n;
    if (ax) nx = r.x0 + mod(nx - r.x0, r.x1 - r.x0 + 1);
    if (ay) ny = r.y0 + mod(ny - r.y0, r.y1 - r.y0 + 1);
  }
  return nodeKey(z, nx, ny);
}

/**
 * Wrap, bilinear: where sample (j, q) (q rows from the south) of node (z, x, y) comes from when its
 * point (the texel's centre) lies outside the window: [key, j', q'] of the same-zoom tile holding the
 * point's period copy; null inside the window, or where the window's side is not a multiple of the
 * texel along an axis the point is outside on (stream_render `seam_source`).
 */
export function seamSource(p: Pyramid, z: number, x: number, y: number, j: number, q: number): [string, number, number] | null {
  const t = texelSize(p, z);
  const [ox, oy] = nodeOrigin(p, z, x, y);
  const sx = ox + (j + 0.5) * t;
  const sy = oy + (q + 0.5) * t;
  const W = p.win.width;
  const H = p.win.height;
  const outx = !(sx >= 0 && sx < W);
  const outy = !(sy >= 0 && sy < H);
  if (!(outx || outy) || (outx && W % t !== 0) || (outy && H % t !== 0)) return null;
  const wx = sx - Math.floor(sx / W) * W;
  const wy = sy - Math.floor(sy / H) * H;
  const span = p.tileSize * t;
  const tx = Math.floor((wx + p.win.px0) / span);
  const ty = Math.floor((H - wy + p.win.py0) / span);
  const [mx, my] = nodeOrigin(p, z, tx, ty);
  return [nodeKey(z, tx, ty), Math.floor((wx - mx) / t), Math.floor((wy - my) / t)];
}

/**
 * Sample (j, q) of drawn node (z, x, y)'s grid (q rows from the south; stream_render `cut_sample`,
 * the shader's sampleAt): wrap (bilinear), a point outside the window the drawn same-zoom sample at
 * its period copy where there is one; else its own inside the page, beyond it the drawn same-zoom
 * neighbour's, else the nearest own one (clamped). pageOf(key): the drawn node's GPU page or undefined.
 */
export function cutSample(
  p: Pyramid,
  z: number,
  x: number,
  y: number,
  j: number,
  q: number,
  pageOf: (key: string) => Float32Array | undefined,
  surface: Surface,
  wrap: boolean,
): number {
  const T = p.tileSize;
  if (wrap && surface === "bilinear") {
    const src = seamSource(p, z, x, y, j, q);
    const pg = src ? pageOf(src[0]) : undefined;
    if (src && pg) return pg[src[2] * T + src[1]];
  }
  const own = pageOf(nodeKey(z, x, y))!;
  if (j >= 0 && j < T && q >= 0 && q < T) return own[q * T + j];
  const dx = j < 0 ? -1 : j >= T ? 1 : 0;
  const dq = q < 0 ? -1 : q >= T ? 1 : 0;
  const nb = pageOf(neighbourKey(p, z, x, y, dx, dq, wrap));
  if (nb) return nb[(q - dq * T) * T + (j - dx * T)];
  return own[Math.min(T - 1, Math.max(0, q)) * T + Math.min(T - 1, Math.max(0, j))];
}

/** The outer ring of a drawn node's cells (j0..j1 + 1 by q0..q1 + 1): the samples its border cells use. */
function ring(c: readonly [number, number, number, number], visit: (j: number, q: number) => void): void {
  const [j0, j1, q0, q1] = c;
  for (let q = q0; q <= q1 + 1; q++) {
    visit(j0, q);
    visit(j1 + 1, q);
  }
  for (let j = j0; j <= j1 + 1; j++) {
    visit(j, q0);
    visit(j, q1 + 1);
  }
}

/**
 * Wrap, bilinear: the samples of a drawn node's cell ring (0..T a side) that come from across the
 * seam, as [j, q, value] for `leafMax` (stream_render `leaf_max`'s wrap step); [] otherwise.
 */
export function seamSamples(
  p: Pyramid,
  z: number,
  x: number,
  y: number,
  pageOf: (key: string) => Float32Array | undefined,
  surface: Surface,
  wrap: boolean,
): [number, number, number][] {
  if (!wrap || surface !== "bilinear") return [];
  const T = p.tileSize;
  const out: [number, number, number][] = [];
  ring(nodeCells(p, z, x, y, "bilinear"), (j, q) => {
    if (j >= 0 && j <= T && q >= 0 && q <= T && seamSource(p, z, x, y, j, q))
      out.push([j, q, cutSample(p, z, x, y, j, q, pageOf, surface, true)]);
  });
  return out;
}

/** [j0, j1, q0, q1]: the cells of a drawn node that meet its rectangle (cast.ts `cells`). */
export function nodeCells(p: Pyramid, z: number, x: number, y: number, surface: Surface): [number, number, number, number] {
  const t = texelSize(p, z);
  let [ox, oy] = nodeOrigin(p, z, x, y);
  if (surface === "bilinear") {
    ox += t / 2;
    oy += t / 2;
  }
  const r = nodeRect(p, z, x, y);
  const T = p.tileSize;
  const lo = surface === "bilinear" ? -1 : 0;
  const c = (v: number) => Math.min(T - 1, Math.max(lo, v));
  return [c(Math.floor((r.x0 - ox) / t)), c(Math.ceil((r.x1 - ox) / t) - 1), c(Math.floor((r.y0 - oy) / t)), c(Math.ceil((r.y1 - oy) / t) - 1)];
}

/**
 * A page as the GPU holds it: `metres` (T × T, row 0 = north, NaN void, as decoded) × `scale`,
 * row 0 = south, VOID for holes (float32, as stream_render's `(h * scale).astype(float32)[::-1]`).
 */
export function gpuPage(metres: Float32Array, T: number, scale: number, out = new Float32Array(T * T)): Float32Array {
  for (let q = 0; q < T; q++) {
    const src = (T - 1 - q) * T;
    const dst = q * T;
    for (let j = 0; j < T; j++) {
      const h = metres[src + j];
      out[dst + j] = Number.isNaN(h) ? VOID : h * scale;
    }
  }
  return out;
}

/**
 * What level 1 of a page's max chain reduces (stream_render `leaf_max`): voxel, the samples
 * themselves; bilinear, the max of the four samples of each cell 0..T−1 (beyond the page the drawn
 * east / north / north-east neighbour's samples, else the page's own clamped ones). Arrays are GPU
 * pages (row 0 south, VOID holes); a neighbour is null when not drawn. seam (wrap): the samples
 * (j, q), 0..T a side, that come from across the seam (`seamSamples`), which replace the rule's.
 */
export function leafMax(
  page: Float32Array,
  T: number,
  surface: Surface,
  east: Float32Array | null,
  north: Float32Array | null,
  ne: Float32Array | null,
  seam: readonly [number, number, number][] = [],
): Float32Array {
  if (surface === "voxel") return page;
  const E = T + 1;
  const e = new Float32Array(E * E);
  for (let q = 0; q < T; q++) {
    e.set(page.subarray(q * T, q * T + T), q * E);
    e[q * E + T] = east ? east[q * T] : page[q * T + T - 1];
  }
  for (let j = 0; j < T; j++) e[T * E + j] = north ? north[j] : page[(T - 1) * T + j];
  e[T * E + T] = ne ? ne[0] : page[(T - 1) * T + T - 1];
  for (const [j, q, v] of seam) e[q * E + j] = v;
  const out = new Float32Array(T * T);
  for (let q = 0; q < T; q++)
    for (let j = 0; j < T; j++) {
      const a = q * E + j;
      out[q * T + j] = Math.max(e[a], e[a + E], e[a + 1], e[a + E + 1]);
    }
  return out;
}

/** Levels 1..log2(T) of a page from its leafMax: level k the max over 2^k × 2^k leaf values. */
export function maxChain(leaf: Float32Array, T: number): Float32Array[] {
  const out: Float32Array[] = [];
  let a = leaf;
  let s = T;
  while (s > 1) {
    const r = s >> 1;
    const b = new Float32Array(r * r);
    for (let q = 0; q < r; q++)
      for (let j = 0; j < r; j++) {
        const i = 2 * q * s + 2 * j;
        b[q * r + j] = Math.max(a[i], a[i + 1], a[i + s], a[i + s + 1]);
      }
    out.push(b);
    a = b;
    s = r;
  }
  return out;
}

/**
 * The node table of a drawn cut (stream_render `build_cut`'s table). drawn: nodes with their
 * layers, none an ancestor of another; page(key): the page in the GPU layout (row 0 south, VOID
 * holes) in page units, called once per node and build; `scale` (default 1) turns page units into
 * frame units for the bounds (so pages may be kept in metres: rounding is monotonic, so
 * fround(max h · scale) is the max of the scaled float32 samples). `blockCache` (optional, kept by
 * the caller across rebuilds of one surface) memoises each page's in-page block maximum.
 * colourNode(key): a drawn node's index in the colour node table (field 7; null: the set has no
 * colour, −1 throughout). Throws an Error naming the node for a node drawn twice or an ancestor of
 * another drawn node.
 */
export function buildNodeTable(
  p: Pyramid,
  drawn: readonly DrawnPage[],
  page: (key: string) => Float32Array,
  surface: Surface,
  blockCache?: Map<string, number>,
  scale = 1,
  wrap = false,
  colourNode: ((key: string) => number | undefined) | null = null,
): NodeTable {
  const T = p.tileSize;
  if (drawn.length === 0) throw new Error("the drawn cut is empty");
  const layerOf = new Map<string, number>();
  const pages = new Map<string, Float32Array>();
  for (const d of drawn) {
    const k = nodeKey(d.z, d.x, d.y);
    if (layerOf.has(k)) throw new Error(`node ${k} drawn twice`);
    layerOf.set(k, d.layer);
  }
  const pageOf = (k: string): Float32Array | undefined => {
    let pg = pages.get(k);
    if (pg === undefined && layerOf.has(k)) {
      pg = page(k);
      if (pg.length !== T * T) throw new Error(`page ${k} has ${pg.length} samples, not ${T * T}`);
      pages.set(k, pg);
    }
    return pg;
  };
  const isVoid = (v: number) => v <= -1e29;
  const W = p.win.width;
  const H = p.win.height;
  const bound = new Map<string, number>();
  const cells = new Map<string, [number, number, number, number]>();
  for (const d of drawn) {
    const k = nodeKey(d.z, d.x, d.y);
    const own = pageOf(k)!;
    const c = nodeCells(p, d.z, d.x, d.y, surface);
    cells.set(k, c);
    const [j0, j1, q0, q1] = c;
    const extra = surface === "bilinear" ? 1 : 0;
    const ck = `${k}:${surface}`;
    let b = blockCache?.get(ck);
    if (b === undefined) {
      b = -Infinity;
      for (let q = Math.max(q0, 0); q <= Math.min(q1 + extra, T - 1); q++)
        for (let j = Math.max(j0, 0); j <= Math.min(j1 + extra, T - 1); j++) {
          const v = own[q * T + j];
          if (!isVoid(v) && v > b) b = v;
        }
      blockCache?.set(ck, b);
    }
    if (surface === "bilinear") {
      // the samples beyond the page its border cells use (wrap: also those outside the window,
      // which come from across the seam)
      const t = texelSize(p, d.z);
      const [ox, oy] = nodeOrigin(p, d.z, d.x, d.y);
      ring(c, (j, q) => {
        const sx = ox + (j + 0.5) * t;
        const sy = oy + (q + 0.5) * t;
        const outside = !(sx >= 0 && sx < W && sy >= 0 && sy < H);
        if (j >= 0 && j < T && q >= 0 && q < T && !(wrap && outside)) return;
        const v = cutSample(p, d.z, d.x, d.y, j, q, pageOf, surface, wrap);
        if (!isVoid(v) && v > b!) b = v;
      });
    }
    bound.set(k, b * scale);
  }

  // ancestors up to one root (below minzoom too: plain XYZ tiles clipped to the window)
  const kids = new Map<string, string[]>();
  const all = new Map<string, [number, number, number]>(drawn.map((d) => [nodeKey(d.z, d.x, d.y), [d.z, d.x, d.y]]));
  const hasAncestorIn = (z: number, x: number, y: number) => {
    for (let k = 1; k <= z; k++) if (all.has(nodeKey(z - k, x >> k, y >> k))) return true;
    return false;
  };
  let tops: [number, number, number][];
  for (;;) {
    tops = [...all.values()].filter(([z, x, y]) => !hasAncestorIn(z, x, y));
    if (tops.length <= 1) break;
    const zmax = Math.max(...tops.map((n) => n[0]));
    for (const [z, x, y] of tops) {
      if (z !== zmax) continue;
      const par = nodeKey(z - 1, x >> 1, y >> 1);
      if (layerOf.has(par)) throw new Error(`drawn node ${par} is an ancestor of another drawn node`);
      if (!kids.has(par)) kids.set(par, []);
      kids.get(par)!.push(nodeKey(z, x, y));
      all.set(par, [z - 1, x >> 1, y >> 1]);
    }
  }
  for (const d of drawn)
    for (let k = 1; k <= d.z; k++) {
      const a = nodeKey(d.z - k, d.x >> k, d.y >> k);
      if (layerOf.has(a)) throw new Error(`drawn node ${a} is an ancestor of another drawn node`);
    }
  const root = tops[0];
  const subtree = (k: string): number => {
    const b = bound.get(k);
    if (b !== undefined) return b;
    const m = Math.max(...kids.get(k)!.map(subtree));
    bound.set(k, m);
    return m;
  };
  subtree(nodeKey(...root));

  // breadth first; an inner node's children fill four slots in QUADRANTS order
  const order: [number, number, number][] = [root];
  const first = new Map<string, number>();
  for (let i = 0; i < order.length; i++) {
    const [z, x, y] = order[i];
    const k = nodeKey(z, x, y);
    if (kids.has(k)) {
      first.set(k, order.length);
      for (const [dx, dy] of QUADRANTS) order.push([z + 1, 2 * x + dx, 2 * y + dy]);
    }
  }
  const data = new Float32Array(order.length * NODE_FIELDS * 4);
  const nodes: string[] = [];
  const voidOr = (v: number | undefined) => (v !== undefined && v > -Infinity ? v : VOID);
  order.forEach(([z, x, y], idx) => {
    const k = nodeKey(z, x, y);
    nodes.push(k);
    const o = idx * NODE_FIELDS * 4;
    const r = nodeRect(p, z, x, y);
    data.set([r.x0, r.y0, r.x1, r.y1], o);
    const inner = kids.has(k);
    data.set([voidOr(bound.get(k)), layerOf.get(k) ?? -1, first.get(k) ?? 0, inner ? 4 : 0], o + 4);
    const [ox, oy] = nodeOrigin(p, z, x, y);
    data.set([ox, oy, texelSize(p, z), z], o + 8);
    if (layerOf.has(k)) {
      data.set(cells.get(k)!, o + 12);
      const nb = NEIGHBOURS.map(([dx, dq]) => layerOf.get(neighbourKey(p, z, x, y, dx, dq, wrap)) ?? -1);
      data.set(nb, o + 16);
    }
    if (inner) data.set(QUADRANTS.map(([dx, dy]) => voidOr(bound.get(nodeKey(z + 1, 2 * x + dx, 2 * y + dy)))), o + 24);
    data[o + 28] = (layerOf.has(k) && colourNode ? colourNode(k) : undefined) ?? -1;
  });
  return { data, nodes, top: data[4] };
}

// ---- the colour node table (docs/imagery.md "GPU data") ----------------------------------------

/** RGBA32F texels a colour node (uColourNodes, unit 3). */
export const COLOUR_NODE_FIELDS = 4;
/** Texels a row of the colour node table texture. */
export const COLOUR_NODE_ROW = 1024;

export interface ColourTable {
  /** COLOUR_NODE_FIELDS × 4 floats per node, in table order. */
  data: Float32Array;
  /** Node keys in table order ("z/x/y"). */
  nodes: string[];
  /** Colour layer of each node (−1: none), in table order. */
  layers: number[];
}

/**
 * The colour node table of a drawn cut and its resident refinement tiles (the twin of
 * stream_render.py's colour node table):
 *
 *     field 0  ox, oy, texel, layer        the tile's unclipped south-west corner (frame units), its
 *                                          texel (2^(Zh − z) frame units), its colour layer (−1: none)
 *     field 1  first child, child count (0 or 4), z, 0
 *     field 2  colour layers of the W, E, S, N same-zoom neighbours (−1: none)
 *     field 3  colour layers of the SW, SE, NW, NE neighbours
 *
 * Nodes 0..D−1 are the drawn height nodes in `drawn`'s order, each with its page layer (node i is
 * drawn node i: the height table's field 7). Then, breadth first, the refinement slots: a node
 * with a colour layer and a resident child in `refined` ("z/x/y" → colour layer, zooms Zh + 1..Zc)
 * gets four contiguous child slots in QUADRANTS order; a slot whose tile is not resident or lies
 * outside the window has layer −1 and no children. Neighbours are the same-zoom nodes of the table
 * with a layer (never across a wrap set's seam: clamped there).
 */
export function buildColourTable(p: Pyramid, drawn: readonly DrawnPage[], refined: ReadonlyMap<string, number>): ColourTable {
  const order: { z: number; x: number; y: number; key: string; layer: number }[] = drawn.map((d) => ({ z: d.z, x: d.x, y: d.y, key: nodeKey(d.z, d.x, d.y), layer: d.layer }));
  const first: number[] = [];
  for (let i = 0; i < order.length; i++) {
    const n = order[i];
    first.push(0);
    if (n.layer < 0) continue;
    const kids = QUADRANTS.map(([dx, dy]) => {
      const [z, x, y] = [n.z + 1, 2 * n.x + dx, 2 * n.y + dy];
      const r = nodeRect(p, z, x, y);
      const key = nodeKey(z, x, y);
      const layer = r.x1 > r.x0 && r.y1 > r.y0 ? (refined.get(key) ?? -1) : -1;
      return { z, x, y, key, layer };
    });
    if (kids.every((c) => c.layer < 0)) continue;
    first[i] = order.length;
    order.push(...kids);
  }
  const layerOf = new Map<string, number>();
  for (const n of order) if (n.layer >= 0) layerOf.set(n.key, n.layer);
  const data = new Float32Array(order.length * COLOUR_NODE_FIELDS * 4);
  order.forEach((n, i) => {
    const o = i * COLOUR_NODE_FIELDS * 4;
    const [ox, oy] = nodeOrigin(p, n.z, n.x, n.y);
    data.set([ox, oy, texelSize(p, n.z), n.layer], o);
    data.set([first[i], first[i] ? 4 : 0, n.z, 0], o + 4);
    data.set(NEIGHBOURS.map(([dx, dq]) => (n.layer >= 0 ? layerOf.get(nodeKey(n.z, n.x + dx, n.y - dq)) : undefined) ?? -1), o + 8);
  });
  return { data, nodes: order.map((n) => n.key), layers: order.map((n) => n.layer) };
}
