/**
 * The sun's clock in the panel (lil-gui, inside the Light folder): a date, a time and a time zone
 * (IANA name or UTC offset), a time-of-day slider and a play button that runs the day. While the
 * clock is on, Settings.sunTime holds the UTC instant and the sun's azimuth and elevation follow it
 * from the dataset's centre (sun.ts); the two sliders are then read-only. Turning it off leaves the
 * sun where the clock put it.
 */
import type GUI from "lil-gui";
import type { Controller } from "lil-gui";
import type { Settings } from "../settings";
import { formatInstant, formatOffset, parseInstant, parseZone, sunPosition, utcToWallTime, wallTimeToUtc, zoneOffsetMinutes, type Zone } from "../sun";

/** Hours of the day the play button runs per second of wall time. */
export const PLAY_HOURS_PER_SECOND = 1.5;

export interface SunClock {
  /** Re-read Settings.sunTime / timeZone (changed by a link or the test hook) and re-aim the sun. */
  refresh(): void;
  /** Stop the day running (if it is). */
  stop(): void;
}

export function attachSunClock(
  folder: GUI,
  settings: Settings,
  /** The dataset's centre, [lon°, lat°]; null while none is open. */
  centre: () => [number, number] | null,
  /** The sun moved: the app redraws and writes the hash. */
  onChange: (key: keyof Settings) => void,
): SunClock {
  const state = { on: false, date: "", time: "", hour: 12, zone: settings.timeZone, play: () => toggle(), status: "" };
  const clock = folder.addFolder("Sun from the clock");
  const sliders = folder.controllersRecursive().filter((c) => c.property === "sunAzimuth" || c.property === "sunElevation");
  let zone: Zone = safeZone(settings.timeZone);
  let playing = 0;
  let last = 0;

  clock.add(state, "on").name("follow the clock").onChange((v: boolean) => {
    if (v && !settings.sunTime) settings.sunTime = formatInstant(Date.now());
    if (!v) {
      stop();
      settings.sunTime = null;
    }
    refresh();
    onChange("sunTime");
  });
  const date = clock.add(state, "date").name("date (YYYY-MM-DD)").onFinishChange(() => fromWall());
  const time = clock.add(state, "time").name("time (HH:MM)").onFinishChange(() => fromWall());
  const hour = clock.add(state, "hour", 0, 24, 0.05).name("time of day (h)").onChange((h: number) => {
    const hh = Math.min(23, Math.floor(h));
    const mm = Math.min(59, Math.round((h - hh) * 60));
    state.time = `${String(hh).padStart(2, "0")}:${String(mm).padStart(2, "0")}`;
    fromWall();
  });
  clock.add(state, "zone").name("time zone").onFinishChange((text: string) => {
    try {
      zone = parseZone(text);
      settings.timeZone = text.trim();
      refresh();
      onChange("timeZone");
    } catch (e) {
      state.zone = settings.timeZone;
      say((e as Error).message);
    }
  });
  const play = clock.add(state, "play").name("▶ play the day");
  const status = clock.add(state, "status").name("sun").disable();
  clock.close();

  function say(text: string): void {
    state.status = text;
    status.updateDisplay();
  }

  /** The date and time fields (wall time in the zone) changed: set the instant from them. */
  function fromWall(): void {
    try {
      const ms = wallTimeToUtc({ date: state.date, time: state.time }, zone);
      settings.sunTime = formatInstant(ms);
      refresh();
      onChange("sunTime");
    } catch (e) {
      refresh(); // the fields go back to the instant's wall time
      say((e as Error).message);
    }
  }

  /** Aim the sun from Settings.sunTime and show the clock's fields for it. */
  function refresh(): void {
    zone = safeZone(settings.timeZone);
    state.zone = settings.timeZone;
    const ms = settings.sunTime ? parseInstant(settings.sunTime) : null;
    state.on = ms !== null;
    for (const c of sliders) c.disable(state.on);
    for (const c of [date, time, hour, play] as Controller[]) c.disable(!state.on);
    if (ms === null) {
      say("");
      clock.controllersRecursive().forEach((c) => c.updateDisplay());
      return;
    }
    const wall = utcToWallTime(ms, zone);
    state.date = wall.date;
    state.time = wall.time.slice(0, 5);
    const [h, m, s] = wall.time.split(":").map(Number);
    state.hour = h + m / 60 + s / 3600;
    const where = centre();
    if (where) {
      const p = sunPosition(where[0], where[1], ms);
      settings.sunAzimuth = Math.round(p.azimuth * 100) / 100;
      settings.sunElevation = Math.round(p.elevation * 100) / 100;
      const offset = zone.kind === "iana" ? ` (UTC${formatOffset(zoneOffsetMinutes(zone, ms)).replace("UTC", "")})` : "";
      say(`az ${p.azimuth.toFixed(1)}° el ${p.elevation.toFixed(1)}°${p.elevation < 0 ? " (below the horizon)" : ""}${offset}`);
    } else {
      say("no dataset open");
    }
    folder.controllersRecursive().forEach((c) => c.updateDisplay());
  }

  function frame(now: number): void {
    if (!playing) return;
    const dt = Math.min(0.25, (now - last) / 1000); // seconds; a hidden tab does not jump days
    last = now;
    const ms = settings.sunTime ? parseInstant(settings.sunTime) : null;
    if (ms === null) return stop();
    settings.sunTime = formatInstant(ms + dt * PLAY_HOURS_PER_SECOND * 3600e3);
    refresh();
    onChange("sunTime");
    playing = requestAnimationFrame(frame);
  }

  function toggle(): void {
    if (playing) return stop();
    if (!settings.sunTime) return;
    last = performance.now();
    playing = requestAnimationFrame(frame);
    play.name("❚❚ pause");
  }

  function stop(): void {
    if (playing) cancelAnimationFrame(playing);
    playing = 0;
    play.name("▶ play the day");
  }

  refresh();
  return { refresh, stop };
}

function safeZone(text: string): Zone {
  try {
    return parseZone(text);
  } catch {
    return parseZone("UTC");
  }
}
