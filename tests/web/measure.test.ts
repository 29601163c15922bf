import { mkdtempSync, readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { elevationProfile, formatDistance, geodesicInverse, plotLines, polylineLength, sampleAlong } from "../../web/src/measure";
import { prng } from "./prng";

/** WGS84's equatorial radius (metres): a degree of the equator, a geodesic, is a·π/180. */
const A = 6378137;

describe("geodesic lengths", () => {
  it("measures the equator and a meridian quadrant as the ellipsoid says", () => {
    expect(geodesicInverse({ lon: 0, lat: 0 }, { lon: 1, lat: 0 }).distance).toBeCloseTo((A * Math.PI) / 180, 6);
    // the meridian quadrant of WGS84: 10 001 965.729 m (GeographicLib / Rapp)
    expect(geodesicInverse({ lon: 0, lat: 0 }, { lon: 0, lat: 90 }).distance).toBeCloseTo(10001965.729, 2);
  });

  it("sums a polyline's legs", () => {
    const pts = [
      { lon: -98.3, lat: 33.1 },
      { lon: -98.2, lat: 33.25 },
      { lon: -98.05, lat: 33.2 },
    ];
    const { total, legs } = polylineLength(pts);
    expect(legs).toHaveLength(2);
    expect(total).toBeCloseTo(legs[0] + legs[1], 9);
    expect(legs[0]).toBeCloseTo(geodesicInverse(pts[0], pts[1]).distance, 9);
    expect(polylineLength([pts[0]]).total).toBe(0);
    expect(() => polylineLength([{ lon: 0, lat: 95 }])).toThrow(/95/);
  });
});

describe("sampling along a line", () => {
  it("spaces n samples equally in distance, ends on the ends", () => {
    const pts = [
      { lon: 10, lat: 45 },
      { lon: 10.5, lat: 45.2 },
      { lon: 10.6, lat: 44.9 },
    ];
    const s = sampleAlong(pts, 101);
    const total = polylineLength(pts).total;
    expect(s).toHaveLength(101);
    expect(s[0]).toMatchObject({ lon: 10, lat: 45, distance: 0 });
    expect(s[100].distance).toBeCloseTo(total, 6);
    expect(s[100]).toMatchObject({ lon: 10.6, lat: 44.9 });
    // the last inner sample is on the last leg, 1/100 of the length from the end
    expect(geodesicInverse(s[99], pts[2]).distance).toBeCloseTo(total / 100, 4);
    // each sample lies at its distance: the geodesic from the start's leg or the joints adds up
    for (let k = 1; k < 101; k++) expect(s[k].distance - s[k - 1].distance).toBeCloseTo(total / 100, 6);
    const leg0 = polylineLength(pts.slice(0, 2)).total;
    for (const p of s.filter((p) => p.distance <= leg0)) expect(geodesicInverse(pts[0], p).distance).toBeCloseTo(p.distance, 4);
    expect(() => sampleAlong(pts, 1)).toThrow(/1/);
  });
});

describe("elevation profile", () => {
  // An analytic surface on the equator (a geodesic, where distance is a·Δλ exactly): three sine
  // periods over one degree, h = 500 + 300 sin(6π lon). 601 samples land on every crest and trough.
  const height = (lon: number, lat: number) => (Math.abs(lat) < 1e-9 ? 500 + 300 * Math.sin(6 * Math.PI * lon) : null);
  const line = [
    { lon: 0, lat: 0 },
    { lon: 1, lat: 0 },
  ];

  it("gives the analytic min, max, ascent and descent of a known surface", () => {
    const p = elevationProfile(line, 601, height);
    expect(p.length).toBeCloseTo((A * Math.PI) / 180, 6);
    expect(p.min!).toBeCloseTo(200, 6);
    expect(p.max!).toBeCloseTo(800, 6);
    // up 300 to the first crest, down and up 600 twice more, down 600 three times, up 300 to the end
    expect(p.ascent).toBeCloseTo(1800, 6);
    expect(p.descent).toBeCloseTo(1800, 6);
    for (const s of p.samples) expect(s.elevation!).toBeCloseTo(500 + 300 * Math.sin(6 * Math.PI * s.lon), 6);
  });

  it("undersamples narrow bumps honestly and converges as n grows", () => {
    const coarse = elevationProfile(line, 7, height); // a sample every half period: all at 500 m
    expect(coarse.ascent).toBeLessThan(1e-6);
    const errs = [32, 302, 3002].map((n) => Math.abs(elevationProfile(line, n, height).ascent - 1800));
    expect(errs[0]).toBeGreaterThan(1); // samples off the crests (n − 1 not a multiple of 12)
    expect(errs[1]).toBeLessThan(errs[0]);
    expect(errs[2]).toBeLessThan(errs[1]);
    expect(errs[2]).toBeLessThan(1);
  });

  it("skips voids in min/max and joins the ascent over them", () => {
    const ramp = (lon: number) => (lon > 0.4 && lon < 0.6 ? null : 100 * lon);
    const p = elevationProfile(line, 11, ramp);
    expect(p.samples.filter((s) => s.elevation === null)).toHaveLength(1);
    expect(p.min).toBeCloseTo(0, 9);
    expect(p.max).toBeCloseTo(100, 9);
    expect(p.ascent).toBeCloseTo(100, 9);
    expect(p.descent).toBe(0);
    expect(elevationProfile(line, 5, () => null)).toMatchObject({ min: null, max: null, ascent: 0 });
  });

  it("formats lengths for the readout", () => {
    expect(formatDistance(5.25)).toBe("5.25 m");
    expect(formatDistance(812.4)).toBe("812 m");
    expect(formatDistance(12345)).toBe("12.35 km");
  });
});

// The parity test (tests/python/test_measure.py) sets HEIGHTCAST_GEODESIC_DUMP to a file and
// compares these distances with the Python geographiclib's; without it they go to a temporary file.
describe("cases for the Python parity test", () => {
  it("writes random pairs of points with their geodesic distances", () => {
    const rand = prng(7);
    const cases = [];
    for (let i = 0; i < 1000; i++) {
      const a = { lon: -180 + 360 * rand(), lat: -90 + 180 * rand() };
      // half of them short (within a few km: the lengths a user measures), half anywhere
      const b = i % 2 ? { lon: a.lon + (rand() - 0.5) * 0.1, lat: Math.max(-90, Math.min(90, a.lat + (rand() - 0.5) * 0.1)) } : { lon: -180 + 360 * rand(), lat: -90 + 180 * rand() };
      cases.push({ a, b, distance: geodesicInverse(a, b).distance });
    }
    const out = process.env.HEIGHTCAST_GEODESIC_DUMP ?? join(mkdtempSync(join(tmpdir(), "heightcast-geod-")), "geodesic.json");
    writeFileSync(out, JSON.stringify(cases));
    expect(JSON.parse(readFileSync(out, "utf-8"))).toHaveLength(1000);
  });
});

describe("the profile plot", () => {
  it("maps distance to x and elevation to y (up), breaking lines at voids", () => {
    const line = [
      { lon: 0, lat: 0 },
      { lon: 1, lat: 0 },
    ];
    const p = elevationProfile(line, 11, (lon) => (lon > 0.45 && lon < 0.55 ? null : 100 + 50 * lon));
    const plot = plotLines(p, 200, 100, 10)!;
    expect(plot.lines).toHaveLength(2);
    const first = plot.lines[0][0];
    const last = plot.lines[1][plot.lines[1].length - 1];
    expect(first[0]).toBeCloseTo(10, 9); // the start at the left margin, lowest: the bottom margin
    expect(first[1]).toBeCloseTo(90, 9);
    expect(last[0]).toBeCloseTo(190, 6); // the end at the right margin, highest: the top margin
    expect(last[1]).toBeCloseTo(10, 9);
    expect(plotLines(elevationProfile(line, 3, () => null), 200, 100)).toBeNull();
  });
});
