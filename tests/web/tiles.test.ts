import { describe, expect, it } from "vitest";
import {
  chooseZoom,
  groundMetresPerTexel,
  lonLatToTexel,
  overviewZoom,
  placeTile,
  placements,
  resolution,
  texelToLonLat,
  tileUrl,
  windowForBounds,
} from "../../web/src/tiles";

const JACKSBORO = [-84.4, 36.2, -84.0, 36.5]; // degrees, roughly the sample's extent

describe("texel windows", () => {
  it("puts lon 0, lat 0 at global pixel (128, 128) at zoom 0", () => {
    const win = windowForBounds([-1e-9, -1e-9, 1e-9, 1e-9], 0);
    expect(win.px0).toBe(128);
    expect(win.py0).toBe(128);
  });

  it("covers the Mercator world with 512² texels at zoom 1", () => {
    const win = windowForBounds([-180, -85.0511287798066, 180, 85.0511287798066], 1);
    expect([win.px0, win.py0, win.width, win.height]).toEqual([0, 0, 512, 512]);
  });

  it("round-trips lon/lat through texel space", () => {
    const win = windowForBounds(JACKSBORO, 12);
    for (const [lon, lat] of [[-84.3, 36.3], [-84.01, 36.49], [-84.39, 36.21]]) {
      const [x, y] = lonLatToTexel(win, lon, lat);
      const [lon2, lat2] = texelToLonLat(win, x, y);
      expect(lon2).toBeCloseTo(lon, 10);
      expect(lat2).toBeCloseTo(lat, 10);
    }
    // texel y grows northwards: the north edge is at y = height
    const [, latTop] = texelToLonLat(win, 0, win.height);
    const [, latBottom] = texelToLonLat(win, 0, 0);
    expect(latTop).toBeGreaterThan(latBottom);
    expect(latTop).toBeGreaterThanOrEqual(36.5);
    expect(latBottom).toBeLessThanOrEqual(36.2);
  });

  it("chooses the finest zoom that fits the texture size, and a coarser overview", () => {
    const z = chooseZoom(JACKSBORO, 0, 16, 4096);
    const win = windowForBounds(JACKSBORO, z);
    const finer = windowForBounds(JACKSBORO, z + 1);
    expect(Math.max(win.width, win.height)).toBeLessThanOrEqual(4096);
    expect(Math.max(finer.width, finer.height)).toBeGreaterThan(4096);
    expect(chooseZoom(JACKSBORO, 0, 9, 4096)).toBe(9);
    expect(overviewZoom(JACKSBORO, 0, z)).toBeLessThan(z);
    expect(chooseZoom(JACKSBORO, 5, 16, 1)).toBe(5);
  });

  it("gives ground metres per texel: Mercator resolution times cos(latitude)", () => {
    const win = windowForBounds(JACKSBORO, 12);
    const m = groundMetresPerTexel(win);
    expect(m).toBeCloseTo(resolution(12) * Math.cos((36.35 * Math.PI) / 180), 0);
    expect(resolution(0)).toBeCloseTo(156543.03392804097, 6);
  });
});

describe("tile placement", () => {
  it("writes every texel of the window exactly once", () => {
    for (const [z, bounds] of [[11, JACKSBORO], [3, [-10, -10, 10, 10]], [9, [-84.3, 36.3, -84.29, 36.31]]] as const) {
      const win = windowForBounds(bounds as number[], z as number);
      const count = new Uint8Array(win.width * win.height);
      for (const p of placements(win)) {
        for (let r = 0; r < p.h; r++) {
          for (let c = 0; c < p.w; c++) count[(win.height - 1 - (p.dstRowFromNorth + r)) * win.width + p.dstX + c]++;
        }
        expect(p.srcX + p.w).toBeLessThanOrEqual(256);
        expect(p.srcY + p.h).toBeLessThanOrEqual(256);
      }
      expect(count.every((n) => n === 1)).toBe(true);
    }
  });

  it("puts tile pixel (gx, gy) at texel (gx − px0, height − 1 − (gy − py0)): rows flipped to south-up", () => {
    const win = windowForBounds(JACKSBORO, 10);
    const tex = new Float32Array(win.width * win.height).fill(-1);
    for (const p of placements(win)) {
      const tile = new Float32Array(256 * 256);
      for (let r = 0; r < 256; r++) for (let c = 0; c < 256; c++) {
        tile[r * 256 + c] = (p.y * 256 + r) * 1e5 + (p.x * 256 + c); // encodes the global pixel
      }
      placeTile(tex, win, tile, 256, p, 1);
    }
    for (const [col, row] of [[0, 0], [win.width - 1, win.height - 1], [3, win.height - 2]]) {
      const v = tex[row * win.width + col];
      const gy = win.py0 + (win.height - 1 - row);
      const gx = win.px0 + col;
      expect(v).toBe(Math.fround(gy * 1e5 + gx));
    }
  });

  it("places multi-channel (RGBA) tiles too", () => {
    const win = { zoom: 1, tileSize: 2, px0: 1, py0: 1, width: 2, height: 2 };
    const ps = placements(win);
    expect(ps.length).toBe(4);
    const tex = new Uint8Array(2 * 2 * 4);
    for (const p of ps) {
      const tile = new Uint8Array(2 * 2 * 4).map((_, i) => p.x * 100 + p.y * 10 + (i >> 2));
      placeTile(tex, win, tile, 2, p, 4);
    }
    // texel (0, 0) is the SOUTH-west: tile (0, 1) pixel (1, 0) → index 1
    expect(tex[0]).toBe(0 * 100 + 1 * 10 + 1);
    // texel (1, 1) is the NORTH-east: tile (1, 0) pixel (0, 1) → index 2
    expect(tex[(1 * 2 + 1) * 4]).toBe(1 * 100 + 0 * 10 + 2);
  });

  it("fills URL templates", () => {
    expect(tileUrl("/api/datasets/a/height/{z}/{x}/{y}.png", 3, 4, 5)).toBe("/api/datasets/a/height/3/4/5.png");
  });
});
