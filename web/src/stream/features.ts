/**
 * What web/shaders/stream.fragment.glsl draws yet, and so which settings still take the
 * single-texture fallback (renderer.ts's raycast program over one zoom in one texture). Pure.
 * The stream shader draws every mode (classic, dda, maxmip), surface, shadow kind, light, water
 * and debug view (commit 68478a6); it has no wrapping (a tileable set's texel coordinates repeat
 * in the single texture only), so a set marked `wrap` keeps the fallback.
 */
import type { Settings } from "../settings";

/**
 * Why `s` (on a set that wraps or not) cannot be drawn by the stream program: a short phrase
 * naming what it lacks, or null when it can.
 */
export function streamLacks(_s: Settings, wrap: boolean): string | null {
  return wrap ? "a tileable (wrapping) set" : null;
}
