/**
 * The sun from the clock: where the sun stands for a place on the ground and a UTC instant, by
 * NOAA's solar calculator (the low-accuracy formulas of Meeus, "Astronomical Algorithms", 2nd ed.,
 * ch. 25 and 28; https://gml.noaa.gov/grad/solcalc/calcdetails.html), good to about 0.01° between
 * 1800 and 2100 for the sun above a few degrees (tests/web/sun.test.ts: within 0.1° of NREL's SPA).
 *
 * Frames and units: lon east and lat north in degrees (WGS84); the azimuth is a **bearing**, degrees
 * clockwise from true north in [0, 360), the convention of Settings.sunAzimuth (the renderer's sun
 * direction is (sin az cos el, cos az cos el, sin el) in texels, x east, y north); elevations in
 * degrees above the horizon. Time is UT (UTC; the < 1 s UT1 − UTC and the ~70 s ΔT are below the
 * method's error). server/headless/sun.py is the Python twin (tests/python/test_sun.py holds them
 * to each other).
 *
 * Pure functions only; the panel (ui/sun_clock.ts) turns a date, a time and a zone into the instant.
 */

const DEG = Math.PI / 180;

/** Where the sun stands, degrees. */
export interface SunPosition {
  /** Bearing of the sun, degrees clockwise from true north, [0, 360). */
  azimuth: number;
  /** Apparent elevation above the horizon (with NOAA's standard-atmosphere refraction), degrees. */
  elevation: number;
  /** Geometric elevation (no refraction), degrees. */
  trueElevation: number;
  /** Apparent declination, degrees. */
  declination: number;
  /** Equation of time (apparent − mean solar time), minutes. */
  equationOfTime: number;
}

/** Julian day (UT) of an instant (ms since the Unix epoch). */
export function julianDay(ms: number): number {
  return ms / 86400000 + 2440587.5;
}

function mod360(x: number): number {
  const r = x % 360;
  return r < 0 ? r + 360 : r;
}

/** The sun's apparent declination (degrees) and the equation of time (minutes) at Julian day `jd`. */
export function solarCoordinates(jd: number): { declination: number; equationOfTime: number; apparentLongitude: number; obliquity: number } {
  const t = (jd - 2451545) / 36525; // Julian centuries from J2000.0
  const l0 = mod360(280.46646 + t * (36000.76983 + t * 0.0003032)); // geometric mean longitude
  const m = 357.52911 + t * (35999.05029 - 0.0001537 * t); // mean anomaly
  const e = 0.016708634 - t * (0.000042037 + 0.0000001267 * t); // orbit eccentricity
  const c =
    Math.sin(m * DEG) * (1.914602 - t * (0.004817 + 0.000014 * t)) +
    Math.sin(2 * m * DEG) * (0.019993 - 0.000101 * t) +
    Math.sin(3 * m * DEG) * 0.000289; // equation of the centre
  const omega = 125.04 - 1934.136 * t;
  const lambda = l0 + c - 0.00569 - 0.00478 * Math.sin(omega * DEG); // apparent longitude
  const eps0 = 23 + (26 + (21.448 - t * (46.815 + t * (0.00059 - t * 0.001813))) / 60) / 60;
  const eps = eps0 + 0.00256 * Math.cos(omega * DEG); // corrected obliquity
  const declination = Math.asin(Math.sin(eps * DEG) * Math.sin(lambda * DEG)) / DEG;
  const y = Math.tan((eps / 2) * DEG) ** 2;
  const l = l0 * DEG;
  const mr = m * DEG;
  const eot =
    y * Math.sin(2 * l) -
    2 * e * Math.sin(mr) +
    4 * e * y * Math.sin(mr) * Math.cos(2 * l) -
    0.5 * y * y * Math.sin(4 * l) -
    1.25 * e * e * Math.sin(2 * mr);
  return { declination, equationOfTime: (4 * eot) / DEG, apparentLongitude: mod360(lambda), obliquity: eps };
}

/** NOAA's refraction correction (degrees) for a geometric elevation `e` (degrees). */
export function refraction(e: number): number {
  if (e > 85) return 0;
  const te = Math.tan(e * DEG);
  let arcsec: number;
  if (e > 5) arcsec = 58.1 / te - 0.07 / te ** 3 + 0.000086 / te ** 5;
  else if (e > -0.575) arcsec = 1735 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711)));
  else arcsec = -20.774 / te;
  return arcsec / 3600;
}

/**
 * The sun seen from (lon°, lat°) at the instant `ms` (milliseconds since the Unix epoch, UTC).
 * Throws a RangeError naming the value for a latitude outside ±90° or a non-finite input.
 */
export function sunPosition(lon: number, lat: number, ms: number): SunPosition {
  if (!Number.isFinite(lon)) throw new RangeError(`longitude must be a finite number of degrees, got ${lon}`);
  if (!(Math.abs(lat) <= 90)) throw new RangeError(`latitude must be within ±90°, got ${lat}`);
  if (!Number.isFinite(ms)) throw new RangeError(`the instant must be a finite time, got ${ms}`);
  const { declination, equationOfTime } = solarCoordinates(julianDay(ms));
  const dayMinutes = ((ms % 86400000) + 86400000) % 86400000 / 60000;
  const solarMinutes = dayMinutes + equationOfTime + 4 * lon; // true solar time at lon
  const ha = mod360(solarMinutes / 4) - 180; // hour angle (solar time / 4 − 180), degrees in [-180, 180)
  const phi = lat * DEG;
  const dec = declination * DEG;
  const h = ha * DEG;
  const sinEl = Math.sin(phi) * Math.sin(dec) + Math.cos(phi) * Math.cos(dec) * Math.cos(h);
  const trueElevation = Math.asin(Math.max(-1, Math.min(1, sinEl))) / DEG;
  // azimuth from the south, westwards positive, turned into a bearing (atan2: no 0/0 at the poles'
  // meridian, stable at noon)
  const az = Math.atan2(Math.sin(h), Math.cos(h) * Math.sin(phi) - Math.tan(dec) * Math.cos(phi)) / DEG;
  return { azimuth: mod360(az + 180), elevation: trueElevation + refraction(trueElevation), trueElevation, declination, equationOfTime };
}

// ---- dates, times and zones ------------------------------------------------------------------

/** Date.UTC without its 0..99 → 1900..1999 year mapping (ms since the epoch). */
function utcMs(y: number, mo: number, d: number, h = 0, mi = 0, sec = 0): number {
  const t = new Date(0);
  t.setUTCFullYear(y, mo - 1, d);
  t.setUTCHours(h, mi, 0, 0);
  return t.getTime() + sec * 1000;
}

/** A time zone the panel understands: "UTC", a UTC offset ("+05:30", "UTC-7", "-0800") or an IANA name. */
export type Zone = { kind: "offset"; minutes: number; label: string } | { kind: "iana"; name: string };

/** Read a zone; throws a RangeError naming the text when it is neither an offset nor an IANA name. */
export function parseZone(text: string): Zone {
  const s = text.trim();
  if (/^(utc|gmt|z)$/i.test(s)) return { kind: "offset", minutes: 0, label: "UTC" };
  const m = /^(?:utc|gmt)?\s*([+-])(\d{1,2})(?::?(\d{2}))?$/i.exec(s);
  if (m) {
    const hours = Number(m[2]);
    const mins = Number(m[3] ?? 0);
    if (hours > 14 || mins > 59) throw new RangeError(`time zone offset ${JSON.stringify(text)} is out of range (±14:00)`);
    const minutes = (m[1] === "-" ? -1 : 1) * (hours * 60 + mins);
    return { kind: "offset", minutes, label: formatOffset(minutes) };
  }
  try {
    const name = new Intl.DateTimeFormat("en-US", { timeZone: s }).resolvedOptions().timeZone;
    return { kind: "iana", name };
  } catch {
    throw new RangeError(`unknown time zone ${JSON.stringify(text)}: give an IANA name (America/Chicago) or an offset (UTC-6, +05:30)`);
  }
}

/** "+05:30" / "-07:00" / "UTC" for an offset in minutes east of UTC. */
export function formatOffset(minutes: number): string {
  if (minutes === 0) return "UTC";
  const a = Math.abs(minutes);
  return `${minutes < 0 ? "-" : "+"}${String(Math.floor(a / 60)).padStart(2, "0")}:${String(a % 60).padStart(2, "0")}`;
}

/** The zone's offset from UTC (minutes east) at the instant `ms`. */
export function zoneOffsetMinutes(zone: Zone, ms: number): number {
  if (zone.kind === "offset") return zone.minutes;
  const parts = new Intl.DateTimeFormat("en-US", {
    timeZone: zone.name,
    hourCycle: "h23",
    year: "numeric",
    month: "2-digit",
    day: "2-digit",
    hour: "2-digit",
    minute: "2-digit",
    second: "2-digit",
  }).formatToParts(new Date(ms));
  const get = (t: string) => Number(parts.find((p) => p.type === t)!.value);
  const wall = utcMs(get("year"), get("month"), get("day"), get("hour"), get("minute"), get("second"));
  return Math.round((wall - Math.floor(ms / 1000) * 1000) / 60000);
}

/** A wall-clock date and time in a zone: "YYYY-MM-DD" and "HH:MM" or "HH:MM:SS". */
export interface WallTime {
  date: string;
  time: string;
}

/**
 * The UTC instant (ms) of a wall-clock date and time in `zone`. In a zone's repeated hour (the
 * autumn change) the earlier instant is taken; a time that does not exist (skipped in spring) is
 * read with the offset before the change, as Temporal's "compatible" disambiguation does.
 * Throws a RangeError naming the text for an unreadable date or time.
 */
export function wallTimeToUtc(w: WallTime, zone: Zone): number {
  const d = /^(-?\d{4,6})-(\d{2})-(\d{2})$/.exec(w.date.trim());
  if (!d) throw new RangeError(`date ${JSON.stringify(w.date)} is not YYYY-MM-DD`);
  const t = /^(\d{1,2}):(\d{2})(?::(\d{2}(?:\.\d+)?))?$/.exec(w.time.trim());
  if (!t) throw new RangeError(`time ${JSON.stringify(w.time)} is not HH:MM or HH:MM:SS`);
  const [y, mo, da] = [Number(d[1]), Number(d[2]), Number(d[3])];
  const [hh, mi, ss] = [Number(t[1]), Number(t[2]), Number(t[3] ?? 0)];
  if (mo < 1 || mo > 12 || da < 1 || da > 31) throw new RangeError(`date ${JSON.stringify(w.date)} has no such month or day`);
  if (hh > 23 || mi > 59 || ss >= 60) throw new RangeError(`time ${JSON.stringify(w.time)} is out of range`);
  const wall = utcMs(y, mo, da, hh, mi, ss);
  if (new Date(utcMs(y, mo, da)).getUTCDate() !== da) throw new RangeError(`date ${JSON.stringify(w.date)} does not exist`);
  if (zone.kind === "offset") return wall - zone.minutes * 60000;
  // the offsets a day either side of the wall time bracket any change; try the earlier first
  const before = zoneOffsetMinutes(zone, wall - 86400000);
  const after = zoneOffsetMinutes(zone, wall + 86400000);
  for (const off of [Math.max(before, after), Math.min(before, after)]) {
    const ms = wall - off * 60000;
    if (zoneOffsetMinutes(zone, ms) === off) return ms;
  }
  return wall - before * 60000; // skipped: the offset before the change
}

/** The wall-clock date and time (to the second) of the instant `ms` in `zone`. */
export function utcToWallTime(ms: number, zone: Zone): WallTime {
  const local = new Date(ms + zoneOffsetMinutes(zone, ms) * 60000);
  const iso = local.toISOString(); // YYYY-MM-DDTHH:MM:SS.sssZ (of the shifted instant)
  return { date: iso.slice(0, 10), time: iso.slice(11, 19) };
}

/** The instant as the URL hash keeps it: ISO 8601 UTC to the second ("2026-06-21T17:30:00Z"). */
export function formatInstant(ms: number): string {
  return new Date(Math.round(ms / 1000) * 1000).toISOString().replace(/\.\d{3}Z$/, "Z");
}

/**
 * An ISO 8601 instant with its offset ("…Z", "…+02:00"); one without an offset is read as UTC.
 * Null when unreadable (the hash ignores it then).
 */
export function parseInstant(text: string): number | null {
  const s = text.trim();
  if (!/^-?\d{4,6}-\d{2}-\d{2}T\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:?\d{2})?$/i.test(s)) return null;
  const withZone = /(Z|[+-]\d{2}:?\d{2})$/i.test(s.slice(10)) ? s : s + "Z";
  const ms = Date.parse(withZone);
  return Number.isFinite(ms) ? ms : null;
}
