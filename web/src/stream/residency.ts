/**
 * Residency: which quadtree pages the view needs, in what order to fetch them, which to evict to
 * stay inside a fixed GPU budget, and which resident pages to draw (pure; no GL, no fetch).
 *
 * Frames and units: the streaming frame of `quadtree.ts` (max-zoom texels, x east, y north, z up;
 * heights in the same units); pixels of the drawing buffer; budgets in MiB (`budget.ts`).
 *
 * Per `update(camera)`:
 * 1. **Wanted tree.** From the minzoom roots, a node is kept if its box (its rectangle × a height
 *    range that bounds it and every descendant: the one given by `landed`/`setSubtreeRange` for
 *    it or its nearest ancestor, else the data set's) meets the frustum (`boxVisible`, conservative). A kept node is refined into
 *    its existing, kept children iff z < maxzoom and its projected texel size
 *    t · f / d > sse (t = 2^(maxzoom − z), d = eye to the box's closest point; `view.ts`). The
 *    leaves are the **wanted** cut; every node of the tree is **needed** (the ancestors are what
 *    is drawn while the leaves stream).
 * 2. **Order.** Needed nodes by zoom (coarsest first), then screen area (largest first), then
 *    distance (nearest first), then key.
 * 3. **Drawn cut.** Resident nodes covering the visible part of the tree exactly once: below a
 *    refined node its children's cuts if every kept child is covered, else the node itself if
 *    resident (so a parent is drawn until all its children have landed, never a hole); at a
 *    wanted leaf the leaf, else resident descendants that cover it completely (zooming out
 *    keeps the finer pages until the coarser one lands).
 * 4. **Budget.** capacity = ⌊budget / bytesPerPage⌋ pages; resident + pending never exceed it.
 *    The target is the longest prefix of the needed order that fits together with the drawn
 *    cut, the pending pages and the pinned roots, less the refined nodes already drawn finer
 *    (their children's cuts cover them: such a parent is evictable, last among the LRU, and not
 *    fetched again; a small budget then holds the finest cut, not its ancestors). Requests are
 *    the target's pages neither
 *    resident nor pending (in order, at most `maxRequests`); each is issued only when a page is
 *    free or one can be evicted: least recently needed first (then finer first), never a drawn,
 *    target, pending or root page. An issued request is pending until `landed` or `failed`.
 *    The caller frees the evicted pages at once and uploads landed ones later.
 */
import { bytesPerPage, DEFAULT_BUDGET_MB, MIB } from "./budget";
import {
  children,
  nodeKey,
  nodeRect,
  parentKey,
  parseKey,
  roots,
  texelSize,
  type Pyramid,
  type Rect,
} from "./quadtree";
import { clipAreaPx, clipCorners, clipVisible, closestDistance, projectedTexelPx, type Box3, type StreamCamera } from "./view";

const corners = new Float64Array(32); // scratch: one node's clip-space corners

export const DEFAULT_SSE_PX = 1;

export interface NodeInfo {
  key: string;
  z: number;
  x: number;
  y: number;
  /** Footprint in the frame, clipped to the window. */
  rect: Rect;
  /** The height range the node was culled with (frame units). */
  zRange: [number, number];
  /** Eye to the box's closest point, frame units (0 inside; for orthographic, still Euclidean). */
  distance: number;
  /** Projected texel size, pixels (`projectedTexelPx`). */
  texelPx: number;
  /** Pixels of the box's screen rectangle. */
  areaPx: number;
  /** A leaf of the wanted tree (not refined). False for a node found below a wanted leaf. */
  leaf: boolean;
}

export interface ResidencyOptions {
  /** The data set's height range in frame units: bounds every post at every zoom. */
  heightRange: [number, number];
  /** GPU budget, MiB (default 192). */
  budgetMB?: number;
  /** Screen-space error, pixels per texel (default 1). */
  sse?: number;
  /** GPU bytes per page (default bytesPerPage(tileSize), without the colour layer for a set without colour tiles). */
  pageBytes?: number;
  /** Requests issued per update at most (default: no limit). */
  maxRequests?: number;
}

export interface ResidencyUpdate {
  /** The wanted cut's leaves, in request order. */
  wanted: NodeInfo[];
  /** Nodes of the wanted tree (leaves and their ancestors). */
  needed: number;
  /** Requests issued by this update, in order; now pending. */
  queue: NodeInfo[];
  /** Keys of resident pages to free now (they are no longer resident). */
  evict: string[];
  /** The resident nodes to draw: cover the visible tree exactly once (less where `holes`). */
  drawn: NodeInfo[];
  /** The drawn cut is the wanted cut: the view has converged. */
  complete: boolean;
  /** Some visible area has no resident node at all (only before its coarse pages land). */
  holes: boolean;
  residentBytes: number;
  pendingBytes: number;
  budgetBytes: number;
}

/** Request order: coarsest first, then larger screen area, then nearer, then key. */
export function requestOrder(a: NodeInfo, b: NodeInfo): number {
  return a.z - b.z || b.areaPx - a.areaPx || a.distance - b.distance || a.y - b.y || a.x - b.x;
}

export class Residency {
  readonly pyramid: Pyramid;
  readonly pageBytes: number;
  readonly budgetBytes: number;
  /** Pages the budget holds. */
  readonly capacity: number;
  readonly heightRange: [number, number];
  sse: number;
  maxRequests: number;
  private readonly resident = new Map<string, number>(); // key -> update number when last needed
  private readonly pending = new Set<string>();
  private readonly ranges = new Map<string, [number, number]>();
  private readonly rootKeys: Set<string>;
  private stamp = 0;

  constructor(pyramid: Pyramid, opts: ResidencyOptions) {
    this.pyramid = pyramid;
    const [lo, hi] = opts.heightRange;
    if (!(Number.isFinite(lo) && Number.isFinite(hi) && lo <= hi)) throw new Error(`height range must be finite [lo, hi], got [${lo}, ${hi}]`);
    this.heightRange = [lo, hi];
    this.pageBytes = opts.pageBytes ?? bytesPerPage(pyramid.tileSize, { colour: pyramid.colour });
    if (!(this.pageBytes > 0)) throw new Error(`page bytes must be positive, got ${this.pageBytes}`);
    const mb = opts.budgetMB ?? DEFAULT_BUDGET_MB;
    if (!(Number.isFinite(mb) && mb > 0)) throw new Error(`budget must be a positive number of MiB, got ${mb}`);
    this.budgetBytes = mb * MIB;
    this.capacity = Math.floor(this.budgetBytes / this.pageBytes);
    this.rootKeys = new Set(roots(pyramid).map(([z, x, y]) => nodeKey(z, x, y)));
    if (this.capacity < this.rootKeys.size)
      throw new Error(`budget ${mb} MiB holds ${this.capacity} pages; the set's coarsest level needs ${this.rootKeys.size}`);
    this.sse = checkSse(opts.sse ?? DEFAULT_SSE_PX);
    this.maxRequests = opts.maxRequests ?? Infinity;
  }

  isResident(key: string): boolean {
    return this.resident.has(key);
  }

  isPending(key: string): boolean {
    return this.pending.has(key);
  }

  residentKeys(): string[] {
    return [...this.resident.keys()];
  }

  pendingKeys(): string[] {
    return [...this.pending];
  }

  get residentBytes(): number {
    return this.resident.size * this.pageBytes;
  }

  /**
   * A pending page is resident (uploaded). `subtreeRange` (frame units), when known, bounds the
   * node's heights and every descendant's: later updates cull the node's subtree with it. (A
   * page's own samples do not qualify: 2×2 averaging lowers maxima.)
   */
  landed(key: string, subtreeRange?: [number, number]): void {
    if (!this.pending.delete(key)) throw new Error(`page ${key} landed but was not requested`);
    this.resident.set(key, this.stamp);
    if (subtreeRange) this.setSubtreeRange(key, subtreeRange);
  }

  /** A pending request failed: forget it (a later update asks again). */
  failed(key: string): void {
    if (!this.pending.delete(key)) throw new Error(`page ${key} failed but was not requested`);
  }

  /** Bound the heights of a node and all its descendants (frame units). */
  setSubtreeRange(key: string, range: [number, number]): void {
    const [lo, hi] = range;
    if (!(lo <= hi)) throw new Error(`subtree range of ${key} must be [lo, hi], got [${lo}, ${hi}]`);
    this.ranges.set(key, [lo, hi]); // a copy: scaleHeights changes it in place
  }

  /**
   * Multiply every height bound (the set's range and the subtree ranges) by `factor` > 0: the
   * frame's height scale changed (a new vertical exaggeration); the resident set is kept.
   */
  scaleHeights(factor: number): void {
    if (!(Number.isFinite(factor) && factor > 0)) throw new Error(`height factor must be a positive number, got ${factor}`);
    this.heightRange[0] *= factor;
    this.heightRange[1] *= factor;
    for (const r of this.ranges.values()) {
      r[0] *= factor;
      r[1] *= factor;
    }
  }

  update(cam: StreamCamera, opts: { sse?: number; maxRequests?: number } = {}): ResidencyUpdate {
    const sse = checkSse(opts.sse ?? this.sse);
    const maxRequests = opts.maxRequests ?? this.maxRequests;
    const stamp = ++this.stamp;
    const p = this.pyramid;
    const nodes = new Map<string, NodeInfo>();
    const kidsOf = new Map<string, string[]>();

    // a node's height bound: its own subtree range, else its nearest ancestor's, else the set's
    const info = (z: number, x: number, y: number, leaf: boolean, inherited: [number, number]): NodeInfo | null => {
      const rect = nodeRect(p, z, x, y);
      if (!(rect.x1 > rect.x0 && rect.y1 > rect.y0)) return null;
      const key = nodeKey(z, x, y);
      const zRange = this.ranges.get(key) ?? inherited;
      const box: Box3 = { ...rect, z0: zRange[0], z1: zRange[1] };
      const clip = clipCorners(cam.viewProj, box, corners);
      if (!clipVisible(clip)) return null;
      const distance = closestDistance(cam.eye, box);
      const texelPx = projectedTexelPx(cam, texelSize(p, z), distance);
      return { key, z, x, y, rect, zRange, distance, texelPx, areaPx: clipAreaPx(cam, clip), leaf };
    };
    const visit = (z: number, x: number, y: number, inherited: [number, number]): NodeInfo | null => {
      const n = info(z, x, y, true, inherited);
      if (!n) return null;
      nodes.set(n.key, n);
      if (z < p.maxzoom && n.texelPx > sse) {
        const kids = children(p, z, x, y)
          .map(([cz, cx, cy]) => visit(cz, cx, cy, n.zRange))
          .filter((c): c is NodeInfo => c !== null);
        if (kids.length > 0) {
          n.leaf = false;
          kidsOf.set(n.key, kids.map((c) => c.key));
        }
      }
      return n;
    };
    const top = roots(p)
      .map(([z, x, y]) => visit(z, x, y, this.heightRange))
      .filter((n): n is NodeInfo => n !== null);

    const needed = [...nodes.values()].sort(requestOrder);
    for (const n of needed) if (this.resident.has(n.key)) this.resident.set(n.key, stamp);

    // the drawn cut
    const below = new Set<string>(); // strict ancestors of resident pages
    for (const k of this.resident.keys()) {
      let [z, x, y] = parseKey(k);
      for (let a = parentKey(p, z, x, y); a !== null && !below.has(a); a = parentKey(p, z, x, y)) {
        below.add(a);
        [z, x, y] = [z - 1, x >> 1, y >> 1];
      }
    }
    const coverBelow = (n: NodeInfo): NodeInfo[] | null => {
      const kids = children(p, n.z, n.x, n.y)
        .map(([z, x, y]) => info(z, x, y, false, n.zRange))
        .filter((c): c is NodeInfo => c !== null);
      if (kids.length === 0) return null;
      const out: NodeInfo[] = [];
      for (const c of kids) {
        if (this.resident.has(c.key)) out.push(c);
        else if (below.has(c.key)) {
          const r = coverBelow(c);
          if (!r) return null;
          out.push(...r);
        } else return null;
      }
      return out;
    };
    const replaced = new Set<string>(); // refined nodes whose children's cuts cover them
    const cover = (n: NodeInfo): { cut: NodeInfo[]; complete: boolean } => {
      const kids = kidsOf.get(n.key);
      if (!kids) {
        if (this.resident.has(n.key)) return { cut: [n], complete: true };
        const r = below.has(n.key) ? coverBelow(n) : null;
        return r ? { cut: r, complete: true } : { cut: [], complete: false };
      }
      const parts = kids.map((k) => cover(nodes.get(k)!));
      if (parts.every((q) => q.complete)) {
        replaced.add(n.key);
        return { cut: parts.flatMap((q) => q.cut), complete: true };
      }
      if (this.resident.has(n.key)) return { cut: [n], complete: true };
      return { cut: parts.flatMap((q) => q.cut), complete: false };
    };
    const covers = top.map(cover);
    const drawn = covers.flatMap((c) => c.cut);

    // the target and the requests
    const held = new Set<string>([...drawn.map((d) => d.key), ...this.pending]);
    for (const r of this.rootKeys) if (this.resident.has(r)) held.add(r);
    const target = new Set<string>();
    for (const n of needed) {
      if (replaced.has(n.key) && !held.has(n.key)) continue; // drawn finer: neither fetched nor kept
      if (!held.has(n.key)) {
        if (held.size >= this.capacity) break;
        held.add(n.key);
      }
      target.add(n.key);
    }
    const victims = [...this.resident.entries()]
      .filter(([k]) => !held.has(k) && !target.has(k))
      .map(([k, t]) => ({ k, t, z: parseKey(k)[0] }))
      .sort((a, b) => a.t - b.t || b.z - a.z || (a.k < b.k ? -1 : a.k > b.k ? 1 : 0));
    const queue: NodeInfo[] = [];
    const evict: string[] = [];
    for (const n of needed) {
      if (queue.length >= maxRequests) break;
      if (!target.has(n.key) || this.resident.has(n.key) || this.pending.has(n.key)) continue;
      if (this.resident.size + this.pending.size >= this.capacity) {
        const v = victims.shift();
        if (!v) break;
        this.resident.delete(v.k);
        evict.push(v.k);
      }
      this.pending.add(n.key);
      queue.push(n);
    }

    const wanted = needed.filter((n) => n.leaf);
    const drawnKeys = new Set(drawn.map((d) => d.key));
    const complete = wanted.length === drawn.length && wanted.every((w) => drawnKeys.has(w.key));
    return {
      wanted,
      needed: needed.length,
      queue,
      evict,
      drawn,
      complete,
      holes: covers.some((c) => !c.complete),
      residentBytes: this.resident.size * this.pageBytes,
      pendingBytes: this.pending.size * this.pageBytes,
      budgetBytes: this.budgetBytes,
    };
  }
}

function checkSse(sse: number): number {
  if (!(Number.isFinite(sse) && sse > 0)) throw new Error(`sse must be a positive number of pixels, got ${sse}`);
  return sse;
}

