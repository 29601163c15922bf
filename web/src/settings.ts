/**
 * The viewer's render settings: what the panel edits, the URL hash stores and the renderer reads.
 * Units: exaggeration is a factor on heights; angles in degrees; the water level in metres (the
 * dataset's own heights); the point light as lon, lat (degrees) and height (metres), so that it
 * stays put across zoom levels (the renderer gets it in texels).
 */

export const MODES = ["classic", "dda", "maxmip"] as const;
export const SURFACES = ["voxel", "bilinear"] as const;
export const SHADOWS = ["off", "hard", "translucent", "penumbra"] as const;
export const LIGHTS = ["sun", "point"] as const;
export const DEBUG_VIEWS = ["none", "fetches", "exhausted", "normals"] as const;
export const RAMPS = ["dataset", "terrain", "grey", "viridis"] as const;

export type Mode = (typeof MODES)[number];
export type Surface = (typeof SURFACES)[number];
export type Shadows = (typeof SHADOWS)[number];
export type LightType = (typeof LIGHTS)[number];
export type DebugView = (typeof DEBUG_VIEWS)[number];
export type Ramp = (typeof RAMPS)[number];

export interface Settings {
  mode: Mode;
  surface: Surface;
  exaggeration: number;
  light: LightType;
  sunAzimuth: number;
  sunElevation: number;
  /**
   * The sun from the clock: a UTC instant, ISO 8601 to the second ("2026-06-21T17:30:00Z"); the
   * azimuth and elevation above then follow it (sun.ts, seen from the dataset's centre). null: the
   * two sliders rule, as before.
   */
  sunTime: string | null;
  /** The zone the clock is shown in: an IANA name or a UTC offset (sun.ts parseZone). */
  timeZone: string;
  /** Point light: [lon°, lat°, height m]; null = above the box centre. */
  pointLight: [number, number, number] | null;
  shadows: Shadows;
  water: boolean;
  /** Water level in metres. */
  waterLevel: number;
  ramp: Ramp;
  debug: DebugView;
  /**
   * Split view (split.ts): the divider's place as a fraction of the canvas width (0 left edge,
   * 1 right edge), classic drawn left of it and the exact mode right; null: no split.
   */
  split: number | null;
  /** Aerial perspective (distance haze) and the sun's disc and glow in the sky (the streamed view; web/shaders/README.md "Atmosphere"). */
  atmosphere: boolean;
}

export function defaultSettings(): Settings {
  return {
    mode: "maxmip",
    surface: "bilinear",
    exaggeration: 2,
    light: "sun",
    sunAzimuth: 315,
    sunElevation: 35,
    sunTime: null,
    timeZone: "UTC",
    pointLight: null,
    shadows: "hard",
    water: false,
    waterLevel: 0,
    ramp: "dataset",
    debug: "none",
    split: null,
    atmosphere: true,
  };
}

/** Integer codes the shaders take for each choice (index in the lists above). */
export function code<T extends string>(list: readonly T[], value: T): number {
  return list.indexOf(value);
}
