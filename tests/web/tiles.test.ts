import { describe, expect, it } from "vitest";
import {
  groundMetresPerTexel,
  lonLatToTexel,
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

  it("gives ground metres per texel: Mercator resolution times cos(latitude)", () => {
    const win = windowForBounds(JACKSBORO, 12);
    const m = groundMetresPerTexel(win);
    expect(m).toBeCloseTo(resolution(12) * Math.cos((36.35 * Math.PI) / 180), 0);
    expect(resolution(0)).toBeCloseTo(156543.03392804097, 6);
  });
});

describe("tile URLs", () => {
  it("fills URL templates", () => {
    expect(tileUrl("/api/datasets/a/height/{z}/{x}/{y}.png", 3, 4, 5)).toBe("/api/datasets/a/height/3/4/5.png");
  });
});
