/**
 * What web/shaders/stream.fragment.glsl draws yet, and so which settings still take the
 * single-texture fallback (renderer.ts's raycast program over one zoom in one texture). Pure.
 * When the stream shader gains a feature, drop it here: the fallback then stops being used for it.
 */
import type { Settings } from "../settings";

/**
 * Why `s` (on a set that wraps or not) cannot be drawn by the stream program: a short phrase
 * naming the setting ("classic traversal", "penumbra shadows", ...), or null when it can.
 */
export function streamLacks(s: Settings, wrap: boolean): string | null {
  if (wrap) return "a tileable (wrapping) set";
  if (s.mode === "classic") return "classic traversal";
  if (s.shadows === "translucent" || s.shadows === "penumbra") return `${s.shadows} shadows`;
  if (s.light === "point") return "the point light";
  if (s.water) return "water";
  if (s.debug !== "none") return `the ${s.debug} debug view`;
  return null;
}
