import { mkdtempSync, readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { describe, expect, it } from "vitest";
import {
  formatInstant,
  parseInstant,
  parseZone,
  solarCoordinates,
  sunPosition,
  utcToWallTime,
  wallTimeToUtc,
  zoneOffsetMinutes,
} from "../../web/src/sun";
import { formatHash, parseHash } from "../../web/src/hash";
import { defaultSettings } from "../../web/src/settings";
import { prng } from "./prng";

/** The published table (sources in the file's header): NREL SPA azimuth and zenith. */
function spaTable(): { when: string; lat: number; lon: number; azimuth: number; zenith: number }[] {
  const text = readFileSync(resolve(__dirname, "fixtures/sun_spa_reference.csv"), "utf-8");
  return text
    .split("\n")
    .filter((l) => l.trim() && !l.startsWith("#"))
    .map((l) => {
      const [when, lat, lon, azimuth, zenith] = l.split(",");
      return { when, lat: Number(lat), lon: Number(lon), azimuth: Number(azimuth), zenith: Number(zenith) };
    });
}

function angleDiff(a: number, b: number): number {
  return Math.abs(((a - b + 540) % 360) - 180);
}

describe("sunPosition (NOAA / Meeus)", () => {
  it("gives NREL SPA's published azimuth and elevation within 0.1° (sun ≥ 5° up)", () => {
    const rows = spaTable();
    expect(rows.length).toBeGreaterThanOrEqual(60);
    let worstAz = 0;
    let worstEl = 0;
    for (const r of rows) {
      const s = sunPosition(r.lon, r.lat, Date.parse(r.when));
      const dAz = angleDiff(s.azimuth, r.azimuth);
      const dEl = Math.abs(s.elevation - (90 - r.zenith));
      worstAz = Math.max(worstAz, dAz);
      worstEl = Math.max(worstEl, dEl);
      expect(dAz, `${r.when} ${r.lat},${r.lon} azimuth ${s.azimuth} vs ${r.azimuth}`).toBeLessThanOrEqual(0.1);
      expect(dEl, `${r.when} ${r.lat},${r.lon} elevation ${s.elevation} vs ${90 - r.zenith}`).toBeLessThanOrEqual(0.1);
    }
    // measured: worst 0.028° in azimuth (Brasilia, sun 9° from the zenith) and 0.0065° in elevation
    expect(worstAz + worstEl).toBeGreaterThan(0); // a different algorithm, not a copy of the table
  });

  it("gives Meeus's Example 25.a: the sun on 1992 October 13.0 TD", () => {
    // Meeus, Astronomical Algorithms (2nd ed., 1998), Example 25.a: apparent longitude 199.90895°,
    // corrected obliquity 23.43999°, apparent declination −7.78507° (−7°47′06″)
    const c = solarCoordinates(2448908.5);
    expect(Math.abs(c.apparentLongitude - 199.90895)).toBeLessThan(2e-4);
    expect(Math.abs(c.obliquity - 23.43999)).toBeLessThan(2e-5);
    expect(Math.abs(c.declination - -7.78507)).toBeLessThan(2e-4);
    // Example 28.b (the same instant, formula 28.3 as NOAA uses): E = +13m42.7s
    expect(Math.abs(c.equationOfTime - (13 + 42.7 / 60))).toBeLessThan(0.01);
  });

  it("puts the sun overhead at the subsolar point and below the horizon at its antipode", () => {
    const ms = Date.parse("2026-06-21T12:00:00Z");
    const { declination, equationOfTime } = solarCoordinates(ms / 86400000 + 2440587.5);
    const lon = -equationOfTime / 4; // where true solar time is noon
    expect(sunPosition(lon, declination, ms).trueElevation).toBeGreaterThan(89.99);
    expect(sunPosition(lon + 180, -declination, ms).trueElevation).toBeLessThan(-89.99);
  });

  it("rises in the east and sets in the west, bearing clockwise from north (Settings.sunAzimuth's frame)", () => {
    const day = Date.parse("2026-03-20T00:00:00Z");
    const lon = -98.2; // Jacksboro, Texas: solar noon near 18:40 UTC
    const lat = 33.2;
    const morning = sunPosition(lon, lat, day + 14 * 3600e3);
    // the highest sun of the day (minute steps) stands due south
    let noon = sunPosition(lon, lat, day);
    for (let m = 17 * 60; m < 20 * 60; m++) {
      const s = sunPosition(lon, lat, day + m * 60e3);
      if (s.elevation > noon.elevation) noon = s;
    }
    const evening = sunPosition(lon, lat, day + 23 * 3600e3);
    expect(morning.azimuth).toBeGreaterThan(80);
    expect(morning.azimuth).toBeLessThan(110);
    expect(angleDiff(noon.azimuth, 180)).toBeLessThan(0.5);
    expect(noon.elevation).toBeGreaterThan(55);
    expect(evening.azimuth).toBeGreaterThan(250);
    expect(evening.azimuth).toBeLessThan(280);
  });

  it("refuses a latitude outside ±90° and a non-finite time, naming the value", () => {
    expect(() => sunPosition(0, 91, 0)).toThrow(/91/);
    expect(() => sunPosition(0, 0, NaN)).toThrow(/NaN/);
  });
});

describe("zones and instants", () => {
  it("reads UTC offsets and IANA names, and names an unknown zone", () => {
    expect(parseZone("UTC")).toEqual({ kind: "offset", minutes: 0, label: "UTC" });
    expect(parseZone("+05:30")).toEqual({ kind: "offset", minutes: 330, label: "+05:30" });
    expect(parseZone("UTC-7")).toEqual({ kind: "offset", minutes: -420, label: "-07:00" });
    expect(parseZone("-0800")).toEqual({ kind: "offset", minutes: -480, label: "-08:00" });
    expect(parseZone("America/Chicago")).toEqual({ kind: "iana", name: "America/Chicago" });
    expect(() => parseZone("Mars/Olympus")).toThrow(/Mars\/Olympus/);
    expect(() => parseZone("+15:00")).toThrow(/\+15:00/);
  });

  it("turns a wall time in a zone into the UTC instant, across daylight saving", () => {
    const chicago = parseZone("America/Chicago");
    expect(formatInstant(wallTimeToUtc({ date: "2026-01-15", time: "12:00" }, chicago))).toBe("2026-01-15T18:00:00Z");
    expect(formatInstant(wallTimeToUtc({ date: "2026-07-15", time: "12:00" }, chicago))).toBe("2026-07-15T17:00:00Z");
    // 2026-11-01 01:30 happens twice in Chicago: the earlier (CDT) is taken
    expect(formatInstant(wallTimeToUtc({ date: "2026-11-01", time: "01:30" }, chicago))).toBe("2026-11-01T06:30:00Z");
    // 2026-03-08 02:30 does not exist: read with the offset before the change (= 03:30 CDT)
    expect(formatInstant(wallTimeToUtc({ date: "2026-03-08", time: "02:30" }, chicago))).toBe("2026-03-08T08:30:00Z");
    expect(formatInstant(wallTimeToUtc({ date: "2026-06-21", time: "09:15:30" }, parseZone("+05:30")))).toBe("2026-06-21T03:45:30Z");
    expect(zoneOffsetMinutes(parseZone("Asia/Kathmandu"), Date.parse("2026-01-01T00:00:00Z"))).toBe(345);
    // years below 100 are years, not 1900 + y (Date.UTC's mapping)
    expect(new Date(wallTimeToUtc({ date: "0050-03-01", time: "00:00" }, parseZone("UTC"))).getUTCFullYear()).toBe(50);
    expect(() => wallTimeToUtc({ date: "2026-02-30", time: "12:00" }, chicago)).toThrow(/2026-02-30/);
    expect(() => wallTimeToUtc({ date: "2026-02-03", time: "25:00" }, chicago)).toThrow(/25:00/);
  });

  it("round-trips wall times and instants in random zones", () => {
    const rand = prng(15);
    const zones = ["UTC", "America/Chicago", "Europe/London", "Australia/Lord_Howe", "Asia/Kolkata", "-03:30", "Pacific/Chatham"].map(parseZone);
    for (let i = 0; i < 300; i++) {
      const ms = Math.round((Date.parse("1990-01-01T00:00:00Z") + rand() * 50 * 365.25 * 86400e3) / 1000) * 1000;
      const zone = zones[i % zones.length];
      const wall = utcToWallTime(ms, zone);
      const back = wallTimeToUtc(wall, zone);
      // equal, except in a repeated hour, where the earlier instant of the same wall time comes back
      if (back !== ms) {
        expect(utcToWallTime(back, zone)).toEqual(wall);
        expect(back).toBeLessThan(ms);
      }
    }
  });

  it("reads ISO 8601 instants (no offset = UTC) and refuses other text", () => {
    expect(parseInstant("2026-06-21T17:30:00Z")).toBe(Date.parse("2026-06-21T17:30:00Z"));
    expect(parseInstant("2026-06-21T12:30-05:00")).toBe(Date.parse("2026-06-21T17:30:00Z"));
    expect(parseInstant("2026-06-21T17:30")).toBe(Date.parse("2026-06-21T17:30:00Z"));
    expect(parseInstant("yesterday")).toBeNull();
    expect(parseInstant("2026-13-40T00:00Z")).toBeNull();
  });
});

describe("the clock in the URL hash", () => {
  it("round-trips the instant and the zone, and leaves them out by default", () => {
    const settings = { ...defaultSettings(), sunTime: "2026-06-21T17:30:00Z", timeZone: "+05:30" };
    const text = formatHash({ dataset: "x", view: null, settings });
    expect(text).toContain("t=2026-06-21T17%3A30%3A00Z");
    expect(text).toContain("tz=%2B05%3A30");
    expect(parseHash(text).settings).toEqual(settings);
    expect(formatHash({ dataset: "x", view: null, settings: defaultSettings() })).toBe("#ds=x");
  });

  it("keeps old links (no t=) on the sliders and ignores an unreadable time or zone", () => {
    const old = parseHash("#ds=x&sunAzimuth=120&sunElevation=10");
    expect(old.settings.sunTime).toBeNull();
    expect(old.settings.sunAzimuth).toBe(120);
    const bad = parseHash("#t=teatime&tz=Mars/Olympus");
    expect(bad.settings.sunTime).toBeNull();
    expect(bad.settings.timeZone).toBe("UTC");
    // typed by hand: an offset instant with an unescaped '+' (a space once decoded), an IANA zone
    const typed = parseHash("#t=2026-06-21T19:30+02:00&tz=Europe/Berlin");
    expect(typed.settings.sunTime).toBe("2026-06-21T17:30:00Z");
    expect(typed.settings.timeZone).toBe("Europe/Berlin");
  });
});

// The parity test (tests/python/test_sun.py) sets HEIGHTCAST_SUN_DUMP to a file and compares what
// this writes with server/headless/sun.py on the same inputs; without it the cases go to a
// temporary file (the test still runs).
describe("cases for the Python parity test", () => {
  it("writes random places and instants with their sun positions", () => {
    const rand = prng(2026);
    const cases = [];
    for (let i = 0; i < 500; i++) {
      const lon = -180 + 360 * rand();
      const lat = -89 + 178 * rand();
      const ms = Math.round(Date.parse("1900-01-01T00:00:00Z") + rand() * 200 * 365.25 * 86400e3);
      cases.push({ lon, lat, ms, ...sunPosition(lon, lat, ms) });
    }
    const out = process.env.HEIGHTCAST_SUN_DUMP ?? join(mkdtempSync(join(tmpdir(), "heightcast-sun-")), "sun.json");
    writeFileSync(out, JSON.stringify(cases));
    expect(JSON.parse(readFileSync(out, "utf-8"))).toHaveLength(500);
  });
});
