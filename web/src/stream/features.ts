/**
 * What web/shaders/stream.fragment.glsl draws yet, and so which settings still take the
 * single-texture fallback (renderer.ts's raycast program over one zoom in one texture). Pure.
 * The stream shader draws every mode (classic, dda, maxmip), surface, shadow kind, light, water
 * and debug view (commit 68478a6), and tileable (wrapping) sets: the window repeats over the ray
 * box in period copies, and bilinear samples continue across the seams (docs/streaming.md "Wrap";
 * the host passes StreamTerrain.wrap and the WRAP define, builds its node table with `wrap` and its
 * chains' leaves with node_table.ts `seamSamples`). So nothing needs the fallback.
 */
import type { Settings } from "../settings";

/**
 * Why `s` (on a set that wraps or not) cannot be drawn by the stream program: a short phrase
 * naming what it lacks, or null when it can (always, now).
 */
export function streamLacks(_s: Settings, _wrap: boolean): string | null {
  return null;
}
