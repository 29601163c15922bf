/**
 * The view state in the URL hash, so a link reproduces the view: `#ds=ID&v=lon,lat,h,dist,az,el,fov&p=o`
 * plus one key per changed setting (the sun's clock as `t=` an ISO 8601 UTC instant and `tz=` its zone; split view as `sv=` the divider's place, 0..1; the atmosphere off as `at=0`, absent: on). The view is stored in a frame that does not depend on the zoom
 * a device loads (a GeoView: target lon/lat in degrees and height in metres, distance in metres,
 * angles in degrees; frames.ts converts to and from texels). The `v=` azimuth keeps the convention
 * links were first written in (counter-clockwise from east); `hashAzimuth` is the one place that
 * converts it. Unknown keys and unreadable values are ignored (the default stays), so an old or
 * hand-edited link still opens.
 */
import type { GeoView } from "./frames";
import {
  DEBUG_VIEWS,
  LIGHTS,
  MODES,
  RAMPS,
  SHADOWS,
  SURFACES,
  defaultSettings,
  type Settings,
} from "./settings";
import { formatSplit, parseSplit } from "./split";
import { formatInstant, parseInstant, parseZone } from "./sun";

export interface HashState {
  dataset: string | null;
  view: GeoView | null;
  settings: Settings;
}

/**
 * The hash's azimuth ↔ the viewer's bearing, both ways. Links store the camera's azimuth as
 * degrees counter-clockwise from east (−90 = eye to the south); the viewer uses bearings, degrees
 * clockwise from north (180 = eye to the south), as the sun's azimuth does. a ↦ 90° − a is its own
 * inverse; the result is kept within (−180°, 180°] both ways: the range the hash has always been
 * written in, and the one camera.ts `orbit` keeps bearings in, so a view round-trips exactly.
 */
export function hashAzimuth(deg: number): number {
  const a = (90 - deg) % 360;
  return a > 180 ? a - 360 : a <= -180 ? a + 360 : a;
}

/**
 * Numbers in the hash keep 12 significant digits (lon/lat to ~0.1 mm): the streamed frame is the
 * set's max zoom, whose texels can be under a metre, and a link must give the same picture.
 */
export function fmt(x: number): string {
  return String(Number(x.toPrecision(12)));
}

const ENUMS: Partial<Record<keyof Settings, readonly string[]>> = {
  mode: MODES,
  surface: SURFACES,
  shadows: SHADOWS,
  light: LIGHTS,
  debug: DEBUG_VIEWS,
  ramp: RAMPS,
};
const NUMBERS: (keyof Settings)[] = ["exaggeration", "sunAzimuth", "sunElevation", "waterLevel"];

/** The hash string (with its leading '#') for a state; settings equal to the defaults are left out. */
export function formatHash(state: HashState): string {
  const parts: string[] = [];
  if (state.dataset) parts.push(`ds=${encodeURIComponent(state.dataset)}`);
  const v = state.view;
  if (v) {
    const t = v.target;
    parts.push(`v=${[t.lon, t.lat, t.height, v.distance, hashAzimuth(v.azimuth), v.elevation, v.fovy].map(fmt).join(",")}`);
    parts.push(`p=${v.projection === "orthographic" ? "o" : "p"}`);
  }
  const d = defaultSettings();
  const s = state.settings;
  for (const key of Object.keys(ENUMS) as (keyof Settings)[]) {
    if (s[key] !== d[key]) parts.push(`${key}=${s[key]}`);
  }
  for (const key of NUMBERS) {
    if (s[key] !== d[key]) parts.push(`${key}=${fmt(s[key] as number)}`);
  }
  if (s.water !== d.water) parts.push(`water=${s.water ? 1 : 0}`);
  if (s.pointLight) parts.push(`pl=${s.pointLight.map(fmt).join(",")}`);
  if (s.sunTime) parts.push(`t=${encodeURIComponent(s.sunTime)}`);
  if (s.timeZone !== d.timeZone) parts.push(`tz=${encodeURIComponent(s.timeZone)}`);
  if (s.split !== null) parts.push(`sv=${formatSplit(s.split)}`); // split view: the divider's place
  if (s.atmosphere !== d.atmosphere) parts.push(`at=${s.atmosphere ? 1 : 0}`); // haze and sun (absent: on)
  return "#" + parts.join("&");
}

function numbers(text: string, n: number): number[] | null {
  const xs = text.split(",").map(Number);
  return xs.length === n && xs.every(Number.isFinite) ? xs : null;
}

/** Read a hash (with or without '#'); anything missing or unreadable takes its default. */
export function parseHash(hash: string): HashState {
  const params = new URLSearchParams(hash.replace(/^#/, ""));
  const settings = defaultSettings();
  const record = settings as unknown as Record<string, unknown>;
  for (const [key, list] of Object.entries(ENUMS)) {
    const value = params.get(key);
    if (value !== null && list!.includes(value)) record[key] = value;
  }
  for (const key of NUMBERS) {
    const value = params.get(key);
    if (value !== null && value.trim() !== "" && Number.isFinite(Number(value))) record[key] = Number(value);
  }
  const water = params.get("water");
  if (water === "1" || water === "0") settings.water = water === "1";
  const pl = params.get("pl");
  const plv = pl ? numbers(pl, 3) : null;
  if (plv) settings.pointLight = [plv[0], plv[1], plv[2]];
  // the sun's clock: an ISO 8601 instant (a '+' offset typed unescaped reads as a space) and a zone
  const t = params.get("t");
  const ms = t ? parseInstant(t.replace(/ /g, "+")) : null;
  if (ms !== null) settings.sunTime = formatInstant(ms);
  const tz = params.get("tz");
  if (tz) {
    try {
      parseZone(tz.replace(/^ /, "+"));
      settings.timeZone = tz.replace(/^ /, "+");
    } catch {
      // an unknown zone keeps the default
    }
  }
  settings.split = parseSplit(params.get("sv"));
  const at = params.get("at");
  if (at === "1" || at === "0") settings.atmosphere = at === "1";

  let view: GeoView | null = null;
  const vText = params.get("v");
  const vv = vText ? numbers(vText, 7) : null;
  if (vv && vv[3] > 0 && vv[6] > 0 && vv[6] < 180) {
    view = {
      target: { lon: vv[0], lat: vv[1], height: vv[2] },
      distance: vv[3],
      azimuth: hashAzimuth(vv[4]),
      elevation: vv[5],
      fovy: vv[6],
      projection: params.get("p") === "o" ? "orthographic" : "perspective",
    };
  }
  const ds = params.get("ds");
  return { dataset: ds && ds.length > 0 ? ds : null, view, settings };
}
