import { describe, expect, it } from "vitest";
import { fmt, formatHash, parseHash, type HashState } from "../../web/src/hash";
import { defaultSettings } from "../../web/src/settings";

describe("hash state", () => {
  it("round-trips a full state", () => {
    const state: HashState = {
      dataset: "ds 42/x",
      view: { target: { lon: 123.5, lat: 45.25, height: 7.125 }, distance: 812.75, azimuth: -37.5, elevation: 12.25, fovy: 40, projection: "orthographic" },
      settings: {
        ...defaultSettings(),
        mode: "classic",
        surface: "voxel",
        exaggeration: 3.5,
        light: "point",
        pointLight: [10, 20, 300],
        shadows: "penumbra",
        water: true,
        waterLevel: 312.5,
        ramp: "grey",
        debug: "fetches",
        sunAzimuth: 120,
        sunElevation: 10,
      },
    };
    const text = formatHash(state);
    expect(text.startsWith("#")).toBe(true);
    expect(parseHash(text)).toEqual(state);
    expect(formatHash(parseHash(text))).toBe(text);
  });

  it("leaves defaults out and reads an empty hash as all defaults", () => {
    expect(formatHash({ dataset: null, view: null, settings: defaultSettings() })).toBe("#");
    expect(parseHash("")).toEqual({ dataset: null, view: null, settings: defaultSettings() });
  });

  it("ignores unknown keys and unreadable values", () => {
    const s = parseHash("#mode=warp&exaggeration=abc&v=1,2,3&water=yes&zzz=1&surface=voxel&ex=");
    expect(s.settings.mode).toBe(defaultSettings().mode);
    expect(s.settings.exaggeration).toBe(defaultSettings().exaggeration);
    expect(s.settings.water).toBe(false);
    expect(s.settings.surface).toBe("voxel");
    expect(s.view).toBeNull();
    expect(parseHash("#v=1,2,3,-5,0,0,45").view).toBeNull(); // negative distance
  });

  it("keeps 10 significant digits (lon/lat to about a centimetre)", () => {
    expect(fmt(-84.123456789123)).toBe("-84.12345679");
    expect(fmt(-0.000123456789123)).toBe("-0.0001234567891");
    expect(fmt(100)).toBe("100");
  });
});
