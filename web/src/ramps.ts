/**
 * Client-side colour ramps over elevation (metres → RGBA8), for when the dataset's own colour
 * tiles are not wanted. Voids get alpha 0.
 */
import type { Ramp } from "./settings";

type Stops = [number, [number, number, number]][];

const STOPS: Record<Exclude<Ramp, "dataset">, Stops> = {
  terrain: [
    [0.0, [40, 90, 60]],
    [0.25, [96, 150, 80]],
    [0.5, [190, 180, 120]],
    [0.75, [140, 110, 90]],
    [1.0, [250, 250, 250]],
  ],
  grey: [
    [0, [30, 30, 30]],
    [1, [235, 235, 235]],
  ],
  viridis: [
    [0.0, [68, 1, 84]],
    [0.25, [59, 82, 139]],
    [0.5, [33, 145, 140]],
    [0.75, [94, 201, 98]],
    [1.0, [253, 231, 37]],
  ],
};

/** The ramp's colour at s ∈ [0, 1] (clamped), linear between stops. */
export function rampAt(ramp: Exclude<Ramp, "dataset">, s: number): [number, number, number] {
  const stops = STOPS[ramp];
  const x = Math.min(1, Math.max(0, s));
  for (let i = 1; i < stops.length; i++) {
    const [s1, c1] = stops[i];
    const [s0, c0] = stops[i - 1];
    if (x <= s1) {
      const f = (x - s0) / (s1 - s0);
      return [0, 1, 2].map((k) => Math.round(c0[k] + (c1[k] - c0[k]) * f)) as [number, number, number];
    }
  }
  return stops[stops.length - 1][1];
}

/** Colour every sample of `heights` (metres, NaN void) by elevation between min and max. */
export function colourByElevation(heights: Float32Array, min: number, max: number, ramp: Exclude<Ramp, "dataset">): Uint8Array {
  const lut = new Uint8Array(256 * 3);
  for (let i = 0; i < 256; i++) lut.set(rampAt(ramp, i / 255), i * 3);
  const out = new Uint8Array(heights.length * 4);
  const span = max > min ? max - min : 1;
  for (let i = 0; i < heights.length; i++) {
    const h = heights[i];
    if (Number.isNaN(h)) continue;
    const k = Math.min(255, Math.max(0, Math.round(((h - min) / span) * 255))) * 3;
    out[i * 4] = lut[k];
    out[i * 4 + 1] = lut[k + 1];
    out[i * 4 + 2] = lut[k + 2];
    out[i * 4 + 3] = 255;
  }
  return out;
}
