/**
 * CPU ray cast over a drawn cut of several levels: the reference for the GPU descent of issue 13
 * item 2, and the viewer's picks on a streamed set.
 *
 * The cut covers every point of the set once, and each point's height comes from the drawn node
 * over it, clipped to the node's rectangle; so the surface is a function of (x, y), and where
 * two nodes meet it has a vertical **wall** (the taller side's face). A ray crossing a node
 * border below the far side's height hits that wall, exactly as voxel walls inside one level: a
 * ray never passes between levels. NaN samples are holes.
 * - voxel: texel (column j, page row r from the north) is the column [its footprint] × (−∞, H].
 * - bilinear: sample (j, q) (q: rows from the south) stands at its texel's centre
 *   (ox + (j + ½)·t, oy + (q + ½)·t); a cell is the bilinear patch of four samples. A cell
 *   corner beyond the page is the neighbour page's sample when that neighbour (same zoom, the
 *   diagonal one for a corner) is drawn, else the page's nearest own sample (clamped): so
 *   same-level neighbours join continuously and other borders are walls.
 *
 * Traversal: from the roots through the tree of the cut's ancestors; each node's box is its
 * rectangle × [zFloor, bound], bound = the largest height·scale of the drawn texels below it
 * (a drawn node: its own texels inside its rectangle; an inner node: the max of its children:
 * the coarse bound covers its finer children, never a parent page's 2×2 means). Children are
 * visited front to back (by ray entry); inside a drawn node an Amanatides–Woo walk over its
 * texels (size 2^(maxzoom − z) frame units). Frame: `quadtree.ts` (max-zoom texels, y north).
 *
 * Wrap (a tileable set, docs/streaming.md "Wrap"): the window repeats with period (width, height)
 * over the ray box (scene.json's box.wrapPeriods periods beyond every side); the ray is cast in each
 * period copy it crosses, nearest first (a 2-D DDA over copies), shifted by the copy's offset; a
 * bilinear sample outside the window comes from across the seam (node_table.ts `cutSample`).
 */
import type { Surface } from "../settings";
import { nodeKey, nodeRect, parentKey, texelSize, type Pyramid, type Rect } from "./quadtree";
import { firstNonPositive, rayBox } from "../raycast_cpu";
import scene from "../../shaders/scene.json";
import { neighbourKey, seamSource } from "./node_table";

export interface CutHit {
  /** Ray parameter (distance along the unit direction), frame units. */
  t: number;
  position: [number, number, number];
  /** The drawn node hit, and its zoom. */
  node: string;
  z: number;
  /** The page texel (voxel) or the cell's south-west sample (bilinear) hit: column from the
   * west, row from the north (as the tile is stored; −1 or tileSize − 1 for a straddling cell). */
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

export class CutCaster {
  private readonly roots: Node[] = [];
  private readonly drawnAt = new Map<string, Node>();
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
    readonly surface: Surface = "voxel",
    readonly wrap = false,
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
      const h = page(n.key);
      if (h.length !== T * T) throw new Error(`page ${n.key} has ${h.length} samples, not ${T * T}`);
      n.page = h;
      this.drawnAt.set(n.key, n);
    }
    for (const n of this.drawnAt.values()) {
      // the largest height the node's surface can take: the samples its cells use
      const [j0, j1, q0, q1] = this.cells(n);
      const extra = this.surface === "bilinear" ? 1 : 0;
      let b = -Infinity;
      for (let q = q0; q <= q1 + extra; q++)
        for (let j = j0; j <= j1 + extra; j++) {
          const v = this.sample(n, j, q);
          if (v > b) b = v;
        }
      n.bound = b * scale;
    }
    for (const n of this.drawnAt.values()) {
      // link up to the roots, raising the ancestors' bounds
      let child = n;
      for (let a = parentKey(p, n.z, n.x, n.y); a !== null; a = parentKey(p, child.z, child.x, child.y)) {
        const par = make(child.z - 1, child.x >> 1, child.y >> 1);
        if (par.page) throw new Error(`drawn node ${par.key} is an ancestor of another drawn node`);
        if (!par.kids.includes(child)) par.kids.push(child);
        par.bound = Math.max(par.bound, child.bound);
        child = par;
      }
      if (!this.roots.includes(child)) this.roots.push(child);
    }
  }

  /**
   * Sample (j, q) of a drawn node's grid (q: rows from the south), metres: its own inside the
   * page; beyond it, the neighbour's (same zoom, drawn) or the nearest own one (clamped).
   */
  private sample(n: Node, j: number, q: number): number {
    const T = this.pyramid.tileSize;
    if (this.wrap && this.surface === "bilinear") {
      const src = seamSource(this.pyramid, n.z, n.x, n.y, j, q); // a point outside the window: across the seam
      const m = src ? this.drawnAt.get(src[0]) : undefined;
      if (src && m) return m.page![(T - 1 - src[2]) * T + src[1]];
    }
    if (j >= 0 && j < T && q >= 0 && q < T) return n.page![(T - 1 - q) * T + j];
    const dx = j < 0 ? -1 : j >= T ? 1 : 0;
    const dq = q < 0 ? -1 : q >= T ? 1 : 0;
    const nb = this.drawnAt.get(neighbourKey(this.pyramid, n.z, n.x, n.y, dx, dq, this.wrap)); // north is y − 1
    if (nb) return nb.page![(T - 1 - (q - dq * T)) * T + (j - dx * T)];
    const cj = Math.min(T - 1, Math.max(0, j));
    const cq = Math.min(T - 1, Math.max(0, q));
    return n.page![(T - 1 - cq) * T + cj];
  }

  /**
   * The cells of a drawn node that meet its rectangle: [j0, j1, q0, q1] (q: rows from the
   * south). Voxel cells are texels (0..T−1); bilinear cells run between sample centres
   * (−1..T−1: the first and last straddle the page's border).
   */
  private cells(n: Node): [number, number, number, number] {
    const t = texelSize(this.pyramid, n.z);
    const [ox, oy] = this.origin(n);
    const T = this.pyramid.tileSize;
    const lo = this.surface === "bilinear" ? -1 : 0;
    const clamp = (v: number) => Math.min(T - 1, Math.max(lo, v));
    return [
      clamp(Math.floor((n.rect.x0 - ox) / t)),
      clamp(Math.ceil((n.rect.x1 - ox) / t) - 1),
      clamp(Math.floor((n.rect.y0 - oy) / t)),
      clamp(Math.ceil((n.rect.y1 - oy) / t) - 1),
    ];
  }

  /** The frame origin of a node's cell grid: the page's unclipped south-west corner (voxel), or
   * its first sample's centre (bilinear). */
  private origin(n: Node): [number, number] {
    const p = this.pyramid;
    const span = p.tileSize * texelSize(p, n.z);
    const half = this.surface === "bilinear" ? texelSize(p, n.z) / 2 : 0;
    return [n.x * span - p.win.px0 + half, p.win.height - ((n.y + 1) * span - p.win.py0) + half];
  }

  /** The surface height (frame units) at frame point (x, y); NaN over a hole or outside the cut. */
  heightAt(x: number, y: number): number {
    [x, y] = this.wrapPoint(x, y);
    let nodes = this.roots;
    for (;;) {
      const n = nodes.find((c) => x >= c.rect.x0 && x < c.rect.x1 && y >= c.rect.y0 && y < c.rect.y1);
      if (!n) return NaN;
      if (!n.page) {
        nodes = n.kids;
        continue;
      }
      const t = texelSize(this.pyramid, n.z);
      const [ox, oy] = this.origin(n);
      const u = (x - ox) / t;
      const v = (y - oy) / t;
      const j = Math.floor(u);
      const q = Math.floor(v);
      if (this.surface === "voxel") return this.sample(n, j, q) * this.scale;
      const fu = u - j;
      const fv = v - q;
      const h =
        this.sample(n, j, q) * (1 - fu) * (1 - fv) +
        this.sample(n, j + 1, q) * fu * (1 - fv) +
        this.sample(n, j, q + 1) * (1 - fu) * fv +
        this.sample(n, j + 1, q + 1) * fu * fv;
      return h * this.scale;
    }
  }

  /** Wrap: frame point (x, y)'s period copy in the window; else (x, y). */
  private wrapPoint(x: number, y: number): [number, number] {
    if (!this.wrap) return [x, y];
    const W = this.pyramid.win.width;
    const H = this.pyramid.win.height;
    x -= Math.floor(x / W) * W;
    y -= Math.floor(y / H) * H;
    return [x >= W ? 0 : x, y >= H ? 0 : y];
  }

  /** The first hit of a ray (origin o, unit direction d, frame) with the cut's surface, or null. */
  cast(o: ArrayLike<number>, d: ArrayLike<number>): CutHit | null {
    if (!this.wrap) return this.visit(this.roots, o, d, 0, Infinity);
    // the period copies the ray crosses in the ray box, nearest first, the ray shifted by each's offset
    const W = this.pyramid.win.width;
    const H = this.pyramid.win.height;
    const P = [W, H];
    const ext = scene.box.wrapPeriods * Math.max(W, H);
    const top = Math.max(...this.roots.map((r) => r.bound));
    if (!(top > -Infinity)) return null;
    const box = rayBox(o, d, [-ext, -ext, this.zFloor - 1e-6], [W + ext, H + ext, top + 1e-6]);
    if (!box) return null;
    const cmin = [Math.floor(-ext / W), Math.floor(-ext / H)];
    const cmax = [Math.ceil((W + ext) / W) - 1, Math.ceil((H + ext) / H) - 1];
    const c = [0, 1].map((k) => Math.min(cmax[k], Math.max(cmin[k], Math.floor((o[k] + d[k] * box[0]) / P[k]))));
    const stp = [d[0] > 0 ? 1 : -1, d[1] > 0 ? 1 : -1];
    let t = box[0];
    for (;;) {
      const te = [0, 1].map((k) => (d[k] !== 0 ? ((c[k] + Math.max(stp[k], 0)) * P[k] - o[k]) / d[k] : Infinity));
      const tEnd = Math.min(te[0], te[1], box[1]);
      if (tEnd >= t) {
        const sx = c[0] * W;
        const sy = c[1] * H;
        const hit = this.visit(this.roots, [o[0] - sx, o[1] - sy, o[2]], d, t, tEnd);
        if (hit) {
          hit.position = [o[0] + d[0] * hit.t, o[1] + d[1] * hit.t, o[2] + d[2] * hit.t];
          return hit;
        }
      }
      if (tEnd >= box[1]) return null;
      const k = te[0] < te[1] ? 0 : 1;
      c[k] += stp[k];
      t = Math.max(t, tEnd);
      if (c[k] < cmin[k] || c[k] > cmax[k]) return null;
    }
  }

  private visit(nodes: Node[], o: ArrayLike<number>, d: ArrayLike<number>, tLo: number, tHi: number): CutHit | null {
    const entered: [number, number, Node][] = [];
    for (const n of nodes) {
      if (!(n.bound > -Infinity)) continue; // all void
      const s = rayBox(o, d, [n.rect.x0, n.rect.y0, this.zFloor - 1e-6], [n.rect.x1, n.rect.y1, n.bound + 1e-6]);
      if (s && Math.max(s[0], tLo) <= Math.min(s[1], tHi)) entered.push([Math.max(s[0], tLo), Math.min(s[1], tHi), n]);
    }
    entered.sort((a, b) => a[0] - b[0]);
    for (const [t0, t1, n] of entered) {
      const hit = n.page ? this.walk(n, o, d, t0, t1) : this.visit(n.kids, o, d, tLo, tHi);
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
    const bilinear = this.surface === "bilinear";
    for (;;) {
      const t1 = Math.min(tMaxX, tMaxY, tExit);
      if (t1 >= t0) {
        const row = T - 1 - q;
        let th: number | null = null;
        const z0 = o[2] + d[2] * t0;
        if (!bilinear) {
          const h = H[row * T + j] * s;
          if (!Number.isNaN(h)) {
            if (z0 <= h) th = t0; // the column's wall (or a wall between levels)
            else if (o[2] + d[2] * t1 <= h) th = (h - o[2]) / d[2]; // its top
          }
        } else {
          const h00 = this.sample(n, j, q) * s;
          const h10 = this.sample(n, j + 1, q) * s;
          const h01 = this.sample(n, j, q + 1) * s;
          const h11 = this.sample(n, j + 1, q + 1) * s;
          if (!(Number.isNaN(h00) || Number.isNaN(h10) || Number.isNaN(h01) || Number.isNaN(h11))) {
            // the patch in cell units: h(u, v) = h00 + A u + B v + K u v along u = u0 + s·dx/t ...
            const u0 = (o[0] + d[0] * t0 - ox) / t - j;
            const v0 = (o[1] + d[1] * t0 - oy) / t - q;
            const du = d[0] / t;
            const dv = d[1] / t;
            const A = h10 - h00;
            const B = h01 - h00;
            const K = h00 - h10 - h01 + h11;
            const a = -K * du * dv;
            const b = d[2] - (A * du + B * dv + K * (u0 * dv + v0 * du));
            const c = z0 - (h00 + A * u0 + B * v0 + K * u0 * v0);
            const ds = c <= 0 ? 0 : firstNonPositive(a, b, c, t1 - t0);
            if (ds !== null) th = t0 + ds;
          }
        }
        if (th !== null)
          return { t: th, position: [o[0] + d[0] * th, o[1] + d[1] * th, o[2] + d[2] * th], node: n.key, z: n.z, texel: [j, row] };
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
