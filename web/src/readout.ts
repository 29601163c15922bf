/**
 * What the ground under the cursor and across the screen measures: the CPU pick (a ray through a
 * canvas pixel against the heights on screen: the streamed cut's finest resident level through
 * stream/cast.ts CutCaster), its readout text, and the scale bar.
 * Pure: the caller passes the view, a caster and the canvas's size, and writes the results to the page.
 */
import { vec3 } from "gl-matrix";
import { eyeOf, orthoHalfHeight, pixelToNdc, rayAt, type Ray, type ScreenShift, type ViewState } from "./camera";
import { texelToGeo, texelVectorMetres, type TexelFrame } from "./frames";

export interface Readout {
  elevation: number;
  lon: number;
  lat: number;
  /** Eye (perspective) or view plane (orthographic) to the hit, metres. */
  distance: number;
  /** Hit point, heightfield space (texels). */
  position: [number, number, number];
  cell: [number, number];
  /** The zoom of the data hit (the drawn page's). */
  zoom: number;
}

/** A CPU ray cast in heightfield space: the first hit of (origin, unit direction), or null. */
export type PickCaster = (o: ArrayLike<number>, d: ArrayLike<number>) => { position: [number, number, number]; cell: [number, number]; zoom: number } | null;

/**
 * Metres from where `ray` starts to look to `hit` (heightfield space): from the eye for a
 * perspective view; for an orthographic one from the plane through the eye square to the view
 * (where the ray crosses it, not the eye itself, and not the ray's origin on the near plane far
 * behind it), along the ray.
 */
export function readoutDistance(view: ViewState, ray: Ray, hit: ArrayLike<number>, f: Pick<TexelFrame, "exaggeration" | "metresPerTexel">): number {
  const eye = eyeOf(view);
  let from: vec3 = eye;
  if (view.projection === "orthographic") {
    // every orthographic ray runs along the view direction: step from its origin to the eye's plane
    const along = vec3.dot(vec3.subtract(vec3.create(), eye, ray.origin), ray.direction);
    from = vec3.scaleAndAdd(vec3.create(), ray.origin, ray.direction, along);
  }
  const d = texelVectorMetres([hit[0] - from[0], hit[1] - from[1], hit[2] - from[2]], f);
  return Math.hypot(d[0], d[1], d[2]);
}

/** What a pick needs: the view drawn, its frame, a caster over what is on screen, the canvas. */
export interface PickScene {
  view: ViewState;
  shift: ScreenShift;
  frame: TexelFrame;
  cast: PickCaster;
  /** The renderer's ray box (heightfield space) for these settings. */
  box: { min: [number, number, number]; max: [number, number, number] };
  /** Canvas size: CSS pixels (what x, y count) and device pixels (its aspect). */
  css: [number, number];
  device: [number, number];
}

/** CPU ray cast through CSS pixel (x, y) of the canvas against the heights on screen; null: no terrain. */
export function pick(s: PickScene, x: number, y: number): Readout | null {
  const diag = Math.hypot(s.box.max[0], s.box.max[1], s.box.max[2] - s.box.min[2]);
  const [nx, ny] = pixelToNdc(x, y, s.css[0], s.css[1]);
  const ray = rayAt(s.view, s.device[0] / s.device[1], diag, nx, ny, s.shift);
  const hit = s.cast(ray.origin, ray.direction);
  if (!hit) return null;
  const g = texelToGeo(hit.position, s.frame);
  return {
    elevation: g.height,
    lon: g.lon,
    lat: g.lat,
    distance: readoutDistance(s.view, ray, hit.position, s.frame),
    position: hit.position,
    cell: hit.cell,
    zoom: hit.zoom,
  };
}

/** The readout's three lines: elevation, position, distance. */
export function readoutText(rd: Readout): string {
  const ns = rd.lat >= 0 ? "N" : "S";
  const ew = rd.lon >= 0 ? "E" : "W";
  const dist = rd.distance >= 10000 ? `${(rd.distance / 1000).toFixed(2)} km` : `${rd.distance.toFixed(0)} m`;
  return (
    `elevation ${rd.elevation.toFixed(1)} m\n` +
    `${Math.abs(rd.lat).toFixed(5)}° ${ns}  ${Math.abs(rd.lon).toFixed(5)}° ${ew}\n` +
    `distance ${dist}`
  );
}

/**
 * The scale bar for a view on a canvas `cssHeight` CSS pixels tall: a round ground length (1, 2
 * or 5 × 10^k metres) of at most about 120 px at the target's depth, its length in CSS pixels.
 */
export function scaleBar(view: ViewState, metresPerTexel: number, cssHeight: number): { px: number; label: string } {
  const perPx = ((2 * orthoHalfHeight(view)) / Math.max(1, cssHeight)) * metresPerTexel;
  const want = perPx * 120;
  const pow = 10 ** Math.floor(Math.log10(want));
  const nice = [5, 2, 1].map((k) => k * pow).find((x) => x <= want) ?? pow;
  return { px: Math.round(nice / perPx), label: nice >= 1000 ? `${nice / 1000} km` : `${nice} m` };
}
