/**
 * Tools to read the land, pure parts: the length of a line on the ground and an elevation profile
 * along it.
 *
 * Frames and units: points are lon east / lat north in degrees on WGS84 (what the readout gives);
 * distances are metres along the ellipsoid, by GeographicLib's geodesics (Karney 2013, the npm
 * package `geographiclib-geodesic`, accurate to about 15 nm; tests/python/test_measure.py holds it
 * to the Python `geographiclib` within 1 mm). Each leg of a polyline is the geodesic between its
 * two points. Heights are metres, from the caller's height function (the viewer's CPU ray caster
 * or readout elevation); null where there is no terrain (a void or outside the data).
 */
import { Geodesic } from "geographiclib-geodesic";

const WGS84 = Geodesic.WGS84;

/** A point on the ground, degrees. */
export interface LonLat {
  lon: number;
  lat: number;
}

/** Heights of the ground (metres) at a point, or null where there is none. */
export type HeightFn = (lon: number, lat: number) => number | null;

function check(points: readonly LonLat[]): void {
  for (const [i, p] of points.entries()) {
    if (!Number.isFinite(p.lon) || !(Math.abs(p.lat) <= 90)) {
      throw new RangeError(`point ${i} (${p.lon}, ${p.lat}) is not a longitude and a latitude within ±90°`);
    }
  }
}

/** Geodesic distance (metres) between two points on WGS84, and the forward azimuths (degrees from north). */
export function geodesicInverse(a: LonLat, b: LonLat): { distance: number; azimuth1: number; azimuth2: number } {
  check([a, b]);
  const r = WGS84.Inverse(a.lat, a.lon, b.lat, b.lon);
  return { distance: r.s12!, azimuth1: r.azi1!, azimuth2: r.azi2! };
}

/** The length of a polyline on the ground: each leg's geodesic distance and their sum (metres). */
export function polylineLength(points: readonly LonLat[]): { total: number; legs: number[] } {
  check(points);
  const legs: number[] = [];
  for (let i = 1; i < points.length; i++) legs.push(geodesicInverse(points[i - 1], points[i]).distance);
  return { total: legs.reduce((s, d) => s + d, 0), legs };
}

/** A point along a line: where it is and how far along (metres from the first point). */
export interface LinePoint extends LonLat {
  distance: number;
}

/**
 * `n` points (n ≥ 2) equally spaced along the polyline's geodesic legs, the first and last on its
 * ends; `distance` is metres from the start along the line. A polyline of one point (or of zero
 * length) gives n copies of its start.
 */
export function sampleAlong(points: readonly LonLat[], n: number): LinePoint[] {
  if (!Number.isInteger(n) || n < 2) throw new RangeError(`samples must be a whole number ≥ 2, got ${n}`);
  if (points.length === 0) throw new RangeError("a line needs at least one point");
  check(points);
  const lines = points.slice(1).map((b, i) => WGS84.InverseLine(points[i].lat, points[i].lon, b.lat, b.lon));
  const lengths = lines.map((l) => l.s13);
  const total = lengths.reduce((s, d) => s + d, 0);
  const out: LinePoint[] = [];
  let leg = 0;
  let start = 0; // distance of the current leg's start
  if (lines.length === 0) return Array.from({ length: n }, () => ({ lon: points[0].lon, lat: points[0].lat, distance: 0 }));
  for (let k = 0; k < n; k++) {
    const d = k === n - 1 ? total : (total * k) / (n - 1);
    while (leg < lines.length - 1 && d > start + lengths[leg]) start += lengths[leg++];
    const end = k === 0 ? points[0] : k === n - 1 ? points[points.length - 1] : null; // the ends exactly
    const p = end ? { lon2: end.lon, lat2: end.lat } : lines[leg].Position(Math.min(lengths[leg], Math.max(0, d - start)));
    out.push({ lon: p.lon2!, lat: p.lat2!, distance: d });
  }
  return out;
}

/** An elevation profile: the samples, and the numbers a reader wants (metres). */
export interface Profile {
  samples: (LinePoint & { elevation: number | null })[];
  /** Length of the line along the ground (geodesic, ignoring relief), metres. */
  length: number;
  /** Lowest and highest sampled elevation; null when no sample has terrain. */
  min: number | null;
  max: number | null;
  /** Sums of the rises and of the falls between consecutive samples with terrain (voids are skipped over). */
  ascent: number;
  descent: number;
}

/**
 * The profile of `height` along the polyline at `n` equally spaced samples (sampleAlong). Ascent
 * and descent are those of the sampled profile: a bump narrower than the spacing is missed, so they
 * grow towards the ground's true totals as n grows.
 */
export function elevationProfile(points: readonly LonLat[], n: number, height: HeightFn): Profile {
  const along = sampleAlong(points, n);
  const samples = along.map((p) => ({ ...p, elevation: finiteOrNull(height(p.lon, p.lat)) }));
  let min: number | null = null;
  let max: number | null = null;
  let ascent = 0;
  let descent = 0;
  let prev: number | null = null;
  for (const s of samples) {
    const e = s.elevation;
    if (e === null) continue;
    min = min === null ? e : Math.min(min, e);
    max = max === null ? e : Math.max(max, e);
    if (prev !== null) {
      if (e > prev) ascent += e - prev;
      else descent += prev - e;
    }
    prev = e;
  }
  return { samples, length: along[along.length - 1].distance, min, max, ascent, descent };
}

function finiteOrNull(x: number | null): number | null {
  return x !== null && Number.isFinite(x) ? x : null;
}

/** "812 m" / "12.35 km": a length for a readout. */
export function formatDistance(metres: number): string {
  return metres < 1000 ? `${metres.toFixed(metres < 10 ? 2 : 0)} m` : `${(metres / 1000).toFixed(metres < 1e5 ? 2 : 1)} km`;
}

/**
 * Where a profile's samples go on a plot of `width` × `height` pixels with `pad` pixels of margin:
 * distance to the right, elevation up (y grows downwards, as on a canvas). Runs of samples with
 * terrain become separate polylines (a void breaks the line). Null when nothing has terrain.
 */
export function plotLines(p: Profile, width: number, height: number, pad = 4): { lines: [number, number][][]; yOf: (elevation: number) => number } | null {
  if (p.min === null || p.max === null) return null;
  const span = p.max - p.min || 1;
  const length = p.length || 1;
  const xOf = (d: number) => pad + ((width - 2 * pad) * d) / length;
  const yOf = (e: number) => height - pad - ((height - 2 * pad) * (e - p.min!)) / span;
  const lines: [number, number][][] = [];
  let run: [number, number][] = [];
  for (const s of p.samples) {
    if (s.elevation === null) {
      if (run.length) lines.push(run);
      run = [];
    } else run.push([xOf(s.distance), yOf(s.elevation)]);
  }
  if (run.length) lines.push(run);
  return { lines, yOf };
}
