/**
 * CPU ray cast against the same heightfield the shader sees, for the cursor readouts. Exact
 * cell-by-cell traversal (Amanatides & Woo) with the exact surface test of each model:
 * - voxel: cell (i, j) is the column [j, j+1] × [i, i+1] × (−∞, H(i, j)]; the box is [0,W]×[0,H].
 * - bilinear: samples stand at grid points (x = j, y = i); the cell [j, j+1] × [i, i+1] is the
 *   bilinear patch of its four corners (a quadratic in t along the ray); the box is [0,W−1]×[0,H−1].
 * Void samples (NaN) are holes. Heightfield space: texels, x east, y north (row 0 = south), z up.
 */
import type { Surface } from "./settings";

export interface Heightfield {
  /** Heights in metres, row-major, row 0 = south, NaN = void. */
  heights: Float32Array;
  width: number;
  height: number;
  /** Texel units per metre of height (exaggeration / ground metres per texel). */
  scale: number;
  /** min and max of the finite heights, metres. */
  min: number;
  max: number;
}

export interface CpuHit {
  /** Ray parameter (distance along the unit direction), texels. */
  t: number;
  /** Hit point, heightfield space. */
  position: [number, number, number];
  /** The cell (column, row) that was hit. */
  cell: [number, number];
}

/** Finite min and max of an array (NaN skipped); [0, 0] when all are void. */
export function finiteRange(a: Float32Array): [number, number] {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < a.length; i++) {
    const v = a[i];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return lo <= hi ? [lo, hi] : [0, 0];
}

/** The box the surface lives in, heightfield space. */
export function surfaceBox(hf: Heightfield, surface: Surface): { x: number; y: number; zmin: number; zmax: number } {
  const cells = surface === "voxel" ? 0 : 1;
  return { x: hf.width - cells, y: hf.height - cells, zmin: hf.min * hf.scale, zmax: hf.max * hf.scale };
}

/** Slab test: [tEnter, tExit] of the ray in an axis-aligned box, or null when it misses. */
export function rayBox(o: ArrayLike<number>, d: ArrayLike<number>, lo: number[], hi: number[]): [number, number] | null {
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

/** Smallest s in [0, smax] where a·s² + b·s + c ≤ 0, given c > 0; null when none. */
export function firstNonPositive(a: number, b: number, c: number, smax: number): number | null {
  const roots: number[] = [];
  if (Math.abs(a) < 1e-12 * (Math.abs(b) + Math.abs(c) + 1)) {
    if (b !== 0) roots.push(-c / b);
  } else {
    const disc = b * b - 4 * a * c;
    if (disc < 0) return null;
    const q = -0.5 * (b + Math.sign(b || 1) * Math.sqrt(disc));
    roots.push(q / a);
    if (q !== 0) roots.push(c / q);
  }
  let best: number | null = null;
  for (const r of roots) if (r >= 0 && r <= smax && (best === null || r < best)) best = r;
  if (best !== null) return best;
  const end = a * smax * smax + b * smax + c;
  return end <= 0 ? smax : null;
}

/** The first hit of a ray (origin o, unit direction d) with the surface, or null. */
export function castRay(hf: Heightfield, surface: Surface, o: ArrayLike<number>, d: ArrayLike<number>): CpuHit | null {
  const box = surfaceBox(hf, surface);
  if (box.x <= 0 || box.y <= 0) return null;
  const span = rayBox(o, d, [0, 0, box.zmin - 1e-6], [box.x, box.y, box.zmax + 1e-6]);
  if (!span) return null;
  const [tEnter, tExit] = span;
  const W = hf.width;
  const H = hf.heights;
  const s = hf.scale;
  const px = o[0] + d[0] * tEnter;
  const py = o[1] + d[1] * tEnter;
  let cx = Math.min(box.x - 1, Math.max(0, Math.floor(px)));
  let cy = Math.min(box.y - 1, Math.max(0, Math.floor(py)));
  const stepX = d[0] > 0 ? 1 : -1;
  const stepY = d[1] > 0 ? 1 : -1;
  const dtX = d[0] !== 0 ? Math.abs(1 / d[0]) : Infinity;
  const dtY = d[1] !== 0 ? Math.abs(1 / d[1]) : Infinity;
  let tMaxX = d[0] !== 0 ? (cx + (d[0] > 0 ? 1 : 0) - o[0]) / d[0] : Infinity;
  let tMaxY = d[1] !== 0 ? (cy + (d[1] > 0 ? 1 : 0) - o[1]) / d[1] : Infinity;
  let t0 = tEnter;
  for (;;) {
    const t1 = Math.min(tMaxX, tMaxY, tExit);
    if (t1 >= t0) {
      const z0 = o[2] + d[2] * t0;
      if (surface === "voxel") {
        const h = H[cy * W + cx] * s;
        if (!Number.isNaN(h)) {
          let t: number | null = null;
          if (z0 <= h) t = t0;
          else if (o[2] + d[2] * t1 <= h) t = (h - o[2]) / d[2];
          if (t !== null) return hitAt(o, d, t, cx, cy);
        }
      } else {
        const h00 = H[cy * W + cx] * s;
        const h10 = H[cy * W + cx + 1] * s;
        const h01 = H[(cy + 1) * W + cx] * s;
        const h11 = H[(cy + 1) * W + cx + 1] * s;
        if (!(Number.isNaN(h00) || Number.isNaN(h10) || Number.isNaN(h01) || Number.isNaN(h11))) {
          const u0 = o[0] + d[0] * t0 - cx;
          const v0 = o[1] + d[1] * t0 - cy;
          const A = h10 - h00;
          const B = h01 - h00;
          const K = h00 - h10 - h01 + h11;
          const a = -K * d[0] * d[1];
          const b = d[2] - (A * d[0] + B * d[1] + K * (u0 * d[1] + v0 * d[0]));
          const c = z0 - (h00 + A * u0 + B * v0 + K * u0 * v0);
          const ds = c <= 0 ? 0 : firstNonPositive(a, b, c, t1 - t0);
          if (ds !== null) return hitAt(o, d, t0 + ds, cx, cy);
        }
      }
    }
    if (t1 >= tExit) return null;
    if (tMaxX < tMaxY) {
      cx += stepX;
      t0 = tMaxX;
      tMaxX += dtX;
    } else {
      cy += stepY;
      t0 = tMaxY;
      tMaxY += dtY;
    }
    if (cx < 0 || cy < 0 || cx >= box.x || cy >= box.y) return null;
  }
}

function hitAt(o: ArrayLike<number>, d: ArrayLike<number>, t: number, cx: number, cy: number): CpuHit {
  return { t, position: [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t], cell: [cx, cy] };
}

/** Height in metres of the surface at texel point (x, y), per the surface model; NaN over a hole. */
export function surfaceHeight(hf: Heightfield, surface: Surface, x: number, y: number): number {
  const W = hf.width;
  const H = hf.heights;
  if (surface === "voxel") {
    const j = Math.min(W - 1, Math.max(0, Math.floor(x)));
    const i = Math.min(hf.height - 1, Math.max(0, Math.floor(y)));
    return H[i * W + j];
  }
  const j = Math.min(W - 2, Math.max(0, Math.floor(x)));
  const i = Math.min(hf.height - 2, Math.max(0, Math.floor(y)));
  const u = x - j;
  const v = y - i;
  return (
    H[i * W + j] * (1 - u) * (1 - v) +
    H[i * W + j + 1] * u * (1 - v) +
    H[(i + 1) * W + j] * (1 - u) * v +
    H[(i + 1) * W + j + 1] * u * v
  );
}
