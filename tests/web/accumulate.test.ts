/**
 * The anti-aliasing sequence and the page's sample count (web/src/gl/accumulate.ts,
 * web/src/gl/scene_params.ts aaJitter). With HEIGHTCAST_AA_DUMP=<out.json> it also writes the
 * first 64 offsets for tests/render/test_aa.py, which holds the headless aa_jitter to them.
 */
import { writeFileSync } from "node:fs";
import { describe, expect, it } from "vitest";
import { DEFAULT_SAMPLES, MAX_SAMPLES, samplesFromQuery } from "../../web/src/gl/accumulate";
import { aaJitter } from "../../web/src/gl/scene_params";

describe("aaJitter", () => {
  const pts = Array.from({ length: 64 }, (_, k) => aaJitter(k));
  it("starts at the pixel centre and stays inside the pixel", () => {
    expect(pts[0]).toEqual([0, 0]);
    for (const [x, y] of pts) {
      expect(x).toBeGreaterThanOrEqual(-0.5);
      expect(x).toBeLessThan(0.5);
      expect(y).toBeGreaterThanOrEqual(-0.5);
      expect(y).toBeLessThan(0.5);
    }
    if (process.env.HEIGHTCAST_AA_DUMP) writeFileSync(process.env.HEIGHTCAST_AA_DUMP, JSON.stringify(pts));
  });
  it("spreads its first 16 samples over the pixel: every 2x2 quadrant gets 3..5, no two closer than 0.1 px", () => {
    const first = pts.slice(0, 16);
    const quad = [0, 0, 0, 0];
    for (const [x, y] of first) quad[(x < 0 ? 0 : 1) + (y < 0 ? 0 : 2)]++;
    for (const q of quad) expect(q).toBeGreaterThanOrEqual(3);
    for (const q of quad) expect(q).toBeLessThanOrEqual(5);
    let dmin = Infinity;
    for (let i = 0; i < 16; i++)
      for (let j = 0; j < i; j++) dmin = Math.min(dmin, Math.hypot(first[i][0] - first[j][0], first[i][1] - first[j][1]));
    expect(dmin).toBeGreaterThan(0.1);
  });
});

describe("samplesFromQuery", () => {
  it("takes ?samples=N, defaults to DEFAULT_SAMPLES, and to 1 on a test-hook page", () => {
    expect(samplesFromQuery("")).toEqual({ samples: DEFAULT_SAMPLES, error: null });
    expect(samplesFromQuery("?testhook=1")).toEqual({ samples: 1, error: null });
    expect(samplesFromQuery("?testhook=1&samples=8")).toEqual({ samples: 8, error: null });
    expect(samplesFromQuery(`?samples=${MAX_SAMPLES}`).samples).toBe(MAX_SAMPLES);
  });
  it("refuses a value outside 1..MAX_SAMPLES in one line naming it, keeping the default", () => {
    for (const bad of ["0", "65", "2.5", "lots", ""]) {
      const r = samplesFromQuery(`?samples=${bad}`);
      expect(r.samples).toBe(DEFAULT_SAMPLES);
      expect(r.error).toContain(JSON.stringify(bad));
    }
  });
});
