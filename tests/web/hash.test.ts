import { describe, expect, it } from "vitest";
import { defaultView, eyeOf } from "../../web/src/camera";
import { viewFromGeo, viewToGeo, type TexelFrame } from "../../web/src/frames";
import { fmt, formatHash, hashAzimuth, parseHash, type HashState } from "../../web/src/hash";
import { defaultSettings } from "../../web/src/settings";
import { windowForBounds } from "../../web/src/tiles";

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

  it("keeps 12 significant digits (lon/lat to about 0.1 mm)", () => {
    expect(fmt(-84.12345678912345)).toBe("-84.1234567891");
    expect(fmt(-0.000123456789123456)).toBe("-0.000123456789123");
    expect(fmt(100)).toBe("100");
  });

  it("keeps the v= azimuth of links written before the viewer used bearings (counter-clockwise from east)", () => {
    // a link as the viewer has always written it: eye to the south is −90 in the hash
    const s = parseHash("#v=-98.2,33.2,300,5000,-90,45,45");
    expect(s.view!.azimuth).toBe(180);
    const frame: TexelFrame = { win: windowForBounds([-98.3, 33.1, -98.1, 33.3], 11, 256), metresPerTexel: 70, exaggeration: 2, surface: "bilinear" };
    // every hash azimuth puts the eye where the old code put it: cos/sin of the angle from east
    for (const a of [-179.5, -90, -37.5, 0, 12.25, 90, 135, 180]) {
      const v = viewFromGeo(parseHash(`#v=-98.2,33.2,300,5000,${a},30,45`).view!, frame);
      const eye = eyeOf(v);
      const r = (a * Math.PI) / 180;
      const flat = v.distance * Math.cos((30 * Math.PI) / 180);
      expect(eye[0] - v.target[0]).toBeCloseTo(flat * Math.cos(r), 6);
      expect(eye[1] - v.target[1]).toBeCloseTo(flat * Math.sin(r), 6);
      // and writes it back as it was
      expect(formatHash({ dataset: null, view: viewToGeo(v, frame), settings: defaultSettings() })).toContain(`,${fmt(a)},30,45&`);
    }
    // the fitted default view (eye to the south) is written −90, as before
    const geo = viewToGeo(defaultView({ width: 100, height: 80, zmin: 0, zmax: 10 }), frame);
    expect(formatHash({ dataset: null, view: geo, settings: defaultSettings() }).split("v=")[1].split(",")[4]).toBe("-90");
  });

  it("converts azimuths both ways with one function, into (−180°, 180°]", () => {
    for (const a of [-270, -180, -90, -37.5, 0, 90, 179, 180, 270, 450]) {
      const b = hashAzimuth(a);
      expect(b).toBeGreaterThan(-180);
      expect(b).toBeLessThanOrEqual(180);
      const back = hashAzimuth(b);
      expect(Math.cos(((back - a) * Math.PI) / 180)).toBeCloseTo(1, 12);
    }
    // a bearing as orbit leaves it, within (−180°, 180°], comes back as it was
    for (const b of [-179.5, -156, -90, 0, 45.25, 179, 180]) expect(hashAzimuth(hashAzimuth(b))).toBeCloseTo(b, 9);
    expect(hashAzimuth(-90)).toBe(180);
    expect(hashAzimuth(180)).toBe(-90);
    expect(hashAzimuth(0)).toBe(90);
    expect(hashAzimuth(90)).toBe(0);
  });
});
