import { describe, expect, it } from "vitest";
import type { ViewState } from "../../web/src/camera";
import {
  geoToTexel,
  heightScale,
  sampleOffset,
  sceneBox,
  texelToGeo,
  texelVectorMetres,
  viewFromGeo,
  viewToGeo,
  type TexelFrame,
} from "../../web/src/frames";
import { lonLatToTexel, windowForBounds } from "../../web/src/tiles";

// Jacksboro's bounds at zoom 11 (about 66 m per texel at 33° N)
const win = windowForBounds([-98.25, 33.15, -98.1, 33.3], 11, 256);
const frame = (surface: "bilinear" | "voxel", exaggeration = 2): TexelFrame => ({ win, metresPerTexel: 64.9, exaggeration, surface });

describe("frames: texels ↔ the ground", () => {
  it("scales heights by the exaggeration over the ground metres per texel", () => {
    expect(heightScale(frame("bilinear", 2))).toBeCloseTo(2 / 64.9, 12);
    expect(texelVectorMetres([1, 2, 2 / 64.9], frame("voxel", 2))).toEqual([64.9, 129.8, 1]);
  });

  it("puts a bilinear sample's footprint centre half a texel from its grid point, a voxel's at it", () => {
    expect(sampleOffset("bilinear")).toBe(0.5);
    expect(sampleOffset("voxel")).toBe(0);
    // the same ground point is half a texel lower-left in the bilinear frame
    const g = { lon: -98.2, lat: 33.2, height: 250 };
    const b = geoToTexel(g, frame("bilinear"));
    const v = geoToTexel(g, frame("voxel"));
    expect(v[0] - b[0]).toBeCloseTo(0.5, 9);
    expect(v[1] - b[1]).toBeCloseTo(0.5, 9);
    expect(b[2]).toBeCloseTo(250 * (2 / 64.9), 12);
    // and the voxel frame is tiles.ts's texel grid
    const [x, y] = lonLatToTexel(win, g.lon, g.lat);
    expect(v[0]).toBe(x);
    expect(v[1]).toBe(y);
  });

  for (const surface of ["bilinear", "voxel"] as const) {
    it(`round-trips points and views (${surface})`, () => {
      const f = frame(surface, 3);
      const p: [number, number, number] = [123.25, 45.5, 17];
      const g = texelToGeo(p, f);
      const back = geoToTexel(g, f);
      for (let k = 0; k < 3; k++) expect(back[k]).toBeCloseTo(p[k], 8);
      const v: ViewState = { target: p, distance: 250, azimuth: -37, elevation: 20, fovy: 45, projection: "orthographic" };
      const gv = viewToGeo(v, f);
      expect(gv.distance).toBeCloseTo(250 * 64.9, 9);
      expect(gv.target.height).toBeCloseTo(17 / (3 / 64.9), 9);
      expect([gv.azimuth, gv.elevation, gv.fovy, gv.projection]).toEqual([-37, 20, 45, "orthographic"]);
      const v2 = viewFromGeo(gv, f);
      for (let k = 0; k < 3; k++) expect(v2.target[k]).toBeCloseTo(p[k], 8);
      expect(v2.distance).toBeCloseTo(250, 9);
    });
  }

  it("keeps a ground view when the exaggeration or the surface model changes the texels", () => {
    const gv = viewToGeo({ target: [200, 150, 10], distance: 300, azimuth: 10, elevation: 30, fovy: 45, projection: "perspective" }, frame("bilinear", 2));
    const other = viewFromGeo(gv, frame("voxel", 4));
    expect(other.target[2]).toBeCloseTo(20, 9); // twice the exaggeration, twice the texels
    expect(other.target[0]).toBeCloseTo(200.5, 8);
    expect(viewToGeo(other, frame("voxel", 4)).target.lat).toBeCloseTo(gv.target.lat, 12);
  });

  it("boxes a level's heights in texels", () => {
    const f = frame("bilinear", 2);
    expect(sceneBox(f, -10, 500)).toEqual({ width: win.width, height: win.height, zmin: -10 * heightScale(f), zmax: 500 * heightScale(f) });
  });
});
