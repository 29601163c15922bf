/**
 * The multi-level cast over a drawn cut against the single-level CPU cast (raycast_cpu) on the
 * same surface flattened to max-zoom texels: a ray grid across same-level and cross-level
 * borders, 0 mismatches. Levels are offset from each other so every level border is a wall.
 */
import { describe, expect, it } from "vitest";
import { rayAt } from "../../web/src/camera";
import { castRay, type Heightfield } from "../../web/src/raycast_cpu";
import { CutCaster } from "../../web/src/stream/cast";
import { children, nodeKey, nodeRect, parseKey, pyramidFromTileJson, roots, texelSize, type Pyramid } from "../../web/src/stream/quadtree";
import { Residency } from "../../web/src/stream/residency";
import { streamCamera } from "../../web/src/stream/view";

const P = pyramidFromTileJson({ bounds: [-122.3, 37.0, -122.265, 37.026], minzoom: 12, maxzoom: 15, tileSize: 256 });
const T = P.tileSize;
const SCALE = 1 / P.metresPerTexel;

function prng(seed: number): () => number {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** A page: smooth terrain of the texel centre, a per-level offset (walls at level borders), noise, 1 % voids. */
function makePage(key: string): Float32Array {
  const [z, x, y] = parseKey(key);
  const t = texelSize(P, z);
  const rnd = prng((z * 7919 + x * 104729 + y * 1299709) >>> 0);
  const h = new Float32Array(T * T);
  for (let r = 0; r < T; r++)
    for (let j = 0; j < T; j++) {
      const X = x * T * t - P.win.px0 + (j + 0.5) * t;
      const Y = P.win.height - (y * T * t - P.win.py0 + (r + 0.5) * t);
      const v = 300 + 200 * Math.sin(X / 90) * Math.cos(Y / 70) + 40 * (z - P.minzoom) + 25 * rnd();
      h[r * T + j] = rnd() < 0.01 ? NaN : v;
    }
  return h;
}

/** The cut's surface at max-zoom texels (row 0 south): each texel from the drawn node over it. */
function flatten(p: Pyramid, drawn: { z: number; x: number; y: number }[], page: (k: string) => Float32Array): Heightfield {
  const W = p.win.width;
  const H = p.win.height;
  const out = new Float32Array(W * H).fill(NaN);
  for (const d of drawn) {
    const r = nodeRect(p, d.z, d.x, d.y);
    const t = texelSize(p, d.z);
    const ox = d.x * T * t - p.win.px0;
    const oy = p.win.height - (d.y + 1) * T * t + p.win.py0;
    const pg = page(nodeKey(d.z, d.x, d.y));
    for (let Y = r.y0; Y < r.y1; Y++)
      for (let X = r.x0; X < r.x1; X++) {
        const j = Math.floor((X - ox) / t);
        const q = Math.floor((Y - oy) / t);
        out[Y * W + X] = pg[(T - 1 - q) * T + j];
      }
  }
  let min = Infinity;
  let max = -Infinity;
  for (const v of out) if (v === v) [min, max] = [Math.min(min, v), Math.max(max, v)];
  return { heights: out, width: W, height: H, scale: SCALE, min, max };
}

/** A random cut: refine each node with probability `p` down to maxzoom. */
function randomCut(rnd: () => number, p: number): { z: number; x: number; y: number }[] {
  const out: { z: number; x: number; y: number }[] = [];
  const go = (z: number, x: number, y: number) => {
    const kids = children(P, z, x, y);
    if (kids.length && rnd() < p) for (const [cz, cx, cy] of kids) go(cz, cx, cy);
    else out.push({ z, x, y });
  };
  for (const [z, x, y] of roots(P)) go(z, x, y);
  return out;
}

type RayGen = (i: number, rnd: () => number) => [number[], number[]];

/** Rays from above at any angle, and grazing ones from the side (crossing many borders). */
const randomRays: RayGen = (i, rnd) => {
  const W = P.win.width;
  const H = P.win.height;
  const grazing = i % 3 === 0;
  const o = grazing
    ? [rnd() < 0.5 ? -50 : W + 50, rnd() * H, (400 + rnd() * 200) * SCALE]
    : [rnd() * W, rnd() * H, (700 + rnd() * 600) * SCALE];
  const to = [rnd() * W, rnd() * H, grazing ? (250 + rnd() * 200) * SCALE : 0];
  const len = Math.hypot(to[0] - o[0], to[1] - o[1], to[2] - o[2]);
  return [o, [(to[0] - o[0]) / len, (to[1] - o[1]) / len, (to[2] - o[2]) / len]];
};

function compare(drawn: { z: number; x: number; y: number }[], rays: number, seed: number, gen: RayGen = randomRays) {
  const pages = new Map<string, Float32Array>();
  const page = (k: string) => pages.get(k) ?? (pages.set(k, makePage(k)), pages.get(k)!);
  const hf = flatten(P, drawn, page);
  const cc = new CutCaster(P, drawn, page, SCALE, hf.min * SCALE);
  const rnd = prng(seed);
  let hits = 0;
  let mismatches = 0;
  const zooms = new Set<number>();
  for (let i = 0; i < rays; i++) {
    const [o, d] = gen(i, rnd);
    const a = castRay(hf, "voxel", o, d);
    const b = cc.cast(o, d);
    if (a) hits++;
    if (!a !== !b || (a && b && Math.abs(a.t - b.t) > 1e-6 * (1 + a.t))) mismatches++;
    if (b) zooms.add(b.z);
  }
  return { hits, mismatches, zooms: zooms.size };
}

describe("cast over a multi-level cut", () => {
  it("hits exactly where the flattened single-level surface does (random cuts, ray grid)", () => {
    const rnd = prng(99);
    for (let k = 0; k < 4; k++) {
      const drawn = randomCut(rnd, 0.6);
      expect(new Set(drawn.map((d) => d.z)).size).toBeGreaterThan(1);
      const r = compare(drawn, 1500, 1000 + k);
      expect(r.mismatches).toBe(0);
      expect(r.hits).toBeGreaterThan(1000);
      expect(r.zooms).toBeGreaterThan(1);
    }
  });

  it("walls between levels stop grazing rays (a coarse high node beside a fine low one)", () => {
    // root refined once: its first child coarse, the others refined to maxzoom
    const [rz, rx, ry] = roots(P)[0];
    const kids = children(P, rz, rx, ry);
    const drawn: { z: number; x: number; y: number }[] = [{ z: kids[0][0], x: kids[0][1], y: kids[0][2] }];
    const deep = (z: number, x: number, y: number) => {
      const c = children(P, z, x, y);
      if (!c.length) drawn.push({ z, x, y });
      else for (const [cz, cx, cy] of c) deep(cz, cx, cy);
    };
    for (const [z, x, y] of kids.slice(1)) deep(z, x, y);
    for (const [z, x, y] of roots(P).slice(1)) drawn.push({ z, x, y });
    const r = compare(drawn, 2000, 5);
    expect(r.mismatches).toBe(0);
    expect(r.zooms).toBeGreaterThan(1);
  });

  it("casts over Residency's drawn cut for a camera", () => {
    const HR: [number, number] = [0, 700 * SCALE];
    const box = { width: P.win.width, height: P.win.height, zmin: HR[0], zmax: HR[1] };
    const res = new Residency(P, { heightRange: HR, budgetMB: 1e4 });
    const v = { target: [P.win.width / 2, P.win.height / 2, 100] as [number, number, number], distance: 900, azimuth: 200, elevation: 25, fovy: 50, projection: "perspective" as const };
    const cam = streamCamera(v, 640, 360, box);
    let u = res.update(cam);
    for (let i = 0; i < 20 && u.queue.length; i++) {
      for (const n of u.queue) res.landed(n.key);
      u = res.update(cam);
    }
    expect(u.complete).toBe(true);
    expect(new Set(u.drawn.map((d) => d.z)).size).toBeGreaterThan(1);
    // the cut covers what the view sees: cast the view's own rays through a pixel grid
    const size = Math.hypot(box.width, box.height, box.zmax - box.zmin);
    const r = compare(u.drawn, 64 * 36, 1, (i) => {
      const ray = rayAt(v, 640 / 360, size, ((i % 64) + 0.5) / 32 - 1, (Math.floor(i / 64) + 0.5) / 18 - 1);
      return [[...ray.origin], [...ray.direction]];
    });
    expect(r.mismatches).toBe(0);
    expect(r.hits).toBeGreaterThan(500);
    expect(r.zooms).toBeGreaterThan(1);
  });

  it("rejects a cut that is not one", () => {
    const [z, x, y] = roots(P)[0];
    const [c] = children(P, z, x, y);
    expect(() => new CutCaster(P, [{ z, x, y }, { z: c[0], x: c[1], y: c[2] }], makePage, SCALE, 0)).toThrow(/ancestor of another drawn node/);
  });
});
