/**
 * Residency on the 32,768²-post synthetic set (`python -m ingest.synthetic --side 32768`): the
 * viewer's default view converges inside small budgets, fetching a small fraction of the tiles
 * that loading the whole fine level would.
 */
import { describe, expect, it } from "vitest";
import { defaultView, type SceneBox } from "../../web/src/camera";
import { bytesPerPage, MIB } from "../../web/src/stream/budget";
import { metresToFrame, pyramidFromTileJson } from "../../web/src/stream/quadtree";
import { Residency } from "../../web/src/stream/residency";
import { streamCamera } from "../../web/src/stream/view";
import { mercatorToLonLat, ORIGIN_SHIFT } from "../../web/src/tiles";

// ingest.synthetic's default set: z17 tiles x 20992..21119, y 50944..51071 (make_terrain(32768))
const Z = 17;
const span = (2 * ORIGIN_SHIFT) / 2 ** Z;
const [west, north] = mercatorToLonLat(-ORIGIN_SHIFT + 20992 * span, ORIGIN_SHIFT - 50944 * span);
const [east, south] = mercatorToLonLat(-ORIGIN_SHIFT + 21120 * span, ORIGIN_SHIFT - 51072 * span);
const TJ = { bounds: [west, south, east, north], minzoom: 10, maxzoom: Z, tileSize: 256, color_tiles: ["c"] };
const P = pyramidFromTileJson(TJ);
const HR: [number, number] = [metresToFrame(P, 81.06), metresToFrame(P, 1641.75)]; // its metadata min/max
const BOX: SceneBox = { width: P.win.width, height: P.win.height, zmin: HR[0], zmax: HR[1] };
const FINE_TILES = 128 * 128;

function converge(budgetMB: number, w: number, h: number, near = false) {
  const r = new Residency(P, { heightRange: HR, budgetMB });
  const fit = defaultView(BOX, { aspect: w / h, visible: { x0: -1, x1: 1, y0: -1, y1: 1 } });
  // near: 2 km from a point 1 km up in the middle of the set, 10° down (a low oblique view)
  const v = near ? { ...fit, target: [16384, 16384, metresToFrame(P, 1000)] as [number, number, number], distance: 2000, elevation: 10 } : fit;
  const cam = streamCamera(v, w, h, BOX);
  let fetched = 0;
  let peak = 0;
  let u = r.update(cam);
  for (let i = 0; i < 100 && u.queue.length > 0; i++) {
    fetched += u.queue.length;
    peak = Math.max(peak, u.residentBytes + u.pendingBytes);
    for (const n of u.queue) r.landed(n.key);
    u = r.update(cam);
  }
  return { u, fetched, peak, r };
}

describe("default view of a 32,768² set", () => {
  it("is the one max-zoom window of 32,768² texels with z10..z17", () => {
    expect([P.win.width, P.win.height]).toEqual([32768, 32768]);
    expect(P.ranges[0]).toEqual({ x0: 164, y0: 398, x1: 164, y1: 398 });
  });

  for (const [budget, w, h] of [[192, 1920, 1080], [64, 1920, 1080], [64, 1280, 720]] as const) {
    it(`converges inside ${budget} MiB at ${w}×${h}, fetching ≥ 10× fewer tiles than the fine level`, () => {
      const { u, fetched, peak, r } = converge(budget, w, h);
      expect(u.complete).toBe(true);
      expect(u.holes).toBe(false);
      expect(peak).toBeLessThanOrEqual(budget * MIB);
      expect(r.residentKeys().length * bytesPerPage(256)).toBeLessThanOrEqual(budget * MIB);
      expect(fetched * 10).toBeLessThanOrEqual(FINE_TILES);
      const zooms = [...new Set(u.drawn.map((n) => n.z))].sort();
      console.log(`${budget} MiB ${w}x${h}: ${u.wanted.length} wanted, ${fetched} fetched (of ${FINE_TILES} fine tiles), ` +
        `${r.residentKeys().length} resident = ${(u.residentBytes / MIB).toFixed(1)} MiB, drawn zooms ${zooms.join(",")}`);
    });
  }

  it("a low oblique view wants more than 64 MiB: it draws the coarse-first prefix that fits, no holes", () => {
    const { u, peak, r } = converge(64, 1920, 1080, true);
    const all = converge(1e5, 1920, 1080, true);
    expect(all.u.complete).toBe(true);
    expect(all.u.wanted.length).toBeGreaterThan(r.capacity); // the wanted cut does not fit
    expect(u.complete).toBe(false);
    expect(u.queue.length).toBe(0); // a steady state: nothing evicted and fetched again
    expect(u.holes).toBe(false);
    // the budget holds the finest cut, not its ancestors: most pages are drawn
    expect(u.drawn.length).toBeGreaterThan(0.8 * r.capacity);
    expect(peak).toBeLessThanOrEqual(64 * MIB);
    expect(r.residentKeys().length).toBe(r.capacity); // the budget is used, not exceeded
    console.log(`low view: ${all.u.wanted.length} wanted (${(all.u.residentBytes / MIB).toFixed(0)} MiB converged), ` +
      `64 MiB draws ${u.drawn.length} pages, zooms ${[...new Set(u.drawn.map((n) => n.z))].sort((a, b) => a - b).join(",")}`);
  });
});
