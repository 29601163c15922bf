import { describe, expect, it } from "vitest";
import { formatHash, parseHash } from "../../web/src/hash";
import { defaultSettings, MODES } from "../../web/src/settings";
import { prng } from "./prng";
import { clampSplit, dividerColumn, exactMode, formatSplit, parseSplit, splitFromPointer, splitLabels, splitParts, splitRects, splitSettings } from "../../web/src/split";

describe("split view geometry", () => {
  it("partitions the drawing at the divider: classic columns [0, d), exact [d, width)", () => {
    expect(splitRects(0.5, 160, 120)).toEqual({ left: [0, 0, 80, 120], right: [80, 0, 80, 120] });
    expect(splitRects(0.25, 161, 7)).toEqual({ left: [0, 0, 40, 7], right: [40, 0, 121, 7] });
    expect(splitRects(0, 48, 36)).toEqual({ left: [0, 0, 0, 36], right: [0, 0, 48, 36] });
    expect(splitRects(1, 48, 36)).toEqual({ left: [0, 0, 48, 36], right: [48, 0, 0, 36] });
    for (let w = 1; w < 300; w += 7) {
      for (const f of [0, 0.01, 0.3333, 0.5, 0.77, 0.999, 1]) {
        const { left, right } = splitRects(f, w, 10);
        expect(left[2] + right[2]).toBe(w);
        expect(right[0]).toBe(left[2]);
        expect(Math.abs(left[2] - f * w)).toBeLessThanOrEqual(0.5);
      }
    }
  });

  it("clamps the divider into the drawing (a pointer past either edge, a fraction out of range)", () => {
    expect(clampSplit(-0.2)).toBe(0);
    expect(clampSplit(1.7)).toBe(1);
    expect(clampSplit(Number.NaN)).toBe(0.5);
    expect(dividerColumn(3, 100)).toBe(100);
    expect(dividerColumn(-1, 100)).toBe(0);
    expect(splitFromPointer(50, 100, 400)).toBe(0);
    expect(splitFromPointer(600, 100, 400)).toBe(1);
    expect(splitFromPointer(200, 100, 400)).toBe(0.25);
    expect(splitFromPointer(200, 100, 0)).toBe(0.5);
  });

  it("draws classic left and the chosen exact mode right (maxmip when classic is chosen)", () => {
    for (const mode of MODES) {
      const s = { ...defaultSettings(), mode, split: 0.4, shadows: "penumbra" as const };
      const [l, r] = splitParts(s, 100, 50);
      expect(l.settings.mode).toBe("classic");
      expect(r.settings.mode).toBe(mode === "classic" ? "maxmip" : mode);
      expect(r.settings.mode).toBe(exactMode(mode));
      // the parts draw as plain frames with everything else as chosen
      expect(l.settings.split).toBeNull();
      expect(r.settings.split).toBeNull();
      expect(l.settings.shadows).toBe("penumbra");
      expect(l.rect).toEqual([0, 0, 40, 50]);
      expect(r.rect).toEqual([40, 0, 60, 50]);
      expect(splitLabels(mode).right).toBe(`exact · ${exactMode(mode)}`);
    }
    expect(splitSettings({ ...defaultSettings(), mode: "dda", split: 0.5 }).map((s) => s.mode)).toEqual(["classic", "dda"]);
    const off = { ...defaultSettings(), mode: "dda" as const };
    expect(splitSettings(off)).toEqual([off]);
    expect(splitParts(off, 100, 50)).toEqual([{ settings: off, rect: null }]);
  });

  it("round-trips through the hash as sv=; old links (no sv) have no split", () => {
    expect(parseHash("#ds=x&mode=dda").settings.split).toBeNull();
    expect(formatHash({ dataset: "x", view: null, settings: defaultSettings() })).toBe("#ds=x");
    const on = { ...defaultSettings(), split: 0.375 };
    const text = formatHash({ dataset: "x", view: null, settings: on });
    expect(text).toBe("#ds=x&sv=0.375");
    expect(parseHash(text).settings).toEqual(on);
    expect(parseHash("#sv=0").settings.split).toBe(0);
    expect(parseHash("#sv=2").settings.split).toBe(1);
    for (const bad of ["", "x", "NaN", " "]) expect(parseHash(`#sv=${bad}`).settings.split).toBeNull();
    expect(parseSplit(null)).toBeNull();
    const rand = prng(15);
    for (let i = 0; i < 500; i++) {
      const f = i === 0 ? 1 : rand();
      const back = parseHash(formatHash({ dataset: null, view: null, settings: { ...defaultSettings(), split: f } })).settings.split!;
      expect(Math.abs(back - f)).toBeLessThanOrEqual(5e-5);
      expect(formatSplit(back)).toBe(formatSplit(f));
    }
  });
});
