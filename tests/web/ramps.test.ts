import { describe, expect, it } from "vitest";
import { colourByElevation, rampAt } from "../../web/src/ramps";
import { leafCells } from "../../web/src/gl/renderer";

describe("colour ramps", () => {
  it("hits the end stops and stays in range", () => {
    expect(rampAt("grey", 0)).toEqual([30, 30, 30]);
    expect(rampAt("grey", 1)).toEqual([235, 235, 235]);
    expect(rampAt("grey", 2)).toEqual([235, 235, 235]);
    expect(rampAt("grey", 0.5)).toEqual([133, 133, 133]);
  });
  it("colours by elevation, voids transparent", () => {
    const c = colourByElevation(new Float32Array([0, 100, NaN]), 0, 100, "grey");
    expect([...c.subarray(0, 4)]).toEqual([30, 30, 30, 255]);
    expect([...c.subarray(4, 8)]).toEqual([235, 235, 235, 255]);
    expect(c[11]).toBe(0);
  });
});

describe("leaf cells", () => {
  it("are the samples for voxel and wrap, one fewer each way for bilinear", () => {
    expect(leafCells(10, 7, "voxel", false)).toEqual([10, 7]);
    expect(leafCells(10, 7, "bilinear", false)).toEqual([9, 6]);
    expect(leafCells(16, 16, "bilinear", true)).toEqual([16, 16]);
  });
});
