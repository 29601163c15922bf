import { describe, expect, it } from "vitest";
import { colourByElevation, rampAt } from "../../web/src/ramps";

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
