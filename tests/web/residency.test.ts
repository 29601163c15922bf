import { mat4, vec4 } from "gl-matrix";
import { describe, expect, it } from "vitest";
import { eyeOf, rayAt, type SceneBox, type ViewState } from "../../web/src/camera";
import { bytesPerPage, MIB, pagesInBudget } from "../../web/src/stream/budget";
import {
  children,
  metresToFrame,
  nodeKey,
  nodeRect,
  parseKey,
  pyramidFromTileJson,
  roots,
  texelSize,
  type Pyramid,
} from "../../web/src/stream/quadtree";
import { requestOrder, Residency, type NodeInfo, type ResidencyUpdate } from "../../web/src/stream/residency";
import { boxVisible, clipCorners, closestDistance, projectedTexelPx, streamCamera } from "../../web/src/stream/view";
import { prng } from "./prng";

// A 0.35° × 0.3° set near 37° N (about 31 × 33 km), z8..z16: 16,311 × 17,399 max-zoom texels.
const TJ = { bounds: [-122.3, 36.9, -121.95, 37.2], minzoom: 8, maxzoom: 16, tileSize: 256, color_tiles: ["color/{z}/{x}/{y}.png"] };
const P = pyramidFromTileJson(TJ);
const W = P.win.width;
const H = P.win.height;
const HR: [number, number] = [metresToFrame(P, 0), metresToFrame(P, 1500)];
const BOX: SceneBox = { width: W, height: H, zmin: HR[0], zmax: HR[1] };
const CW = 1280;
const CH = 720;

function view(target: [number, number, number], distance: number, azimuth: number, elevation: number, fovy = 45): ViewState {
  return { target, distance, azimuth, elevation, fovy, projection: "perspective" };
}

/** The view from `eye` towards `target` (whatever azimuth convention camera.ts uses: the one eyeOf inverts). */
function look(eye: [number, number, number], target: [number, number, number], fovy = 45): ViewState {
  const [dx, dy, dz] = [0, 1, 2].map((k) => eye[k] - target[k]);
  const distance = Math.hypot(dx, dy, dz);
  const elevation = (Math.asin(dz / distance) * 180) / Math.PI;
  for (const azimuth of [Math.atan2(dy, dx), Math.atan2(dx, dy)].map((a) => (a * 180) / Math.PI)) {
    const v = view(target, distance, azimuth, elevation, fovy);
    const e = eyeOf(v);
    if (Math.hypot(e[0] - eye[0], e[1] - eye[1], e[2] - eye[2]) < 1e-6 * distance) return v;
  }
  throw new Error("no azimuth convention reproduces the eye");
}
/** From `distance` away, `elevation`° up, due south of the target. */
const fromSouth = (target: [number, number, number], distance: number, elevation: number, fovy = 45) => {
  const el = (elevation * Math.PI) / 180;
  return look([target[0], target[1] - distance * Math.cos(el), target[2] + distance * Math.sin(el)], target, fovy);
};
const cam = (v: ViewState) => streamCamera(v, CW, CH, BOX);


function isAncestor(a: NodeInfo, b: NodeInfo): boolean {
  return a.z < b.z && b.x >> (b.z - a.z) === a.x && b.y >> (b.z - a.z) === a.y;
}

/** Land everything requested until nothing is (or `rounds` run out); returns the last update. */
function converge(r: Residency, v: ViewState, rounds = 40): ResidencyUpdate {
  let u = r.update(cam(v));
  for (let i = 0; i < rounds && u.queue.length > 0; i++) {
    for (const n of u.queue) r.landed(n.key);
    u = r.update(cam(v));
  }
  return u;
}

/**
 * Where view rays through a grid of pixels meet the planes z = lo, mid, hi inside the window, the
 * number of drawn rectangles containing each hit (half-open rectangles).
 */
function coverCounts(v: ViewState, drawn: NodeInfo[], nx = 32, ny = 18): number[] {
  const counts: number[] = [];
  const size = Math.hypot(W, H, HR[1] - HR[0]);
  for (let j = 0; j < ny; j++)
    for (let i = 0; i < nx; i++) {
      const ray = rayAt(v, CW / CH, size, ((i + 0.5) / nx) * 2 - 1, ((j + 0.5) / ny) * 2 - 1);
      for (const zp of [HR[0] + 1e-6, (HR[0] + HR[1]) / 2, HR[1] - 1e-6]) {
        if (Math.abs(ray.direction[2]) < 1e-12) continue;
        const t = (zp - ray.origin[2]) / ray.direction[2];
        if (t <= 0) continue;
        const x = ray.origin[0] + t * ray.direction[0];
        const y = ray.origin[1] + t * ray.direction[1];
        if (!(x >= 0 && x < W && y >= 0 && y < H)) continue;
        counts.push(drawn.filter((d) => x >= d.rect.x0 && x < d.rect.x1 && y >= d.rect.y0 && y < d.rect.y1).length);
      }
    }
  return counts;
}

const oblique = look([W * 0.4 - 1900, H * 0.3 - 5300, 2250], [W * 0.4, H * 0.3, 200]);
const overhead = fromSouth([W / 2, H / 2, 0], 3 * Math.max(W, H), 89);

describe("page bytes", () => {
  it("is R32F heights + their full max chain + RGBA8 colour with its mips (docs/imagery.md)", () => {
    for (const [t, border] of [[256, 0], [256, 1], [512, 2], [64, 0]]) {
      const s = t + 2 * border;
      let chain = 0;
      for (let w = s; w >= 1; w = Math.floor(w / 2)) chain += w * w; // GL's floor halving
      expect(bytesPerPage(t, { border })).toBe(4 * chain + 4 * chain);
      expect(bytesPerPage(t, { border, colour: false })).toBe(4 * chain);
    }
    expect(bytesPerPage(256)).toBe(699048);
    expect(pagesInBudget(192, bytesPerPage(256))).toBe(288);
    expect(() => bytesPerPage(0)).toThrow(/tile size .* got 0/);
    expect(() => pagesInBudget(-1, 100)).toThrow(/got -1/);
    // a set without colour tiles: pages without the colour layer, more of them in the budget
    const grey = new Residency(pyramidFromTileJson({ ...TJ, color_tiles: undefined }), { heightRange: HR });
    expect(grey.pageBytes).toBe(bytesPerPage(256, { colour: false }));
    expect(grey.capacity).toBeGreaterThan(new Residency(P, { heightRange: HR }).capacity);
  });
});

describe("quadtree", () => {
  it("tiles the max-zoom window exactly once at every zoom, children inside parents", () => {
    for (let z = P.minzoom; z <= P.maxzoom - 3; z++) {
      const r = P.ranges[z - P.minzoom];
      let area = 0;
      for (let y = r.y0; y <= r.y1; y++)
        for (let x = r.x0; x <= r.x1; x++) {
          const a = nodeRect(P, z, x, y);
          area += (a.x1 - a.x0) * (a.y1 - a.y0);
          let kidArea = 0;
          for (const [cz, cx, cy] of children(P, z, x, y)) {
            const c = nodeRect(P, cz, cx, cy);
            expect(c.x0 >= a.x0 && c.x1 <= a.x1 && c.y0 >= a.y0 && c.y1 <= a.y1).toBe(true);
            kidArea += (c.x1 - c.x0) * (c.y1 - c.y0);
          }
          expect(kidArea).toBe((a.x1 - a.x0) * (a.y1 - a.y0));
        }
      expect(area).toBe(W * H);
    }
    expect(texelSize(P, P.minzoom)).toBe(2 ** 8);
    expect(parseKey(nodeKey(12, 655, 1581))).toEqual([12, 655, 1581]);
    expect(() => pyramidFromTileJson({ ...TJ, bounds: [1, 2, 0, 3] })).toThrow(/bounds .*\[1,2,0,3\]/);
    expect(() => pyramidFromTileJson({ ...TJ, minzoom: 17 })).toThrow(/minzoom 17/);
  });
});

describe("screen-space error", () => {
  it("refines a node iff its projected texel t·f/d exceeds sse (f = height / 2 tan(fovy/2), d to the box)", () => {
    for (const v of [oblique, overhead, look([W * 0.7 + 800, H * 0.6 + 400, 480], [W * 0.7, H * 0.6, 400], 60)]) {
      const r = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
      const u = r.update(cam(v)); // from empty with room for all: the queue is the whole wanted tree
      expect(u.queue.length).toBe(u.needed);
      const inTree = new Set(u.queue.map((n) => n.key));
      const f = CH / (2 * Math.tan((v.fovy * Math.PI) / 360));
      const eye = eyeOf(v);
      let refined = 0;
      for (const n of u.queue) {
        const d = closestDistance([eye[0], eye[1], eye[2]], { ...n.rect, z0: HR[0], z1: HR[1] });
        expect(n.distance).toBeCloseTo(d, 6);
        expect(n.texelPx).toBeCloseTo((texelSize(P, n.z) * f) / d, 6);
        const kids = children(P, n.z, n.x, n.y).filter(([z, x, y]) => inTree.has(nodeKey(z, x, y)));
        if (n.leaf) expect(n.z === P.maxzoom || n.texelPx <= 1 || kids.length === 0).toBe(true);
        else {
          refined++;
          expect(n.texelPx).toBeGreaterThan(1);
          expect(kids.length).toBeGreaterThan(0);
        }
      }
      expect(refined).toBeGreaterThan(0);
      expect(u.wanted.every((n) => n.leaf)).toBe(true);
    }
  });

  it("flips at the threshold: a root at texel size τ px is a leaf for sse ≥ τ and refined below", () => {
    const r = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    const first = r.update(cam(overhead));
    const root = first.queue[0];
    expect(root.z).toBe(P.minzoom);
    const tau = root.texelPx;
    expect(tau).toBeCloseTo(projectedTexelPx(cam(overhead), 256, root.distance), 9);
    const leafAt = (sse: number) => r.update(cam(overhead), { sse, maxRequests: 0 }).wanted.some((n) => n.key === root.key);
    expect(leafAt(tau * (1 + 1e-9))).toBe(true);
    expect(leafAt(tau * (1 - 1e-9))).toBe(false);
    // a coarser sse wants fewer pages
    const fine = r.update(cam(oblique), { sse: 1, maxRequests: 0 }).wanted.length;
    const coarse = r.update(cam(oblique), { sse: 4, maxRequests: 0 }).wanted.length;
    expect(coarse).toBeLessThan(fine);
  });
});

describe("cameras", () => {
  it("clip corners are the view-projection of the box's eight corners (the culling test's input)", () => {
    const rnd = prng(3);
    const c = cam(oblique);
    for (let i = 0; i < 50; i++) {
      const b = { x0: rnd() * W, x1: 0, y0: rnd() * H, y1: 0, z0: rnd() * 100, z1: 0 };
      [b.x1, b.y1, b.z1] = [b.x0 + rnd() * 3000, b.y0 + rnd() * 3000, b.z0 + rnd() * 500];
      const got = clipCorners(c.viewProj, b);
      let k = 0;
      for (const x of [b.x0, b.x1])
        for (const y of [b.y0, b.y1])
          for (const z of [b.z0, b.z1]) {
            const q = vec4.transformMat4(vec4.create(), vec4.fromValues(x, y, z, 1), c.viewProj as mat4);
            for (let r = 0; r < 4; r++) expect(got[k + r]).toBeCloseTo(q[r], 6);
            k += 4;
          }
      // visible iff some corner is inside, or the box straddles the frustum: at least never
      // culled when a corner is inside
      const inside = [0, 4, 8, 12, 16, 20, 24, 28].some((o) => [0, 1, 2].every((a) => Math.abs(got[o + a]) <= got[o + 3]));
      if (inside) expect(boxVisible(c.viewProj, b)).toBe(true);
    }
  });

  it("orthographic: a texel spans t·H/(2·halfHeight) pixels at any distance", () => {
    const v: ViewState = { ...oblique, projection: "orthographic" };
    const c = cam(v);
    const half = v.distance * Math.tan((v.fovy * Math.PI) / 360);
    expect(c.pixelScale).toBeCloseTo(CH / (2 * half), 9);
    const q = new Residency(P, { heightRange: HR, budgetMB: 1e6 }).update(c).queue;
    expect(q.length).toBeGreaterThan(0);
    for (const n of q) {
      expect(n.texelPx).toBeCloseTo((texelSize(P, n.z) * CH) / (2 * half), 9);
      if (!n.leaf) expect(n.texelPx).toBeGreaterThan(1);
    }
    // one zoom meets sse over the whole picture: every leaf that meets it is at that zoom
    const zs = new Set(q.filter((n) => n.leaf && n.texelPx <= 1).map((n) => n.z));
    expect(zs.size).toBe(1);
  });

  it("strict: folds the picture corner's sec²θ into f, so it wants at least as many pages", () => {
    const loose = cam(oblique);
    const strict = streamCamera(oblique, CW, CH, BOX, [0, 0], true);
    const t = Math.tan((oblique.fovy * Math.PI) / 360);
    expect(strict.pixelScale / loose.pixelScale).toBeCloseTo(1 + (t * CW) / CH * ((t * CW) / CH) + t * t, 9);
    const n = (c: typeof loose) => new Residency(P, { heightRange: HR, budgetMB: 1e6 }).update(c, { maxRequests: 0 }).wanted.length;
    expect(n(strict)).toBeGreaterThan(n(loose));
  });
});

describe("culling", () => {
  it("wants nothing when the camera looks away from the set", () => {
    const r = new Residency(P, { heightRange: HR });
    const away = look([W / 2, -H / 2, 800], [W / 2, -H, 0]); // eye south of the set, looking south
    const u = r.update(cam(away));
    expect([u.wanted.length, u.queue.length, u.drawn.length, u.holes]).toEqual([0, 0, 0, false]);
  });

  it("culls less of the set than the frustum leaves out, and uses a node's subtree height range", () => {
    const r = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    // a corner view: far from all of the set in the picture
    const u = r.update(cam(look([W * 0.1 - 1800, H * 0.1 - 1800, 1500], [W * 0.1, H * 0.1, 0])));
    const area = u.wanted.reduce((s, n) => s + (n.rect.x1 - n.rect.x0) * (n.rect.y1 - n.rect.y0), 0);
    expect(area).toBeGreaterThan(0);
    expect(area).toBeLessThan(W * H);
    // an eye 100 units up, just south of the set, looking 30° above the horizon (its lowest ray
    // 7.5° up) sees only boxes taller than itself
    const up = look([W / 2, -100, 100], [W / 2, -100 + 5000 * Math.cos(Math.PI / 6), 100 + 5000 * Math.sin(Math.PI / 6)]);
    expect(eyeOf(up)[2]).toBeCloseTo(100, 6);
    const r2 = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    expect(r2.update(cam(up), { maxRequests: 0 }).wanted.length).toBeGreaterThan(0);
    for (const [z, x, y] of roots(P)) r2.setSubtreeRange(nodeKey(z, x, y), [HR[0], 50]);
    expect(r2.update(cam(up), { maxRequests: 0 }).wanted.length).toBe(0);
  });
});

describe("request order", () => {
  it("asks coarsest first, then by screen area, then nearest; maxRequests takes a prefix", () => {
    const all = new Residency(P, { heightRange: HR, budgetMB: 1e6 }).update(cam(oblique)).queue;
    expect(all.length).toBeGreaterThan(20);
    const rootKeys = new Set(roots(P).map(([z, x, y]) => nodeKey(z, x, y)));
    expect(rootKeys.has(all[0].key)).toBe(true);
    for (let i = 1; i < all.length; i++) {
      const a = all[i - 1];
      const b = all[i];
      expect(a.z <= b.z).toBe(true);
      if (a.z === b.z) expect(a.areaPx > b.areaPx || (a.areaPx === b.areaPx && a.distance <= b.distance)).toBe(true);
      expect(requestOrder(a, b)).toBeLessThanOrEqual(0);
    }
    const few = new Residency(P, { heightRange: HR, budgetMB: 1e6 }).update(cam(oblique), { maxRequests: 5 }).queue;
    expect(few.map((n) => n.key)).toEqual(all.slice(0, 5).map((n) => n.key));
  });
});

describe("drawn cut", () => {
  it("converges to the wanted cut, covering every visible point of the set exactly once", () => {
    for (const v of [oblique, overhead]) {
      const r = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
      const u = converge(r, v);
      expect(u.queue.length).toBe(0);
      expect(u.complete).toBe(true);
      expect(u.holes).toBe(false);
      expect(new Set(u.drawn.map((n) => n.key))).toEqual(new Set(u.wanted.map((n) => n.key)));
      const counts = coverCounts(v, u.drawn);
      expect(counts.length).toBeGreaterThan(100);
      expect(counts.every((c) => c === 1)).toBe(true);
    }
  });

  it("draws nothing before the roots land, then never leaves a hole", () => {
    const r = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    const u0 = r.update(cam(oblique), { maxRequests: 1 });
    expect(u0.drawn).toEqual([]);
    expect(u0.holes).toBe(true);
    // land the requests in a scrambled order, a few at a time
    const rnd = prng(7);
    let u = r.update(cam(oblique));
    for (let step = 0; step < 400 && !u.complete; step++) {
      const pend = r.pendingKeys();
      const land = pend.filter(() => rnd() < 0.2);
      for (const k of land) r.landed(k);
      u = r.update(cam(oblique));
      const rootsIn = roots(P).every(([z, x, y]) => r.isResident(nodeKey(z, x, y)));
      const counts = coverCounts(oblique, u.drawn, 16, 9);
      expect(counts.every((c) => c <= 1)).toBe(true);
      if (rootsIn) {
        expect(u.holes).toBe(false);
        expect(counts.every((c) => c === 1)).toBe(true);
      }
    }
    expect(u.complete).toBe(true);
  });

  it("keeps a parent drawn, and resident, until every visible child has landed", () => {
    const near = fromSouth([W * 0.4, H * 0.3, 200], 1500, 35);
    // room for the coarse view's pages and a few more
    const probe = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    const coarseCount = converge(probe, overhead).drawn.length + probe.residentKeys().length;
    const r = new Residency(P, { heightRange: HR, budgetMB: coarseCount + 6, pageBytes: MIB });
    converge(r, overhead);
    let u = r.update(cam(near), { maxRequests: 0 });
    const parents = u.drawn.filter((d) => !d.leaf || !u.wanted.some((w) => w.key === d.key));
    expect(parents.length).toBeGreaterThan(0); // drawn nodes the near view refines
    const watched = parents[0];
    let landedKids = 0;
    for (let step = 0; step < 200; step++) {
      u = r.update(cam(near), { maxRequests: 2 });
      const kids = children(P, watched.z, watched.x, watched.y).map(([z, x, y]) => nodeKey(z, x, y));
      const drawnKeys = new Set(u.drawn.map((d) => d.key));
      const kidsIn = kids.filter((k) => r.isResident(k)).length;
      for (const e of u.evict) expect(drawnKeys.has(e)).toBe(false);
      expect(u.holes).toBe(false);
      if (drawnKeys.has(watched.key)) {
        expect(r.isResident(watched.key)).toBe(true);
        expect(kids.some((k) => drawnKeys.has(k))).toBe(false);
      } else if (!u.drawn.some((d) => isAncestor(d, { ...watched, key: watched.key }))) {
        // the watched node's area is drawn finer: through its children (or their descendants)
        expect(u.drawn.some((d) => isAncestor(watched, d))).toBe(true);
        landedKids = Math.max(landedKids, kidsIn);
      }
      // land one pending page at a time: children arrive one by one
      const pend = r.pendingKeys();
      if (pend.length) r.landed(pend[0]);
      if (u.complete) break;
    }
    expect(landedKids).toBeGreaterThan(0); // the watched parent was replaced by its children
  });
});

describe("budget", () => {
  it("never exceeds the budget over a random camera walk, evicting least-recently-needed pages", () => {
    const rnd = prng(20261216);
    const r = new Residency(P, { heightRange: HR, budgetMB: 24 }); // 41 pages
    expect(r.capacity).toBe(Math.floor((24 * MIB) / bytesPerPage(256)));
    let v = oblique;
    let evictions = 0;
    let completes = 0;
    const everDrawn = new Set<string>();
    for (let step = 0; step < 250; step++) {
      if (rnd() < 0.1) v = view([rnd() * W, rnd() * H, rnd() * HR[1]], 200 + rnd() * 3 * W, rnd() * 360, 5 + rnd() * 80);
      else
        v = {
          ...v,
          azimuth: v.azimuth + (rnd() - 0.5) * 20,
          elevation: Math.min(89, Math.max(3, v.elevation + (rnd() - 0.5) * 10)),
          distance: Math.max(100, v.distance * (0.8 + rnd() * 0.4)),
          target: [v.target[0] + (rnd() - 0.5) * 500, v.target[1] + (rnd() - 0.5) * 500, v.target[2]],
        };
      const residentBefore = new Set(r.residentKeys());
      const u = r.update(cam(v), { sse: rnd() < 0.3 ? 3 : 1, maxRequests: 1 + Math.floor(rnd() * 12) });
      expect(u.residentBytes + u.pendingBytes).toBeLessThanOrEqual(u.budgetBytes);
      expect(u.residentBytes).toBe(r.residentKeys().length * r.pageBytes);
      const drawnKeys = new Set(u.drawn.map((d) => d.key));
      expect(drawnKeys.size).toBe(u.drawn.length);
      for (const d of u.drawn) expect(r.isResident(d.key)).toBe(true);
      for (const a of u.drawn) for (const b of u.drawn) expect(isAncestor(a, b)).toBe(false);
      for (const e of u.evict) {
        expect(residentBefore.has(e)).toBe(true);
        expect(r.isResident(e)).toBe(false);
        expect(drawnKeys.has(e)).toBe(false);
        expect(parseKey(e)[0]).toBeGreaterThan(P.minzoom); // roots are pinned
      }
      for (const q of u.queue) expect(r.isPending(q.key) && !r.isResident(q.key)).toBe(true);
      for (let i = 1; i < u.queue.length; i++) expect(requestOrder(u.queue[i - 1], u.queue[i])).toBeLessThanOrEqual(0);
      if (roots(P).every(([z, x, y]) => r.isResident(nodeKey(z, x, y)))) {
        expect(u.holes).toBe(false);
        expect(coverCounts(v, u.drawn, 8, 5).every((c) => c === 1)).toBe(true);
      }
      evictions += u.evict.length;
      if (u.complete) completes++;
      for (const k of drawnKeys) everDrawn.add(k);
      for (const k of r.pendingKeys()) {
        const x = rnd();
        if (x < 0.03) r.failed(k);
        else if (x < 0.6) r.landed(k);
      }
    }
    expect(evictions).toBeGreaterThan(50);
    expect(completes).toBeGreaterThan(0);
    expect(everDrawn.size).toBeGreaterThan(r.capacity);
  });

  it("evicts the least recently needed pages first, and only what the requests need room for", () => {
    const a = fromSouth([W * 0.2, H * 0.2, 100], 2500, 40);
    const c = fromSouth([W * 0.8, H * 0.2, 100], 2500, 40);
    const b = fromSouth([W * 0.5, H * 0.8, 100], 2500, 40);
    const big = new Residency(P, { heightRange: HR, budgetMB: 1e6 });
    converge(big, a);
    const aKeys = new Set(big.residentKeys());
    converge(big, c);
    const acKeys = new Set(big.residentKeys());
    // exactly room for A ∪ C: viewing B must evict, A's pages (needed longer ago) first
    const r = new Residency(P, { heightRange: HR, budgetMB: acKeys.size, pageBytes: MIB });
    converge(r, a);
    converge(r, c);
    expect(new Set(r.residentKeys())).toEqual(acKeys);
    const cNeeded = new Set(r.update(cam(c), { maxRequests: 0 }).wanted.map((n) => n.key));
    const u = r.update(cam(b));
    expect(u.evict.length).toBeGreaterThan(0);
    expect(u.evict.length).toBe(Math.max(0, u.queue.length - (r.capacity - acKeys.size)));
    let seenC = false;
    for (const e of u.evict) {
      const onlyA = aKeys.has(e) && !cNeeded.has(e);
      if (!onlyA) seenC = true;
      else expect(seenC).toBe(false); // no A-only page after a page C still needed
    }
    expect(aKeys.has(u.evict[0])).toBe(true);
  });

  it("rejects a budget below the coarsest level, a bad sse, and unknown pages", () => {
    expect(() => new Residency(P, { heightRange: HR, budgetMB: 0.1 })).toThrow(/budget 0.1 MiB holds 0 pages/);
    expect(() => new Residency(P, { heightRange: HR, sse: 0 })).toThrow(/sse .* got 0/);
    const r = new Residency(P, { heightRange: HR });
    expect(() => r.landed("9/1/2")).toThrow(/9\/1\/2 landed but was not requested/);
  });
});
