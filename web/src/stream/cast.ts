/**
 * CPU ray cast over a drawn cut of several levels (voxel surface): the reference for the GPU
 * descent of issue 13 item 2, and the viewer's picks on a streamed set.
 *
 * Surface: each drawn node's texel (column j, page row r from the north) is the column
 * [its footprint] × (−∞, H·scale], clipped to the node's rectangle; the cut covers every point of
 * the set once, so the surface is a function of (x, y) and where two nodes of different levels
 * meet it has a vertical **wall** (the taller side's column face). A ray crossing a node border
 * below the far side's height hits that wall, exactly as voxel walls inside one level: a ray
 * never passes between levels. NaN samples are holes.
 *
 * Traversal: from the roots through the tree of the cut's ancestors; each node's box is its
 * rectangle × [zFloor, bound], bound = the largest height·scale of the drawn texels below it
 * (a drawn node: its own texels inside its rectangle; an inner node: the max of its children:
 * the coarse bound covers its finer children, never a parent page's 2×2 means). Children are
 * visited front to back (by ray entry); inside a drawn node an Amanatides–Woo walk over its
 * texels (size 2^(maxzoom − z) frame units). Frame: `quadtree.ts` (max-zoom texels, y north).
 */
import { nodeKey, nodeRect, parentKey, texelSize, type Pyramid, type Rect } from "./quadtree";

export interface CutHit {
  /** Ray parameter (distance along the unit direction), frame units. */
  t: number;
  position: [number, number, number];
  /** The drawn node hit, and its zoom. */
  node: string;
  z: number;
  /** The page texel hit: column from the west, row from the north (as the tile is stored). */
  texel: [number, number];
}

interface Node {
  key: string;
  z: number;
  x: number;
  y: number;
  rect: Rect;
  bound: number;
  kids: Node[];
  page: Float32Array | null;
}

/** Slab test of a ray against [lo, hi]: [tEnter, tExit] clipped to t ≥ 0, or null. */
function slab(o: ArrayLike<number>, d: ArrayLike<number>, lo: number[], hi: number[]): [number, number] | null {
  let t0 = 0;
  let t1 = Infinity;
  for (let k = 0; k < 3; k++) {
    if (d[k] === 0) {
      if (o[k] < lo[k] || o[k] > hi[k]) return null;
      continue;
    }
    let a = (lo[k] - o[k]) / d[k];
    let b = (hi[k] - o[k]) / d[k];
    if (a > b) [a, b] = [b, a];
    t0 = Math.max(t0, a);
    t1 = Math.min(t1, b);
    if (t0 > t1) return null;
  }
  return [t0, t1];
}

export class CutCaster {
  private readonly roots: Node[] = [];
  readonly zFloor: number;

  /**
   * drawn: a cut (no node an ancestor of another; `Residency.update().drawn`); page(key): its
   * tileSize² heights in metres, row 0 = north, NaN void; scale: frame units per metre;
   * zFloor: a frame height at or below every finite height·scale (the box floor).
   */
  constructor(
    readonly pyramid: Pyramid,
    drawn: readonly { z: number; x: number; y: number }[],
    page: (key: string) => Float32Array,
    readonly scale: number,
    zFloor: number,
  ) {
    this.zFloor = zFloor;
    const p = pyramid;
    const T = p.tileSize;
    const all = new Map<string, Node>();
    const make = (z: number, x: number, y: number): Node => {
      const key = nodeKey(z, x, y);
      let n = all.get(key);
      if (!n) {
        n = { key, z, x, y, rect: nodeRect(p, z, x, y), bound: -Infinity, kids: [], page: null };
        all.set(key, n);
      }
      return n;
    };
    for (const d of drawn) {
      const n = make(d.z, d.x, d.y);
      if (n.page) throw new Error(`node ${n.key} drawn twice`);
      if (n.kids.length) throw new Error(`drawn node ${n.key} is an ancestor of another drawn node`);
      const h = page(n.key);
      if (h.length !== T * T) throw new Error(`page ${n.key} has ${h.length} samples, not ${T * T}`);
      n.page = h;
      const [j0, j1, q0, q1] = this.cells(n);
      let b = -Infinity;
      for (let q = q0; q <= q1; q++)
        for (let j = j0; j <= j1; j++) {
          const v = h[(T - 1 - q) * T + j];
          if (v > b) b = v;
        }
      n.bound = b * scale;
      // link up to the roots, raising the ancestors' bounds
      let child = n;
      for (let a = parentKey(p, d.z, d.x, d.y); a !== null; a = parentKey(p, child.z, child.x, child.y)) {
        const par = make(child.z - 1, child.x >> 1, child.y >> 1);
        if (par.page) throw new Error(`drawn node ${par.key} is an ancestor of another drawn node`);
        if (!par.kids.includes(child)) par.kids.push(child);
        par.bound = Math.max(par.bound, child.bound);
        child = par;
      }
      if (!this.roots.includes(child)) this.roots.push(child);
    }
  }

  /** A drawn node's texel ranges inside its rectangle: [j0, j1, q0, q1] (q: rows from the south). */
  private cells(n: Node): [number, number, number, number] {
    const t = texelSize(this.pyramid, n.z);
    const [ox, oy] = this.origin(n);
    const T = this.pyramid.tileSize;
    const clamp = (v: number) => Math.min(T - 1, Math.max(0, v));
    return [
      clamp(Math.floor((n.rect.x0 - ox) / t)),
      clamp(Math.ceil((n.rect.x1 - ox) / t) - 1),
      clamp(Math.floor((n.rect.y0 - oy) / t)),
      clamp(Math.ceil((n.rect.y1 - oy) / t) - 1),
    ];
  }

  /** The unclipped south-west corner of a node's page in the frame. */
  private origin(n: Node): [number, number] {
    const p = this.pyramid;
    const span = p.tileSize * texelSize(p, n.z);
    return [n.x * span - p.win.px0, p.win.height - ((n.y + 1) * span - p.win.py0)];
  }

  /** The first hit of a ray (origin o, unit direction d, frame) with the cut's surface, or null. */
  cast(o: ArrayLike<number>, d: ArrayLike<number>): CutHit | null {
    return this.visit(this.roots, o, d);
  }

  private visit(nodes: Node[], o: ArrayLike<number>, d: ArrayLike<number>): CutHit | null {
    const entered: [number, number, Node][] = [];
    for (const n of nodes) {
      if (!(n.bound > -Infinity)) continue; // all void
      const s = slab(o, d, [n.rect.x0, n.rect.y0, this.zFloor - 1e-6], [n.rect.x1, n.rect.y1, n.bound + 1e-6]);
      if (s) entered.push([s[0], s[1], n]);
    }
    entered.sort((a, b) => a[0] - b[0]);
    for (const [t0, t1, n] of entered) {
      const hit = n.page ? this.walk(n, o, d, t0, t1) : this.visit(n.kids, o, d);
      if (hit) return hit;
    }
    return null;
  }

  private walk(n: Node, o: ArrayLike<number>, d: ArrayLike<number>, tEnter: number, tExit: number): CutHit | null {
    const T = this.pyramid.tileSize;
    const t = texelSize(this.pyramid, n.z);
    const [ox, oy] = this.origin(n);
    const [j0, j1, q0, q1] = this.cells(n);
    const H = n.page!;
    const s = this.scale;
    let j = Math.min(j1, Math.max(j0, Math.floor((o[0] + d[0] * tEnter - ox) / t)));
    let q = Math.min(q1, Math.max(q0, Math.floor((o[1] + d[1] * tEnter - oy) / t)));
    const stepX = d[0] > 0 ? 1 : -1;
    const stepY = d[1] > 0 ? 1 : -1;
    const dtX = d[0] !== 0 ? Math.abs(t / d[0]) : Infinity;
    const dtY = d[1] !== 0 ? Math.abs(t / d[1]) : Infinity;
    let tMaxX = d[0] !== 0 ? (ox + (j + (d[0] > 0 ? 1 : 0)) * t - o[0]) / d[0] : Infinity;
    let tMaxY = d[1] !== 0 ? (oy + (q + (d[1] > 0 ? 1 : 0)) * t - o[1]) / d[1] : Infinity;
    let t0 = tEnter;
    for (;;) {
      const t1 = Math.min(tMaxX, tMaxY, tExit);
      if (t1 >= t0) {
        const row = T - 1 - q;
        const h = H[row * T + j] * s;
        if (!Number.isNaN(h)) {
          let th: number | null = null;
          if (o[2] + d[2] * t0 <= h) th = t0; // the column's wall (or a wall between levels)
          else if (o[2] + d[2] * t1 <= h) th = (h - o[2]) / d[2]; // its top
          if (th !== null)
            return { t: th, position: [o[0] + d[0] * th, o[1] + d[1] * th, o[2] + d[2] * th], node: n.key, z: n.z, texel: [j, row] };
        }
      }
      if (t1 >= tExit) return null;
      if (tMaxX < tMaxY) {
        j += stepX;
        t0 = tMaxX;
        tMaxX += dtX;
      } else {
        q += stepY;
        t0 = tMaxY;
        tMaxY += dtY;
      }
      if (j < j0 || j > j1 || q < q0 || q > q1) return null;
    }
  }
}
