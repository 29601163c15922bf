/**
 * The split view's geometry (pure): the frame drawn twice from the same camera, the classic
 * fixed-step march left of a vertical divider and an exact traversal (the chosen mode, or maxmip
 * when the chosen one is classic) right of it, so that classic's aliasing shows beside the exact
 * picture. The divider's place is a fraction of the drawing's width, 0 (left edge) .. 1 (right
 * edge); `Settings.split` holds it (null: no split). The two parts partition the drawing exactly:
 * device pixel columns [0, d) are classic and [d, width) exact, d = round(fraction × width), in
 * GL's window frame (origin at the lower left; both parts span the full height).
 */
import type { Mode, Settings } from "./settings";

/** A scissor rectangle, device pixels from the lower left: [x, y, width, height]. */
export type Rect = [number, number, number, number];

/** The divider's place when split view is first turned on: the middle. */
export const SPLIT_DEFAULT = 0.5;

/** A divider fraction kept within [0, 1]; a non-finite one is the middle. */
export function clampSplit(f: number): number {
  return Number.isFinite(f) ? Math.min(1, Math.max(0, f)) : SPLIT_DEFAULT;
}

/** The exact traversal the right part draws for the chosen `mode`: it, unless it is classic (then maxmip). */
export function exactMode(mode: Mode): Exclude<Mode, "classic"> {
  return mode === "classic" ? "maxmip" : mode;
}

/** The divider's device pixel column d for `fraction` of a drawing `width` pixels wide (0..width). */
export function dividerColumn(fraction: number, width: number): number {
  return Math.round(clampSplit(fraction) * Math.max(0, width));
}

/** The two scissor rectangles for a `width`×`height` drawing split at `fraction`: left classic, right exact. */
export function splitRects(fraction: number, width: number, height: number): { left: Rect; right: Rect } {
  const d = dividerColumn(fraction, width);
  return { left: [0, 0, d, height], right: [d, 0, width - d, height] };
}

/** One draw of a frame: these settings inside `rect` (null: the whole drawing, no scissor). */
export interface SplitPart {
  settings: Settings;
  rect: Rect | null;
}

/**
 * The draws of one frame for `s`: one over the whole drawing when split view is off, else the
 * classic part and the exact part (each with `split` cleared, so a part draws as a plain frame).
 */
export function splitParts(s: Settings, width: number, height: number): SplitPart[] {
  if (s.split === null || s.split === undefined) return [{ settings: s, rect: null }];
  const { left, right } = splitRects(s.split, width, height);
  return [
    { settings: { ...s, mode: "classic", split: null }, rect: left },
    { settings: { ...s, mode: exactMode(s.mode), split: null }, rect: right },
  ];
}

/** The settings each part of a frame draws with (one entry without a split): what the renderer's warm-up should compile. */
export function splitSettings(s: Settings): Settings[] {
  return splitParts(s, 1, 1).map((p) => p.settings);
}

/** The divider's fraction for a pointer at CSS x `clientX` over a canvas whose box starts at `left` and is `width` wide. */
export function splitFromPointer(clientX: number, left: number, width: number): number {
  return width > 0 ? clampSplit((clientX - left) / width) : SPLIT_DEFAULT;
}

/** The hash's `sv=` value for a divider fraction (4 decimals: a pixel on a 10 000 px canvas). */
export function formatSplit(f: number): string {
  return String(Number(clampSplit(f).toFixed(4)));
}

/** A hash `sv=` value read back: the fraction (clamped to [0, 1]), or null when it is not a number. */
export function parseSplit(text: string | null): number | null {
  if (text === null || text.trim() === "") return null;
  const f = Number(text);
  return Number.isFinite(f) ? clampSplit(f) : null;
}

/** The labels either side of the divider. */
export function splitLabels(mode: Mode): { left: string; right: string } {
  return { left: "classic · fixed steps", right: `exact · ${exactMode(mode)}` };
}
