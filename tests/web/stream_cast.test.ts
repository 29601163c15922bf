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
import { prng } from "./prng";

const P = pyramidFromTileJson({ bounds: [-122.3, 37.0, -122.265, 37.026], minzoom: 12, maxzoom: 15, tileSize: 256 });
const T = P.tileSize;
const SCALE = 1 / P.metresPerTexel;


/** A page: smooth terrain of the texel centre, a per-level offset (walls at level borders), noise, 1 % voids. */
function makePage(key: string, p: Pyramid = P, voids = 0.01, wave = 90): Float32Array {
  const [z, x, y] = parseKey(key);
  const t = texelSize(p, z);
  const T = p.tileSize;
  const rnd = prng((z * 7919 + x * 104729 + y * 1299709) >>> 0);
  const h = new Float32Array(T * T);
  for (let r = 0; r < T; r++)
    for (let j = 0; j < T; j++) {
      const X = x * T * t - p.win.px0 + (j + 0.5) * t;
      const Y = p.win.height - (y * T * t - p.win.py0 + (r + 0.5) * t);
      const v = 300 + 200 * Math.sin(X / wave) * Math.cos(Y / (0.8 * wave)) + 40 * (z - p.minzoom) + 25 * rnd();
      h[r * T + j] = rnd() < voids ? NaN : v;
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
function randomCut(rnd: () => number, p: number, pyr: Pyramid = P): { z: number; x: number; y: number }[] {
  const out: { z: number; x: number; y: number }[] = [];
  const go = (z: number, x: number, y: number) => {
    const kids = children(pyr, z, x, y);
    if (kids.length && rnd() < p) for (const [cz, cx, cy] of kids) go(cz, cx, cy);
    else out.push({ z, x, y });
  };
  for (const [z, x, y] of roots(pyr)) go(z, x, y);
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

// --- bilinear -----------------------------------------------------------------------------------

/** The spec of the bilinear surface, written out again (independent of cast.ts). */
class BilinearSpec {
  readonly drawn: Map<string, { z: number; x: number; y: number; page: Float32Array }>;
  constructor(
    readonly p: Pyramid,
    cut: { z: number; x: number; y: number }[],
    page: (k: string) => Float32Array,
  ) {
    this.drawn = new Map(cut.map((d) => [nodeKey(d.z, d.x, d.y), { ...d, page: page(nodeKey(d.z, d.x, d.y)) }]));
  }
  /** Sample (j, q) of node n (q from the south): own, a drawn same-zoom neighbour's, or clamped. */
  sample(n: { z: number; x: number; y: number; page: Float32Array }, j: number, q: number): number {
    const T = this.p.tileSize;
    const gx = n.x * T + j; // global sample column / row-from-north at zoom z
    const gr = n.y * T + (T - 1 - q);
    const owner = this.drawn.get(nodeKey(n.z, Math.floor(gx / T), Math.floor(gr / T)));
    if (owner) return owner.page[(gr - owner.y * T) * T + (gx - owner.x * T)];
    const cj = Math.min(T - 1, Math.max(0, j));
    const cq = Math.min(T - 1, Math.max(0, q));
    return n.page[(T - 1 - cq) * T + cj];
  }
  /** Every (node, cell) piece: the cell's rectangle clipped to the node, and its four corners. */
  *pieces() {
    const T = this.p.tileSize;
    for (const n of this.drawn.values()) {
      const t = texelSize(this.p, n.z);
      const r = nodeRect(this.p, n.z, n.x, n.y);
      const gx0 = n.x * T * t - this.p.win.px0 + t / 2; // first sample centre
      const gy0 = this.p.win.height - ((n.y + 1) * T * t - this.p.win.py0) + t / 2;
      for (let q = -1; q < T; q++)
        for (let j = -1; j < T; j++) {
          const cx0 = gx0 + j * t;
          const cy0 = gy0 + q * t;
          const x0 = Math.max(cx0, r.x0), x1 = Math.min(cx0 + t, r.x1); // prettier-ignore
          const y0 = Math.max(cy0, r.y0), y1 = Math.min(cy0 + t, r.y1); // prettier-ignore
          if (!(x1 > x0 && y1 > y0)) continue;
          const h = [this.sample(n, j, q), this.sample(n, j + 1, q), this.sample(n, j, q + 1), this.sample(n, j + 1, q + 1)];
          yield { x0, x1, y0, y1, cx0, cy0, t, h, z: n.z };
        }
    }
  }
}

/** Brute force: the first t where the ray is at or below some piece's patch (every piece tried). */
function bruteForce(pieces: ReturnType<BilinearSpec["pieces"]> extends Iterable<infer U> ? U[] : never, scale: number, o: number[], d: number[]): number | null {
  let best: number | null = null;
  for (const pc of pieces) {
    if (pc.h.some((v) => Number.isNaN(v))) continue;
    // the ray's t-interval over the piece's rectangle
    let ta = 0;
    let tb = Infinity;
    for (const [k, lo, hi] of [[0, pc.x0, pc.x1], [1, pc.y0, pc.y1]] as const) {
      if (d[k] === 0) {
        if (o[k] < lo || o[k] >= hi) ta = Infinity;
        continue;
      }
      const a = (lo - o[k]) / d[k];
      const b = (hi - o[k]) / d[k];
      ta = Math.max(ta, Math.min(a, b));
      tb = Math.min(tb, Math.max(a, b));
    }
    if (!(ta <= tb) || (best !== null && ta > best)) continue;
    const [h00, h10, h01, h11] = pc.h.map((v) => v * scale);
    // g(t) = z(t) − h(u(t), v(t)), a quadratic in t
    const u = (tt: number) => (o[0] + d[0] * tt - pc.cx0) / pc.t;
    const v = (tt: number) => (o[1] + d[1] * tt - pc.cy0) / pc.t;
    const g = (tt: number) => {
      const uu = u(tt);
      const vv = v(tt);
      return o[2] + d[2] * tt - (h00 * (1 - uu) * (1 - vv) + h10 * uu * (1 - vv) + h01 * (1 - uu) * vv + h11 * uu * vv);
    };
    let hit: number | null = null;
    if (g(ta) <= 0) hit = ta;
    else {
      // coefficients from three values (exact for a quadratic)
      const m = (ta + tb) / 2;
      const [g0, g1, g2] = [g(ta), g(m), g(tb)];
      const hlen = (tb - ta) / 2;
      const A = (g0 - 2 * g1 + g2) / (2 * hlen * hlen); // g(ta + s) = A s² + B s + C
      const B = (4 * g1 - 3 * g0 - g2) / (2 * hlen);
      const C = g0;
      const cands: number[] = [];
      const disc = B * B - 4 * A * C;
      if (B !== 0) cands.push(-C / B); // the linear root: a flat patch, or a start for Newton
      if (disc >= 0 && A !== 0) {
        const qq = -0.5 * (B + (B >= 0 ? 1 : -1) * Math.sqrt(disc)); // the stable pair of roots
        cands.push(qq / A);
        if (qq !== 0) cands.push(C / qq);
      }
      // polish every candidate on g itself (two Newton steps) and keep the true roots
      for (let c = 0; c < cands.length; c++) {
        let sRoot = cands[c];
        for (let it = 0; it < 2; it++) {
          const slope = 2 * A * sRoot + B;
          if (slope !== 0) sRoot -= (A * sRoot * sRoot + B * sRoot + C) / slope;
        }
        cands[c] = Math.abs(g(ta + sRoot)) < 1e-9 ? sRoot : NaN;
      }
      for (const sRoot of cands) if (sRoot >= 0 && sRoot <= tb - ta && (hit === null || ta + sRoot < hit)) hit = ta + sRoot;
      if (hit === null && g2 <= 0) hit = tb;
    }
    if (hit !== null && (best === null || hit < best)) best = hit;
  }
  return best;
}

describe("bilinear cast over a multi-level cut", () => {
  // 8-texel pages keep the brute force small: a 0.3° × 0.2° set, z11..z14, 109 × 91 max-zoom texels
  const PS = pyramidFromTileJson({ bounds: [-122.3, 37.0, -122.0, 37.2], minzoom: 11, maxzoom: 14, tileSize: 8 });
  const S8 = 0.05;

  it("matches a brute force over every patch on random cuts: same-level seams join, level borders are walls", () => {
    const rnd = prng(4242);
    let hits = 0;
    let walls = 0;
    for (let k = 0; k < 3; k++) {
      const cut = randomCut(rnd, 0.6, PS);
      expect(new Set(cut.map((d) => d.z)).size).toBeGreaterThan(1);
      const pages = new Map<string, Float32Array>();
      const page = (key: string) => pages.get(key) ?? (pages.set(key, makePage(key, PS, 0.005, 12)), pages.get(key)!);
      const spec = new BilinearSpec(PS, cut, page);
      const pieces = [...spec.pieces()];
      const cc = new CutCaster(PS, cut, page, S8, 0, "bilinear");
      const W = PS.win.width;
      const H = PS.win.height;
      for (let i = 0; i < 250; i++) {
        const grazing = i % 2 === 0;
        const o = grazing ? [rnd() < 0.5 ? -5 : W + 5, rnd() * H, 22 + rnd() * 8] : [rnd() * W, rnd() * H, 40 + rnd() * 40];
        const to = [rnd() * W, rnd() * H, grazing ? 12 + rnd() * 10 : 0];
        const len = Math.hypot(to[0] - o[0], to[1] - o[1], to[2] - o[2]);
        const d = [(to[0] - o[0]) / len, (to[1] - o[1]) / len, (to[2] - o[2]) / len];
        const want = bruteForce(pieces, S8, o, d);
        const got = cc.cast(o, d);
        expect(got === null).toBe(want === null);
        if (want !== null && got) {
          expect(Math.abs(got.t - want)).toBeLessThanOrEqual(1e-6 * (1 + want));
          hits++;
          // a wall hit: the ray meets the surface exactly where it crosses a node border
          const [x, y] = got.position;
          const r = nodeRect(PS, ...(parseKey(got.node) as [number, number, number]));
          if (Math.min(Math.abs(x - r.x0), Math.abs(x - r.x1), Math.abs(y - r.y0), Math.abs(y - r.y1)) < 1e-9) walls++;
          expect(cc.heightAt(x + d[0] * 1e-9, y + d[1] * 1e-9)).toBeGreaterThanOrEqual(got.position[2] - 1e-6);
        }
      }
    }
    expect(hits).toBeGreaterThan(500);
    expect(walls).toBeGreaterThan(0);
  });

  it("bounds a node by the neighbour samples its border cells rise to", () => {
    // flat 100 m pages, but the first column of every page in one tile column is a 1,000 m
    // ridge: the cells west of it rise towards the ridge inside the western node
    const cut = randomCut(() => 0, 1, PS);
    const r0 = PS.ranges[PS.maxzoom - PS.minzoom];
    const ridgeX = r0.x0 + 1;
    const T8 = PS.tileSize;
    const page = (key: string) => {
      const [, x] = parseKey(key);
      const h = new Float32Array(T8 * T8).fill(100);
      if (x === ridgeX) for (let r = 0; r < T8; r++) h[r * T8] = 1000;
      return h;
    };
    const cc = new CutCaster(PS, cut, page, S8, 100 * S8, "bilinear");
    const border = nodeRect(PS, PS.maxzoom, ridgeX, r0.y0).x0;
    const o = [border - 0.25, -5, 250 * S8]; // a level ray northwards, 0.25 texel west of the border
    const d = [0, 1, 0];
    const spec = new BilinearSpec(PS, cut, page);
    const want = bruteForce([...spec.pieces()], S8, o, d);
    const got = cc.cast(o, d);
    expect(want).not.toBeNull();
    expect(got).not.toBeNull();
    expect(Math.abs(got!.t - want!)).toBeLessThanOrEqual(1e-9 * (1 + want!));
    expect(got!.position[0]).toBeLessThan(border); // inside the western node
  });

  it("on a one-level cut equals raycast_cpu's bilinear on the mosaic, half a texel shifted", () => {
    // every node at maxzoom: the flattened samples, with sample k at x = k in raycast_cpu and at
    // k + ½ here
    const cut = randomCut(() => 0, 1, P); // refine always: all maxzoom
    const pages = new Map<string, Float32Array>();
    const page = (k: string) => pages.get(k) ?? (pages.set(k, makePage(k, P, 0.002)), pages.get(k)!);
    const hf = flatten(P, cut, page);
    const cc = new CutCaster(P, cut, page, SCALE, hf.min * SCALE, "bilinear");
    const rnd = prng(77);
    const W = P.win.width;
    const H = P.win.height;
    let compared = 0;
    for (let i = 0; i < 1500; i++) {
      const [o, d] = randomRays(i, rnd);
      const got = cc.cast(o, d);
      const want = castRay(hf, "bilinear", [o[0] - 0.5, o[1] - 0.5, o[2]], d);
      const inRing = (x: number, y: number) => x < 0.5 || y < 0.5 || x > W - 0.5 || y > H - 0.5;
      if (got && inRing(got.position[0], got.position[1])) continue; // the outer half texel: clamped here, outside there
      compared++;
      expect(got === null).toBe(want === null);
      if (got && want) expect(Math.abs(got.t - want.t)).toBeLessThanOrEqual(1e-6 * (1 + want.t));
    }
    expect(compared).toBeGreaterThan(1200);
  });
});

// ---- wrap (a tileable set): the cast over the period copies against the headless CPU reference ----

const WRAP_TJ = { bounds: [-122.3, 37.0, -122.1, 37.15], minzoom: 12, maxzoom: 14, tileSize: 16 };

/** Frame-unit heights (row 0 north, NaN void) of node key: an exact pattern (the same floats in Python). */
function wrapPage(key: string, T: number): Float32Array {
  const [z, x, y] = parseKey(key);
  const h = new Float32Array(T * T);
  for (let r = 0; r < T; r++)
    for (let j = 0; j < T; j++) {
      const v = (j * 7 + r * 13 + z * 31 + x * 3 + y * 5) % 97;
      h[r * T + j] = (j * r + x + y) % 41 === 3 ? NaN : v * 0.25 + ((x * 17 + y * 29 + z * 11) % 23);
    }
  return h;
}

const WRAP_PY = `
import json, sys
import numpy as np
from server.headless.stream_render import pyramid_from_tilejson
from tests.render import stream_reference as SR
a = json.load(sys.stdin)
p = pyramid_from_tilejson(a["tilejson"])
T = p.tile_size
def page(z, x, y):
    r, j = np.mgrid[0:T, 0:T]
    v = ((j * 7 + r * 13 + z * 31 + x * 3 + y * 5) % 97).astype(np.float64) * 0.25 + ((x * 17 + y * 29 + z * 11) % 23)
    v[(j * r + x + y) % 41 == 3] = np.nan
    return v.astype(np.float32)[::-1]
drawn = [tuple(d) for d in a["drawn"]]
c = SR.CutCaster(p, drawn, [page(*d) for d in drawn], a["z_floor"], a["surface"], wrap=True)
o, d = np.array(a["o"], float), np.array(a["d"], float)
v = SR.cut_reference(c, o, d, delta=1e-6, pos_tol=1e-3)
print(json.dumps({"hit": v.hit.tolist(), "t": [x if x == x else None for x in v.t.tolist()],
                  "ambiguous": v.ambiguous.tolist()}))
`;

describe("cast over a wrapping (tileable) cut", () => {
  it("equals the headless reference (stream_reference.CutCaster, wrap) on rays across the seams and many copies", async () => {
    const { spawnSync } = await import("node:child_process");
    const { join, resolve } = await import("node:path");
    const repo = resolve(__dirname, "../..");
    const p = pyramidFromTileJson(WRAP_TJ);
    const T = p.tileSize;
    const r = p.ranges[p.maxzoom - p.minzoom];
    // one level at max zoom (same-zoom pages across the seams) beside a coarser corner: refine all
    // of zoom 13 but its first tile
    const z13 = p.ranges[1];
    const drawn: { z: number; x: number; y: number }[] = [];
    for (let y = z13.y0; y <= z13.y1; y++)
      for (let x = z13.x0; x <= z13.x1; x++) {
        if (x === z13.x0 && y === z13.y0) drawn.push({ z: 13, x, y });
        else for (const [z, cx, cy] of children(p, 13, x, y)) drawn.push({ z, x: cx, y: cy });
      }
    expect(drawn.some((d) => d.z === 14 && d.x === r.x1)).toBe(true);
    const W = p.win.width;
    const H = p.win.height;
    const rnd = prng(77);
    const o: number[][] = [];
    const d: number[][] = [];
    for (let i = 0; i < 600; i++) {
      // from above the window's east / north part, down and outwards across the seams (a third
      // towards far copies, low)
      const far = i % 3 === 0;
      const a = [W * (0.5 + 0.6 * rnd()), H * (0.5 + 0.6 * rnd()), 40 + 30 * rnd()];
      const b = [a[0] + (far ? 4 : 0.6) * W * (rnd() - 0.3), a[1] + (far ? 4 : 0.6) * H * (rnd() - 0.3), far ? 10 : 5 * rnd()];
      const v = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
      const n = Math.hypot(...v);
      o.push(a);
      d.push(v.map((c) => c / n));
    }
    for (const surface of ["voxel", "bilinear"] as const) {
      const zFloor = -1;
      const input = JSON.stringify({ tilejson: WRAP_TJ, drawn: drawn.map((k) => [k.z, k.x, k.y]), surface, z_floor: zFloor, o, d });
      const py = spawnSync(join(repo, ".venv", "bin", "python"), ["-c", WRAP_PY], { cwd: repo, input, encoding: "utf8", maxBuffer: 1 << 26 });
      if (py.status !== 0) throw new Error(`python: ${py.stderr}`);
      const want = JSON.parse(py.stdout) as { hit: boolean[]; t: (number | null)[]; ambiguous: boolean[] };
      const c = new CutCaster(p, drawn, (k) => wrapPage(k, T), 1, zFloor, surface, true);
      let hits = 0;
      let decided = 0;
      const bad: unknown[] = [];
      const copies = new Set<string>();
      o.forEach((oi, i) => {
        if (want.ambiguous[i]) return;
        decided += 1;
        const h = c.cast(oi, d[i]);
        if ((h !== null) !== want.hit[i] || (h && Math.abs(h.t - want.t[i]!) > 1e-6 * Math.max(1, h.t))) bad.push([i, h?.t, want.t[i]]);
        if (h) {
          hits += 1;
          copies.add(`${Math.floor(h.position[0] / W)},${Math.floor(h.position[1] / H)}`);
        }
      });
      expect(bad.slice(0, 5)).toEqual([]);
      expect(decided).toBeGreaterThan(570);
      expect(hits).toBeGreaterThan(300);
      expect(copies.size).toBeGreaterThanOrEqual(4);
      // heights repeat with the period
      for (let i = 0; i < 50; i++) {
        const [x, y] = [W * rnd(), H * rnd()];
        const h0 = c.heightAt(x, y);
        if (h0 === h0) expect(c.heightAt(x - 2 * W, y + 3 * H)).toBeCloseTo(h0, 9);
      }
    }
  }, 120_000);
});
