import { describe, expect, it } from "vitest";
import { castRay, finiteRange, surfaceHeight, type Heightfield } from "../../web/src/raycast_cpu";
import type { Surface } from "../../web/src/settings";
import { prng as rng } from "./prng";


function field(w: number, h: number, rand: () => number, voids = 0.1): Heightfield {
  const heights = new Float32Array(w * h).map(() => (rand() < voids ? NaN : Math.round(rand() * 800) / 4));
  const [min, max] = finiteRange(heights);
  return { heights, width: w, height: h, scale: 0.05, min, max };
}

/** Referee: march in tiny steps and report the first point under the surface (inside the box, not over a hole). */
function march(hf: Heightfield, surface: Surface, o: number[], d: number[], step = 1e-3): number | null {
  const bx = surface === "voxel" ? hf.width : hf.width - 1;
  const by = surface === "voxel" ? hf.height : hf.height - 1;
  for (let t = 0; t < 200; t += step) {
    const x = o[0] + d[0] * t;
    const y = o[1] + d[1] * t;
    const z = o[2] + d[2] * t;
    if (x < 0 || y < 0 || x > bx || y > by || z < hf.min * hf.scale) continue;
    const h = surfaceHeight(hf, surface, x, y) * hf.scale;
    if (!Number.isNaN(h) && z <= h) return t;
  }
  return null;
}

describe("CPU ray cast", () => {
  for (const surface of ["voxel", "bilinear"] as const) {
    it(`agrees with a fine march on random rays over a random map (${surface})`, () => {
      const rand = rng(surface === "voxel" ? 1 : 2);
      const hf = field(9, 7, rand);
      let hits = 0;
      for (let k = 0; k < 300; k++) {
        const o = [rand() * 14 - 2.5, rand() * 12 - 2.5, hf.max * hf.scale + 0.5 + rand() * 3];
        const target = [rand() * 9, rand() * 7, rand() * hf.max * hf.scale];
        const d = target.map((v, i) => v - o[i]);
        const n = Math.hypot(d[0], d[1], d[2]);
        const dir = d.map((v) => v / n);
        const hit = castRay(hf, surface, o, dir);
        const ref = march(hf, surface, o, dir);
        if (ref === null) {
          expect(hit).toBeNull();
        } else {
          expect(hit).not.toBeNull();
          expect(Math.abs(hit!.t - ref)).toBeLessThan(2e-3);
          hits++;
        }
      }
      expect(hits).toBeGreaterThan(50);
    });
  }

  it("hits a flat map looking straight down at the sample height, in the right cell", () => {
    const heights = new Float32Array(16).fill(100);
    heights[1 * 4 + 2] = 200; // row 1 (from the south), column 2
    const hf: Heightfield = { heights, width: 4, height: 4, scale: 0.1, min: 100, max: 200 };
    const hit = castRay(hf, "voxel", [2.5, 1.5, 50], [0, 0, -1])!;
    expect(hit.cell).toEqual([2, 1]);
    expect(hit.position[2]).toBeCloseTo(20, 12);
    const side = castRay(hf, "voxel", [0.2, 1.5, 15], [1, 0, 0])!;
    expect(side.position[0]).toBeCloseTo(2, 12); // the column's west wall
  });

  it("passes through holes and misses outside the box", () => {
    const heights = new Float32Array(4).fill(NaN);
    const hf: Heightfield = { heights, width: 2, height: 2, scale: 1, min: 0, max: 0 };
    expect(castRay(hf, "voxel", [1, 1, 5], [0, 0, -1])).toBeNull();
    const solid: Heightfield = { ...hf, heights: new Float32Array(4).fill(1), min: 1, max: 1 };
    expect(castRay(solid, "voxel", [5, 5, 5], [0, 0, -1])).toBeNull();
    expect(castRay(solid, "bilinear", [0.5, 0.5, 5], [0, 0, -1])!.position[2]).toBeCloseTo(1, 12);
  });
});
